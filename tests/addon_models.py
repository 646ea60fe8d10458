"""Tiny trained face models for the add-on tests: a small synthetic database written in the
dataset format (docs/dataset-format.md) and trained with sdfm.model.train for a few seconds."""

import json
from pathlib import Path

import numpy as np

import tensor_files


def grid(n):
    """An n×n vertex grid face (canonical: x right, y up, z toward the viewer) with UVs."""
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    verts = np.stack([(u - 0.5) * 150, (v - 0.5) * 200, 40 * np.cos((u - 0.5) * 2.5) * np.cos((v - 0.5) * 2)], -1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.int32)
    uvs = np.stack([u.ravel(), v.ravel()], 1).astype(np.float32)
    return verts.reshape(-1, 3).astype(np.float32), tris, uvs


EXPRESSIONS = ("jaw_open", "smile", "brow_raise", "blink")
LANDMARKS = 68


def landmark_vertices(n):
    """68 distinct grid vertices standing in for the iBUG points, with the outer eye corners
    (36, 45) level and apart, as on a face."""
    rng = np.random.default_rng(68)
    lv = rng.choice(n * n, size=LANDMARKS, replace=False).astype(np.int32)
    eyes = {36: (2 * n // 3) * n + n // 5, 45: (2 * n // 3) * n + n - 1 - n // 5}
    for k, vertex in eyes.items():
        clash = np.nonzero(lv == vertex)[0]
        if clash.size:
            lv[clash[0]] = lv[k]
        lv[k] = vertex
    return lv


def project(positions, lv):
    """Pixels (x right, y down) of the landmark vertices in an orthographic frontal camera."""
    p = positions[lv]
    return np.stack([320 + 2 * p[:, 0], 240 - 2 * p[:, 1]], axis=1).astype(np.float32)


def write_safetensors(path, tensors, metadata):
    """safetensors: u64 header length, JSON header (8-byte aligned), then the raw data; sealed
    with sdfm's whole-file checksum (tests/tensor_files.py)."""
    header, offset, blobs = {}, 0, []
    for name, array in tensors.items():
        a = np.ascontiguousarray(array)
        dtype = {np.dtype("float32"): "F32", np.dtype("int32"): "I32", np.dtype("uint8"): "U8"}[a.dtype]
        header[name] = {"dtype": dtype, "shape": list(a.shape), "data_offsets": [offset, offset + a.nbytes]}
        offset += a.nbytes
        blobs.append(a.tobytes())
    header["__metadata__"] = {**metadata, tensor_files.CHECKSUM_KEY: tensor_files.PLACEHOLDER.decode()}
    tmp = Path(str(path) + ".tmp")
    tmp.write_bytes(tensor_files.seal(tensor_files.header_bytes(header) + b"".join(blobs)))
    tmp.replace(path)
    return path


# ICT-FaceKit's part names, one of each kind the add-on's materials know (addon/core/materials.py).
GRID_PART_NAMES = ("face", "head_and_neck", "mouth_socket", "gums_and_tongue", "teeth", "eyeball_left",
                   "eyeball_right", "lacrimal_fluid_left", "eye_occlusion_left", "eyelashes_left")


def grid_parts(n):
    """The n×n grid's triangles cut into consecutive ranges named as ICT's head parts (what an
    `sdfm synth --head ict` dataset records in source.head.parts): a cheap stand-in for the
    26,719-vertex head in tests of the parts' materials."""
    t, v = 2 * (n - 1) ** 2, n * n
    cut = lambda total: np.linspace(0, total, len(GRID_PART_NAMES) + 1).astype(int)  # noqa: E731
    tri, vert = cut(t), cut(v)
    return [{"name": name, "vertices": [int(vert[k]), int(vert[k + 1])], "polygons": [int(tri[k]), int(tri[k + 1])],
             "triangles": [int(tri[k]), int(tri[k + 1])]} for k, name in enumerate(GRID_PART_NAMES)]


def write_dataset(path, expressions=EXPRESSIONS, subjects=8, n=14, seed=0, landmarks=True, parts=None):
    """Subjects with identity shape modes; expressions whose shape depends nonlinearly on the
    weights and on the identity; per-vertex albedo. Neutral + one-hot + mixed samples, with
    68 landmarks (iBUG layout) when `landmarks`; `parts` (e.g. grid_parts(n)) recorded as the
    source's head parts."""
    rng = np.random.default_rng(seed)
    ref, tris, uvs = grid(n)
    v, e = ref.shape[0], len(expressions)
    id_modes = rng.normal(0, 3, (4, v, 3)).astype(np.float32)
    exp_modes = rng.normal(0, 4, (e, v, 3)).astype(np.float32)
    mean_albedo = rng.uniform(0.3, 0.7, (v, 3)).astype(np.float32)
    b_rows = [np.zeros(e)] + list(np.eye(e)) + [rng.uniform(0, 1, e) * (rng.uniform(size=e) < 0.5) for _ in range(4)]
    disp, bw, subj, alb = [], [], [], []
    for s in range(subjects):
        z = rng.normal(size=4).astype(np.float32)
        neutral = np.einsum("k,kvc->vc", z, id_modes)
        for b in b_rows:
            b = np.asarray(b, np.float32)
            shape = np.einsum("e,evc->vc", np.tanh(1.5 * b) * (1 + 0.2 * z[0]), exp_modes)
            disp.append(neutral + shape)
            bw.append(b)
            subj.append(s)
            alb.append((0.05 * z[1] + 0.1 * np.einsum("e,evc->vc", b, np.abs(exp_modes) / 8)).astype(np.float32))
    n_samples = len(disp)
    landmark_tensors = {}
    if landmarks and v >= LANDMARKS:  # 68 distinct vertices in the iBUG roles the normalisation uses
        lv = landmark_vertices(n)
        landmark_tensors = {"landmark_vertices": lv,
                            "landmarks": np.stack([project(ref + d, lv) for d in disp]).astype(np.float32)}
    meta = {"format": "sdfm-dataset", "version": 1, "unit": "mm", "expressions": list(expressions),
            "subjects": [f"s{i}" for i in range(subjects)],
            "splits": {"train": list(range(subjects - 1)), "validation": [subjects - 1], "test": []},
            "seed": seed, "source": {"generator": "tests/addon_models.py", **({"head": {"parts": parts}} if parts else {})}}
    if landmark_tensors:
        meta.update(landmark_layout="ibug68", image_size=[640, 480])
    tensors = {
        "reference": ref, "uvs": uvs, "triangles": tris, "triangle_uvs": tris,
        "displacements": np.stack(disp).astype(np.float32), "blendweights": np.stack(bw).astype(np.float32),
        "subject": np.array(subj, np.int32), "sequence": np.full(n_samples, -1, np.int32),
        "frame": np.full(n_samples, -1, np.int32), "linear_fit_residual": np.zeros(n_samples, np.float32),
        "camera": np.full((n_samples, 20), np.nan, np.float32),
        "mean_albedo": mean_albedo, "albedo_deltas": np.stack(alb).astype(np.float32),
        **landmark_tensors,
    }
    return write_safetensors(path, tensors, {"sdfm": json.dumps(meta)})


TINY_CONFIG = {"n_id": 8, "n_exp": 16, "decoder_widths": [64, 64], "batch_size": 8, "epochs": 30,
               "device": "cpu", "seed": 0}


def throwaway_model(out, n=45):
    """A model trained for one epoch on a 3-subject n² vertex grid face, for benchmarks that need
    some face of a given size, not a good one."""
    import sdfm.model

    model = Path(out) / "m.sdfm"
    data = write_dataset(Path(out) / "d.sdfmdata", subjects=3, n=n)
    sdfm.model.train(data, model, config={**TINY_CONFIG, "epochs": 1})
    return model


# Expression names as the built-in ICT head's models carry them (ARKit's shapes in ICT-FaceKit's
# spelling: sides as _L/_R, browInnerUp split in two) and one ICT shape ARKit lacks.
ICT_NAMED = ("jawOpen", "mouthSmile_L", "eyeBlink_L", "browInnerUp_L", "browInnerUp_R", "PupilDilate_L")


def train_ict_named(out):
    """A model whose expressions have ICT-FaceKit's ARKit names, trained for one epoch on a small
    grid face: the cheapest model a Live Link Face capture drives with no map."""
    import sdfm.model
    from addon_helpers import one_torch_thread

    model = Path(out) / "ict_named.sdfm"
    with one_torch_thread():
        data = write_dataset(Path(out) / "ict_named.sdfmdata", expressions=ICT_NAMED, subjects=3, n=9, seed=2, landmarks=False)
        sdfm.model.train(data, model, config={**TINY_CONFIG, "epochs": 1})
    return model


def train_tiny(out):
    """(main model path, model path with another expression list), trained once per test run."""
    import sdfm.model
    from addon_helpers import one_torch_thread

    with one_torch_thread():
        out = Path(out)
        main = out / "main.sdfm"
        sdfm.model.train(write_dataset(out / "main.sdfmdata"), main, config=TINY_CONFIG)
        other = out / "other.sdfm"
        sdfm.model.train(write_dataset(out / "other.sdfmdata", expressions=("a", "b", "c"), subjects=4, n=8, seed=1, landmarks=False),
                         other, config={**TINY_CONFIG, "epochs": 1})
    return main, other
