"""sdfm.synth from Python: generation with a progress callback, determinism, the template, and the
ground-truth rig evaluated from a generated dataset (nonlinear: a linear blend misses it)."""

import json
import math

import numpy as np
import pytest

import sdfm
import sdfm.synth as synth
from conftest import run_sdfm
from sdfm import errors

SMALL = dict(subjects=3, vertices=2000, texture_size=16, dynamic_subjects=1, frames_per_subject=10)


def test_generate_reports_progress_and_is_deterministic(tmp_path):
    calls = []
    a = synth.generate(tmp_path / "a", seed=5, progress=lambda stage, done, total, message: calls.append((stage, done, total)), **SMALL)
    b = synth.generate(tmp_path / "b", seed=5, **SMALL)
    assert a.static_samples == 3 * 24 and a.dynamic_frames == 10 and a.path == str(tmp_path / "a" / "dataset.sdfmdata")
    assert (tmp_path / "a" / "dataset.sdfmdata").read_bytes() == (tmp_path / "b" / "dataset.sdfmdata").read_bytes()
    stages = {c[0] for c in calls}
    assert {"neutrals", "expressions", "performances"} <= stages
    assert ("expressions", 3, 3) in calls


def test_progress_exception_cancels(tmp_path):
    def stop(stage, done, total, message):
        if done > 0:
            raise KeyboardInterrupt

    with pytest.raises(errors.SdfmCancelled):
        synth.generate(tmp_path / "c", progress=stop, **SMALL)
    assert not (tmp_path / "c" / "dataset.sdfmdata").exists()


def test_template_arrays():
    t = synth.template(2000)
    v, tri = t["vertices"], t["triangles"]
    assert v.dtype == np.float32 and v.shape[1] == 3 and v.flags["C_CONTIGUOUS"]
    assert tri.dtype == np.int32 and tri.max() < len(v) and tri.min() >= 0
    assert t["uvs"].shape == (len(v), 2) and 0.0 <= t["uvs"].min() and t["uvs"].max() <= 1.0
    assert t["landmark_vertices"].shape == (68,)
    assert len(t["expressions"]) == 23 and "neutral" not in t["expressions"] and t["expressions"][0] == "jaw_open"


def test_evaluate_reproduces_the_dataset_and_is_nonlinear(tmp_path):
    synth.generate(tmp_path / "d", seed=2, **SMALL)
    path = tmp_path / "d" / "dataset.sdfmdata"
    names = synth.EXPRESSIONS
    eye = np.eye(len(names), dtype=np.float32)
    zero = np.zeros((1, len(names)), np.float32)
    pos, alb = synth.evaluate(path, 1, np.concatenate([zero, eye]))
    assert pos.shape == (24, pos.shape[1], 3) and alb.shape == pos.shape
    assert np.isfinite(pos).all() and (alb >= 0).all() and (alb <= 1).all()
    neutral, deltas = pos[0], pos[1:] - pos[0]
    smile, jaw = names.index("smile"), names.index("jaw_open")
    b = np.zeros(len(names), np.float32)
    b[[smile, jaw]] = [1.5, 0.5]
    rigged = synth.evaluate(path, 1, b)[0][0]
    linear = neutral + np.tensordot(b, deltas, axes=1)
    assert np.linalg.norm(rigged - linear, axis=1).max() > 2.0
    with pytest.raises(errors.SdfmValueError):
        synth.evaluate(path, 1, np.zeros((1, 5), np.float32))
    with pytest.raises(errors.SdfmValueError):
        synth.evaluate(path, 99, zero)


