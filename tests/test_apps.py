"""sdfm.apps and the application CLI: performances, editing, fitting, retargeting, landmark
training and capture on a tiny trained model; bad frames give warnings, not exceptions."""

import json

import numpy as np
import pytest

import sdfm
from sdfm.errors import SdfmFormatError, SdfmValueError
from conftest import run_sdfm
import grid_data

SIDE = 10
EXPRESSIONS = ["smile", "jaw_open", "frown"]
LANDMARK_VERTICES = np.array([(i * 37 + 11) % (SIDE * SIDE) for i in range(68)], dtype=np.int32)
LANDMARK_VERTICES[36], LANDMARK_VERTICES[45] = 6 * SIDE + 1, 6 * SIDE + SIDE - 2


def _grid():
    return grid_data.grid(SIDE)


def _shape(identity, weights, grid):
    x, y = grid[:, 0] / 10.0, grid[:, 1] / 10.0
    z = 2.0 * identity[0] * (1 - x * x) + identity[1] * y
    py = grid[:, 1].copy()
    for k, w in enumerate(weights):
        z = z + w * 1.5 * (1 + 0.5 * np.tanh(identity[0])) * np.sin((k + 1) * x + identity[1]) * (1 - y * y)
        py = py + w * 0.8 * np.cos((k + 1) * y)
    return np.stack([grid[:, 0], py, z], axis=1).astype(np.float32)


def _project(positions):
    """Pixels of the landmark vertices (orthographic, y down)."""
    p = positions[LANDMARK_VERTICES]
    return np.stack([320 + 8 * p[:, 0], 240 - 8 * p[:, 1]], axis=1).astype(np.float32)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """8 subjects × (neutral + 3 one-hot + 6 mixes), in mm, with 68 projected landmarks."""
    path = tmp_path_factory.mktemp("data") / "tiny.sdfmdata"
    rng = np.random.default_rng(1)
    grid = _grid()
    ids = rng.normal(size=(8, 2))
    rows = []
    for s in range(8):
        for b in [np.zeros(3)] + list(np.eye(3)) + [rng.uniform(0, 1, 3) for _ in range(6)]:
            rows.append((s, b.astype(np.float32)))
    shapes = np.stack([_shape(ids[s], b, grid) for s, b in rows])
    neutrals = np.stack([_shape(i, np.zeros(3), grid) for i in ids])
    reference = neutrals.mean(axis=0).astype(np.float32)
    meta = {
        "unit": "mm", "expressions": EXPRESSIONS,
        "subjects": [f"s{i}" for i in range(8)], "splits": {"train": list(range(6)), "validation": [6], "test": [7]},
        "sequences": [], "seed": 1, "landmark_layout": "ibug68",
    }
    tris = grid_data.write_static_dataset(path, grid, reference, (shapes - reference).astype(np.float32), rows, meta, {
        "landmark_vertices": LANDMARK_VERTICES,
        "landmarks": np.stack([_project(p) for p in shapes]),
    })
    return {"path": path, "ids": ids, "grid": grid, "tris": tris}


@pytest.fixture(scope="module")
def model_path(dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("model") / "tiny.sdfm"
    config = {"epochs": 60, "batch_size": 16, "n_id": 4, "n_exp": 8, "decoder_widths": [64, 64], "device": "cpu", "seed": 3, "learning_rate": 3e-3}
    sdfm.model.train(dataset["path"], out, config)
    return out


def _write_obj(path, vertices, tris):
    lines = [f"v {x} {y} {z}" for x, y, z in vertices] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in tris]
    path.write_text("\n".join(lines) + "\n")


def test_performance_files_round_trip_and_errors_name_file_and_column(tmp_path):
    w = np.array([[0.0, 0.5, 1.0], [0.25, -1.0, 2.0]], dtype=np.float32)
    for ext in ("csv", "json"):
        p = tmp_path / f"perf.{ext}"
        sdfm.apps.write_performance(p, w, EXPRESSIONS, frames=[10, 11], fps=30)
        back = sdfm.apps.read_performance(p)
        np.testing.assert_array_equal(back["weights"], w)
        assert back["expressions"] == EXPRESSIONS and back["frames"] == [10, 11]
    bad = tmp_path / "bad.csv"
    bad.write_text("frame,smile,jaw_open\n0,0.1,x\n")
    with pytest.raises(SdfmFormatError, match=r"bad\.csv.*line 2.*'jaw_open'"):
        sdfm.apps.read_performance(bad)


