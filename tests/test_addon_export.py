"""USD export from the add-on: the face's live animation, texture and blend-shape rig, checked
with usd-core against the native decode at each frame."""

import numpy as np
from pxr import Usd, UsdGeom, UsdSkel

from addon_helpers import add_face, native_vertices, z_of


def test_export_usd_matches_live_frames_and_validates(addon, face_model_files, tmp_path):
    import bpy

    from sdfm import usd

    obj = add_face(bpy, face_model_files["main"])
    obj.sdfm.seed = 3
    bpy.ops.sdfm.random_identity()
    w = obj.sdfm.weights
    w[0].value = 0.0
    w[0].keyframe_insert("value", frame=1)
    w[0].value = 1.2
    w[0].keyframe_insert("value", frame=3)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 3
    scene.frame_set(1)
    bpy.context.view_layer.objects.active = obj
    out = tmp_path / "face.usda"
    assert bpy.ops.sdfm.export_usd(filepath=str(out), blendshapes=True) == {'FINISHED'}

    stage = Usd.Stage.Open(str(out))
    mesh = UsdGeom.Mesh(stage.GetDefaultPrim().GetChild("Geometry"))
    assert mesh.GetPointsAttr().GetTimeSamples() == [1, 2, 3]
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    e = len(w)
    for frame, weight in ((1, 0.0), (3, 1.2)):
        b = np.zeros(e, np.float32)
        b[0] = weight
        expect = native_vertices(face_model_files["api"], face_model_files["main"], z_of(obj), b, live=False)[0]
        np.testing.assert_allclose(np.array(mesh.GetPointsAttr().Get(frame)), expect, atol=1e-4)
    anim = next(UsdSkel.Animation(p) for p in stage.Traverse() if p.IsA(UsdSkel.Animation))
    assert list(anim.GetBlendShapesAttr().Get()) == [x.name for x in w]
    np.testing.assert_allclose(np.array(anim.GetBlendShapeWeightsAttr().Get(3))[0], 1.2, atol=1e-5)
    assert (tmp_path / "textures" / "face_albedo.png").exists()
    assert usd.validate(out) == []


def test_export_menu_entry_is_registered(addon):
    import bpy

    from addon.ui.export import operators

    assert operators.menu_entry in bpy.types.TOPBAR_MT_file_export._dyn_ui_initialize()
