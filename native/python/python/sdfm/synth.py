"""The built-in ground-truth face database: a procedural, nonlinear face rig (23 named expressions
plus neutral, identities, albedo, textures, dynamic performances, 2D landmarks), written as an sdfm
dataset file. Because it knows the truth, it is the yardstick for evaluation: :func:`evaluate`
rebuilds a generated dataset's rig and evaluates it for any blendweights."""

from typing import Any

import numpy as np

from . import _native, errors
from ._types import ArrayLike, Float32Array, PathLike, Progress
from .reports import SynthSummary

__all__ = ["generate", "template", "evaluate", "EXPRESSIONS"]


def generate(out_dir: PathLike, subjects: int = 50, vertices: int = 10_000, texture_size: int = 256, seed: int = 0,
             dynamic_subjects: int = 4, frames_per_subject: int = 200, head: str = "procedural",
             progress: Progress | None = None) -> SynthSummary:
    """Generates the database into ``out_dir``/dataset.sdfmdata and returns its summary
    (``path``: the dataset file, ``subjects``, ``static_samples``, ``dynamic_frames``,
    ``vertices``, ``seconds``, …).

    ``head``: ``"procedural"`` (the generated template and its ground-truth rig), ``"ict"``
    (ICT-FaceKit's scanned head, built in: identities from its 100 modes, its 57 ARKit-named
    expressions through its nonlinear ground-truth rig, each identity's albedo and texture,
    dynamic performances on ARKit's names) or a FaceXModel folder's path.

    ``progress``, if given, is called as ``progress(stage, done, total, message)``; returning True
    from it cancels the work with :class:`sdfm.errors.SdfmCancelled`. Same seed, same bytes."""
    if progress is not None and not callable(progress):
        raise errors.SdfmValueError(f"invalid progress = {progress!r}: expected a callable (stage, done, total, message)")
    dynamic_subjects = min(int(dynamic_subjects), int(subjects))
    return _native.synth_generate(
        str(out_dir), subjects=int(subjects), vertices=int(vertices), texture_size=int(texture_size), seed=int(seed),
        dynamic_subjects=dynamic_subjects, frames_per_subject=int(frames_per_subject), head=str(head), progress=progress)


def template(vertices: int = 10_000) -> dict[str, Any]:
    """The template topology at about ``vertices`` vertices, as a dict of numpy arrays:
    ``vertices`` float32 (V, 3) (the average face's neutral, mm), ``uvs`` float32 (V, 2),
    ``triangles`` int32 (F, 3), ``landmark_vertices`` int32 (68,), and ``expressions`` (names)."""
    p, uv, tri, lm, names = _native.synth_template(int(vertices))
    return {"vertices": p, "uvs": uv, "triangles": tri, "landmark_vertices": lm, "expressions": names}


def evaluate(dataset_path: PathLike, subject: int, blendweights: ArrayLike) -> tuple[Float32Array, Float32Array]:
    """Ground truth of ``subject`` in a dataset made by :func:`generate`, for each row of
    ``blendweights`` (N, E) or (E,) — E the rig's expressions: 23 procedural, 57 on the ICT head:
    returns ``(positions, albedo)``, float32 (N, V, 3) each, positions in the dataset's unit,
    albedo linear RGB ((N, 0, 3) on the ICT head, which has no per-vertex albedo). Weights are
    clamped to [-1, 2]."""
    b = np.ascontiguousarray(blendweights, dtype=np.float32)
    if b.ndim == 1:
        b = b[None, :]
    if b.ndim != 2:
        raise errors.SdfmValueError(f"invalid blendweights = shape {b.shape}: expected (N, E), E the rig's expressions ({len(EXPRESSIONS)} procedural)")
    return _native.synth_evaluate(str(dataset_path), int(subject), b)


EXPRESSIONS = tuple(_native.synth_template(500)[4])