def test_edit_changes_only_the_range_continuously_and_clamps():
    w = np.full((100, 3), 0.5, dtype=np.float32)
    out = sdfm.apps.edit(w, EXPRESSIONS, "smile", add=1.0, start=40, end=80, ease=8)
    changed = np.nonzero(np.any(out != w, axis=1))[0]
    assert changed.min() > 40 and changed.max() < 80
    np.testing.assert_array_equal(out[:, 1:], w[:, 1:])
    assert np.max(np.abs(np.diff(out[:, 0]))) <= 1.5 / 8 + 1e-6
    assert out[60, 0] == 1.5
    big = sdfm.apps.edit(w, EXPRESSIONS, "frown", add=5.0, start=0, end=99, ease=0)
    assert np.all(big[:, 2] == 2.0)
    with pytest.raises(SdfmValueError, match="grin"):
        sdfm.apps.edit(w, EXPRESSIONS, "grin", add=1.0)


def test_retarget_own_identity_reproduces_the_fitted_source(dataset, model_path):
    m = sdfm.model.FaceModel.load(model_path, device="cpu")
    neutral = _shape(dataset["ids"][7], np.zeros(3), dataset["grid"])  # held-out actor
    weights = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.3, 0.8, 0.0], [0.0, 0.2, 0.9]], dtype=np.float32)
    source = np.stack([_shape(dataset["ids"][7], b, dataset["grid"]) for b in weights])
    fitted = sdfm.apps.fit(model_path, source, neutral=neutral, device="cpu")
    assert fitted["weights"].shape == (4, 3) and fitted["unit"] == "mm"
    res = fitted["residuals"]
    assert np.all(res["refined"] <= res["network_at_linear"] + 1e-4)
    own = sdfm.apps.retarget(model_path, neutral, fitted["weights"], device="cpu")
    assert own.shape == source.shape and own.dtype == np.float32
    err = np.sqrt(np.mean(np.sum((own - source) ** 2, axis=2)))
    motion = np.sqrt(np.mean(np.sum((source - source[:1]) ** 2, axis=2)))
    assert err < 0.5 * motion, f"own-identity retarget error {err} vs expression motion {motion}"
    # retargeting = decoding the target's identity code with the same weights
    z = m.encode_identity(neutral)
    direct, _ = m.decode_blendweights(z, fitted["weights"])
    np.testing.assert_allclose(own, direct, atol=1e-4)


def test_fit_skips_bad_frames_with_warnings(dataset, model_path):
    good = _shape(dataset["ids"][6], np.array([0.5, 0.0, 0.0]), dataset["grid"])
    frames = [good, good[:-5], good]
    out = sdfm.apps.fit(model_path, frames, optimize_latent=True, latent_steps=20, refine_steps=20, device="cpu")
    assert any("frame 1" in w for w in out["warnings"]), out["warnings"]
    assert np.isnan(out["residuals"]["refined"][1]) and not np.isnan(out["residuals"]["latent"][0])
    assert out["z_exp"].shape == (3, 8)
    np.testing.assert_allclose(out["weights"][1], out["weights"][0], atol=1e-5)


