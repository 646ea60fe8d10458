"""addon/core/blender_compat.py on the Blender running the tests (5.0.1 in the venv, 4.2.0 under
scripts/test_blender42.sh): each wrapper reaches the API this version has."""

import subprocess
import sys
from pathlib import Path

import bpy
import pytest

from addon_helpers import add_face

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
from addon.core import blender_compat  # noqa: E402


def test_render_engines_resolve_to_this_blenders_identifiers(empty_scene):
    for name, candidates in blender_compat.ENGINES.items():
        identifier = blender_compat.set_engine(empty_scene, name)
        assert identifier in candidates and empty_scene.render.engine == identifier


def test_missing_render_engine_names_what_was_tried(empty_scene, monkeypatch):
    monkeypatch.setitem(blender_compat.ENGINES, "OTHER", ("NO_SUCH_ENGINE",))
    with pytest.raises(ValueError, match=r"none of NO_SUCH_ENGINE .*CYCLES"):
        blender_compat.set_engine(empty_scene, "OTHER")


def test_action_curves_hold_a_keyed_slider(addon, face_model_files):
    obj = add_face(bpy, face_model_files["main"])
    obj.sdfm.weights[1].keyframe_insert("value", frame=3)
    ad = obj.animation_data
    slot = blender_compat.action_slot(ad)
    has_slots = "slots" in bpy.types.Action.bl_rna.properties
    assert (slot is not None) == has_slots  # slotted actions: 4.4 and later
    curves = blender_compat.action_curves(ad.action, slot)
    assert [fc.data_path for fc in curves] == ["sdfm.weights[1].value"]
    assert [tuple(kp.co) for kp in curves[0].keyframe_points] == [(3.0, 0.0)]


def test_use_nodes_gives_materials_and_worlds_their_default_nodes(empty_scene):
    material = bpy.data.materials.new("m")
    assert any(n.type == 'BSDF_PRINCIPLED' for n in blender_compat.use_nodes(material).nodes)
    world = bpy.data.worlds.new("w")
    assert "Background" in blender_compat.use_nodes(world).nodes


def test_multilayer_exr_settings_are_restored(empty_scene):
    settings = empty_scene.render.image_settings
    settings.file_format, settings.color_depth = "PNG", "16"
    with blender_compat.multilayer_exr(settings):
        assert (settings.file_format, settings.color_depth, settings.exr_codec) == ("OPEN_EXR_MULTILAYER", "32", "ZIP")
    assert (settings.file_format, settings.color_depth) == ("PNG", "16")
    if "media_type" in settings.bl_rna.properties:
        assert settings.media_type == "IMAGE"


EXIT_PROBE = r"""
import atexit, sys
sys.path[:0] = [{root!r}]
import bpy
import addon
from addon.ui.face import panel
# Registered before the add-on's hook, so it runs after it (atexit runs last-in first-out).
atexit.register(lambda: print("AT-EXIT registered:", panel.SDFM_PT_face.is_registered, flush=True))
addon.register()
addon.register()                 # register() runs unregister() first: the hook is re-armed
print("REGISTERED", panel.SDFM_PT_face.is_registered, flush=True)
"""


def test_add_on_registered_by_a_script_is_unregistered_at_exit(tmp_path):
    """A plain-Python script that registers the add-on and exits: the add-on is unregistered
    before Blender shuts down (bpy 4.2 as a module segfaults otherwise) and the exit status is 0."""
    assert blender_compat.running_as_module()
    r = subprocess.run([sys.executable, "-c", EXIT_PROBE.format(root=str(ROOT))], capture_output=True, text=True,
                       timeout=120, cwd=tmp_path)
    assert r.returncode == 0, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    assert "REGISTERED True" in r.stdout and "AT-EXIT registered: False" in r.stdout, r.stdout[-2000:]
