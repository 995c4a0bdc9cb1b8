# The README's two commands: `make demo` (main job on the bundled default) and
# `make test` (the whole test suite). Both install what is missing first.
.PHONY: demo test deps bench fixtures fmt fuzz licences

deps:
	./scripts/ensure-deps.sh

demo: deps
	cargo build --release
	./target/release/tendonscope process fixtures/sweep --out target/sweep-results.csv --plot target/sweep.png
	@echo "Starting the live service on the bundled recording; open the dashboard address below (Ctrl-C stops)."
	./target/release/tendonscope serve

test: deps
	cargo test --all-targets
	./scripts/browser-test.sh
	./scripts/licence-check.sh

# Dependencies' licences (cargo-deny, deny.toml).
licences:
	./scripts/licence-check.sh

bench: deps
	cargo bench
	cargo build --release && ./target/release/tendonscope bench fixtures/sweep

fixtures:
	./scripts/make-fixtures.sh

fmt:
	cargo fmt --all

# Generated inputs for every parser (tests/it/fuzz.rs): 200 000 per target, 1 M in all.
fuzz: deps
	TENDONSCOPE_FUZZ_CASES=200000 cargo test --test it fuzz:: -- --nocapture 2>&1 | grep -E '^fuzz |^test result' | \
	  awk '/^fuzz/ {print; n += $$(NF-1)} /^test result/ {print} END {print "fuzz: " n " generated inputs in all"}'