def test_train_landmarks_then_capture_with_bad_frames(dataset, model_path, tmp_path):
    net = tmp_path / "lm.safetensors"
    report = sdfm.apps.train_landmarks(dataset["path"], model_path, out=net, network={"hidden": 64, "layers": 2}, training={"epochs": 60, "batch_size": 16}, device="cpu")
    assert net.exists() and report.files == [str(net)]
    ids, grid = dataset["ids"], dataset["grid"]
    weights = np.eye(3, dtype=np.float32)
    lm = np.stack([_project(_shape(ids[7], b, grid)) for b in weights] + [np.full((68, 2), np.nan, np.float32)])
    lm[1, 36] = np.nan  # a lost marker
    m = sdfm.model.FaceModel.load(model_path, device="cpu")
    z = m.encode_identity(_shape(ids[7], np.zeros(3), grid))
    out = sdfm.apps.capture(model_path, lm, z, landmark_model=net, device="cpu")
    assert out["vertices"].shape == (4, SIDE * SIDE, 3) and out["z_exp"].shape == (4, 8)
    assert any("frame 3" in w for w in out["warnings"]) and any("frame 1" in w and "36" in w for w in out["warnings"])
    assert np.all(np.isfinite(out["vertices"]))
    assert out["weights"].shape == (4, 3)
    with pytest.raises(SdfmValueError, match="landmarks"):
        sdfm.apps.capture(model_path, np.zeros((2, 60, 2), np.float32), z, landmark_model=net, device="cpu")


def test_cli_edit_retarget_and_fit(dataset, model_path, tmp_path):
    perf = tmp_path / "perf.csv"
    sdfm.apps.write_performance(perf, np.tile(np.array([[0.2, 0.0, 0.5]], np.float32), (12, 1)), ["smile", "frown", "jaw_open"])
    edited = tmp_path / "perf2.csv"
    r = run_sdfm("edit", perf, "--expression", "smile", "--add", "0.5", "--frames", "2-9", "--ease", "2", "--out", edited)
    assert r.returncode == 0, r.stderr
    assert sdfm.apps.read_performance(edited)["weights"][5, 0] == pytest.approx(0.7)
    neutral = tmp_path / "target.obj"
    _write_obj(neutral, _shape(dataset["ids"][7], np.zeros(3), dataset["grid"]), dataset["tris"])
    out = tmp_path / "retarget"
    r = run_sdfm("retarget", model_path, "--target-neutral", neutral, "--weights", edited, "--out", out, "--device", "cpu")
    assert r.returncode == 0, r.stderr
    assert len(list((out / "obj").glob("frame_*.obj"))) == 12
    cache = sdfm.apps.read_cache(out / "performance.sdfmcache")
    assert cache["positions"].shape == (12, SIDE * SIDE, 3) and cache["meta"]["source"] == "retarget"
    assert cache["meta"]["expressions"] == EXPRESSIONS
    r = run_sdfm("fit", model_path, "--meshes", out / "obj", "--identity-neutral", neutral, "--out", tmp_path / "fit.json", "--device", "cpu", "--refine-steps", "30")
    assert r.returncode == 0, r.stderr
    fitted = sdfm.apps.read_performance(tmp_path / "fit.json")
    assert fitted["expressions"] == EXPRESSIONS and fitted["weights"].shape == (12, 3)
    # the fitted weights reproduce the meshes they were fitted to (weights of a tiny model need
    # not be unique; its shapes are what the fit matches)
    again = sdfm.apps.retarget(model_path, _shape(dataset["ids"][7], np.zeros(3), dataset["grid"]), fitted["weights"], device="cpu")
    err = np.sqrt(np.mean(np.sum((again - cache["positions"]) ** 2, axis=2)))
    neutral_err = np.sqrt(np.mean(np.sum((cache["positions"] - _shape(dataset["ids"][7], np.zeros(3), dataset["grid"])) ** 2, axis=2)))
    # (0.5 was needed between the identity-input normalisation fix d5273cd and the model's
    # linear shortcuts; with them the tiny model's fit is back within 0.2.)
    assert err < 0.2 * neutral_err, (err, neutral_err)
    report = json.loads((tmp_path / "fit.fit.json").read_text())
    assert report["unit"] == "mm" and len(report["residuals"]) == 12
    unknown = tmp_path / "unknown.csv"
    unknown.write_text("frame,grin\n0,1\n")
    r = run_sdfm("retarget", model_path, "--target-neutral", neutral, "--weights", unknown, "--out", out, "--device", "cpu")
    assert r.returncode != 0 and "unknown.csv" in r.stderr and "'grin'" in r.stderr


