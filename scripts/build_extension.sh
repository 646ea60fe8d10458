#!/usr/bin/env bash
# Builds dist/sdfm-<version>.zip, the Blender extension (add-on + abi3 native wheel); see
# scripts/build_extension.py.
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck disable=SC1091
[ -f .venv/bin/activate ] && . .venv/bin/activate
export LIBTORCH_USE_PYTORCH=1
python scripts/build_extension.py "$@"
