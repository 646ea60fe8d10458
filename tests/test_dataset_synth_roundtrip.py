"""The built-in database through the importer: `sdfm synth` → `sdfm dataset export` (plain OBJ +
PNG folders, as a user's data) → `sdfm dataset build` → the same arrays within float tolerance."""

import numpy as np

import tensor_files
from conftest import run_sdfm


def meta_expressions(path):
    return tensor_files.read(path)[1]["expressions"]


def test_synthetic_database_round_trips_through_folders(tmp_path):
    r = run_sdfm("synth", "--subjects", "4", "--vertices", "800", "--texture-size", "16", "--dynamic-subjects", "1",
                 "--frames", "6", "--seed", "2", "--out", tmp_path / "synth")
    assert r.returncode == 0, r.stderr
    r = run_sdfm("dataset", "export", tmp_path / "synth" / "dataset.sdfmdata", "--out", tmp_path / "folders")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "folders").is_dir() and any((tmp_path / "folders").rglob("neutral.obj"))
    # Each built-in performance comes out as a performance file (what render_batch.py
    # --performance and the retargeting read): the database's expressions, one row per frame.
    import sdfm.apps

    takes = sorted((tmp_path / "folders").rglob("blendweights.csv"))
    assert takes
    for take in takes:
        perf = sdfm.apps.read_performance(take)
        assert list(perf["expressions"]) == meta_expressions(tmp_path / "synth" / "dataset.sdfmdata")
        assert len(perf["frames"]) == len(list(take.parent.glob("*.obj"))) > 0
    r = run_sdfm("dataset", "build", tmp_path / "folders", "--out", tmp_path / "back.sdfmdata", "--stabilize", "off")
    assert r.returncode == 0, r.stderr

    a, meta_a = tensor_files.read(tmp_path / "synth" / "dataset.sdfmdata")
    b, meta_b = tensor_files.read(tmp_path / "back.sdfmdata")
    assert meta_b["expressions"] == meta_a["expressions"]
    assert sorted(meta_b["subjects"]) == sorted(meta_a["subjects"])
    np.testing.assert_array_equal(b["triangles"], a["triangles"])

    def shapes(t, meta):
        """Absolute positions keyed by (subject name, sequence name or '', frame)."""
        pos = t["displacements"] + t["reference"][None]
        seqs = meta.get("sequences", [])
        out = {}
        for i in range(len(pos)):
            s = meta["subjects"][t["subject"][i]]
            seq = seqs[t["sequence"][i]].split("/")[-1] if t["sequence"][i] >= 0 else ""
            key = (s, seq, int(t["frame"][i])) if seq else (s, "", tuple(np.round(t["blendweights"][i], 3)))
            out[key] = (pos[i], t["mean_albedo"] + t["albedo_deltas"][i])
        return out

    sa, sb = shapes(a, meta_a), shapes(b, meta_b)
    static_a = {k: v for k, v in sa.items() if k[1] == ""}
    static_b = {k: v for k, v in sb.items() if k[1] == ""}
    assert static_a.keys() == static_b.keys()
    for k, (p, alb) in static_a.items():
        np.testing.assert_allclose(static_b[k][0], p, atol=1e-3)  # OBJ keeps 6 decimals of mm
        np.testing.assert_allclose(static_b[k][1], alb, atol=2e-3)  # colours through 8-bit sRGB
    dyn_a = sorted(v[0].sum() for k, v in sa.items() if k[1])
    dyn_b = sorted(v[0].sum() for k, v in sb.items() if k[1])
    assert len(dyn_a) == len(dyn_b) == 6
    np.testing.assert_allclose(dyn_b, dyn_a, rtol=1e-5)