def test_read_landmarks_csv_and_json_with_lost_points(tmp_path):
    header = "frame," + ",".join(f"x{i},y{i}" for i in range(68))
    row = lambda f, lost: ",".join([str(f)] + [("" if i in lost else f"{i}.5") for i in range(136)])
    csv = tmp_path / "take.csv"
    csv.write_text("\n".join([header, row(4, set()), row(9, {72, 73})]) + "\n")
    t = sdfm.apps.read_landmarks(csv)
    assert t["frames"] == [4, 9] and t["landmarks"].shape == (2, 68, 2) and t["landmarks"].dtype == np.float32
    assert np.isnan(t["landmarks"][1, 36]).all() and t["landmarks"][0, 36, 0] == 72.5
    js = tmp_path / "take.json"
    js.write_text('{"fps": 30, "landmarks": [' + "[" + ",".join(["[1, null]"] + ["[2, 3]"] * 67) + "]]}")
    t = sdfm.apps.read_landmarks(js)
    assert t["frames"] == [0] and t["fps"] == 30 and np.isnan(t["landmarks"][0, 0, 1])
    bad = tmp_path / "bad.csv"
    bad.write_text("frame,x0\n0,1\n")
    with pytest.raises(SdfmFormatError, match=r"bad\.csv.*line 1"):
        sdfm.apps.read_landmarks(bad)
    with pytest.raises(SdfmValueError, match="frames"):
        sdfm.apps.capture(tmp_path / "none.sdfm", np.zeros((2, 68, 2), np.float32), np.zeros(4), frames=[1])


def _write_ply(path, vertices, tris):
    head = ["ply", "format ascii 1.0", f"element vertex {len(vertices)}", "property float x", "property float y", "property float z",
            f"element face {len(tris)}", "property list uchar int vertex_indices", "end_header"]
    lines = head + [f"{x} {y} {z}" for x, y, z in vertices] + [f"3 {a} {b} {c}" for a, b, c in tris]
    path.write_text("\n".join(lines) + "\n")


def test_mesh_sequences_are_obj_and_ply_in_frame_order_for_python_and_the_cli(dataset, model_path, tmp_path):
    from pathlib import Path

    folder = tmp_path / "take"
    folder.mkdir()
    shapes = [_shape(dataset["ids"][7], np.array(w, np.float32), dataset["grid"]) for w in ([0, 0, 0], [0.5, 0, 0], [0, 0.5, 0])]
    _write_obj(folder / "f_2.obj", shapes[0], dataset["tris"])
    _write_ply(folder / "f_3.PLY", shapes[1], dataset["tris"])
    _write_ply(folder / "f_10.ply", shapes[2], dataset["tris"])
    (folder / "f_5.obj").write_text("v 0 0 nope\n")
    (folder / "notes.txt").write_text("not a mesh\n")
    paths, frames = sdfm.apps.mesh_sequence_files(folder)
    assert [Path(p).name for p in paths] == ["f_2.obj", "f_3.PLY", "f_5.obj", "f_10.ply"] and frames == [2, 3, 5, 10]
    seq = sdfm.apps.read_mesh_sequence(folder)
    assert [m.shape for m in seq["meshes"]] == [shapes[0].shape, shapes[0].shape, (0, 3), shapes[0].shape]
    np.testing.assert_allclose(seq["meshes"][3], shapes[2], atol=1e-4)
    assert len(seq["warnings"]) == 1 and "f_5.obj" in seq["warnings"][0], seq["warnings"]
    # The CLI reads the same folder by the same rule: PLY frames included, the bad one interpolated.
    r = run_sdfm("fit", model_path, "--meshes", folder, "--identity-neutral", folder / "f_3.PLY", "--out", tmp_path / "fit.json", "--device", "cpu", "--refine-steps", "5")
    assert r.returncode == 0, r.stderr
    assert sdfm.apps.read_performance(tmp_path / "fit.json")["frames"] == [2, 3, 5, 10]
