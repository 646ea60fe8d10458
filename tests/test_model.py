"""sdfm.model: train a tiny model, load it, encode, decode, the cached face path, and errors."""

import json
import re

import numpy as np
import pytest

import sdfm
from sdfm.errors import SdfmFormatError, SdfmValueError
import grid_data

SIDE = 10
EXPRESSIONS = ["smile", "jaw_open", "frown"]


def _shape(identity, weights, grid):
    x, y = grid[:, 0] / 10.0, grid[:, 1] / 10.0
    z = 2.0 * identity[0] * (1 - x * x) + identity[1] * y
    for k, w in enumerate(weights):
        z = z + w * 1.5 * (1 + 0.5 * np.tanh(identity[0])) * np.sin((k + 1) * x + identity[1]) * (1 - y * y)
    return np.stack([grid[:, 0], grid[:, 1], z], axis=1).astype(np.float32)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """7 subjects × (neutral + 3 one-hot expressions) + 2 mixed frames each, in mm, with albedo."""
    path = tmp_path_factory.mktemp("data") / "tiny.sdfmdata"
    rng = np.random.default_rng(0)
    grid = grid_data.grid(SIDE)
    ids = rng.normal(size=(7, 2))
    rows = []
    for s in range(7):
        for b in [np.zeros(3)] + list(np.eye(3)) + [rng.uniform(0, 1, 3) for _ in range(2)]:
            rows.append((s, b.astype(np.float32)))
    neutrals = np.stack([_shape(i, np.zeros(3), grid) for i in ids])
    reference = neutrals.mean(axis=0).astype(np.float32)
    disp = np.stack([_shape(ids[s], b, grid) - reference for s, b in rows]).astype(np.float32)
    albedo = np.stack([np.full((SIDE * SIDE, 3), 0.1 * np.tanh(ids[s][0]) + 0.02 * b.sum()) for s, b in rows]).astype(np.float32)
    meta = {
        "unit": "mm", "expressions": EXPRESSIONS,
        "subjects": [f"s{i}" for i in range(7)], "splits": {"train": [0, 1, 2, 3, 4], "validation": [5], "test": [6]},
        "sequences": [], "seed": 0,
    }
    grid_data.write_static_dataset(path, grid, reference, disp, rows, meta, {
        "mean_albedo": np.full((SIDE * SIDE, 3), 0.5, dtype=np.float32),
        "albedo_deltas": albedo,
    })
    return {"path": path, "reference": reference, "disp": disp, "rows": rows}


