"""A face that stacks with the scene: the user's shape keys (correctives) on top of the live
result, modifiers after it (armature, subdivision, corrective smooth), linked and
library-overridden faces, with undo and save/reload."""

import numpy as np

from addon_helpers import add_face, mesh_co, native_vertices, weights, z_of


def decoded(face_model_files, obj):
    return native_vertices(face_model_files["api"], obj.sdfm.model_path, z_of(obj), weights(obj))[0]


def add_corrective(obj, offset, name="corrective"):
    """A shape key moving every vertex by `offset` (local space) over the rest shape."""
    if obj.data.shape_keys is None:
        obj.shape_key_add(name="Basis", from_mix=False)
    key = obj.shape_key_add(name=name, from_mix=False)
    n = len(obj.data.vertices)
    co = np.empty(n * 3, np.float32)
    key.data.foreach_get("co", co)
    key.data.foreach_set("co", (co.reshape(n, 3) + np.asarray(offset, np.float32)).ravel())
    key.value = 1.0
    return key


def test_corrective_shape_key_stacks_on_the_live_face(addon, face_model_files):
    import bpy

    from addon.core import view

    obj = add_face(bpy, face_model_files["main"])
    shift = np.array([0.0, 1.5, 0.0], np.float32)
    key = add_corrective(obj, shift)
    for value in (0.0, 1.0, 0.4):
        obj.sdfm.weights[0].value = value
        assert view.status(obj) == ('INFO', "")  # main: "the face mesh has shape keys" (refused)
        np.testing.assert_allclose(mesh_co(obj), decoded(face_model_files, obj) + shift, atol=1e-4)
    key.value = 0.5
    np.testing.assert_allclose(mesh_co(obj), decoded(face_model_files, obj) + shift / 2, atol=1e-4)


def test_corrective_survives_undo_and_save_reload(addon, face_model_files, tmp_path):
    import bpy

    obj = add_face(bpy, face_model_files["main"])
    shift = np.array([0.5, 0.0, -1.0], np.float32)
    add_corrective(obj, shift)
    bpy.ops.ed.undo_push(message="corrective")
    obj.sdfm.weights[1].value = 1.0
    bpy.ops.ed.undo_push(message="slider")
    name = obj.name
    bpy.ops.ed.undo()
    obj = bpy.data.objects[name]
    assert obj.sdfm.weights[1].value == 0.0 and obj.data.shape_keys is not None
    np.testing.assert_allclose(mesh_co(obj), decoded(face_model_files, obj) + shift, atol=1e-4)
    bpy.ops.ed.redo()
    obj = bpy.data.objects[name]
    np.testing.assert_allclose(mesh_co(obj), decoded(face_model_files, obj) + shift, atol=1e-4)

    path = tmp_path / "corrective.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    obj = bpy.data.objects[name]
    obj.sdfm.weights[2].value = 0.7
    np.testing.assert_allclose(mesh_co(obj), decoded(face_model_files, obj) + shift, atol=1e-4)


def test_armature_modifier_deforms_the_live_face_and_its_corrective(addon, face_model_files):
    """A production rig: correctives on the live face, then the skeleton (main refused the
    corrective, so the armature only ever saw the bare decode)."""
    import bpy

    obj = add_face(bpy, face_model_files["main"])
    shift = np.array([0.0, 0.0, 2.0], np.float32)
    add_corrective(obj, shift)
    arm_data = bpy.data.armatures.new("Rig")
    rig = bpy.data.objects.new("Rig", arm_data)
    bpy.context.collection.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode='EDIT')
    bone = arm_data.edit_bones.new("head")
    bone.head, bone.tail = (0, 0, 0), (0, 0, 1)  # bone Y = armature Z
    bpy.ops.object.mode_set(mode='OBJECT')
    group = obj.vertex_groups.new(name="head")
    group.add(list(range(len(obj.data.vertices))), 1.0, 'REPLACE')
    mod = obj.modifiers.new("Armature", 'ARMATURE')
    mod.object = rig
    rig.pose.bones["head"].location = (0.0, 0.01, 0.0)  # 1 cm up in the world
    m = np.asarray(obj.matrix_world)
    local_up = np.linalg.inv(m[:3, :3]) @ np.array([0.0, 0.0, 0.01])
    for value in (0.0, 1.0):
        obj.sdfm.weights[3].value = value
        bpy.context.view_layer.update()
        np.testing.assert_allclose(mesh_co(obj), decoded(face_model_files, obj) + shift + local_up, atol=1e-3)
    assert [m.name for m in obj.modifiers] == ["sdfm Live", "Armature"]  # the live offset comes first


