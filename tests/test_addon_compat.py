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


def test_nla_strip_drives_the_mesh_and_is_remapped_with_the_sliders(addon, face_model_files):
    """The slider action pushed down to an NLA strip (the strip plays its own slot from 4.4 on):
    frames evaluate through the strip, and adopting a reordered expression list re-indexes the
    strip's F-curve."""
    import numpy as np

    from addon.core import animation
    from addon_helpers import mesh_co, native_vertices, z_of

    obj = add_face(bpy, face_model_files["main"])  # model: jaw_open, smile, brow_raise, blink
    names = [w.name for w in obj.sdfm.weights]
    w = obj.sdfm.weights
    w[1].value = 0.0
    w[1].keyframe_insert("value", frame=1)
    w[1].value = 0.8
    w[1].keyframe_insert("value", frame=9)
    ad = obj.animation_data
    action = ad.action
    strip = ad.nla_tracks.new().strips.new("take", 1, action)
    ad.action = None
    if "slots" in bpy.types.Action.bl_rna.properties:
        assert strip.action_slot is not None
    scene = bpy.context.scene
    for frame, smile in ((9, 0.8), (5, 0.4)):
        scene.frame_set(frame)
        b = np.zeros(len(names), np.float32)
        b[1] = smile
        np.testing.assert_allclose(mesh_co(obj), native_vertices(face_model_files["api"], face_model_files["main"],
                                                                 z_of(obj), b)[0], atol=1e-4)
    # An older slider order: smile at index 0; adopting the model's order moves its curve to 1.
    w.move(1, 0)
    strip_curves = animation.all_curve_collections(obj)[0]
    strip_curves[0].data_path = "sdfm.weights[0].value"
    assert bpy.ops.sdfm.adopt_expressions() == {'FINISHED'}
    assert [x.name for x in obj.sdfm.weights] == names
    assert [fc.data_path for fc in blender_compat.action_curves(action, blender_compat.action_slot(strip))] == \
        ["sdfm.weights[1].value"]


def test_use_nodes_gives_materials_and_worlds_their_default_nodes(empty_scene):
    material = bpy.data.materials.new("m")
    assert any(n.type == 'BSDF_PRINCIPLED' for n in blender_compat.use_nodes(material).nodes)
    world = bpy.data.worlds.new("w")
    assert "Background" in blender_compat.use_nodes(world).nodes


def test_physical_sky_is_nishitas_under_this_blenders_name(empty_scene):
    world = bpy.data.worlds.new("sky")
    sky = blender_compat.use_nodes(world).nodes.new("ShaderNodeTexSky")
    chosen = blender_compat.physical_sky(sky)
    assert sky.sky_type == chosen == ("MULTIPLE_SCATTERING" if bpy.app.version >= (5, 0, 0) else "NISHITA")
    assert hasattr(sky, "sun_elevation") and hasattr(sky, "sun_rotation")  # what render_batch's sky sets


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