def test_cli_writes_the_dataset_and_names_bad_flags(tmp_path):
    r = run_sdfm("synth", "--subjects", 2, "--vertices", 2000, "--texture-size", 16, "--dynamic-subjects", 0, "--seed", 3, "--out", tmp_path, "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["static_samples"] == 48 and summary["textures"] == 48
    assert (tmp_path / "dataset.sdfmdata").stat().st_size == summary["bytes"]
    bad = run_sdfm("synth", "--vertices", 10, "--out", tmp_path / "bad")
    assert bad.returncode == 2 and "vertices" in bad.stderr


def test_dynamic_frames_leave_a_linear_fit_residual(tmp_path):
    # The rig's contact, glide and roll mechanisms: the subject's own bounded linear fit cannot
    # follow its performances (before them the residual was ~0.004 mm).
    r = run_sdfm("synth", "--subjects", 2, "--vertices", 2000, "--texture-size", 0, "--dynamic-subjects", 1, "--frames", 120, "--seed", 4, "--out", tmp_path)
    assert r.returncode == 0, r.stderr
    info = json.loads(run_sdfm("dataset", "info", tmp_path / "dataset.sdfmdata", "--json").stdout)
    assert info["dynamic_frames"] == 120
    assert 0.03 < info["mean_linear_fit_residual"] <= info["max_linear_fit_residual"], info
    text = run_sdfm("dataset", "info", tmp_path / "dataset.sdfmdata").stdout
    assert "linear blendweight fit of the dynamic frames: RMS residual mean" in text


def info_vertices(data):
    return json.loads(run_sdfm("dataset", "info", data, "--json").stdout)["vertices"]


def small_trained_database(tmp_path, dynamic_subjects, config=""):
    """A 10-subject, 600-vertex built-in database with 4 frames for each of its first
    `dynamic_subjects`, and a small model trained on it for one epoch with `config`'s extra
    keys: (dataset, model)."""
    r = run_sdfm("synth", "--subjects", 10, "--vertices", 600, "--texture-size", 0, "--dynamic-subjects", dynamic_subjects, "--frames", 4, "--seed", 5, "--out", tmp_path / "db")
    assert r.returncode == 0, r.stderr
    data = tmp_path / "db" / "dataset.sdfmdata"
    cfg = tmp_path / "c.toml"
    cfg.write_text("n_id = 4\nn_exp = 32\ndecoder_widths = [48]\nbatch_size = 16\n" + config)
    model = tmp_path / "m.sdfm"
    r = run_sdfm("train", data, "--out", model, "--config", cfg, "--epochs", "1", "--device", "cpu")
    assert r.returncode == 0, r.stderr
    return data, model


def test_cli_evaluate_apps_measures_the_fitted_weights_against_the_true_ones(tmp_path):
    data, model = small_trained_database(tmp_path, dynamic_subjects=10)
    r = run_sdfm("evaluate-apps", data, "--model", model, "--split", "test", "--out", tmp_path / "e.json", "--device", "cpu")
    assert r.returncode == 0, r.stderr
    assert "fit weights against the true ones" in r.stdout and "(what the Apps key)" in r.stdout, r.stdout
    w = json.loads((tmp_path / "e.json").read_text())["fit_weights"]
    # Every test subject's dynamic frames against their true weights, per stage (a one-epoch
    # model's own blendshapes are far from the truth's: only the figures' presence is checked).
    assert w["frames"] == sum(s["frames"] for s in w["per_subject"]) > 0 and len(w["per_subject"]) >= 1
    assert all(math.isfinite(w[k]) and w[k] > 0 for k in ("dataset_fit", "linear", "refined", "zero")), w
    # Beside them the constant floor (every weight 0) and the weights retargeted onto the next
    # subject of the split against its ground truth: none with one test subject; on the 8
    # training subjects the true weights keyed there leave the model's own error, the neutral
    # (every weight 0) the whole expression.
    assert w["retargeted"] is None, w
    r = run_sdfm("evaluate-apps", data, "--model", model, "--split", "train", "--out", tmp_path / "train.json", "--device", "cpu")
    assert r.returncode == 0, r.stderr
    t = json.loads((tmp_path / "train.json").read_text())["fit_weights"]["retargeted"]
    assert all(math.isfinite(t[k]) and t[k] > 0 for k in ("dataset_fit", "linear", "refined", "zero", "true_weights")), t
    assert t["true_weights"] < t["zero"], t
    assert "retargeted onto the next subject of the split" in r.stdout, r.stdout
    # A fitting configuration reaches the fits it measures; a bad key is named.
    cfg = tmp_path / "fit.toml"
    cfg.write_text("sparsity = 0.01\nnon_negative = false\n")
    r = run_sdfm("evaluate-apps", data, "--model", model, "--fit-config", cfg, "--device", "cpu")
    assert r.returncode != 0 and "sparsity" in r.stderr and "non_negative" in r.stderr, r.stderr


def test_cli_model_probe_gives_the_nonlinearity_figures_as_json(tmp_path):
    data, model = small_trained_database(tmp_path, dynamic_subjects=2)
    r = run_sdfm("model", "probe", model, data, "--split", "held-out", "--bootstrap", "20", "--device", "cpu", "--json")
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    families = {f["family"]: f for f in report["families"]}
    assert {"intermediate intensities", "pairs", "three or more", "extrapolation [-1, 0)", "extrapolation (1, 2]"} <= set(families)
    pairs = families["pairs"]
    assert pairs["truth_non_additive_rms"]["value"] > 0.05
    # What a least-squares fit of the weights leaves to learn: a share of the truth's
    # non-additive part, absent where the fit cannot reach the weights (below 0).
    assert 0.0 < pairs["truth_learnable_share"]["value"] < 1.0
    assert families["extrapolation [-1, 0)"]["truth_learnable_share"] is None
    models = [m["model"] for m in pairs["models"]]
    assert models[0] == "m.sdfm" and any(m.startswith("bilinear") for m in models) and models[-1].startswith("own linear rig")
    assert abs(pairs["models"][-1]["non_additive_r2"]["value"]) < 1e-4
    # Beside the figures: flipped and self-intersecting triangles over [-1, 2] sweeps of every
    # expression, for the model, the own linear rig, PCA + deltas and the truth.
    sweeps = report["sweep_quality"]
    assert sweeps["weights"][0] == -1.0 and sweeps["weights"][-1] == 2.0 and sweeps["shapes"] == sweeps["subjects"] * 23 * len(sweeps["weights"])
    names = [r["model"] for r in sweeps["rows"]]
    assert names[0] == "m.sdfm" and "own linear rig" in names and names[-1].startswith("truth")
    assert all(r["flipped"] >= 0 and r["self_intersections"] >= 0 for r in sweeps["rows"])
    # Markdown by default; a dataset of another topology is named with the model.
    r = run_sdfm("model", "probe", model, data, "--split", "held-out", "--bootstrap", "20", "--device", "cpu")
    assert r.returncode == 0 and "| model | Δ error, all (mm) |" in r.stdout and "| model | flipped | self-intersections | broken shapes |" in r.stdout, r.stderr
    # Narrowed: two families by name, one part of the model (the procedural head has one, "skin"),
    # no sweeps; an unknown family or part is refused with what there is.
    r = run_sdfm("model", "probe", model, data, "--split", "held-out", "--bootstrap", "20", "--device", "cpu", "--json",
                 "--families", "pairs,three or more", "--region", "skin", "--no-sweeps")
    assert r.returncode == 0, r.stderr
    narrowed = json.loads(r.stdout)
    assert [f["family"] for f in narrowed["families"]] == ["pairs", "three or more"] and "sweep_quality" not in narrowed
    assert narrowed["region"] == {"name": "skin", "vertices": [0, info_vertices(data)]}
    assert narrowed["families"][0]["models"][1]["delta_error_moving_minus_first"]["value"] is not None
    bad = run_sdfm("model", "probe", model, data, "--device", "cpu", "--families", "pairs,paris")
    assert bad.returncode != 0 and "paris" in bad.stderr and "three or more" in bad.stderr, bad.stderr
    bad = run_sdfm("model", "probe", model, data, "--device", "cpu", "--region", "face")
    assert bad.returncode != 0 and "m.sdfm" in bad.stderr and "skin" in bad.stderr, bad.stderr
    r = run_sdfm("synth", "--subjects", 4, "--vertices", 2000, "--texture-size", 0, "--dynamic-subjects", 0, "--out", tmp_path / "other")
    other = tmp_path / "other" / "dataset.sdfmdata"
    bad = run_sdfm("model", "probe", model, other, "--device", "cpu")
    assert bad.returncode != 0 and str(other) in bad.stderr and "m.sdfm" in bad.stderr, bad.stderr


def test_fits_onto_the_actors_scanned_expressions_and_a_studio_model_retargets_that_fit_unrefined(tmp_path):
    # The studio protocol: no rig poses, dynamic frames on the dataset's least-squares weights.
    data, model = small_trained_database(tmp_path, dynamic_subjects=10, config="rig_poses = 0\ntrue_weights = false\n")
    r = run_sdfm("dataset", "export", data, "--out", tmp_path / "folders")
    assert r.returncode == 0, r.stderr
    # A subject's exported folder is its scans: <expression>.obj and neutral.obj (dynamic/ aside).
    actor = tmp_path / "folders" / "s001"
    frames = actor / "dynamic" / "speech"

    def fit(*extra, out):
        r = run_sdfm("fit", model, "--meshes", frames, "--identity-neutral", actor / "neutral.obj", "--refine-steps", "0", "--out", out, "--device", "cpu", *extra)
        assert r.returncode == 0, r.stderr
        report = json.loads(out.with_suffix(".fit.json").read_text())
        return sdfm.apps.read_performance(out)["weights"], np.mean([f["linear"]["rms"] for f in report["residuals"]]), r

    own_shapes, own_residual, _ = fit(out=tmp_path / "own.csv")
    scans, scan_residual, r = fit("--actor-expressions", actor, out=tmp_path / "scans.csv")
    # The frames were made by the actor's own rig: its scans explain them far better than a
    # one-epoch model's shapes do.
    assert "scanned expressions" in r.stdout + r.stderr
    assert scan_residual < 0.5 * own_residual, (scan_residual, own_residual)
    assert scans.min() >= 0.0 and scans.max() <= 2.0
    # Retargeted with a studio-protocol model and the scans, the least-squares fit onto them is
    # keyed unrefined, and the run says so.
    out = tmp_path / "retarget"
    r = run_sdfm("retarget", model, "--target-neutral", tmp_path / "folders" / "s002" / "neutral.obj", "--source-meshes", frames, "--actor-expressions", actor, "--out", out, "--device", "cpu")
    assert r.returncode == 0, r.stderr
    assert "trained on least-squares weights" in r.stdout + r.stderr, r.stdout + r.stderr
    keyed = sdfm.apps.read_performance(out / "performance.csv")["weights"]
    np.testing.assert_allclose(keyed, scans, atol=1e-5)
    # A mesh named after no expression is refused, naming it.
    (actor / "grin.obj").write_bytes((actor / "neutral.obj").read_bytes())
    r = run_sdfm("fit", model, "--meshes", frames, "--actor-expressions", actor, "--out", tmp_path / "bad.csv", "--device", "cpu")
    assert r.returncode != 0 and "grin.obj" in r.stderr and "not one of the model's expressions" in r.stderr, r.stderr