def _static_copy_with(bpy, verts, template, modifier_type, **settings):
    """A plain mesh object with `verts` and one modifier of `modifier_type`: what the face's
    evaluated mesh must equal when its modifier comes after the live decode."""
    mesh = template.data.copy()
    mesh.vertices.foreach_set("co", np.ascontiguousarray(verts, np.float32).ravel())
    for name in [a.name for a in mesh.attributes if a.name.startswith(".sdfm")]:
        mesh.attributes.remove(mesh.attributes[name])
    copy = bpy.data.objects.new("Static", mesh)
    bpy.context.collection.objects.link(copy)
    mod = copy.modifiers.new("m", modifier_type)
    for k, v in settings.items():
        setattr(mod, k, v)
    return copy


def test_subdivision_after_the_live_face(addon, face_model_files):
    import bpy

    obj = add_face(bpy, face_model_files["main"])
    obj.sdfm.weights[0].value = 1.0
    sub = obj.modifiers.new("Subdivision", 'SUBSURF')
    sub.levels = 1
    live = decoded(face_model_files, obj)
    static = _static_copy_with(bpy, live, obj, 'SUBSURF', levels=1)
    got, want = mesh_co(obj), mesh_co(static)
    assert got.shape[0] > live.shape[0]
    np.testing.assert_allclose(got, want, atol=1e-4)


def test_corrective_smooth_after_the_live_face(addon, face_model_files):
    import bpy

    obj = add_face(bpy, face_model_files["main"])
    rest = mesh_co(obj).copy()
    cs = obj.modifiers.new("CorrectiveSmooth", 'CORRECTIVE_SMOOTH')
    cs.rest_source = 'ORCO'
    np.testing.assert_allclose(mesh_co(obj), rest, atol=1e-4)  # undeformed: nothing to correct
    obj.sdfm.weights[0].value = 1.0
    live, got = decoded(face_model_files, obj), mesh_co(obj)
    moved = np.linalg.norm(live - rest, axis=1).max()
    assert moved > 1.0
    # It smooths the live deformation (it sees it): close to, but not exactly, the decode.
    assert 0 < np.abs(got - live).max() < moved
    assert np.linalg.norm(got - rest, axis=1).max() > moved / 4


def _library_with_face(bpy, face_model_files, path, value):
    obj = add_face(bpy, face_model_files["main"])
    obj.name = "LibFace"
    obj.sdfm.weights[0].value = value
    saved = mesh_co(obj).copy()
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.read_homefile(use_empty=True)
    return saved


def _link(bpy, path, name="LibFace"):
    with bpy.data.libraries.load(str(path), link=True) as (_, dst):
        dst.objects = [name]
    obj = dst.objects[0]
    bpy.context.scene.collection.objects.link(obj)
    return obj


def test_linked_face_shows_its_library_shape_and_says_how_to_animate(addon, face_model_files, tmp_path):
    import bpy

    from addon.core import face, view

    lib = tmp_path / "lib.blend"
    saved = _library_with_face(bpy, face_model_files, lib, 0.8)
    obj = _link(bpy, lib)
    face.update(obj, force=True)
    np.testing.assert_allclose(mesh_co(obj), saved, atol=1e-4)
    level, message = view.status(obj)
    assert level == 'INFO' and "library override" in message and str(lib.name) in message


def test_library_overridden_face_decodes_and_survives_save_reload(addon, face_model_files, tmp_path):
    import bpy

    lib = tmp_path / "lib.blend"
    _library_with_face(bpy, face_model_files, lib, 0.0)
    obj = _link(bpy, lib).override_create(remap_local_usages=True)
    assert obj.override_library is not None
    obj.sdfm.weights[1].value = 1.0
    np.testing.assert_allclose(mesh_co(obj), decoded(face_model_files, obj), atol=1e-4)
    obj.sdfm.weights[1].keyframe_insert("value", frame=1)
    obj.sdfm.weights[1].value = 0.2
    obj.sdfm.weights[1].keyframe_insert("value", frame=5)
    shot = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot))
    bpy.ops.wm.open_mainfile(filepath=str(shot))
    obj = bpy.data.objects["LibFace"]
    assert obj.override_library is not None
    for frame, value in ((1, 1.0), (5, 0.2)):
        bpy.context.scene.frame_set(frame)
        assert abs(obj.sdfm.weights[1].value - value) < 1e-5
        np.testing.assert_allclose(mesh_co(obj), decoded(face_model_files, obj), atol=1e-4)
