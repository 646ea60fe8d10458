"""Blender's own exporters on a live face (File > Export > USD, Alembic, and FBX through the
shape-key bake): the files read back (pxr, Blender's Alembic and FBX importers) hold the face's
per-frame points as the live mesh showed them."""

import numpy as np
import pytest
from pxr import Usd, UsdGeom

from addon_helpers import add_face, mesh_co

FRAMES = (1, 2, 3, 4)


def animated_face(bpy, path):
    """A face whose first two sliders are keyframed over FRAMES; returns (face, {frame: live
    vertices in the face's local space}, {frame: live vertices in world space})."""
    obj = add_face(bpy, path)
    w = obj.sdfm.weights
    for frame, (a, b) in zip(FRAMES, ((0.0, 0.0), (1.0, 0.2), (0.3, 1.0), (1.2, 0.6))):
        w[0].value, w[1].value = a, b
        w[0].keyframe_insert("value", frame=frame)
        w[1].keyframe_insert("value", frame=frame)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = FRAMES[0], FRAMES[-1]
    local, world = {}, {}
    m = np.asarray(obj.matrix_world)
    for frame in FRAMES:
        scene.frame_set(frame)
        local[frame] = mesh_co(obj).copy()
        world[frame] = local[frame] @ m[:3, :3].T + m[:3, 3]
    assert not np.allclose(local[1], local[3], atol=1e-3)  # the face really moves
    scene.frame_set(FRAMES[0])
    return obj, local, world


def face_points(stage):
    """The points attribute of the one mesh in `stage` (the caller keeps `stage` alive)."""
    meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert len(meshes) == 1, [m.GetPath() for m in meshes]
    return meshes[0].GetPointsAttr()


def test_blender_usd_export_writes_the_live_face_per_frame(addon, face_model_files, tmp_path):
    import bpy

    _, local, _ = animated_face(bpy, face_model_files["main"])
    out = tmp_path / "scene.usdc"
    assert bpy.ops.wm.usd_export(filepath=str(out), export_animation=True) == {'FINISHED'}
    stage = Usd.Stage.Open(str(out))
    points = face_points(stage)
    assert points.GetTimeSamples() == list(FRAMES)  # main before the live modifier: [] (static)
    for frame in FRAMES:
        np.testing.assert_allclose(np.asarray(points.Get(frame)), local[frame], atol=1e-4)


def test_blender_usd_export_skips_the_offset_attribute(addon, face_model_files, tmp_path):
    import bpy

    from addon.core import live

    animated_face(bpy, face_model_files["main"])
    out = tmp_path / "scene.usda"
    assert bpy.ops.wm.usd_export(filepath=str(out), export_animation=True) == {'FINISHED'}
    assert live.OFFSET.lstrip(".") not in out.read_text()


def test_blender_alembic_export_reads_back_as_the_live_face(addon, face_model_files, tmp_path):
    import bpy

    obj, _, world = animated_face(bpy, face_model_files["main"])
    out = tmp_path / "scene.abc"
    assert bpy.ops.wm.alembic_export(filepath=str(out), start=FRAMES[0], end=FRAMES[-1]) == {'FINISHED'}
    obj.hide_set(True)
    before = set(bpy.data.objects)
    assert bpy.ops.wm.alembic_import(filepath=str(out)) == {'FINISHED'}
    imported = [o for o in bpy.data.objects if o not in before and o.type == 'MESH']
    assert len(imported) == 1
    cached = imported[0]
    scene = bpy.context.scene
    for frame in FRAMES:
        scene.frame_set(frame)
        dg = bpy.context.evaluated_depsgraph_get()
        ev = cached.evaluated_get(dg)
        n = len(ev.data.vertices)
        co = np.empty(n * 3, np.float32)
        ev.data.vertices.foreach_get("co", co)
        m = np.asarray(ev.matrix_world)
        got = co.reshape(n, 3) @ m[:3, :3].T + m[:3, 3]
        np.testing.assert_allclose(got, world[frame], atol=1e-5)


def test_fbx_export_of_the_shape_key_bake_animates_the_key_values(addon, face_model_files, tmp_path):
    import bpy

    if not hasattr(bpy.ops.export_scene, "fbx") or not hasattr(bpy.ops.import_scene, "fbx"):
        pytest.skip("this Blender has no FBX add-on")
    obj, _, _ = animated_face(bpy, face_model_files["main"])
    names = [w.name for w in obj.sdfm.weights]
    expected = {}
    for frame in FRAMES:
        bpy.context.scene.frame_set(frame)
        expected[frame] = [w.value for w in obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).sdfm.weights]
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.sdfm.bake_shape_keys() == {'FINISHED'}
    baked = bpy.data.objects[f"{obj.name} (shape keys)"]
    bpy.ops.object.select_all(action='DESELECT')
    baked.select_set(True)
    out = tmp_path / "face.fbx"
    assert bpy.ops.export_scene.fbx(filepath=str(out), use_selection=True, bake_anim=True,
                                    bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False) == {'FINISHED'}

    bpy.ops.wm.read_factory_settings(use_empty=True)
    # anim_offset 0: the importer otherwise shifts the animation by its default of one frame
    assert bpy.ops.import_scene.fbx(filepath=str(out), anim_offset=0.0) == {'FINISHED'}
    imported = next(o for o in bpy.data.objects if o.type == 'MESH')
    keys = imported.data.shape_keys
    assert keys is not None and [k.name for k in keys.key_blocks][1:] == names
    assert keys.animation_data is not None and keys.animation_data.action is not None
    scene = bpy.context.scene
    for frame in FRAMES:
        scene.frame_set(frame)
        got = [keys.key_blocks[n].value for n in names[:2]]
        np.testing.assert_allclose(got, expected[frame][:2], atol=1e-3)
