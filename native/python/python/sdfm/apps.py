"""The applications of §4.3: blendweight retargeting, fitting blendweights (or z_exp) to meshes,
performance editing, and 2D-landmark capture; performance (CSV/JSON) and cache files.

Arrays are numpy float32, C-contiguous: vertices (V, 3), meshes (frames, V, 3), blendweights
(frames, E) in the model's expression order, landmarks (frames, 68, 2) in pixels in the iBUG 68
layout (docs/landmarks.md) with NaN for lost points. Models are named by path. Bad frames (NaN
landmarks, meshes with the wrong vertex count) come back as warnings, never as exceptions.
"""

import json
import os
from typing import Any

import numpy as np

from . import _native
from ._types import ArrayLike, Float32Array, PathLike, Progress, f32
from .reports import JobReport

__all__ = ["retarget", "fit", "edit", "capture", "train_landmarks", "read_performance", "read_arkit", "write_performance", "read_cache", "read_landmarks", "landmark_companion", "mesh_sequence_files", "read_mesh_sequence"]



def landmark_companion(model_path: PathLike) -> str:
    """The landmark network file that belongs to ``model_path`` (``face.sdfm`` → ``face.landmarks.safetensors``)."""
    s = str(model_path)
    dot = s.rfind(".")
    slash = max(s.rfind("/"), s.rfind("\\"))
    return (s[:dot] if dot > slash else s) + ".landmarks.safetensors"


def mesh_sequence_files(path: PathLike) -> tuple[list[str], list[int]]:
    """The files of a mesh sequence and their frame numbers, as ``(paths, frames)``: ``path`` is one
    mesh, or a folder whose OBJ and PLY files (any case) are taken in the order of the number
    ending each name, then by name (``frame_2`` before ``frame_10``); frames are those numbers
    when every name ends in one, else 0, 1, …. The same rule as ``sdfm retarget --meshes``."""
    return _native.apps_mesh_sequence_files(os.fspath(path))


def read_mesh_sequence(path: PathLike) -> dict[str, Any]:
    """The mesh sequence of :func:`mesh_sequence_files` read: a dict with ``paths``, ``frames``,
    ``meshes`` (a list of (V, 3) float32 arrays, (0, 3) for a file that could not be read) and
    ``warnings`` (one per unreadable file, naming it)."""
    return _native.apps_read_mesh_sequence(os.fspath(path))


def retarget(model_path: PathLike, target_neutral: ArrayLike, weights: ArrayLike, device: str = "auto") -> Float32Array:
    """The target actor's performance (frames, V, 3): the identity of ``target_neutral`` (V, 3)
    driven by ``weights`` (frames, E)."""
    return _native.apps_retarget(str(model_path), f32(target_neutral), f32(np.atleast_2d(weights)), device=device)


def fit(model_path: PathLike, meshes: ArrayLike, neutral: ArrayLike | None = None, optimize_latent: bool = False,
        refine_steps: int | None = None, latent_steps: int | None = None, prior: str | None = None,
        prior_weight: float | None = None, device: str = "auto", actor_expressions: PathLike | None = None,
        retarget: bool = False) -> dict[str, Any]:
    """Blendweights of ``meshes`` ((frames, V, 3), or a list of (V_i, 3) arrays: frames with the
    wrong vertex count are skipped with a warning and interpolated) for the identity of
    ``neutral`` (default: the first frame). ``actor_expressions``: a folder of the actor's
    scanned expressions (``<expression>.obj|.ply``, ``neutral.obj`` optional, else ``neutral``)
    that the linear stage fits onto instead of the model's own shapes. ``retarget``: the weights
    are for retargeting onto another face, so a model trained on least-squares weights (protocol
    studio) keys the fit onto the scans unrefined (a note in ``warnings`` says so).
    ``refine_steps``, ``latent_steps``, ``prior``, ``prior_weight``: None keeps the fit
    configuration's default (docs/config.md, "Fitting meshes").
    Returns a dict: ``weights`` (frames, E) refined
    through the network, ``linear_weights``, ``residuals`` (dict of per-frame RMS arrays for
    ``linear``, ``network_at_linear``, ``refined`` and, with ``optimize_latent``, ``latent``;
    NaN for skipped frames), ``z_exp`` (frames, n_exp) or None, ``unit``, ``warnings``."""
    if isinstance(meshes, np.ndarray) and meshes.ndim == 2:
        meshes = meshes[None]
    frames = [f32(m) for m in meshes]
    return _native.apps_fit(str(model_path), frames, neutral=None if neutral is None else f32(neutral),
                            actor_expressions=None if actor_expressions is None else str(actor_expressions),
                            retarget=retarget, optimize_latent=optimize_latent, refine_steps=refine_steps, latent_steps=latent_steps,
                            prior_name=prior, prior_weight=prior_weight, device=device)


