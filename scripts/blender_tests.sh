#!/usr/bin/env bash
# Runs the tests that use Blender (each tests/test_*.py naming bpy, addon or blender_scripts) with
# the Python given first, which imports some bpy; pytest's own arguments follow:
#   bash scripts/blender_tests.sh .venv313/bin/python -k export
# scripts/test.sh runs them under Blender 5.3 (.venv313), scripts/test_blender42.sh under 4.2 LTS.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=$1
shift
mapfile -t TESTS < <(grep -lwE "bpy|addon|blender_scripts" tests/test_*.py)
export LIBTORCH_USE_PYTORCH=1
exec "$PY" -m pytest -q -p no:cacheprovider "${TESTS[@]}" "$@"
