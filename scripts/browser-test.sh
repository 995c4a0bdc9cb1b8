#!/usr/bin/env bash
# The dashboard's browser test: Debian's headless Chromium driven by playwright-core
# against a real `tendonscope serve`. Screenshots land in target/browser/.
set -euo pipefail
cd "$(dirname "$0")/.."
WITH_BROWSER=1 ./scripts/ensure-deps.sh
[ -d tests/browser/node_modules/playwright-core ] || npm ci --prefix tests/browser --no-audit --no-fund
# `cargo test` (run first by `make test`) has built the binary; build it only when absent.
[ -x target/debug/tendonscope ] || cargo build -q --bin tendonscope
node tests/browser/dashboard.mjs