def edit(weights: ArrayLike, expressions: list[str], expression: str, add: float | None = None,
         scale: float | None = None, start: int = 0, end: int | None = None, ease: float = 8.0) -> Float32Array:
    """``weights`` (frames, E) with ``expression`` changed over rows ``start``..``end``
    (inclusive; default: to the last row): ``add`` an amount or ``scale`` by a factor, with
    smoothstep ramps ``ease`` frames long at both ends; edited values are clamped to [-1, 2],
    rows outside the range are returned unchanged."""
    w = f32(np.atleast_2d(weights))
    if end is None:
        end = w.shape[0] - 1
    return _native.apps_edit(w, list(expressions), expression, start=int(start), end=int(end), add=add, scale=scale,
                             ease=float(ease))


def capture(model_path: PathLike, landmarks: ArrayLike, z_id: ArrayLike, landmark_model: PathLike | None = None,
            fit_weights: bool = True, device: str = "auto", frames: list[int] | None = None) -> dict[str, Any]:
    """Landmarks (frames, 68, 2) → z_exp per frame → the performance of identity ``z_id``.
    Returns a dict: ``vertices`` (frames, V, 3), ``z_exp`` (frames, n_exp), ``weights``
    (frames, E) fitted to the captured frames (None without ``fit_weights``), ``warnings``
    (naming ``frames``, default 0, 1, …). The landmark network defaults to the model's
    companion file."""
    lm = f32(landmarks)
    if lm.ndim == 2:
        lm = lm[None]
    z = [float(x) for x in np.asarray(z_id, dtype=np.float32).ravel()]
    return _native.apps_capture(str(model_path), lm, z, landmark_model=None if landmark_model is None else str(landmark_model),
                                fit_weights=fit_weights, device=device,
                                frames=None if frames is None else [int(f) for f in frames])


def read_landmarks(path: PathLike) -> dict[str, Any]:
    """A landmark file (.csv or .json, docs/landmarks.md): dict with ``frames``, ``fps`` (or
    None) and ``landmarks`` (frames, 68, 2) in pixels, NaN for lost points."""
    return _native.apps_read_landmarks(str(path))


def train_landmarks(dataset: PathLike, model_path: PathLike, out: PathLike | None = None,
                    network: dict[str, Any] | None = None, training: dict[str, Any] | None = None,
                    progress: Progress | None = None, device: str = "auto") -> JobReport:
    """Trains the landmark → z_exp network of ``model_path`` on ``dataset``'s training split
    (``network``: hidden, layers, center; ``training``: epochs, batch_size, learning_rate,
    geometry_weight, input_noise, seed; docs/config.md). Saves it to ``out`` (default: the
    companion file) and returns the job's report (files, warnings, summary)."""
    config: dict[str, Any] = {}
    if network:
        config["network"] = network
    if training:
        config["training"] = training
    return _native.apps_train_landmarks(str(dataset), str(model_path), out_path=None if out is None else str(out),
                                       config_json=json.dumps(config) if config else None, progress=progress,
                                       device=device)


def read_performance(path: PathLike) -> dict[str, Any]:
    """A performance file (.csv or .json): dict with fps, expressions, frames, weights (frames, E)."""
    return _native.apps_read_performance(str(path))


def read_arkit(path: PathLike, expressions: list[str], fps: float, map_path: PathLike | None = None,
               timecode_fps: float = 60.0) -> dict[str, Any]:
    """An ARKit capture (Live Link Face CSV, or any CSV of ARKit's 52 names) on a model's
    ``expressions``, resampled to ``fps`` (docs/arkit.md): dict with fps, expressions, frames
    (from 0), weights (frames, E) and warnings."""
    return _native.apps_read_arkit(str(path), list(expressions), fps=float(fps),
                                   map_path=None if map_path is None else str(map_path), timecode_fps=float(timecode_fps))


def write_performance(path: PathLike, weights: ArrayLike, expressions: list[str], frames: list[int] | None = None,
                      fps: float = 24.0) -> None:
    """Writes ``weights`` (frames, E) with named columns as .csv or .json, atomically."""
    _native.apps_write_performance(str(path), f32(np.atleast_2d(weights)), list(expressions),
                                   frames=None if frames is None else [int(f) for f in frames], fps=float(fps))


def read_cache(path: PathLike) -> dict[str, Any]:
    """An animation cache (docs/cache-format.md): dict with positions (frames, V, 3), triangles,
    weights, z_id, z_exp and ``meta`` (dict)."""
    d = _native.apps_read_cache(str(path))
    d["meta"] = json.loads(d["meta"])
    return d

