"""The semantic deep face model from Python: load a model file, encode a neutral mesh or
blendweights, sample identities, decode batches of frames, and a per-face decoder whose identity
part is cached (the slider path). Arrays are float32 C-contiguous numpy; blendweights are
(frames, E) or (E,); outputs are new arrays, vertices (frames, V, 3) in the model's space and unit.

Method names are the Rust core's: ``decode_blendweights`` decodes blendweights, ``decode_latent``
expression codes; ``decode`` is the old name of ``decode_blendweights`` (deprecated, warns).
"""

from __future__ import annotations

import json
import warnings
from typing import Any

import numpy as np

from . import _native, errors
from ._types import ArrayLike, Float32Array, Int32Array, PathLike, Progress, f32
from .reports import LinearComparison, TrainReport

Decoded = tuple[Float32Array, Float32Array | None]  # (vertices, albedo or None), each (frames, V, 3)

__all__ = ["FaceModel", "FaceDecoder", "train", "compare_linear"]



class FaceDecoder:
    """One identity with its part of the decoder's first layer cached: ``vertices(b)`` runs
    only the expression encoder and the rest of the decoder, geometry head only."""

    __slots__ = ("_native", "z_id")

    def __init__(self, native: Any) -> None:
        self._native = native
        self.z_id: Float32Array = native.z_id

    def vertices(self, blendweights: ArrayLike) -> Float32Array:
        """Absolute positions (frames, V, 3) float32 for blendweights (frames, E) or (E,)."""
        return self._native.vertices(f32(blendweights))

    def offsets(self, blendweights: ArrayLike, rest: ArrayLike) -> Float32Array:
        """Positions minus ``rest`` (V, 3): offsets (frames, V, 3) float32 from a mesh's rest
        shape, subtracted in the decode's pass (what a live mesh stores)."""
        return self._native.offsets(f32(blendweights), f32(rest))

    def albedo(self, blendweights: ArrayLike) -> Float32Array:
        """Linear RGB albedo (frames, V, 3); SdfmValueError for a geometry-only model."""
        return self._native.albedo(f32(blendweights))


