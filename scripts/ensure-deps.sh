#!/usr/bin/env bash
# Installs what the build and the tests need on a fresh Debian 12 machine, only where
# it is missing: OpenCV 4.6 (+ clang for the opencv crate's binding generator), and
# Python's venv for the test-only bag writer (scripts/bag-tools.sh).
# Run as root (CI) or with sudo available.
set -euo pipefail
need=()
for p in libopencv-dev clang libclang-dev pkg-config; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || need+=("$p")
done
python3 -c 'import venv, ensurepip' 2>/dev/null || need+=(python3-venv)
if [ "${WITH_BROWSER:-0}" = 1 ]; then
  # The dashboard test: Debian's Chromium, driven by playwright-core from npm.
  dpkg-query -W -f='${Status}' chromium 2>/dev/null | grep -q "install ok installed" || need+=(chromium)
  command -v node >/dev/null || need+=(nodejs)
  command -v npm >/dev/null || need+=(npm)
fi
if [ ${#need[@]} -gt 0 ]; then
  echo "ensure-deps: installing ${need[*]}" >&2
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi
command -v cargo >/dev/null || { echo "ensure-deps: cargo not found: install Rust (rustup) first" >&2; exit 1; }
