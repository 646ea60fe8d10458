#!/usr/bin/env python3
"""Builds sdfm's built-in head (native/core/assets/ict-facekit/ict-facekit.sdfmhead.xz) from
ICT-FaceKit's FaceXModel folder, byte for byte the same on every run (fixed layout, fixed xz
preset, no timestamps, no file names or dates from the input).

    python scripts/build_ict_asset.py path/to/FaceXModel \
        --out native/core/assets/ict-facekit/ict-facekit.sdfmhead.xz

What is kept (units: ICT's cm; positions quantised to 10 µm = 0.001 cm):
  neutral            int32 [3, V]     generic_neutral_mesh.obj
  identity_modes     int16 [K, 3, V]  identityNNN.obj − neutral (K = 100)
  expression_deltas  int16 [E, 3, V]  <name>.obj − neutral: vertex_indices.json's "expressions"
                                      in its order, then any other OBJ in the folder (sorted)
Shapes are component-planar (every vertex's x, then y, then z): xz packs them 23 % smaller than
interleaved xyz (3.33 → 2.56 MB for the identity modes at preset 6).
  uvs                float32 [T, 2]   the neutral's vt lines
  polygon_sizes      uint8 [P]        the neutral's f lines (3 or 4 corners, file order)
  polygon_vertices   uint32 [C]       0-based vertex index of each corner
  polygon_uvs        uint32 [C]       0-based UV index of each corner
plus a JSON header: the 17 parts (ICT's README table, checked against the faces), the 68 iBUG
landmark vertices (vertex_indices.json's idx_to_landmark_verts), its rigid vertices and the
shapes' names. The layout is docs/synth.md's "Built-in head"; the Rust reader is synth/head.rs.
Needs numpy only (lzma is in Python's standard library).
"""
import argparse
import hashlib
import json
import lzma
import os
import re
import sys
import tempfile

import numpy as np

MAGIC = b"SDFMHEAD"
FORMAT_VERSION = 1
QUANTUM_CM = 0.001  # 10 µm
# xz at preset 9 with a CRC-64 check; the same liblzma gives the same bytes on every run.
XZ_PRESET = 9
NEUTRAL_FILE = "generic_neutral_mesh.obj"
IDENTITY_RE = re.compile(r"^identity(\d+)\.obj$")

# ICT-FaceKit's README, "Geometries": (name, first vertex, last vertex, first polygon, last polygon).
PARTS = [
    ("face", 0, 9408, 0, 9229),
    ("head_and_neck", 9409, 11247, 9230, 11143),
    ("mouth_socket", 11248, 13293, 11144, 13225),
    ("eye_socket_left", 13294, 13677, 13226, 13629),
    ("eye_socket_right", 13678, 14061, 13630, 14033),
    ("gums_and_tongue", 14062, 17038, 14034, 17005),
    ("teeth", 17039, 21450, 17006, 21495),
    ("eyeball_left", 21451, 23020, 21496, 23093),
    ("eyeball_right", 23021, 24590, 23094, 24691),
    ("lacrimal_fluid_left", 24591, 24794, 24692, 24854),
    ("lacrimal_fluid_right", 24795, 24998, 24855, 25017),
    ("eye_blend_left", 24999, 25022, 25018, 25032),
    ("eye_blend_right", 25023, 25046, 25033, 25047),
    ("eye_occlusion_left", 25047, 25198, 25048, 25175),
    ("eye_occlusion_right", 25199, 25350, 25176, 25303),
    ("eyelashes_left", 25351, 26034, 25304, 25843),
    ("eyelashes_right", 26035, 26718, 25844, 26383),
]


def fail(path, what):
    sys.exit(f"error: {path}: {what}")


