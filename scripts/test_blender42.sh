#!/usr/bin/env bash
# Runs the tests that use Blender (each tests/test_*.py naming bpy, addon or blender_scripts) under
# Blender 4.2 LTS, the oldest version the add-on's manifest accepts; `bash scripts/test.sh` runs
# them (and everything else) under the venv's bpy 5.0.1, and again under bpy 5.3.1 (.venv313).
# Not part of test.sh or CI: the first run
# downloads bpy 4.2.0 (519 MB).
#   bash scripts/test_blender42.sh                      all Blender tests under 4.2
#   bash scripts/test_blender42.sh -k render            pytest's own arguments pass through
#   BPY42_WHEEL=/path/bpy-4.2.0-cp311-...whl bash scripts/test_blender42.sh   install from a file
#
# .venv42 holds bpy 4.2.0 only; a .pth file appends .venv's site-packages (torch, numpy 1.26.4 —
# bpy 4.2 is a numpy 1.x build —, usd-core, pytest and the sdfm module, which is abi3 and built
# once), so nothing but bpy is installed twice and .venv42's own bpy comes first on sys.path.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3.11}
BPY42=${BPY42_WHEEL:-bpy==4.2.0}
step() { printf '\n== %s\n' "$*"; }

bash scripts/setup.sh --no-demo

if [ ! -x .venv42/bin/python ]; then
  step "creating .venv42 with $PYTHON"
  "$PYTHON" -m venv .venv42
fi
SITE=$(.venv42/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
MAIN_SITE=$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
PTH=$SITE/zz_sdfm_main_venv.pth
if [ ! -d "$SITE/bpy-4.2.0.dist-info" ]; then
  step "installing $BPY42 into .venv42 (519 MB; its dependencies come from .venv)"
  rm -f "$PTH"  # pip must not see .venv's bpy 5.0.1 as the one to replace
  .venv42/bin/python -m pip install --disable-pip-version-check --progress-bar off --no-deps "$BPY42"
fi
# addsitedir (not a bare path line) so .venv's own .pth files (the sdfm module's) are read too.
echo "import site; site.addsitedir('$MAIN_SITE')" > "$PTH"
.venv42/bin/python -c 'import bpy, sdfm; assert bpy.app.version[:2] == (4, 2), bpy.app.version_string; print("Blender", bpy.app.version_string, "with sdfm", sdfm.__version__)'

step "pytest under Blender 4.2"
bash scripts/blender_tests.sh .venv42/bin/python "$@"