@pytest.fixture(scope="module")
def trained(dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("model") / "tiny.sdfm"
    calls = []
    config = {"epochs": 6, "batch_size": 8, "n_id": 4, "n_exp": 8, "decoder_widths": [32, 32], "device": "cpu", "seed": 3}
    report = sdfm.model.train(dataset["path"], out, config, progress=lambda *a: calls.append(a))
    return out, report, calls


def test_train_reports_and_writes_a_loadable_model(trained):
    out, report, calls = trained
    assert out.exists()
    assert report.unit == "mm" and len(report.history) == 6
    assert report.validation_error > 0 and report.seconds > 0
    assert any(c[0] == "train" for c in calls)
    assert any(c[3] and "loss" in c[3] for c in calls)
    # A dataset without a rig or true weights trains on what a capture has: the studio protocol.
    assert report.protocol == "studio" and report.to_dict()["protocol"] == "studio"
    assert any(c[3] and c[3].startswith("protocol: studio") for c in calls)


def test_load_properties_and_decode(trained, dataset):
    m = sdfm.model.FaceModel.load(trained[0], device="cpu")
    assert m.expressions == EXPRESSIONS
    assert (m.vertex_count, m.n_id, m.n_exp, m.unit, m.has_albedo) == (SIDE * SIDE, 4, 8, "mm", True)
    assert m.reference.dtype == np.float32 and m.reference.shape == (SIDE * SIDE, 3)
    np.testing.assert_array_equal(m.reference, dataset["reference"])
    assert m.triangles.dtype == np.int32 and m.triangles.shape[1] == 3
    assert m.uvs.shape == (SIDE * SIDE, 2) and m.triangle_uvs.dtype == np.int32
    assert m.mean_albedo.shape == (SIDE * SIDE, 3)
    assert m.metadata["format"] == "sdfm-model" and m.metadata["provenance"]["seed"] == 3
    assert m.landmark_vertices is None and m.landmark_layout is None  # the dataset has no landmarks
    assert m.protocol == "studio" and m.metadata["provenance"]["protocol"] == "studio"

    z = m.encode_identity(dataset["reference"] + dataset["disp"][0])
    assert z.shape == (4,) and z.dtype == np.float32
    np.testing.assert_array_equal(m.mean_identity(), np.zeros(4, np.float32))
    s = m.sample_identity(7)
    np.testing.assert_array_equal(s, m.sample_identity(7))
    # A sampled identity blends the training subjects' codes the file keeps: inside their range.
    codes = np.asarray(m.metadata["identity_prior"]["codes"], np.float32)
    assert codes.shape == (len(m.metadata["provenance"]["train_subjects"]), 4)
    assert np.all(codes.min(0) - 1e-5 <= s) and np.all(s <= codes.max(0) + 1e-5)

    b = np.array([[0, 0, 0], [1, 0, 0], [0.2, 0.5, 0]], dtype=np.float32)
    verts, albedo = m.decode_blendweights(z, b)
    assert verts.shape == (3, SIDE * SIDE, 3) and albedo.shape == (3, SIDE * SIDE, 3)
    assert verts.dtype == np.float32 and verts.flags["C_CONTIGUOUS"]
    single, _ = m.decode_blendweights(z, b[1])
    np.testing.assert_allclose(single[0], verts[1], atol=1e-5)
    ze = m.encode_expression(b)
    assert ze.shape == (3, 8)
    v2, a2 = m.decode_latent(z, ze)
    np.testing.assert_array_equal(v2, verts)

    face = m.face(z)
    np.testing.assert_array_equal(face.vertices(b), verts)
    np.testing.assert_array_equal(face.albedo(b), albedo)
    assert face.vertices(b[2]).shape == (1, SIDE * SIDE, 3)
    rest = verts[0] + np.float32(0.25)  # a mesh's rest positions: any (V, 3)
    np.testing.assert_allclose(face.offsets(b, rest), verts - rest, atol=1e-6)
    with pytest.raises(SdfmValueError, match="rest"):
        face.offsets(b, rest[:-1])


def test_decode_into_provided_buffers(trained):
    m = sdfm.model.FaceModel.load(trained[0], device="cpu")
    z = m.sample_identity(1)
    b = np.array([[0, 0, 0], [1, 0, 0], [0.2, 0.5, 0]], dtype=np.float32)
    want_v, want_a = m.decode_blendweights(z, b)
    shape = (3, SIDE * SIDE, 3)
    vo, ao = np.full(shape, np.nan, np.float32), np.full(shape, np.nan, np.float32)
    for _ in range(2):  # the second call reuses (overwrites) the first's buffers
        v, a = m.decode_blendweights(z, b, out=(vo, ao))
        assert v is vo and a is ao
        np.testing.assert_array_equal(vo, want_v)
        np.testing.assert_array_equal(ao, want_a)
    one = np.zeros((1, SIDE * SIDE, 3), np.float32), np.zeros((1, SIDE * SIDE, 3), np.float32)
    m.decode_blendweights(z, b[1], out=one)
    np.testing.assert_array_equal(one[0][0], m.decode_blendweights(z, b[1])[0][0])

    def bad(out, pattern):
        with pytest.raises(SdfmValueError, match=pattern):
            m.decode_blendweights(z, b, out=out)

    bad((np.zeros((2, SIDE * SIDE, 3), np.float32), ao), r"out vertices.*shape \[2, 100, 3\].*expected \[3, 100, 3\]")
    bad((vo, np.zeros(shape, np.float64)), r"out albedo.*float64.*expected float32")
    bad((vo, np.zeros((SIDE * SIDE, 3, 3), np.float32).transpose(1, 0, 2)), r"out albedo.*non-contiguous")
    ro = np.zeros(shape, np.float32)
    ro.flags.writeable = False
    bad((ro, ao), r"out vertices.*not writable")
    bad((vo, vo), r"out albedo.*not writable")  # the same array for both outputs
    bad((vo, None), r"out albedo.*has albedo")
    bad(([0.0] * 3, ao), r"out vertices.*list.*numpy array")
    bad(vo, r"out: expected a pair")
    np.testing.assert_array_equal(vo, want_v)  # nothing was written by the refused calls


def test_half_precision_one_frame_reads_rounded_heads_and_leaves_batches_alone(trained):
    m = sdfm.model.FaceModel.load(trained[0], device="cpu")
    assert not m.half_precision_one_frame, "off by default: only the add-on's live mesh turns it on"
    face = m.face(m.sample_identity(2))
    b = np.array([[0.3, 0.8, 0.1], [0.0, 1.0, 0.5]], np.float32)
    full_one, full_batch = face.vertices(b[:1])[0], face.vertices(b)
    alb_one = face.albedo(b[:1])[0]
    m.half_precision_one_frame = True
    assert m.half_precision_one_frame
    half_one = face.vertices(b[:1])[0]
    offsets = full_one - m.reference
    # The heads' weights rounded to half precision (11 significant bits): the one-frame decode
    # moves, by a small fraction of the offsets, and the albedo head alike.
    assert 0 < np.abs(half_one - full_one).max() < 2e-3 * np.abs(offsets).max()
    assert np.abs(face.albedo(b[:1])[0] - alb_one).max() < 2e-3 * max(np.abs(alb_one).max(), 1e-3)
    assert np.array_equal(face.vertices(b), full_batch), "a batch still reads float32"
    m.half_precision_one_frame = False
    assert np.array_equal(face.vertices(b[:1])[0], full_one)


def test_bad_inputs_raise_sdfm_errors(trained, tmp_path):
    m = sdfm.model.FaceModel.load(trained[0], device="cpu")
    z = m.mean_identity()
    with pytest.raises(SdfmValueError, match="3 expressions"):
        m.decode_blendweights(z, np.zeros(4))
    with pytest.raises(SdfmValueError, match="finite"):
        m.decode_blendweights(z, np.array([0, np.nan, 0]))
    with pytest.raises(SdfmValueError, match=r"100 vertices.*99"):
        m.encode_identity(np.zeros((99, 3)))
    with pytest.raises(SdfmValueError):
        m.face(np.zeros(5))
    bad = tmp_path / "cut.sdfm"
    bad.write_bytes(trained[0].read_bytes()[:-50])
    with pytest.raises(SdfmFormatError, match="cut.sdfm"):
        sdfm.model.FaceModel.load(bad)


def test_compare_linear_and_resume(trained, dataset, tmp_path):
    c = sdfm.model.compare_linear(trained[0], dataset["path"], device="cpu")
    assert c.unit == "mm" and c.frames == 5 and c.identity_components == 4
    assert c.model_error > 0 and c.linear_error > 0
    config = {"epochs": 2, "batch_size": 8, "n_id": 4, "n_exp": 8, "decoder_widths": [32, 32], "device": "cpu", "checkpoint_every": 1}
    # An interrupted run resumed from its epoch-1 checkpoint replays epoch 2 exactly (the
    # learning-rate schedule spans the run's epochs, so the checkpoint must come from this run).
    whole = sdfm.model.train(dataset["path"], tmp_path / "c.sdfm", config, checkpoint_dir=tmp_path / "ck")
    ck = tmp_path / "ck" / "checkpoint-epoch00001.sdfmckpt"
    assert ck.exists()
    resumed = sdfm.model.train(dataset["path"], tmp_path / "b.sdfm", config, resume=ck)
    assert resumed.history[0].loss == pytest.approx(whole.history[0].loss, rel=1e-12)
    assert resumed.history[1].loss == pytest.approx(whole.history[1].loss, rel=1e-6)
    with pytest.raises(SdfmValueError, match="epochs"):
        sdfm.model.train(dataset["path"], tmp_path / "d.sdfm", {"epochs": "many"})


def test_a_bad_config_value_is_refused_once_with_one_message(dataset, tmp_path):
    """The config is validated once, where it enters: `sdfm train --config`, `sdfm.model.train(config=…)`
    and (the core's `a_bad_value_is_refused_where_the_config_enters_with_one_message`) a
    TrainOptions built in code refuse the same bad value with the same message, said once."""
    from conftest import run_sdfm

    message = "invalid batch_size = 0: must be at least 1"
    cfg = tmp_path / "bad.toml"
    cfg.write_text("batch_size = 0\n")
    r = run_sdfm("train", dataset["path"], "--out", tmp_path / "cli.sdfm", "--config", cfg, "--device", "cpu")
    assert r.returncode != 0 and r.stderr.count(message) == 1 and "invalid" not in r.stderr.replace(message, ""), r.stderr
    with pytest.raises(SdfmValueError) as refused:
        sdfm.model.train(dataset["path"], tmp_path / "py.sdfm", {"batch_size": 0, "device": "cpu"})
    assert str(refused.value) == message
    assert not (tmp_path / "cli.sdfm").exists() and not (tmp_path / "py.sdfm").exists()


def test_cli_train_info_compare_and_resume(dataset, tmp_path):
    from conftest import run_sdfm

    cfg = tmp_path / "c.toml"
    cfg.write_text('n_id = 4\nn_exp = 8\ndecoder_widths = [32, 32]\nbatch_size = 8\n')
    out = tmp_path / "m.sdfm"
    r = run_sdfm("train", dataset["path"], "--out", out, "--config", cfg, "--epochs", "2", "--device", "cpu",
                 "--checkpoint-dir", tmp_path / "ck", "--checkpoint-every", "1", "--seed", "5")
    assert r.returncode == 0, r.stderr
    assert "validation: mean vertex error" in r.stdout and "mm" in r.stdout
    # stderr is a pipe here, as in a log file: progress comes as plain lines, ending at the total
    assert "train: started" in r.stderr and re.search(r"^train: (\d+)/\1 ", r.stderr, re.M), r.stderr
    # The loss curve beside the model: a CSV row per epoch and the two charts.
    rows = (tmp_path / "m.loss.csv").read_text().splitlines()
    assert rows[0].startswith("epoch,loss,geometry_l1") and len(rows) == 3
    assert (tmp_path / "m.loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and (tmp_path / "m.validation.png").exists()
    assert "loss curve:" in r.stdout
    info = run_sdfm("model", "info", out, "--json")
    meta = json.loads(info.stdout)
    assert meta["architecture"]["n_id"] == 4 and meta["training"]["seed"] == 5 and meta["provenance"]["epochs"] == 2
    train_subjects = len(meta["provenance"]["train_subjects"])
    assert f"sampled identities: blends of {train_subjects} training subjects' codes" in run_sdfm("model", "info", out).stdout
    c = run_sdfm("model", "compare-linear", out, dataset["path"], "--device", "cpu", "--json")
    assert c.returncode == 0, c.stderr
    assert json.loads(c.stdout)["frames"] == 5
    r = run_sdfm("train", dataset["path"], "--out", tmp_path / "m2.sdfm", "--epochs", "3", "--device", "cpu",
                 "--resume", tmp_path / "ck" / "checkpoint-epoch00002.sdfmckpt", "--json", "--report-dir", tmp_path / "rep")
    assert r.returncode == 0, r.stderr
    assert len(json.loads(r.stdout)["history"]) == 3
    assert len((tmp_path / "rep" / "loss.csv").read_text().splitlines()) == 4, "a resumed run's curve continues"
    obj = tmp_path / "face.obj"
    r = run_sdfm("decode", out, "--identity-seed", "2", "--weights", "smile=0.8,frown=0.2", "--out", obj, "--device", "cpu")
    assert r.returncode == 0, r.stderr
    text = obj.read_text()
    assert text.count("\nv ") == SIDE * SIDE and "\nf " in text
    r = run_sdfm("decode", out, "--weights", "grin=1", "--out", obj)
    assert r.returncode == 2 and "grin" in r.stderr and "smile" in r.stderr
    bad = run_sdfm("train", dataset["path"], "--out", tmp_path / "x.sdfm", "--config", tmp_path / "nope.toml")
    assert bad.returncode == 1 and "nope.toml" in bad.stderr  # a file missing: a failed run (2 is for usage errors)


def test_geometry_only_model_from_a_dataset_with_albedo(dataset, tmp_path):
    from conftest import run_sdfm

    cfg = tmp_path / "c.toml"
    cfg.write_text('n_id = 4\nn_exp = 8\ndecoder_widths = [32, 32]\nbatch_size = 8\n')
    out = tmp_path / "geo.sdfm"
    r = run_sdfm("train", dataset["path"], "--out", out, "--config", cfg, "--epochs", "2", "--device", "cpu", "--geometry-only")
    assert r.returncode == 0, r.stderr
    m = sdfm.model.FaceModel.load(out, device="cpu")
    assert not m.has_albedo and m.metadata["architecture"]["albedo"] is False and m.mean_albedo is None
    vertices, albedo = m.decode_blendweights(m.sample_identity(1), np.array([[0.5, 0.0, 0.2]], dtype=np.float32))
    assert vertices.shape == (1, SIDE * SIDE, 3) and albedo is None
    # The same through a Python config dict; the model with albedo is unchanged by default.
    report = sdfm.model.train(dataset["path"], tmp_path / "geo2.sdfm", {"epochs": 1, "n_id": 4, "n_exp": 8, "decoder_widths": [32, 32], "device": "cpu", "albedo": False})
    assert report.history[0].albedo_l1 == 0.0
    assert not sdfm.model.FaceModel.load(tmp_path / "geo2.sdfm", device="cpu").has_albedo


def test_decode_is_a_deprecated_name_of_decode_blendweights(trained):
    """The old Python name still works, warns, and gives what the Rust core's name gives."""
    m = sdfm.model.FaceModel.load(trained[0], device="cpu")
    z, b = m.sample_identity(2), np.array([[0.3, 0.0, 0.6]], dtype=np.float32)
    with pytest.warns(DeprecationWarning, match="decode_blendweights"):
        old_v, old_a = m.decode(z, b)
    new_v, new_a = m.decode_blendweights(z, b)
    np.testing.assert_array_equal(old_v, new_v)
    np.testing.assert_array_equal(old_a, new_a)
