"""The extension ships a trained head (issue 34, items 1 and 6): the zip scripts/build_extension.py
builds, with the recipe's smoke-scale head (tests' stand-in for the full one: the same steps and
files), passes the validator and installs into headless Blender (the README's own command, with
maturin's wheel, once; the probe wheel elsewhere); Add Built-in Head puts the face
in the scene from the extension's own folder with no training; its sliders key, the .blend saves
and reloads with the face working, a frame renders in Cycles and one in EEVEE; a Live Link Face
capture drives it with no map; a zip without the head says so."""

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from addon_helpers import call
from test_addon_habits import write_live_link_face_csv
from test_addon_package import _blender_ext, _builder, _probe_wheel

TESTS = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def head_zip(smoke_head, tmp_path_factory):
    """The extension zip with the smoke head (and the probe wheel: the native module comes from
    the venv, as in test_addon_package)."""
    out = tmp_path_factory.mktemp("head_zip")
    return _builder().build_zip(_probe_wheel(out), out / "dist", head=smoke_head)


def test_the_zip_carries_the_head_and_its_companion_and_passes_strict_validation(head_zip):
    umask = os.umask(0)
    os.umask(umask)
    assert os.stat(head_zip).st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's private 0600
    with zipfile.ZipFile(head_zip) as z:
        names = set(z.namelist())
    assert {"models/builtin-head.sdfm", "models/builtin-head.sr.safetensors"} <= names
    result = _blender_ext().pkg_manifest_from_archive_and_validate(str(head_zip), strict=True)
    assert not isinstance(result, str), result


def test_a_head_not_named_as_the_recipe_names_it_is_refused(smoke_head, tmp_path):
    import shutil

    renamed = tmp_path / "other.sdfm"
    shutil.copy(smoke_head, renamed)
    shutil.copy(Path(smoke_head).with_name("builtin-head.sr.safetensors"), tmp_path / "other.sr.safetensors")
    with pytest.raises(ValueError, match="must be named builtin-head.sdfm"):
        _builder().build_zip(_probe_wheel(tmp_path), tmp_path / "dist", head=renamed)
    alone = tmp_path / "alone" / "builtin-head.sdfm"
    alone.parent.mkdir()
    shutil.copy(smoke_head, alone)
    with pytest.raises(FileNotFoundError, match="super-resolution companion builtin-head.sr.safetensors"):
        _builder().build_zip(_probe_wheel(tmp_path), tmp_path / "dist", head=alone)