class FaceModel:
    """A trained model (``sdfm train`` / :func:`train`)."""

    def __init__(self, native: Any) -> None:
        self._native = native
        self.expressions: list[str] = list(native.expressions)
        self.vertex_count: int = native.vertex_count
        self.n_id: int = native.n_id
        self.n_exp: int = native.n_exp
        self.unit: str = native.unit
        self.has_albedo: bool = native.has_albedo
        self.metadata: dict[str, Any] = json.loads(native.metadata_json())
        lv = self.metadata.get("landmark_vertices")
        # Template vertex of each 2D landmark in `landmark_layout` order (e.g. "ibug68"), from
        # the training dataset: (L,) int32, or None when the dataset had no landmarks.
        self.landmark_vertices: Int32Array | None = None if lv is None else np.asarray(lv, dtype=np.int32)
        self.landmark_layout: str | None = self.metadata.get("landmark_layout")
        # What training read: "rig" (rig poses and true blendweights, which no capture has),
        # "studio" (only what a capture has) or "mixed"; older files derive it on load.
        self.protocol: str = self.metadata["provenance"]["protocol"]
        # The head's parts (what the renderers give a material each): dicts with name and
        # [start, end) ranges of vertices, polygons and triangles; one "skin" part over the whole
        # template for a model whose training dataset recorded none.
        self.parts: list[dict[str, Any]] = json.loads(native.parts_json())
        self._template: dict[str, Any] = {}

    @classmethod
    def load(cls, path: PathLike, device: str = "auto") -> FaceModel:
        """Loads a model file onto ``device`` ("auto", "cpu" or "cuda")."""
        return cls(_native.FaceModel.load(str(path), device=device))

    def _cached(self, name: str) -> Any:
        if name not in self._template:
            self._template[name] = getattr(self._native, name)
        return self._template[name]

    @property
    def half_precision_one_frame(self) -> bool:
        """Whether one-frame CPU decodes (the slider path) read the decoder's heads in half
        precision, widened to float32 in the dot: half the bytes read, offsets within about 1e-3
        of their size (docs/benchmarks.md). Batches always read float32. Off by default; the
        add-on's live mesh turns it on. Set it before decoding, not while training."""
        return bool(self._native.half_precision_one_frame)

    @half_precision_one_frame.setter
    def half_precision_one_frame(self, on: bool) -> None:
        self._native.half_precision_one_frame = bool(on)

    @property
    def reference(self) -> Float32Array:
        """R, the mean neutral: (V, 3) float32."""
        return self._cached("reference")

    @property
    def triangles(self) -> Int32Array:
        return self._cached("triangles")

    @property
    def uvs(self) -> Float32Array:
        return self._cached("uvs")

    @property
    def triangle_uvs(self) -> Int32Array:
        return self._cached("triangle_uvs")

    @property
    def mean_albedo(self) -> Float32Array | None:
        """(V, 3) linear RGB, or None for a geometry-only model."""
        return self._cached("mean_albedo")

    def sample_identity(self, seed: int) -> Float32Array:
        """A new identity from ``seed``: (n_id,) float32, the same on every machine. A blend of a
        few training subjects' codes where the model keeps them (trained by this sdfm), else
        z_id ~ N(0, I)."""
        return self._native.sample_identity(int(seed))

    def mean_identity(self) -> Float32Array:
        """The mean identity code (zeros): (n_id,) float32."""
        return np.zeros(self.n_id, dtype=np.float32)

    def encode_identity(self, vertices: ArrayLike, albedo: ArrayLike | None = None) -> Float32Array:
        """μ_id of a neutral mesh in the model's topology, (V, 3) positions and optional (V, 3)
        linear albedo: (n_id,) float32."""
        return self._native.encode_identity(f32(vertices), albedo=None if albedo is None else f32(albedo))

    def encode_expression(self, blendweights: ArrayLike) -> Float32Array:
        """μ_exp of blendweights (frames, E) or (E,): (frames, n_exp) float32."""
        return self._native.encode_expression(f32(blendweights))

    def decode_blendweights(self, z_id: ArrayLike, blendweights: ArrayLike,
                            out: tuple[Float32Array, Float32Array | None] | None = None) -> Decoded:
        """(vertices (frames, V, 3), albedo (frames, V, 3) or None) for one identity code and
        blendweights (frames, E) or (E,).

        ``out=(vertices, albedo)``: writable float32 C-contiguous arrays of shape (frames, V, 3)
        (``albedo`` None for a geometry-only model) to decode into, returned as the result. A
        pipeline decoding many batches reuses them: writing fresh memory costs about as much as
        the decode itself at 1,000 frames × 49k vertices (first-touch page faults)."""
        if out is not None:
            if not isinstance(out, (tuple, list)) or len(out) != 2:
                raise errors.SdfmValueError(f"out: expected a pair (vertices, albedo or None), got {type(out).__name__}")
            out = (out[0], out[1])
        return self._native.decode_blendweights(f32(z_id), f32(blendweights), out=out)

    def decode(self, z_id: ArrayLike, blendweights: ArrayLike,
               out: tuple[Float32Array, Float32Array | None] | None = None) -> Decoded:
        """Deprecated name of :meth:`decode_blendweights` (renamed to the Rust core's name)."""
        warnings.warn("FaceModel.decode is deprecated: call decode_blendweights (the same arguments)",
                      DeprecationWarning, stacklevel=2)
        return self.decode_blendweights(z_id, blendweights, out=out)

    def decode_latent(self, z_id: ArrayLike, z_exp: ArrayLike) -> Decoded:
        """Like :meth:`decode_blendweights` from expression codes (frames, n_exp) or (n_exp,)."""
        return self._native.decode_latent(f32(z_id), f32(z_exp))

    def face(self, z_id: ArrayLike) -> FaceDecoder:
        """A :class:`FaceDecoder` for ``z_id`` (identity part computed once)."""
        return FaceDecoder(self._native.face(f32(z_id)))

    def __repr__(self) -> str:
        return f"FaceModel({self.vertex_count} vertices, {len(self.expressions)} expressions, n_id={self.n_id}, n_exp={self.n_exp}, unit={self.unit}, protocol={self.protocol})"


def train(dataset_path: PathLike, out_path: PathLike, config: dict[str, Any] | None = None,
          progress: Progress | None = None, checkpoint_dir: PathLike | None = None,
          resume: PathLike | None = None) -> TrainReport:
    """Trains a model on a dataset file and writes it to ``out_path``.

    ``config``: a dict of :class:`Config` fields (``epochs``, ``batch_size``, ``n_id``,
    ``n_exp``, ``seed``, ``device``, ``kl_id_weight``, …); ``progress``:
    ``callable(stage, done, total, message)``, returning True cancels. Returns the
    :class:`~sdfm.reports.TrainReport`: the loss ``history`` (one
    :class:`~sdfm.reports.EpochStats` per epoch), ``final_loss``, ``validation_error`` (in
    ``unit``: mm when known), ``seconds``, ``protocol`` (``"rig"``, ``"studio"`` or
    ``"mixed"``: docs/model.md), …
    """
    text = None if config is None else json.dumps(dict(config))
    return _native.train_model(
        str(dataset_path),
        str(out_path),
        config_json=text,
        progress=progress,
        checkpoint_dir=None if checkpoint_dir is None else str(checkpoint_dir),
        resume=None if resume is None else str(resume),
    )


def compare_linear(model_path: PathLike, dataset_path: PathLike, device: str = "auto") -> LinearComparison:
    """Mean vertex error of the model and of a linear baseline (PCA identity with n_id
    components + mean delta blendshapes) on the dataset's held-out subjects."""
    return _native.compare_linear(str(model_path), str(dataset_path), device=device)