def read_obj(path, with_faces):
    """(positions float64 [V,3], uvs, polygon sizes, corner vertices, corner uvs) of an OBJ."""
    pos, uvs, sizes, cv, cu = [], [], [], [], []
    with open(path, "r", encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            if line.startswith("v "):
                p = line.split()
                if len(p) < 4:
                    fail(path, f"line {n}: a 'v' line needs x y z, got {line.strip()!r}")
                pos.append((float(p[1]), float(p[2]), float(p[3])))
            elif with_faces and line.startswith("vt "):
                p = line.split()
                uvs.append((float(p[1]), float(p[2])))
            elif with_faces and line.startswith("f "):
                corners = line.split()[1:]
                sizes.append(len(corners))
                for c in corners:
                    idx = c.split("/")
                    if len(idx) < 2 or not idx[1]:
                        fail(path, f"line {n}: corner {c!r} has no UV index")
                    cv.append(int(idx[0]) - 1)
                    cu.append(int(idx[1]) - 1)
    return np.array(pos, dtype=np.float64), uvs, sizes, cv, cu


def quantise(values, dtype, path, what):
    q = np.rint(values / QUANTUM_CM)
    info = np.iinfo(dtype)
    if q.min() < info.min or q.max() > info.max:
        fail(path, f"{what}: {np.abs(values).max():.4f} cm does not fit {np.dtype(dtype).name} at {QUANTUM_CM} cm steps")
    return q.astype(dtype)


def build_payload(folder):
    neutral_path = os.path.join(folder, NEUTRAL_FILE)
    if not os.path.isfile(neutral_path):
        fail(neutral_path, "missing: not an ICT-FaceKit FaceXModel folder")
    config_path = os.path.join(folder, "vertex_indices.json")
    with open(config_path, "r", encoding="utf-8") as f:
        config = json.load(f)
    neutral, uvs, sizes, cv, cu = read_obj(neutral_path, True)
    v = len(neutral)
    if not sizes:
        fail(neutral_path, "no faces")
    if max(cv) >= v or min(cv) < 0 or max(cu) >= len(uvs) or min(cu) < 0:
        fail(neutral_path, "a face corner indexes past the vertices or UVs")
    identities = sorted((int(m.group(1)), name) for name in os.listdir(folder) if (m := IDENTITY_RE.match(name)))
    listed = list(config.get("expressions", []))
    others = sorted(n[:-4] for n in os.listdir(folder) if n.endswith(".obj") and n != NEUTRAL_FILE and not IDENTITY_RE.match(n) and n[:-4] not in listed)
    expressions = listed + others

    def deltas(names, what):
        out = []
        for name in names:
            path = os.path.join(folder, name)
            if not os.path.isfile(path):
                fail(path, f"missing: {what} listed in {config_path}")
            p = read_obj(path, False)[0]
            if len(p) != v:
                fail(path, f"{len(p)} vertices, the neutral ({neutral_path}) has {v}")
            out.append(quantise(p - neutral, np.int16, path, what).T)
        return np.stack(out) if out else np.zeros((0, 3, v), np.int16)

    modes = deltas([n for _, n in identities], "identity mode")
    expr = deltas([n + ".obj" for n in expressions], "expression")
    # Parts: ICT's table, kept only where it describes this mesh (a crafted or future folder may differ).
    starts = np.concatenate([[0], np.cumsum(sizes)])
    parts = []
    if v == PARTS[-1][2] + 1 and len(sizes) == PARTS[-1][4] + 1:
        cv_arr = np.array(cv)
        for name, v0, v1, p0, p1 in PARTS:
            corners = cv_arr[starts[p0]:starts[p1 + 1]]
            # Stitched parts (head, mouth and eye sockets) share the face's border vertices, so a
            # part's polygons may use earlier vertices but never later ones.
            if corners.max() > v1:
                fail(neutral_path, f"part {name}: its polygons {p0}–{p1} use vertex {corners.max()}, past its last vertex {v1}")
            parts.append({"name": name, "vertices": [v0, v1 + 1], "polygons": [p0, p1 + 1]})
    else:
        parts.append({"name": "whole", "vertices": [0, v], "polygons": [0, len(sizes)]})
    landmarks = [int(i) for i in config.get("idx_to_landmark_verts", [])]
    if landmarks and (len(landmarks) != 68 or max(landmarks) >= v or min(landmarks) < 0):
        fail(config_path, f"idx_to_landmark_verts: {len(landmarks)} indices, expected 68 below {v}")
    rigid = [int(i) for i in config.get("idx_to_rigid_verts", [])]
    arrays = [
        ("neutral", quantise(neutral, np.int32, neutral_path, "neutral").T),
        ("identity_modes", modes),
        ("expression_deltas", expr),
        ("uvs", np.array(uvs, dtype=np.float32).reshape(-1, 2)),
        ("polygon_sizes", np.array(sizes, dtype=np.uint8)),
        ("polygon_vertices", np.array(cv, dtype=np.uint32)),
        ("polygon_uvs", np.array(cu, dtype=np.uint32)),
    ]
    header = {
        "source": "ICT-FaceKit FaceXModel (USC ICT, MIT licence)",
        "unit": "cm",
        "quantum": QUANTUM_CM,
        "vertices": v,
        "identity_modes": [n[:-4] for _, n in identities],
        "expressions": expressions,
        "parts": parts,
        "landmark_layout": "ibug68" if landmarks else None,
        "landmarks": landmarks,
        "rigid_vertices": rigid,
        "arrays": [],
    }
    body = bytearray()
    for name, a in arrays:
        a = np.ascontiguousarray(a).astype(a.dtype.newbyteorder("<"), copy=False)
        header["arrays"].append({"name": name, "dtype": a.dtype.str.lstrip("<|="), "shape": list(a.shape), "offset": len(body)})
        body += a.tobytes()
        body += b"\0" * (-len(body) % 8)
    head = json.dumps(header, sort_keys=True, separators=(",", ":")).encode("utf-8")
    return MAGIC + FORMAT_VERSION.to_bytes(4, "little") + len(head).to_bytes(4, "little") + head + bytes(body)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder", help="ICT-FaceKit's FaceXModel folder")
    ap.add_argument("--out", required=True, help="the .sdfmhead.xz file to write")
    args = ap.parse_args()
    payload = build_payload(args.folder)
    packed = lzma.compress(payload, format=lzma.FORMAT_XZ, check=lzma.CHECK_CRC64, preset=XZ_PRESET)
    out = os.path.abspath(args.out)
    fd, tmp = tempfile.mkstemp(prefix=".build_ict_asset.", dir=os.path.dirname(out))
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(packed)
        os.chmod(tmp, 0o644)
        os.replace(tmp, out)
    except BaseException:
        os.unlink(tmp)
        raise
    print(f"{out}: {len(packed)} bytes (payload {len(payload)} bytes)")
    print(f"sha256 {hashlib.sha256(packed).hexdigest()}  {os.path.basename(out)}")
    print(f"payload sha256 {hashlib.sha256(payload).hexdigest()}")


if __name__ == "__main__":
    main()
