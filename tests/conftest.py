"""Shared fixtures. Tests run in the venv that scripts/setup.sh builds; bpy is Blender 5.0.1 as a
module (4.2.0 under scripts/test_blender42.sh), so Blender tests run headless in this same process."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SDFM_BIN = ROOT / "target" / "release" / "sdfm"


@pytest.fixture
def empty_scene():
    """A factory-fresh, empty Blender scene."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield bpy.context.scene


def run_python(code, **kwargs):
    """Runs ``code`` in a fresh interpreter of this venv (for import-order tests)."""
    env = {k: v for k, v in os.environ.items() if k not in ("LD_LIBRARY_PATH", "LD_PRELOAD")}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, **kwargs)


def script_module(name):
    """scripts/<name>.py imported by path (scripts/ is not a package), as `sdfm_script_<name>`."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"sdfm_script_{name}", ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run_sdfm(*args, **kwargs):
    env = {k: v for k, v in os.environ.items() if k != "LD_LIBRARY_PATH"}
    return subprocess.run([str(SDFM_BIN), *map(str, args)], capture_output=True, text=True, env=env, **kwargs)


# --- Blender add-on (addon/) -------------------------------------------------------------------

@pytest.fixture(scope="session")
def face_model_files(tmp_path_factory):
    """Two tiny trained models (the second with another expression list) and a corrupt file,
    made once per run: {'main', 'other', 'corrupt', 'api', 'main_dataset'}; 'api' is
    sdfm.model.FaceModel, for decoding independently of the add-on; 'main_dataset' (with 68
    projected landmarks) is what 'main' was trained on."""
    import sdfm.model
    from addon_models import train_tiny

    out = tmp_path_factory.mktemp("addon_models")
    corrupt = out / "corrupt.sdfm"
    corrupt.write_bytes(b"SDFM\x00not really a model" * 7)
    main, other = train_tiny(out)
    return {"main": str(main), "other": str(other), "corrupt": str(corrupt), "api": sdfm.model.FaceModel,
            "main_dataset": str(out / "main.sdfmdata")}


@pytest.fixture(scope="session")
def smoke_head():
    """The built-in head at the recipe's smoke scale (scripts/builtin_head.toml: 6 subjects, one
    epoch, a two-step super-resolution run; ~1.5 min the first time), from its cache
    (${SDFM_CACHE_DIR:-~/.cache/sdfm}/builtin-head/smoke-<key>/), built there when missing: the
    path of its builtin-head.sdfm, the super-resolution companion beside it."""
    return script_module("builtin_head").ensure("smoke", sdfm=SDFM_BIN)


@pytest.fixture
def addon(empty_scene, face_model_files):
    """The add-on registered from the working tree (import addon), unregistered afterwards."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    import addon as module

    module.register()
    yield module
    module.unregister()
