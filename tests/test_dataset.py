"""sdfm.dataset and `sdfm dataset`: folders of meshes in, a dataset file out, and back."""

import json

import numpy as np
import pytest

import sdfm
from conftest import run_sdfm


def grid(nx=5, ny=4):
    u, v = np.meshgrid(np.linspace(0, 1, nx), np.linspace(0, 1, ny))
    verts = np.stack([u * 100, v * 120, 15 * np.sin(3 * u) + 10 * np.cos(2 * v)], -1).reshape(-1, 3)
    quads = [(y * nx + x, y * nx + x + 1, (y + 1) * nx + x + 1, (y + 1) * nx + x) for y in range(ny - 1) for x in range(nx - 1)]
    return verts.astype(np.float32), np.stack([u, v], -1).reshape(-1, 2).astype(np.float32), quads


def write_obj(path, verts, uvs, quads, colors=None):
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = ["# test\r", "mtllib x.mtl", "o face"]
    for i, p in enumerate(verts):
        c = "" if colors is None else " %g %g %g" % tuple(colors[i])
        lines.append("v %r %r %r%s" % (float(p[0]), float(p[1]), float(p[2]), c))
    lines += ["vt %r %r" % (float(t[0]), float(t[1])) for t in uvs]
    lines += ["usemtl skin", "s 1"]
    lines += ["f " + " ".join(f"{i + 1}/{i + 1}" for i in q) for q in quads]
    path.write_text("\n".join(lines) + "\n")


def make_folder(root, subjects=3, expressions=("smile", "frown")):
    verts, uvs, quads = grid()
    for s in range(subjects):
        n = verts * np.float32(1 + 0.05 * s)
        write_obj(root / f"s{s}" / "neutral.obj", n, uvs, quads)
        for k, name in enumerate(expressions):
            e = n.copy()
            e[:, 1] -= (k + 1) * np.maximum(0, 1 - n[:, 1] / 60) ** 2 * 5
            write_obj(root / f"s{s}" / f"{name}.obj", e, uvs, quads)
    return verts, quads


def test_read_obj_gives_numpy_arrays(tmp_path):
    verts, uvs, quads = grid()
    write_obj(tmp_path / "m.obj", verts, uvs, quads, colors=np.full((len(verts), 3), 0.5))
    m = sdfm.dataset.read_obj(tmp_path / "m.obj")
    assert m["vertices"].dtype == np.float32 and m["vertices"].shape == (20, 3)
    assert m["triangles"].dtype == np.int32 and m["triangles"].shape == (2 * len(quads), 3)
    assert m["triangle_uvs"].shape == m["triangles"].shape and m["uvs"].shape == (20, 2)
    np.testing.assert_allclose(m["vertices"], verts, rtol=1e-6)
    np.testing.assert_allclose(m["colors"], 0.21404, atol=1e-4)  # sRGB 0.5 → linear
    assert m["vertices"].flags["C_CONTIGUOUS"]


def test_bad_obj_raises_format_error_naming_file_and_line(tmp_path):
    p = tmp_path / "bad.obj"
    p.write_text("v 0 0 0\nv 1 nan 0\n")
    with pytest.raises(sdfm.errors.SdfmFormatError, match=r"bad\.obj \(line 2\).*not finite"):
        sdfm.dataset.read_obj(p)


def test_build_info_export_round_trip(tmp_path):
    make_folder(tmp_path / "in")
    out = tmp_path / "d.sdfmdata"
    stages = set()
    report = sdfm.dataset.build(tmp_path / "in", out, seed=4, unit="mm", stabilize="off",
                                progress=lambda stage, done, total, msg: stages.add(stage))
    assert {"stabilize", "write"} <= stages
    assert report.samples == 9 and report.subjects == 3
    info = sdfm.dataset.info(out)
    assert info.expressions == ["frown", "smile"]  # first subject's files, sorted
    assert info.unit == "mm" and info.vertices == 20 and info.samples == 9
    assert info.seed == 4 and info.importer == "generic"
    assert sorted(info.splits.train + info.splits.validation + info.splits.test) == [0, 1, 2]
    sdfm.dataset.export(out, tmp_path / "back")
    again = tmp_path / "again.sdfmdata"
    sdfm.dataset.build(tmp_path / "back", again, stabilize="off")
    a, b = sdfm.dataset.info(out), sdfm.dataset.info(again)
    assert (a.expressions, a.splits.to_dict(), a.unit) == (b.expressions, b.splits.to_dict(), b.unit)
    m1 = sdfm.dataset.read_obj(tmp_path / "back" / "s2" / "smile.obj")
    m0 = sdfm.dataset.read_obj(tmp_path / "in" / "s2" / "smile.obj")
    np.testing.assert_allclose(m1["vertices"], m0["vertices"], atol=1e-4)


