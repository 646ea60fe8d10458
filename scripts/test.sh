#!/usr/bin/env bash
# Runs every test: Rust unit and CLI tests, then pytest (headless Blender through bpy included).
# Sets up first (idempotent), so it works on a fresh clone.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --no-demo
# shellcheck disable=SC1091
. .venv/bin/activate
export LIBTORCH_USE_PYTORCH=1
printf '\n== cargo test\n'
cargo test --release --locked -p sdfm -p sdfm-cli
printf '\n== pytest\n'
python -m pytest tests -q -p no:cacheprovider "$@"
