"""blender_scripts/render_batch.py: sidecars, deterministic shards, resume, manifest and contact sheet."""

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _render(model, out, *extra):
    sys.path.insert(0, str(ROOT / "blender_scripts"))
    import render_batch

    render_batch.main(["--model", str(model), "--out", str(out), "--identities", "2", "--expressions", "neutral,one-hot",
                       "--resolution", "48", "--samples", "2", *extra])


def test_shards_sidecars_resume_and_contact_sheet(face_model_files, tmp_path, capsys):
    model = face_model_files["main"]
    import sdfm.model

    expressions = sdfm.model.FaceModel.load(model).expressions
    total = 2 * (1 + len(expressions))
    _render(model, tmp_path, "--shard", "0/2")
    first = sorted(p.name for p in tmp_path.glob("*.json"))
    _render(model, tmp_path, "--shard", "1/2")
    both = sorted(p.name for p in tmp_path.glob("*.json"))
    assert len(first) == total // 2 and len(both) == total and set(first) < set(both)
    for p in tmp_path.glob("*.json"):
        side = json.loads(p.read_text())
        assert (tmp_path / side["image"]).exists()
        assert set(side["blendweights"]) == set(expressions)
        assert len(side["z_id"]) > 0 and side["identity_seed"] in (0, 1)
        cam = side["camera"]
        assert cam["intrinsics"]["width"] == 48 and len(cam["world_to_camera"]) == 4
    # Shards leave the manifest and contact sheet to the run that finalizes the whole job.
    assert not (tmp_path / "contact_sheet.png").exists()
    _render(model, tmp_path, "--finalize", "only")
    manifest = [json.loads(line) for line in (tmp_path / "manifest.jsonl").read_text().splitlines()]
    assert sorted(f"{m['image'][:-4]}.json" for m in manifest) == both
    assert (tmp_path / "contact_sheet.png").exists()
    capsys.readouterr()
    _render(model, tmp_path, "--shard", "0/2")  # rerun: everything of the shard is done
    assert f"{total // 2} done, 0 to render" in capsys.readouterr().out
    assert not list(tmp_path.glob(".*"))  # no temporaries left behind


def test_landmarks_exr_passes_and_usd_per_face(face_model_files, tmp_path):
    import bpy
    import numpy as np
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Matrix, Vector
    from pxr import Usd, UsdGeom, UsdShade

    import addon_models
    import exr_files
    from sdfm import usd

    size = 64
    _render(face_model_files["main"], tmp_path, "--identities", "1", "--expressions", "neutral,smile", "--exr", "--usd", "usda",
            "--resolution", str(size))
    model = face_model_files["api"].load(face_model_files["main"], device="cpu")
    np.testing.assert_array_equal(model.landmark_vertices, addon_models.landmark_vertices(int(round(model.vertex_count ** 0.5))))
    assert model.landmark_layout == "ibug68"
    scene = bpy.context.scene
    sides = [json.loads(p.read_text()) for p in sorted(tmp_path.glob("*.json"))]
    assert [s["expression"] for s in sides] == ["neutral", "smile"]
    for side in sides:
        # Landmarks: inside the image, and where Blender's own projection puts the vertices of
        # the mesh decoded here (not by the add-on) moved by the recorded face transform.
        lm = np.array(side["landmarks_2d"])
        assert side["landmark_layout"] == "ibug68" and lm.shape == (68, 2)
        assert (lm > 0).all() and (lm < size).all()
        np.testing.assert_allclose(side["camera"]["world_to_camera"], np.array(scene.camera.matrix_world.inverted()), atol=1e-6)
        b = np.array([side["blendweights"][e] for e in model.expressions], np.float32)
        verts = model.decode_blendweights(np.array(side["z_id"], np.float32), b)[0][0]
        to_world = Matrix(side["face_to_world"])
        expected = []
        for i in model.landmark_vertices:
            p = world_to_camera_view(scene, scene.camera, to_world @ Vector(verts[i].tolist()))
            expected.append([p.x * size, (1 - p.y) * size])
        np.testing.assert_allclose(lm, expected, atol=1e-3)

        # EXR: the combined image plus depth and normal passes with plausible values.
        planes, _ = exr_files.read(tmp_path / side["exr"])
        names = set(planes)
        depth = next(planes[n] for n in names if n.endswith("Depth.Z"))
        normal = np.stack([planes[next(n for n in names if n.endswith(f"Normal.{c}"))] for c in "XYZ"], -1)
        assert any(n.endswith("Combined.R") for n in names) and depth.shape == (size, size)
        world_to_cam = np.array(side["camera"]["world_to_camera"])
        face_depth = -(np.c_[verts @ np.array(to_world)[:3, :3].T + np.array(to_world)[:3, 3], np.ones(len(verts))] @ world_to_cam.T)[:, 2]
        on_face = depth < 1e3  # background: Cycles' "infinitely far"
        assert 0.2 < on_face.mean() < 0.95
        assert face_depth.min() - 1e-3 <= depth[on_face].min() and depth[on_face].max() <= face_depth.max() + 1e-3
        # A pixel averages its samples' normals: at the silhouette (about a tenth of the face's
        # pixels at 64²) they include the background's, and at folds of this bumpy test face they
        # differ (a tenth of the interior with the linear-start model), so the check is on pixels whose
        # four neighbours are face too, and on three quarters of them.
        interior = on_face & np.roll(on_face, 1, 0) & np.roll(on_face, -1, 0) & np.roll(on_face, 1, 1) & np.roll(on_face, -1, 1)
        lengths = np.linalg.norm(normal[interior], axis=1)
        assert interior.mean() > 0.1 and np.percentile(np.abs(lengths - 1), 75) < 0.02
        assert np.median(normal[on_face][:, 1]) < -0.5  # world normals face the camera (at −Y)

        # USD: the decoded mesh at one time code, its texture, extents, and a clean validation.
        stage = Usd.Stage.Open(str(tmp_path / side["usd"]))
        prim = stage.GetDefaultPrim()
        mesh = UsdGeom.Mesh(prim.GetChild("Geometry"))
        (t,) = mesh.GetPointsAttr().GetTimeSamples()
        np.testing.assert_allclose(np.array(mesh.GetPointsAttr().Get(t)), verts, atol=1e-4)
        np.testing.assert_allclose(np.array(mesh.GetExtentAttr().Get(t)), [verts.min(0), verts.max(0)], atol=1e-4)
        material, _ = UsdShade.MaterialBindingAPI(mesh.GetPrim()).ComputeBoundMaterial()
        albedo = UsdShade.Shader(stage.GetPrimAtPath(material.GetPath().AppendChild("Albedo")))
        assert Path(albedo.GetInput("file").Get().resolvedPath).is_file()
        custom = stage.GetRootLayer().customLayerData["sdfm"]
        assert custom["identity_seed"] == side["identity_seed"] and custom["blendweights"]["smile"] == side["blendweights"]["smile"]
        assert usd.validate(tmp_path / side["usd"]) == []


