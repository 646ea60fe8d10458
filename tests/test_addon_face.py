"""The add-on in headless Blender: registration, faces, sliders, animation, undo, save/reload."""

import math

import numpy as np
import pytest

from addon_helpers import add_face, mesh_co, native_vertices, weights, z_of


def test_register_unregister_twice(addon):
    import bpy

    addon.register()  # second register on top of the fixture's: replaces cleanly
    assert hasattr(bpy.types.Object, "sdfm") and hasattr(bpy.ops.sdfm, "add_face")
    addon.unregister()
    addon.unregister()
    assert not hasattr(bpy.types.Object, "sdfm")
    handlers = [h.__name__ for h in bpy.app.handlers.frame_change_post]
    assert "on_frame_change" not in handlers
    addon.register()
    addon.register()
    assert [h.__name__ for h in bpy.app.handlers.frame_change_post].count("on_frame_change") == 1


def test_add_face_topology_uvs_material_transform(addon, face_model_files):
    import bpy

    obj = add_face(bpy, face_model_files["main"])
    m = face_model_files["api"].load(face_model_files["main"])
    mesh = obj.data
    assert len(mesh.vertices) == m.vertex_count and len(mesh.polygons) == len(m.triangles)
    loops = np.empty(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", loops)
    np.testing.assert_array_equal(loops.reshape(-1, 3), m.triangles)
    uv = np.empty(len(mesh.loops) * 2, dtype=np.float32)
    mesh.uv_layers["UVMap"].data.foreach_get("uv", uv)
    np.testing.assert_allclose(uv.reshape(-1, 2), np.asarray(m.uvs)[np.asarray(m.triangle_uvs).ravel()])
    smooth = np.empty(len(mesh.polygons), dtype=bool)
    mesh.polygons.foreach_get("use_smooth", smooth)
    assert smooth.all()
    tex = mesh.materials[0].node_tree.nodes["sdfm Albedo"]
    assert tex.type == 'TEX_IMAGE' and tex.image is not None
    assert [w.name for w in obj.sdfm.weights] == list(m.expressions)
    # The canonical → Blender conversion lives in the transform only: +Y up becomes +Z up.
    assert tuple(obj.rotation_euler) == pytest.approx((math.pi / 2, 0, 0))
    assert tuple(obj.scale) == pytest.approx((0.001,) * 3) if m.unit == "mm" else True
    up = obj.matrix_world.to_3x3() @ __import__("mathutils").Vector((0, 1, 0))
    assert up.z > 0 and abs(up.y) < 1e-6
    np.testing.assert_allclose(mesh_co(obj), native_vertices(face_model_files["api"], obj.sdfm.model_path,
                                                             z_of(obj), weights(obj))[0], atol=1e-5)


def test_slider_updates_mesh_like_native_decode(addon, face_model_files):
    import bpy

    obj = add_face(bpy, face_model_files["main"])
    before = mesh_co(obj).copy()
    obj.sdfm.weights[1].value = 0.8
    obj.sdfm.weights[0].value = -0.4
    b = weights(obj)
    expected = native_vertices(face_model_files["api"], face_model_files["main"], z_of(obj), b)[0]
    np.testing.assert_allclose(mesh_co(obj), expected, atol=1e-5)
    assert not np.allclose(mesh_co(obj), before, atol=1e-3)
    # World positions are the same vertices through the object transform (metres).
    world = np.array(obj.matrix_world)
    pts = expected @ world[:3, :3].T + world[:3, 3]
    assert abs(np.ptp(pts[:, 2]) - np.ptp(expected[:, 1]) * obj.scale[0]) < 1e-6


def test_slider_change_resolves_the_face_once(addon, face_model_files, monkeypatch):
    """One slider change canonicalises the model path once and stats the file once (the view
    keeps the key for the decoder cache and the update's signature)."""
    import bpy

    from addon.core import registry

    obj = add_face(bpy, face_model_files["main"])
    calls = {"key": 0, "stat": 0}
    key, stat = registry.key, registry.os.stat

    def counting_key(path):
        calls["key"] += 1
        return key(path)

    def counting_stat(path, *args, **kwargs):
        calls["stat"] += 1
        return stat(path, *args, **kwargs)

    monkeypatch.setattr(registry, "key", counting_key)
    monkeypatch.setattr(registry.os, "stat", counting_stat)
    obj.sdfm.weights[0].value = 0.7  # RNA update → face.update
    monkeypatch.undo()
    assert calls == {"key": 1, "stat": 1}
    b = weights(obj)
    expected = native_vertices(face_model_files["api"], face_model_files["main"], z_of(obj), b)[0]
    np.testing.assert_allclose(mesh_co(obj), expected, atol=1e-5)


def test_keyframed_sliders_follow_frames(addon, face_model_files):
    import bpy

    obj = add_face(bpy, face_model_files["main"])
    scene = bpy.context.scene
    w = obj.sdfm.weights
    w[0].value, w[2].value = 0.0, 1.0
    w[0].keyframe_insert("value", frame=1)
    w[2].keyframe_insert("value", frame=1)
    w[0].value, w[2].value = 1.0, 0.0
    w[0].keyframe_insert("value", frame=11)
    w[2].keyframe_insert("value", frame=11)
    api, path, z = face_model_files["api"], face_model_files["main"], z_of(obj)
    for frame in (1, 6, 11, 3):
        scene.frame_set(frame)
        b = weights(obj)
        if frame == 6:
            assert 0.2 < b[0] < 0.8 and 0.2 < b[2] < 0.8
        np.testing.assert_allclose(mesh_co(obj), native_vertices(api, path, z, b)[0], atol=1e-5)
    assert obj.animation_data.action is not None


def test_driver_on_slider_updates_mesh(addon, face_model_files):
    import bpy

    obj = add_face(bpy, face_model_files["main"])
    obj["ctl"] = 0.0
    fc = obj.driver_add('sdfm.weights[1].value')
    var = fc.driver.variables.new()
    var.targets[0].id = obj
    var.targets[0].data_path = '["ctl"]'
    fc.driver.expression = "var * 2"
    obj["ctl"] = 0.35
    obj.update_tag()
    bpy.context.view_layer.update()
    b = weights(obj)
    assert b[1] == pytest.approx(0.7)
    np.testing.assert_allclose(mesh_co(obj), native_vertices(face_model_files["api"], face_model_files["main"],
                                                             z_of(obj), b)[0], atol=1e-5)


def test_undo_restores_sliders_and_mesh(addon, face_model_files):
    import bpy

    obj = add_face(bpy, face_model_files["main"])
    bpy.ops.ed.undo_push(message="face added")
    neutral = mesh_co(obj).copy()
    obj.sdfm.weights[1].value = 1.0
    bpy.ops.ed.undo_push(message="slider")
    moved = mesh_co(obj).copy()
    assert not np.allclose(moved, neutral, atol=1e-3)
    name = obj.name
    bpy.ops.ed.undo()
    obj = bpy.data.objects[name]
    assert obj.sdfm.weights[1].value == 0.0
    np.testing.assert_allclose(mesh_co(obj), neutral, atol=1e-5)
    bpy.ops.ed.redo()
    obj = bpy.data.objects[name]
    assert obj.sdfm.weights[1].value == 1.0
    np.testing.assert_allclose(mesh_co(obj), moved, atol=1e-5)


def test_undo_handler_redecodes_from_restored_sliders(addon, face_model_files):
    """The undo_post logic itself: a mesh out of step with its sliders is re-decoded."""
    import bpy

    from addon.core import face, handlers

    obj = add_face(bpy, face_model_files["main"])
    obj.sdfm.weights[2].value = 0.6
    good = mesh_co(obj).copy()
    face.write_vertices(obj, good * 0)  # what an undo step might leave behind
    handlers.on_undo_redo(bpy.context.scene)
    np.testing.assert_allclose(mesh_co(obj), good, atol=1e-5)


def test_save_and_reload_keeps_face_identity_animation(addon, face_model_files, tmp_path):
    import bpy

    obj = add_face(bpy, face_model_files["main"])
    assert bpy.ops.sdfm.random_identity() == {'FINISHED'}
    obj.sdfm.weights[0].value = 0.25
    obj.sdfm.weights[3].keyframe_insert("value", frame=1)
    obj.sdfm.weights[3].value = 0.9
    obj.sdfm.weights[3].keyframe_insert("value", frame=9)
    bpy.ops.sdfm.store_identity(name="Alice")
    bpy.context.scene.frame_set(5)
    z, b, co = z_of(obj), weights(obj), mesh_co(obj).copy()
    path = str(tmp_path / "face.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert "Face" not in bpy.data.objects
    bpy.ops.wm.open_mainfile(filepath=path)
    obj = bpy.data.objects["Face"]
    np.testing.assert_array_equal(z_of(obj), z)
    np.testing.assert_allclose(weights(obj), b)
    assert obj.sdfm.identities["Alice"]["z_id"].to_list() == pytest.approx(list(z))
    np.testing.assert_allclose(mesh_co(obj), co, atol=1e-5)
    bpy.context.scene.frame_set(9)
    assert weights(obj)[3] == pytest.approx(0.9)
    np.testing.assert_allclose(mesh_co(obj), native_vertices(face_model_files["api"], face_model_files["main"],
                                                             z, weights(obj))[0], atol=1e-5)
