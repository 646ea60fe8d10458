#!/usr/bin/env bash
# Sets up everything sdfm needs on a fresh machine and runs the demo job:
#   .venv (Python 3.11) with the pinned PyPI packages, the `sdfm` binary, the `sdfm` Python module,
#   and .venv313 (Python 3.13) with bpy 5.3.1, for the Blender tests on the current Blender.
# Idempotent: a second run downloads nothing and rebuilds only what changed.
#   bash scripts/setup.sh            set up, then run the demo (outputs under out/demo/)
#   bash scripts/setup.sh --no-demo  set up only (scripts/test.sh uses this)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
PYTHON=${PYTHON:-python3.11}
step() { printf '\n== %s\n' "$*"; }

if [ ! -x .venv/bin/python ]; then
  step "creating .venv with $PYTHON"
  "$PYTHON" -m venv .venv
fi
# shellcheck disable=SC1091
. .venv/bin/activate

if ! cmp -s requirements.lock .venv/.installed-requirements.lock; then
  step "installing Python packages from requirements.lock (PyTorch with CUDA libraries: ~5 GB)"
  python -m pip install --disable-pip-version-check --progress-bar off -r requirements.lock
  cp requirements.lock .venv/.installed-requirements.lock
else
  step "Python packages: up to date"
fi

# torch-sys locates libtorch in the venv's torch package (LIBTORCH_USE_PYTORCH=1, also set in
# .cargo/config.toml); one release profile serves the binary, the tests and the Python module.
export LIBTORCH_USE_PYTORCH=1
step "building the sdfm binary (first time: ~3 min, torch-sys compiles its C++ once)"
cargo build --release --locked -p sdfm-cli
ln -sf "$ROOT/target/release/sdfm" .venv/bin/sdfm

step "building the Python module sdfm._native"
# maturin develop puts the extension beside native/python/python/sdfm/ and links that folder
# into the venv, so Python edits apply without reinstalling.
maturin develop --release --locked -m native/python/Cargo.toml
python -c "import sdfm; print('sdfm', sdfm.__version__, 'imports in the venv')"

# Blender moved to Python 3.13 with 5.1, and PyPI's bpy 5.3.x is built for 3.13 only, so the
# current Blender gets a second venv: .venv313 holds what the Blender tests import there (bpy
# 5.3.1 with the NumPy 2 it brings, usd-core, pytest; requirements-bpy53.lock, ~430 MB). The sdfm
# module is abi3 and finds libtorch through its rpath into .venv's torch, so a .pth shares it
# and no second PyTorch (4 GB) is installed; the add-on imports PyTorch's Python API only for
# its thread count, where that package is there.
PYTHON313=${PYTHON313:-python3.13}
if [ ! -x .venv313/bin/python ]; then
  step "creating .venv313 with $PYTHON313 (Blender 5.3 as a module)"
  "$PYTHON313" -m venv .venv313
fi
if ! cmp -s requirements-bpy53.lock .venv313/.installed-requirements.lock; then
  step "installing bpy 5.3.1 and the Blender tests' packages into .venv313 (~430 MB)"
  .venv313/bin/python -m pip install --disable-pip-version-check --progress-bar off -r requirements-bpy53.lock
  cp requirements-bpy53.lock .venv313/.installed-requirements.lock
else
  step ".venv313 packages: up to date"
fi
SITE313=$(.venv313/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
echo "$ROOT/native/python/python" > "$SITE313/sdfm_source.pth"
.venv313/bin/python -c "import bpy, sdfm; print('sdfm', sdfm.__version__, 'imports beside Blender', bpy.app.version_string, 'in .venv313')"

if [ "${1:-}" = "--no-demo" ]; then
  exit 0
fi
step "demo"
python blender_scripts/demo.py --out out/demo
