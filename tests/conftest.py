"""Shared fixtures. Tests run in the venv that scripts/setup.sh builds; bpy is Blender 5.0.1 as a
module, so Blender tests run headless in this same process."""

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


def run_sdfm(*args, **kwargs):
    env = {k: v for k, v in os.environ.items() if k != "LD_LIBRARY_PATH"}
    return subprocess.run([str(SDFM_BIN), *map(str, args)], capture_output=True, text=True, env=env, **kwargs)
