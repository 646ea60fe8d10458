"""Hostile situations in Blender (issue #12): each gives a clear message, the scene stays intact
and no exception escapes a handler."""

import os
import shutil

import numpy as np

from addon_helpers import add_face, call, mesh_co, native_vertices, weights, z_of


def _status(obj):
    from addon.core import view
    from addon.core import state
    return view.status(obj)


def test_edited_mesh_reports_and_keeps_mesh(addon, face_model_files):
    import bmesh
    import bpy

    from addon.core import handlers
    from addon.core import state

    obj = add_face(bpy, face_model_files["main"])
    bm = bmesh.new()
    bm.from_mesh(obj.data)
    bm.verts.ensure_lookup_table()
    bmesh.ops.delete(bm, geom=[bm.verts[0]], context='VERTS')
    bm.to_mesh(obj.data)
    bm.free()
    edited = mesh_co(obj).copy()
    state.reports.handler_error = None
    obj.sdfm.weights[0].value = 1.0
    bpy.context.scene.frame_set(4)
    level, msg = _status(obj)
    assert level == 'ERROR' and "edited" in msg and str(len(edited)) in msg
    np.testing.assert_array_equal(mesh_co(obj), edited)
    assert state.reports.handler_error is None
    assert bpy.ops.sdfm.rebuild_mesh() == {'FINISHED'}
    m = face_model_files["api"].load(face_model_files["main"])
    assert len(obj.data.vertices) == m.vertex_count and _status(obj)[1] == ""
    np.testing.assert_allclose(mesh_co(obj), native_vertices(face_model_files["api"], face_model_files["main"],
                                                             z_of(obj), weights(obj))[0], atol=1e-5)


