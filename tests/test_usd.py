"""USD export checked with usd-core: structure, time samples, texture, extents, validation."""

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdShade, UsdSkel

from sdfm import errors, usd


def _grid(n=6):
    xs, ys = np.meshgrid(np.linspace(0, 10, n), np.linspace(0, 10, n))
    verts = np.stack([xs.ravel(), ys.ravel(), np.zeros(n * n)], 1).astype(np.float32)
    quads = [(r * n + c, r * n + c + 1, (r + 1) * n + c + 1, (r + 1) * n + c) for r in range(n - 1) for c in range(n - 1)]
    tris = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))], dtype=np.int32)
    uvs = verts[:, :2] / 10.0
    return verts, tris, uvs


def test_animation_texture_and_validation(tmp_path):
    verts, tris, uvs = _grid()
    frames = np.stack([verts + [0, 0, k] for k in range(4)]).astype(np.float32)
    frames[2, 5] += [1, 2, 3]
    tex = tmp_path / "textures" / "albedo.png"
    tex.parent.mkdir()
    tex.write_bytes(b"\x89PNG\r\n\x1a\n")  # only its path is checked here
    out = usd.write_face(tmp_path / "face.usda", frames, tris, uvs=uvs, triangle_uvs=tris, unit="mm", fps=30,
                         start_frame=10, texture=tex, metadata={"seed": 7, "blendweights": [0.5, 1.0]})
    stage = Usd.Stage.Open(str(out))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.001)
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode(), stage.GetTimeCodesPerSecond()) == (10, 13, 30)
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Face/Geometry"))
    assert mesh.GetPointsAttr().GetTimeSamples() == [10, 11, 12, 13]
    for k in range(4):
        np.testing.assert_allclose(np.array(mesh.GetPointsAttr().Get(10 + k)), frames[k])
        ext = np.array(mesh.GetExtentAttr().Get(10 + k))
        np.testing.assert_allclose(ext, [frames[k].min(0), frames[k].max(0)])
    assert len(mesh.GetNormalsAttr().Get(11)) == len(verts)
    assert list(mesh.GetFaceVertexIndicesAttr().Get()) == tris.ravel().tolist()
    st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
    assert st.GetInterpolation() == UsdGeom.Tokens.faceVarying and len(st.GetIndices()) == tris.size
    material, _ = UsdShade.MaterialBindingAPI(mesh.GetPrim()).ComputeBoundMaterial()
    albedo = UsdShade.Shader(stage.GetPrimAtPath(material.GetPath().AppendChild("Albedo")))
    asset = albedo.GetInput("file").Get()
    assert asset.path == "./textures/albedo.png"
    assert asset.resolvedPath and asset.resolvedPath.endswith("textures/albedo.png")
    assert stage.GetRootLayer().customLayerData["sdfm"]["seed"] == 7
    assert usd.validate(out) == []


def test_blendshape_rig_and_usdc(tmp_path):
    verts, tris, _ = _grid(4)
    deltas = np.zeros((2, len(verts), 3), np.float32)
    deltas[0, :, 2] = 1.0
    deltas[1, 3] = [0, 5, 0]
    weights = np.array([[0, 0], [1, 0], [0.5, 1]], np.float32)
    frames = verts[None] + np.einsum("te,evc->tvc", weights, deltas)
    out = usd.write_face(tmp_path / "rig.usdc", frames, tris, blendshapes={
        "names": ["jaw_open", "smile"], "neutral": verts, "deltas": deltas, "weights": weights})
    stage = Usd.Stage.Open(str(out))
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/FaceRig/Skeleton/Weights"))
    assert list(anim.GetBlendShapesAttr().Get()) == ["jaw_open", "smile"]
    np.testing.assert_allclose(np.array(anim.GetBlendShapeWeightsAttr().Get(3)), [0.5, 1.0])
    shape = UsdSkel.BlendShape(stage.GetPrimAtPath("/FaceRig/Geometry/smile"))
    np.testing.assert_allclose(np.array(shape.GetOffsetsAttr().Get())[3], [0, 5, 0])
    binding = UsdSkel.BindingAPI(stage.GetPrimAtPath("/FaceRig/Geometry"))
    assert len(binding.GetBlendShapeTargetsRel().GetTargets()) == 2
    assert usd.validate(out) == []


def test_bad_input_is_named_and_nothing_is_written(tmp_path):
    verts, tris, _ = _grid(3)
    with pytest.raises(errors.SdfmValueError, match="triangles"):
        usd.write_face(tmp_path / "a.usda", verts, tris + 100)
    with pytest.raises(errors.SdfmValueError, match="finite"):
        usd.write_face(tmp_path / "a.usda", np.full_like(verts, np.nan), tris)
    with pytest.raises(errors.SdfmValueError, match="unit"):
        usd.write_face(tmp_path / "a.usda", verts, tris, unit="inch")
    assert list(tmp_path.iterdir()) == []


def test_validation_reports_errors_of_a_bad_stage(tmp_path):
    stage = Usd.Stage.CreateNew(str(tmp_path / "bad.usda"))
    UsdGeom.Mesh.Define(stage, "/M")
    stage.Save()
    problems = usd.validate(tmp_path / "bad.usda")
    assert any("upAxis" in p for p in problems) and any("metersPerUnit" in p for p in problems)
