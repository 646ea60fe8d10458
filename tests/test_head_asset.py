"""The built-in head (native/core/assets/ict-facekit/): its builder is deterministic and reads a
FaceXModel-like folder as documented, and the committed file is the one its README names. No
network and no ICT-FaceKit download: the folder here is crafted by the test."""

import hashlib
import json
import lzma
import subprocess
import sys

import numpy as np

from conftest import ROOT

ASSET = ROOT / "native" / "core" / "assets" / "ict-facekit" / "ict-facekit.sdfmhead.xz"
BUILDER = ROOT / "scripts" / "build_ict_asset.py"
ASSET_SHA256 = "a36f142deeaf9720e5cae41978c3b77f61029b907c13f0f8051e15ea056dc123"
PAYLOAD_SHA256 = "b1c0b983916c488dfadfb63ecc9c035be8af4b9b5ac72403f948f94b40c65230"

# A quad strip of 2 quads and a triangle: 7 vertices, 7 UVs.
NEUTRAL = [(0, 0, 0), (1, 0, 0), (2, 0, 0), (0, 1, 0), (1, 1, 0.5), (2, 1, 0), (3, 1, 0)]
FACES = "f 1/1 2/2 5/5 4/4\nf 2/2 3/3 6/6 5/5\nf 3/3 7/7 6/6\n"


def write_obj(path, positions, header="# crafted\nmtllib x.mtl\n"):
    text = header + "".join(f"v {x} {y} {z}\n" for x, y, z in positions)
    text += "".join(f"vt {i / 10} {1 - i / 10}\n" for i in range(len(positions)))
    path.write_text(text + "usemtl M_Face\n" + FACES)


def crafted_folder(root):
    root.mkdir()
    write_obj(root / "generic_neutral_mesh.obj", NEUTRAL)
    shifted = lambda dx, dz: [(x + dx * i, y, z + dz) for i, (x, y, z) in enumerate(NEUTRAL)]
    write_obj(root / "identity000.obj", shifted(0.01, 0))
    write_obj(root / "identity001.obj", shifted(0, -0.25))
    write_obj(root / "jawOpen.obj", [(x, y - 0.123456, z) if y == 0 else (x, y, z) for x, y, z in NEUTRAL])
    write_obj(root / "PupilDilate_L.obj", [(x + 0.0004, y, z) for x, y, z in NEUTRAL])  # below the 10 µm step: all zero
    write_obj(root / "eyeBlink_L.obj", shifted(0, 0.002))
    config = {"expressions": ["jawOpen", "eyeBlink_L"], "idx_to_rigid_verts": [3, 6], "idx_to_landmark_verts": []}
    (root / "vertex_indices.json").write_text(json.dumps(config))
    return root


def unpack(blob):
    payload = lzma.decompress(blob)
    assert payload[:8] == b"SDFMHEAD" and int.from_bytes(payload[8:12], "little") == 1
    n = int.from_bytes(payload[12:16], "little")
    header = json.loads(payload[16 : 16 + n])
    body = payload[16 + n :]
    arrays = {}
    for a in header["arrays"]:
        dt = np.dtype("<" + a["dtype"])
        count = int(np.prod(a["shape"]))
        arrays[a["name"]] = np.frombuffer(body, dt, count, a["offset"]).reshape(a["shape"])
    return payload, header, arrays