def test_missing_model_on_reopen_keeps_last_mesh(addon, face_model_files, tmp_path):
    import bpy

    from addon.core import handlers
    from addon.core import state
    from addon.ui import base
    from addon.core import state

    model = str(tmp_path / ("moved" + os.path.splitext(face_model_files["main"])[1]))
    shutil.copy(face_model_files["main"], model)
    obj = add_face(bpy, model)
    obj.sdfm.weights[1].value = 0.5
    obj.sdfm.weights[1].keyframe_insert("value", frame=1)
    co = mesh_co(obj).copy()
    blend = str(tmp_path / "face.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    os.remove(model)
    state.reports.handler_error = None
    bpy.ops.wm.open_mainfile(filepath=blend)
    obj = bpy.data.objects["Face"]
    level, msg = _status(obj)
    assert level == 'ERROR' and "missing" in msg and model in msg and "last shape" in msg
    np.testing.assert_array_equal(mesh_co(obj), co)
    obj.sdfm.weights[1].value = 0.9
    bpy.context.scene.frame_set(7)
    np.testing.assert_array_equal(mesh_co(obj), co)
    assert state.reports.handler_error is None
    bpy.context.view_layer.objects.active = obj
    assert call(bpy.ops.sdfm.reload_model) == {'CANCELLED'}
    assert "missing" in state.reports.operator_error[1]


def test_corrupt_model_file_gives_message(addon, face_model_files):
    import bpy

    from addon.ui import base
    from addon.core import state

    bpy.context.scene.sdfm.model_path = face_model_files["main"]
    assert call(bpy.ops.sdfm.load_model, filepath=face_model_files["corrupt"]) == {'CANCELLED'}
    assert face_model_files["corrupt"] in state.reports.operator_error[1]
    assert bpy.context.scene.sdfm.model_path == face_model_files["main"]
    bpy.context.scene.sdfm.model_path = face_model_files["corrupt"]
    assert call(bpy.ops.sdfm.add_face) == {'CANCELLED'}
    assert not bpy.data.objects


def test_model_with_other_expressions_is_refused(addon, face_model_files):
    import bpy

    from addon.core import handlers
    from addon.core import state

    obj = add_face(bpy, face_model_files["main"])
    obj.sdfm.weights[0].value = 0.4
    names, b, co = [w.name for w in obj.sdfm.weights], weights(obj), mesh_co(obj).copy()
    state.reports.handler_error = None
    obj.sdfm.model_path = face_model_files["other"]
    obj.sdfm.weights[1].value = 0.3
    bpy.context.scene.frame_set(3)
    level, msg = _status(obj)
    assert level == 'ERROR' and "expressions differ" in msg
    assert [w.name for w in obj.sdfm.weights] == names and weights(obj)[0] == b[0]
    np.testing.assert_array_equal(mesh_co(obj), co)
    assert state.reports.handler_error is None


def test_native_module_missing_when_blend_opens(addon, face_model_files, tmp_path, monkeypatch):
    import bpy

    from addon.core import native, registry

    obj = add_face(bpy, face_model_files["main"])
    co = mesh_co(obj).copy()
    blend = str(tmp_path / "face.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)

    def no_native():
        raise ImportError("No module named 'sdfm._native'")

    monkeypatch.setattr(native, "_import_sdfm", no_native)
    # PyTorch's Python package is there (the .venv313 of bpy 5.3 has only sdfm's libtorch).
    monkeypatch.setattr(native, "torch_found", lambda: True)
    native.reset()
    registry.clear()
    bpy.ops.wm.open_mainfile(filepath=blend)
    obj = bpy.data.objects["Face"]
    level, msg = _status(obj)
    assert level == 'ERROR' and "native module is not installed" in msg and "Install from Disk" in msg
    np.testing.assert_array_equal(mesh_co(obj), co)
    ok, text = native.status()
    assert not ok and "native module" in text
    assert call(bpy.ops.sdfm.random_identity) == {'CANCELLED'}


def test_second_model_loaded_while_face_animates(addon, face_model_files):
    import bpy

    from addon.core import handlers
    from addon.core import state

    obj = add_face(bpy, face_model_files["main"])
    w = obj.sdfm.weights
    w[0].keyframe_insert("value", frame=1)
    w[0].value = 1.0
    w[0].keyframe_insert("value", frame=5)
    state.reports.handler_error = None
    bpy.context.scene.frame_set(2)
    assert bpy.ops.sdfm.load_model(filepath=face_model_files["other"]) == {'FINISHED'}
    other = add_face(bpy, face_model_files["other"])
    assert [x.name for x in other.sdfm.weights] != [x.name for x in w]
    for frame in (3, 5):
        bpy.context.scene.frame_set(frame)
        np.testing.assert_allclose(mesh_co(obj), native_vertices(face_model_files["api"], face_model_files["main"],
                                                                 z_of(obj), weights(obj))[0], atol=1e-5)
    assert _status(obj)[1] == "" and _status(other)[1] == ""
    assert state.reports.handler_error is None


def test_native_failure_inside_handler_does_not_escape(addon, face_model_files, monkeypatch):
    import bpy

    from addon.core import registry

    obj = add_face(bpy, face_model_files["main"])
    co = mesh_co(obj).copy()

    def broken(*args):
        raise RuntimeError("libtorch: out of memory")

    # The slider path resolves the model's key once and asks for the decoder by it.
    monkeypatch.setattr(registry, "decoder_by_key", broken)
    obj.sdfm.weights[0].value = 1.0  # RNA update callback
    bpy.context.scene.frame_set(9)   # frame_change_post
    level, msg = _status(obj)
    assert level == 'ERROR' and "out of memory" in msg
    np.testing.assert_array_equal(mesh_co(obj), co)


HOSTILE_SESSION = r"""
import sys
sys.path[:0] = [{root!r}, {tests!r}]
import bpy, numpy as np
import addon
from addon.core import handlers, view
from addon.core import state
bpy.ops.wm.read_factory_settings(use_empty=True)
addon.register()
def new_face():
    bpy.context.scene.sdfm.model_path = {main!r}
    assert bpy.ops.sdfm.add_face() == {{'FINISHED'}}
    obj = bpy.context.active_object
    obj.sdfm.weights[0].keyframe_insert("value", frame=1)
    obj.sdfm.weights[0].value = 2.0
    obj.sdfm.weights[0].keyframe_insert("value", frame=5)
    return obj
sc = bpy.context.scene
obj = new_face()
obj.name = "Renamed"                          # status and caches are keyed by session uid
obj.sdfm["z_id"] = [1.0, 2.0]                 # an identity code of the wrong size
sc.frame_set(3)
assert "identity code has 2 values" in view.status(obj)[1], view.status(obj)
obj.sdfm["z_id"] = [float("nan")] * 64
sc.frame_set(4)
obj.sdfm.weights[1].value = 99.0              # clamped to the hard range
assert obj.sdfm.weights[1].value == 2.0
obj.sdfm.model_path = {corrupt!r}
sc.frame_set(2)
assert view.status(obj)[0] == 'ERROR'
obj.sdfm.model_path = "/nonexistent/dir/model.sdfm"
sc.frame_set(3)
obj2 = new_face()
bpy.data.meshes.remove(obj2.data)             # the face's mesh deleted under it
sc.frame_set(4)
obj3 = new_face()
bpy.data.objects.remove(obj3)                 # the face object deleted
sc.frame_set(5)
for i in range(5):
    bpy.ops.ed.undo_push(message=str(i))
for i in range(12):                           # more undos than steps
    try:
        bpy.ops.ed.undo()
    except RuntimeError:
        pass
sc = bpy.context.scene                        # undo replaced the scene datablock
sc.frame_set(2)
obj4 = new_face()
addon.unregister()                            # faces stay, handlers gone
sc.frame_set(3)
addon.register()
sc.frame_set(4)
assert state.reports.handler_error is None, state.reports.handler_error
print("SESSION-OK")
"""


def test_hostile_session_exits_cleanly(face_model_files, tmp_path):
    """A run of hostile edits in a fresh headless Blender: exit status 0 (no segfault), no
    exception escaped a handler."""
    import subprocess
    import sys as _sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    script = HOSTILE_SESSION.format(root=str(root), tests=str(root / "tests"),
                                    main=face_model_files["main"], corrupt=face_model_files["corrupt"])
    r = subprocess.run([_sys.executable, "-c", script], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0 and "SESSION-OK" in r.stdout, (r.returncode, r.stdout[-3000:], r.stderr[-3000:])