# Run in a fresh Blender with a throwaway user folder: install the zip as Install from Disk does,
# add the head with training made impossible, key, save, reload, render.
INSTALLED = r"""
import os, sys, time
import bpy
import numpy as np
sys.path.insert(0, {tests!r})
r = bpy.ops.extensions.package_install_files(filepath={zip!r}, repo="user_default", enable_on_install=True)
assert r == {{'FINISHED'}}, r
import sdfm.model
def no_training(*a, **k):
    raise AssertionError("the built-in head must not train")
sdfm.model.train = no_training
from bl_ext.user_default.sdfm.core import builtin_head, demo, materials, view
demo.run = no_training
from test_addon_render import _render_setup
for o in list(bpy.data.objects):  # the startup file's cube would hide the head
    bpy.data.objects.remove(o)
start = time.perf_counter()
assert bpy.ops.sdfm.add_builtin_head() == {{'FINISHED'}}
print(f"FIRST-FACE {{time.perf_counter() - start:.2f}} s")
obj = bpy.context.active_object
assert obj.sdfm.is_face and obj.name == "Built-in Head"
assert obj.sdfm.model_path == os.path.join(builtin_head.MODEL_DIR, "builtin-head.sdfm")
assert obj.sdfm.model_path.startswith(os.environ["BLENDER_USER_RESOURCES"])  # the extension's own folder
assert obj.sdfm.sr_path.endswith("builtin-head.sr.safetensors")
assert len(obj.data.vertices) == 26719 and len(obj.sdfm.weights) == 57
assert len(obj.data.materials) >= 5, [m.name for m in obj.data.materials]
w = obj.sdfm.weights
w["jawOpen"].value = 0.0
w["jawOpen"].keyframe_insert("value", frame=1)
w["jawOpen"].value = 1.0
w["jawOpen"].keyframe_insert("value", frame=10)
bpy.context.scene.frame_set(1)
closed = np.array(view.resolve(obj).vertices())
bpy.context.scene.frame_set(10)
opened = np.array(view.resolve(obj).vertices())
assert np.abs(opened - closed).max() > 1.0, np.abs(opened - closed).max()  # mm: the jaw moved
blend = os.path.join({tmp!r}, "head.blend")
assert bpy.ops.wm.save_as_mainfile(filepath=blend) == {{'FINISHED'}}
bpy.ops.wm.open_mainfile(filepath=blend)
obj = bpy.data.objects["Built-in Head"]
scene = bpy.context.scene
scene.frame_set(10)
assert obj.sdfm.weights["jawOpen"].value == 1.0
assert np.allclose(np.array(view.resolve(obj).vertices()), opened, atol=1e-4)
assert view.status(obj)[0] != 'ERROR', view.status(obj)
scene = _render_setup(bpy, __import__("pathlib").Path({tmp!r}))
from bl_ext.user_default.sdfm.core import blender_compat
blender_compat.set_engine(scene, {engine!r})
scene.eevee.taa_render_samples = 1
scene.render.filepath = os.path.join({tmp!r}, "frame.png")
bpy.ops.render.render(write_still=True)
image = bpy.data.images.load(scene.render.filepath)
side = scene.render.resolution_x
pixels = np.array(image.pixels[:]).reshape(side, side, 4)[..., :3]
assert np.isfinite(pixels).all() and pixels.std() > 0.01, pixels.std()
print("INSTALLED-OK")
"""


def _run_installed(head_zip, tmp_path, engine):
    env = {k: v for k, v in os.environ.items() if k not in ("LD_LIBRARY_PATH", "LD_PRELOAD")}
    env["BLENDER_USER_RESOURCES"] = str(tmp_path / "user")
    script = INSTALLED.format(zip=str(head_zip), tests=str(TESTS), tmp=str(tmp_path), engine=engine)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path)
    assert r.returncode == 0 and "INSTALLED-OK" in r.stdout, (r.stdout[-3000:], r.stderr[-3000:])
    print(next(line for line in r.stdout.splitlines() if line.startswith("FIRST-FACE")))


# Each engine in a Blender of its own: EEVEE's software OpenGL must not share a process with a
# later triton import (tests/test_addon_materials.py), and the installed extension is that
# process's anyway.
@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_the_installed_zip_adds_the_built_in_head_without_training_keys_saves_reloads_and_renders(
        head_zip, tmp_path, engine):
    _run_installed(head_zip, tmp_path, engine)


def test_the_zip_the_readmes_command_builds_installs_and_adds_the_head(smoke_head, tmp_path):
    """`bash scripts/build_extension.sh` itself (maturin's wheel, not the probe wheel), here with
    the smoke head: the zip installs and the head adds, keys, saves, reloads and renders. The
    wheel builds in minutes (cargo reuses the tree's build)."""
    root = TESTS.parent
    out = tmp_path / "dist"
    r = subprocess.run(["bash", str(root / "scripts" / "build_extension.sh"), "--head-file", str(smoke_head), "--out", str(out)],
                       capture_output=True, text=True, timeout=1800, cwd=root)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:])
    (built,) = out.glob("sdfm-*.zip")
    with zipfile.ZipFile(built) as z:
        wheels = [n for n in z.namelist() if n.startswith("wheels/")]
    assert len(wheels) == 1 and "abi3-manylinux_2_28_x86_64" in wheels[0], wheels
    _run_installed(built, tmp_path, "CYCLES")


