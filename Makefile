# The README's two commands: `make demo` (main job on the bundled default) and
# `make test` (the whole test suite). Both install what is missing first.
.PHONY: demo test deps bench fixtures fmt

deps:
	./scripts/ensure-deps.sh

demo: deps
	cargo build --release
	./target/release/tendonscope tensions --theta-deg 50 --phi-deg 30 --length-mm 157
	./target/release/tendonscope design --plot target/design.svg

test: deps
	cargo test --all-targets

bench: deps
	cargo bench --bench model

fixtures:
	./scripts/make-fixtures.sh

fmt:
	cargo fmt --all
