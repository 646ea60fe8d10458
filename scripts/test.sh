#!/usr/bin/env bash
# Runs every test: Rust unit and CLI tests, then pytest under .venv (headless Blender 5.0.1 through
# bpy included), then the Blender tests again under Blender 5.3.1 (.venv313, Python 3.13).
# Sets up first (idempotent), so it works on a fresh clone.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --no-demo
# shellcheck disable=SC1091
. .venv/bin/activate
export LIBTORCH_USE_PYTORCH=1
printf '\n== cargo test\n'
cargo test --release --locked -p sdfm -p sdfm-cli
printf '\n== pytest (Blender %s)\n' "$(python -c 'import bpy; print(bpy.app.version_string)')"
python -m pytest tests -q -p no:cacheprovider "$@"
printf '\n== pytest: the Blender tests under Blender 5.3 (.venv313, Python 3.13)\n'
OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} bash scripts/blender_tests.sh .venv313/bin/python "$@"
