# The README's two commands: `make demo` (main job on the bundled default) and
# `make test` (the whole test suite). Both install what is missing first.
.PHONY: demo test deps bench fixtures fmt

deps:
	./scripts/ensure-deps.sh

demo: deps
	cargo build --release
	./target/release/tendonscope process fixtures/sweep --out target/sweep-results.csv --plot target/sweep.png
	./target/release/tendonscope tensions --theta-deg 50 --phi-deg 30 --length-mm 157

test: deps
	cargo test --all-targets

bench: deps
	cargo bench
	cargo build --release && ./target/release/tendonscope bench fixtures/sweep

fixtures:
	./scripts/make-fixtures.sh

fmt:
	cargo fmt --all
