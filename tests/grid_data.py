"""Tiny datasets on a square grid for the model and application tests: the grid, its triangles
and the dataset-file writer both test modules share (each keeps its own shape function)."""

import json

import numpy as np

import tensor_files


def grid(side):
    """(side², 3) points on [-10, 10]² at z = 0."""
    u, v = np.meshgrid(np.linspace(-10, 10, side), np.linspace(-10, 10, side))
    return np.stack([u.ravel(), v.ravel(), np.zeros(side * side)], axis=1)


def grid_triangles(side):
    tris = []
    for yy in range(side - 1):
        for xx in range(side - 1):
            i = yy * side + xx
            tris += [[i, i + 1, i + side], [i + 1, i + side + 1, i + side]]
    return np.array(tris, dtype=np.int32)


def write_static_dataset(path, points, reference, displacements, rows, meta, extra=None):
    """A dataset file of static samples `rows` [(subject, blendweights)] on `points`' grid;
    `meta` is the JSON metadata, `extra` more tensors (albedo, landmarks)."""
    side = int(round(np.sqrt(len(points))))
    tris = grid_triangles(side)
    n = len(rows)
    tensors = {
        "reference": reference,
        "uvs": (points[:, :2] / 20 + 0.5).astype(np.float32),
        "triangles": tris,
        "triangle_uvs": tris,
        "displacements": displacements,
        "blendweights": np.stack([b for _, b in rows]),
        "subject": np.array([s for s, _ in rows], dtype=np.int32),
        "sequence": np.full(n, -1, dtype=np.int32),
        "frame": np.full(n, -1, dtype=np.int32),
        "linear_fit_residual": np.zeros(n, dtype=np.float32),
        "camera": np.full((n, 20), np.nan, dtype=np.float32),
        **(extra or {}),
    }
    tensor_files.write(path, tensors, {"sdfm": json.dumps({"format": "sdfm-dataset", "version": 1, **meta})})
    return tris