@pytest.fixture
def shipped(addon, smoke_head, monkeypatch):
    """The add-on from the working tree, its models/ folder the smoke head's cache folder."""
    from addon.core import builtin_head

    monkeypatch.setattr(builtin_head, "MODEL_DIR", str(Path(smoke_head).parent))
    return addon


def test_a_live_link_face_capture_drives_the_shipped_head_with_no_map(shipped, tmp_path):
    import bpy

    from addon.core import animation, view

    assert bpy.ops.sdfm.add_builtin_head() == {'FINISHED'}
    obj = bpy.context.active_object
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.frame_start = 1
    capture = write_live_link_face_csv(tmp_path / "MySlate_7_iPhone.csv")  # jawOpen 0 → 1, mouthSmileLeft 0.5
    assert bpy.ops.sdfm.import_arkit(filepath=str(capture)) == {'FINISHED'}
    assert {"jawOpen", "mouthSmile_L", "eyeBlink_L", "browInnerUp_L", "browInnerUp_R"} <= set(animation.weight_curves(obj))
    shapes = []
    for frame, jaw in ((1, 0.0), (25, 1.0)):
        scene.frame_set(frame)
        assert obj.sdfm.weights["jawOpen"].value == pytest.approx(jaw, abs=1e-3)
        assert obj.sdfm.weights["mouthSmile_L"].value == pytest.approx(0.5, abs=1e-4)
        shapes.append(np.array(view.resolve(obj).vertices()))
    assert np.abs(shapes[1] - shapes[0]).max() > 1.0  # mm: the capture's jaw opens the head's


def test_a_blend_saved_where_the_extension_lived_elsewhere_binds_to_this_extensions_head(shipped, tmp_path):
    import bpy

    from addon.core import builtin_head, view

    assert bpy.ops.sdfm.add_builtin_head() == {'FINISHED'}
    obj = bpy.context.active_object
    obj.sdfm.weights["jawOpen"].value = 0.7
    opened = np.array(view.resolve(obj).vertices())
    # As another machine's (or user folder's) extension would have stored them.
    elsewhere = tmp_path / "other-user" / "extensions" / "user_default" / "sdfm" / "models"
    obj.sdfm.model_path = str(elsewhere / builtin_head.MODEL_NAME)
    obj.sdfm.sr_path = str(elsewhere / builtin_head.COMPANION_NAME)
    bpy.context.scene.sdfm.model_path = obj.sdfm.model_path
    path = str(tmp_path / "moved.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=path)
    obj = bpy.data.objects[builtin_head.FACE_NAME]
    assert obj.sdfm.model_path == builtin_head.model_path() == bpy.context.scene.sdfm.model_path
    assert obj.sdfm.sr_path == builtin_head.companion_path()
    assert view.status(obj)[0] != 'ERROR', view.status(obj)
    np.testing.assert_allclose(np.array(view.resolve(obj).vertices()), opened, atol=1e-4)
    # Any other missing model stays missing, and says so.
    assert builtin_head.moved(str(tmp_path / "models" / "mine.sdfm"), builtin_head.MODEL_NAME) is None
    assert builtin_head.moved(str(tmp_path / "elsewhere" / builtin_head.MODEL_NAME), builtin_head.MODEL_NAME) is None


def test_add_built_in_head_without_the_head_in_the_zip_says_so(addon, monkeypatch, tmp_path):
    import bpy

    from addon.core import builtin_head, state

    monkeypatch.setattr(builtin_head, "MODEL_DIR", str(tmp_path / "models"))
    assert call(bpy.ops.sdfm.add_builtin_head) == {'CANCELLED'}
    idname, message = state.reports.operator_error
    assert idname == "SDFM_OT_add_builtin_head" and "no built-in head" in message and "build_extension.sh" in message
    assert not any(o.sdfm.is_face for o in bpy.data.objects)