def build(folder, out):
    r = subprocess.run([sys.executable, str(BUILDER), str(folder), "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return r


def test_builder_is_deterministic_and_keeps_what_it_documents(tmp_path):
    folder = crafted_folder(tmp_path / "FaceXModel")
    a, b = tmp_path / "a.sdfmhead.xz", tmp_path / "b.sdfmhead.xz"
    build(folder, a)
    (folder / "identity000.obj").touch()  # a newer mtime changes nothing
    r = build(folder, b)
    assert a.read_bytes() == b.read_bytes()
    assert hashlib.sha256(a.read_bytes()).hexdigest() in r.stdout
    _, header, arrays = unpack(a.read_bytes())
    assert header["vertices"] == 7 and header["unit"] == "cm" and header["quantum"] == 0.001
    assert header["identity_modes"] == ["identity000", "identity001"]
    assert header["expressions"] == ["jawOpen", "eyeBlink_L", "PupilDilate_L"], "listed first, then the rest sorted"
    assert header["parts"] == [{"name": "whole", "vertices": [0, 7], "polygons": [0, 3]}]
    assert header["rigid_vertices"] == [3, 6] and header["landmarks"] == []
    assert arrays["neutral"].shape == (3, 7) and arrays["neutral"][2, 4] == 500
    modes = arrays["identity_modes"]
    assert modes.shape == (2, 3, 7) and modes.dtype == np.int16
    assert list(modes[0, 0]) == [10 * i for i in range(7)] and (modes[1, 2] == -250).all()
    deltas = arrays["expression_deltas"]
    assert deltas.shape == (3, 3, 7)
    assert list(deltas[0, 1]) == [-123, -123, -123, 0, 0, 0, 0], "rounded to 10 µm"
    assert (deltas[1, 2] == 2).all() and not deltas[2].any()
    assert list(arrays["polygon_sizes"]) == [4, 4, 3]
    assert list(arrays["polygon_vertices"]) == [0, 1, 4, 3, 1, 2, 5, 4, 2, 6, 5]
    assert list(arrays["polygon_uvs"]) == list(arrays["polygon_vertices"])
    assert arrays["uvs"].shape == (7, 2) and arrays["uvs"].dtype == np.float32
    # A changed shape changes the file.
    write_obj(folder / "jawOpen.obj", NEUTRAL)
    build(folder, b)
    assert a.read_bytes() != b.read_bytes()


def test_builder_names_the_bad_file(tmp_path):
    folder = crafted_folder(tmp_path / "FaceXModel")
    write_obj(folder / "identity001.obj", NEUTRAL[:5])
    r = subprocess.run([sys.executable, str(BUILDER), str(folder), "--out", str(tmp_path / "x.xz")], capture_output=True, text=True)
    assert r.returncode != 0 and "identity001.obj" in r.stderr and "5 vertices" in r.stderr, r.stderr
    assert not (tmp_path / "x.xz").exists()
    write_obj(folder / "identity001.obj", [(x, y, z + 40.0) for x, y, z in NEUTRAL])
    r = subprocess.run([sys.executable, str(BUILDER), str(folder), "--out", str(tmp_path / "x.xz")], capture_output=True, text=True)
    assert r.returncode != 0 and "identity001.obj" in r.stderr and "int16" in r.stderr, r.stderr


def test_committed_asset_is_the_documented_one():
    blob = ASSET.read_bytes()
    assert len(blob) <= 8 * 1024 * 1024
    assert hashlib.sha256(blob).hexdigest() == ASSET_SHA256
    payload, header, arrays = unpack(blob)
    assert hashlib.sha256(payload).hexdigest() == PAYLOAD_SHA256
    v = header["vertices"]
    assert v == 26719 and arrays["neutral"].shape == (3, v)
    assert arrays["identity_modes"].shape == (100, 3, v)
    assert arrays["expression_deltas"].shape == (57, 3, v)
    assert header["expressions"][:53][26] == "jawOpen" and "eyeBlink_L" in header["expressions"]
    assert len(header["parts"]) == 17 and header["parts"][6]["name"] == "teeth"
    assert header["parts"][-1]["vertices"][1] == v and header["parts"][-1]["polygons"][1] == len(arrays["polygon_sizes"]) == 26384
    assert len(header["landmarks"]) == 68 and header["landmark_layout"] == "ibug68"
    assert arrays["uvs"].shape == (28911, 2)
    assert int(arrays["polygon_sizes"].sum()) == len(arrays["polygon_vertices"]) == len(arrays["polygon_uvs"])


def dataset_meta(path):
    """The dataset file's sdfm metadata (safetensors header: u64 length, JSON)."""
    with open(path, "rb") as f:
        n = int.from_bytes(f.read(8), "little")
        return json.loads(json.loads(f.read(n))["__metadata__"]["sdfm"])


def test_sdfm_synth_on_the_builtin_head_records_it(tmp_path):
    from conftest import run_sdfm

    r = run_sdfm("synth", "--head", "ict", "--subjects", "3", "--seed", "2", "--dynamic-subjects", "1", "--frames", "12",
                 "--out", tmp_path / "ict", "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert (summary["vertices"], summary["expressions"], summary["static_samples"], summary["dynamic_frames"]) == (26719, 57, 174, 12)
    assert summary["sequences"] == 3
    # Appearance (synth/head_albedo.rs): one face texture per identity, at the default size.
    assert (summary["textures"], summary["texture_size"]) == (3, 256)
    info = json.loads(run_sdfm("dataset", "info", "--json", tmp_path / "ict" / "dataset.sdfmdata").stdout)
    assert info["vertices"] == 26719 and info["landmarks"] == 68 and info["unit"] == "mm" and info["head"] == "ict"
    assert {"jawOpen", "eyeBlink_L", "mouthSmile_L", "browInnerUp_R", "noseSneer_L"} <= set(info["expressions"])
    source = dataset_meta(tmp_path / "ict" / "dataset.sdfmdata")["source"]
    assert source["head"]["origin"] == "ict" and source["head"]["sha256"] == PAYLOAD_SHA256
    assert source["config"]["head"] == "ict" and len(source["identity_coefficients"]) == 3
    assert [p["name"] for p in source["head"]["parts"]][:2] == ["face", "head_and_neck"]
    assert [q["kind"] for q in source["sequences"]] == ["speech", "workout", "combinations"]


def test_sdfm_synth_on_a_facexmodel_folder_and_a_bad_head(tmp_path):
    from conftest import run_sdfm

    folder = crafted_folder(tmp_path / "FaceXModel")
    r = run_sdfm("synth", "--head", folder, "--subjects", "2", "--out", tmp_path / "f", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["vertices"] == 7
    source = dataset_meta(tmp_path / "f" / "dataset.sdfmdata")["source"]
    assert source["head"]["origin"] == str(folder) and len(source["head"]["sha256"]) == 64
    r = run_sdfm("synth", "--head", tmp_path / "nothing", "--subjects", "2", "--out", tmp_path / "g")
    assert r.returncode != 0 and "head" in r.stderr and "generic_neutral_mesh.obj" in r.stderr, r.stderr


def test_python_generates_on_a_facexmodel_folder_and_refuses_a_bad_head(tmp_path):
    import pytest
    import sdfm.synth
    from sdfm import errors

    folder = crafted_folder(tmp_path / "FaceXModel")
    summary = sdfm.synth.generate(tmp_path / "p", subjects=2, head=str(folder))
    assert summary.vertices == 7 and summary.dynamic_frames > 0  # its performances, on its linear truth
    assert dataset_meta(summary.path)["source"]["config"]["head"] == str(folder)
    with pytest.raises(errors.SdfmError, match="head"):
        sdfm.synth.generate(tmp_path / "q", subjects=2, head=str(tmp_path / "nothing"))


def test_the_ict_truth_is_rebuilt_from_its_dataset_and_is_nonlinear(tmp_path):
    import numpy as np
    import pytest
    import sdfm.synth
    from sdfm import errors

    summary = sdfm.synth.generate(tmp_path / "r", subjects=3, seed=4, dynamic_subjects=0, head="ict")
    names = dataset_meta(summary.path)["expressions"]
    assert len(names) == 57 and dataset_meta(summary.path)["source"]["rig"] == "sdfm.synth.head_rig 2"
    b = np.zeros((3, 57), np.float32)
    b[1, names.index("jawOpen")] = 0.5
    b[2, names.index("jawOpen")] = 1.0
    pos, albedo = sdfm.synth.evaluate(summary.path, 1, b)
    assert pos.shape == (3, 26719, 3) and albedo.shape == (3, 0, 3)
    # The jaw turns on an arc: halfway open is off the straight line from closed to open.
    off = np.linalg.norm(pos[1] - 0.5 * (pos[0] + pos[2]), axis=1)
    assert off.max() > 0.5, off.max()
    with pytest.raises(errors.SdfmValueError):
        sdfm.synth.evaluate(summary.path, 1, np.zeros((1, 23), np.float32))
