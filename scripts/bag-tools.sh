#!/usr/bin/env bash
# The test-only ROS 2 bag tools (tests/tools/bagtool.py): a virtualenv in
# target/bagtool-venv with the reference MCAP writer and reader from PyPI, pinned.
# Prints the venv's python. Idempotent; the tests call it once per run.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=target/bagtool-venv
stamp="$venv/.pinned-1"
if [ ! -f "$stamp" ]; then
  rm -rf "$venv"
  python3 -m venv "$venv" >&2
  "$venv/bin/pip" install -q --disable-pip-version-check \
    mcap==1.6.0 mcap-ros2-support==0.6.0 pillow==13.0.0 >&2
  touch "$stamp"
fi
echo "$PWD/$venv/bin/python"