def test_expressions_from_a_performance_and_an_arkit_capture(face_model_files, tmp_path):
    import numpy as np

    from sdfm import apps

    model = face_model_files["main"]
    expressions = list(face_model_files["api"].load(model, device="cpu").expressions)
    weights = np.zeros((25, len(expressions)), np.float32)
    weights[:, expressions.index("smile")] = np.linspace(0, 1, 25)
    apps.write_performance(tmp_path / "take.csv", weights, expressions, fps=24.0)
    # An ARKit take at 60 fps (rows without a time column), mapped onto this model's names.
    (tmp_path / "arkit.csv").write_text("jawOpen,eyeBlinkLeft\n" + "".join(f"{k / 11:.4f},0.5\n" for k in range(12)))
    (tmp_path / "map.csv").write_text("arkit,expression\njawOpen,jaw_open\neyeBlinkLeft,blink\n")
    out = tmp_path / "out"
    _render(model, out, "--identities", "1", "--expressions", "neutral", "--performance", str(tmp_path / "take.csv"),
            "--arkit", str(tmp_path / "arkit.csv"), "--arkit-map", str(tmp_path / "map.csv"), "--frame-step", "10",
            "--no-mask")
    sides = {json.loads(p.read_text())["expression"]: json.loads(p.read_text()) for p in out.glob("*.json")}
    # Performance frames 0, 10, 20; the ARKit take resampled to 30 fps has 6 frames: 0 (and 10 is past it).
    assert set(sides) == {"neutral", "perf00000", "perf00010", "perf00020", "arkit00000"}
    assert sides["perf00020"]["blendweights"]["smile"] == pytest.approx(20 / 24, abs=1e-4)
    assert sides["perf00010"]["blendweights"]["jaw_open"] == 0
    assert sides["arkit00000"]["blendweights"]["blink"] == pytest.approx(0.5) and "mask" not in sides["neutral"]
    with pytest.raises(SystemExit, match="--performance .*missing.csv"):
        _render(model, out, "--performance", str(tmp_path / "missing.csv"))


def test_task_ranges_and_bad_input_name_what_is_wrong(tmp_path, capsys):
    sys.path.insert(0, str(ROOT / "blender_scripts"))
    import render_batch

    assert render_batch.parse_tasks("1-3,7") == {1, 2, 3, 7} and render_batch.parse_tasks("2-9:3") == {2, 5, 8}
    for bad in ("0-2", "5-3", "a-b", "1-4:0"):
        with pytest.raises(SystemExit):
            render_batch.parse_args(["--model", "m.sdfm", "--out", str(tmp_path), "--tasks", bad])
        assert f"--tasks '{bad}'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        render_batch.parse_args(["--model", "m.sdfm", "--out", str(tmp_path), "--vary", "pose,weather"])
    assert "--vary: weather not one of pose, camera, light" in capsys.readouterr().err
    sidecar = tmp_path / "x.json"
    sidecar.write_text('{"image": "x.png"}')
    with pytest.raises(SystemExit, match=r"--from-sidecar .*x.json: not a render_batch sidecar \(KeyError: 'render'\)"):
        render_batch.job_from_sidecar(sidecar)
