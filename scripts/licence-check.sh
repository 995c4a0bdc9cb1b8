#!/usr/bin/env bash
# Every dependency's licence against deny.toml's allow-list, with cargo-deny (pinned;
# installed from crates.io into ~/.cargo/bin when missing). Advisories are not
# checked: the RustSec database is on GitHub, out of this CI's reach.
set -euo pipefail
cd "$(dirname "$0")/.."
version=0.22.2
if ! cargo deny --version 2>/dev/null | grep -q " $version"; then
  cargo install cargo-deny --version "$version" --locked
fi
cargo deny check licenses
