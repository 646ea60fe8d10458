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


def test_batch_script_exports_sampled_faces_with_their_animation(face_model_files, tmp_path):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "blender_scripts"))
    import export_usd

    n = 3
    written = export_usd.main(["--model", face_model_files["main"], "--out", str(tmp_path), "--identities", "2",
                               "--identity-seed", "5", "--frames-per-expression", str(n), "--format", "usda", "--blendshapes"])
    model = face_model_files["api"].load(face_model_files["main"], device="cpu")
    e = len(model.expressions)
    # The sweep, written out independently of the script: expression k rises at frames 1 + k·n …
    weights = np.zeros((e * n, e), np.float32)
    for k in range(e):
        weights[k * n:(k + 1) * n, k] = np.sin(np.pi * np.arange(n) / (n - 1))
    assert [Path(w["path"]).name for w in written] == ["id0005.usda", "id0006.usda"]
    for seed, info in zip((5, 6), written):
        stage = Usd.Stage.Open(info["path"])
        assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1, e * n)
        root = stage.GetDefaultPrim()
        mesh = UsdGeom.Mesh(root.GetChild("Geometry"))
        assert mesh.GetPointsAttr().GetTimeSamples() == list(range(1, e * n + 1))
        expected = model.decode_blendweights(model.sample_identity(seed), weights)[0]
        for t in (1, 2, n + 2, e * n):
            np.testing.assert_allclose(np.array(mesh.GetPointsAttr().Get(t)), expected[t - 1], atol=1e-4)
            np.testing.assert_allclose(np.array(mesh.GetExtentAttr().Get(t)), [expected[t - 1].min(0), expected[t - 1].max(0)], atol=1e-4)
        material, _ = UsdShade.MaterialBindingAPI(mesh.GetPrim()).ComputeBoundMaterial()
        albedo = UsdShade.Shader(stage.GetPrimAtPath(material.GetPath().AppendChild("Albedo")))
        asset = albedo.GetInput("file").Get()
        assert asset.path.startswith("./textures/") and Path(asset.resolvedPath).is_file()
        anim = UsdSkel.Animation(stage.GetPrimAtPath(f"/{root.GetName()}Rig/Skeleton/Weights"))
        np.testing.assert_allclose(np.array(anim.GetBlendShapeWeightsAttr().Get(n + 2)), weights[n + 1], atol=1e-6)
        meta = stage.GetRootLayer().customLayerData["sdfm"]
        assert meta["identity_seed"] == seed
        np.testing.assert_allclose(np.array(meta["z_id"]), model.sample_identity(seed), atol=1e-6)
        assert usd.validate(info["path"]) == []