def test_progress_callback_can_cancel(tmp_path):
    make_folder(tmp_path / "in")
    with pytest.raises(sdfm.errors.SdfmCancelled):
        sdfm.dataset.build(tmp_path / "in", tmp_path / "d.sdfmdata", progress=lambda *a: True)
    assert not (tmp_path / "d.sdfmdata").exists()


def test_missing_neutral_is_an_error_and_leaves_no_file(tmp_path):
    make_folder(tmp_path / "in")
    (tmp_path / "in" / "s1" / "neutral.obj").unlink()
    out = tmp_path / "d.sdfmdata"
    with pytest.raises(sdfm.errors.SdfmFormatError, match=r"s1/neutral\.obj.*missing"):
        sdfm.dataset.build(tmp_path / "in", out)
    assert not out.exists() and not list(tmp_path.glob(".d.sdfmdata*"))


def test_cli_build_info_export(tmp_path):
    make_folder(tmp_path / "in")
    (tmp_path / "in" / "manifest.json").write_text(json.dumps({"expressions": ["smile", "frown"], "unit": "cm"}))
    out = tmp_path / "d.sdfmdata"
    r = run_sdfm("dataset", "build", tmp_path / "in", "--out", out, "--seed", 2)
    assert r.returncode == 0, r.stderr
    assert "9 samples" in r.stdout
    r = run_sdfm("dataset", "info", out, "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["expressions"] == ["smile", "frown"] and info["unit"] == "cm"
    r = run_sdfm("dataset", "info", out)
    assert "expressions (2): smile, frown" in r.stdout
    r = run_sdfm("dataset", "export", out, "--out", tmp_path / "exp")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "exp" / "s0" / "frown.obj").is_file() and (tmp_path / "exp" / "manifest.json").is_file()
    r = run_sdfm("dataset", "build", tmp_path / "nowhere", "--out", out)
    assert r.returncode != 0 and "nowhere" in r.stderr


def test_cli_build_without_a_unit_warns_with_the_fix(tmp_path):
    make_folder(tmp_path / "in")
    out = tmp_path / "d.sdfmdata"
    r = run_sdfm("dataset", "build", tmp_path / "in", "--out", out)
    assert r.returncode == 0, r.stderr
    assert "unit is unknown" in r.stderr and "--unit mm|cm|m" in r.stderr and "d.sdfmdata" in r.stderr
    r = run_sdfm("dataset", "build", tmp_path / "in", "--out", out, "--unit", "mm")
    assert r.returncode == 0 and "unit is unknown" not in r.stderr


def test_import_ict_from_a_tiny_model_folder(tmp_path):
    verts, uvs, quads = grid(6, 5)
    model = tmp_path / "FaceXModel"
    write_obj(model / "generic_neutral_mesh.obj", verts, uvs, quads)
    for k in range(2):
        write_obj(model / f"identity{k:03d}.obj", verts + np.float32(k + 1), uvs, quads)
    for k, name in enumerate(["jawOpen", "eyeBlink_L"]):
        e = verts.copy()
        e[:, 1] -= k + 1
        write_obj(model / f"{name}.obj", e, uvs, quads)
    out = tmp_path / "ict.sdfmdata"
    r = run_sdfm("dataset", "import-ict", model, "--subjects", 3, "--out", out, "--expressions", "jawOpen", "--seed", 5)
    assert r.returncode == 0, r.stderr
    info = sdfm.dataset.info(out)
    assert info.expressions == ["jawOpen"] and info.samples == 6 and info.unit == "cm"
    rep = sdfm.dataset.import_ict(model, tmp_path / "b.sdfmdata", 2)
    assert rep.expressions == 2  # ICT order: eyeBlink_L before jawOpen
    assert sdfm.dataset.info(tmp_path / "b.sdfmdata").expressions == ["eyeBlink_L", "jawOpen"]


def test_cli_dataset_contacts_counts_the_pairs_and_draws_them(tmp_path):
    import sdfm.synth

    summary = sdfm.synth.generate(tmp_path / "s", subjects=3, vertices=800, texture_size=0, dynamic_subjects=0)
    png = tmp_path / "contacts.png"
    r = run_sdfm("dataset", "contacts", summary.path, "--png", png, "--json")
    assert r.returncode == 0, r.stderr
    found = json.loads(r.stdout)
    assert found["pairs"] > 0 and 0 < found["vertices_in_pairs"] <= found["vertices"] == summary.vertices
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = run_sdfm("dataset", "contacts", summary.path, "--png", summary.path)
    assert r.returncode != 0 and "--png" in r.stderr, r.stderr
