"""sdfm — Semantic Deep Face Models (Chandran et al., 3DV 2020).

Arrays crossing into sdfm are numpy, C-contiguous: vertices float32 (V, 3), triangles int32
(F, 3), blendweights float32 (frames, E), codes float32 (frames, n). Functions here convert what
they are given once (``np.ascontiguousarray``) and hand slices to Rust without Python loops.
"""

from typing import Any

import numpy as np

from . import errors
from ._loader import load_native
from ._types import ArrayLike, Float32Array, f32
from .errors import SdfmError

_native = load_native()
__version__ = _native.__version__

from . import model  # noqa: E402  (needs _native loaded)
from . import apps  # noqa: E402  (needs _native loaded)
from . import synth  # noqa: E402  (needs _native loaded)
from . import texture  # noqa: E402  (needs _native loaded)

__all__ = ["SdfmError", "errors", "doctor", "set_threads", "affine_transform", "refuse_overwriting_inputs", "__version__"]

from . import dataset  # noqa: E402  (needs _native above)
__all__ += ["dataset"]


def _f32_rows(array: ArrayLike, name: str, cols: int) -> Float32Array:
    a = f32(array)
    if a.ndim != 2 or a.shape[1] != cols:
        raise errors.SdfmValueError(f"invalid {name} = shape {a.shape}: expected (N, {cols})")
    return a


def doctor() -> dict[str, Any]:
    """What libtorch this process runs on, the device ``auto`` picks, threads, and problems
    (each with the command that fixes it), as a dict: the add-on reads it from whatever sdfm is
    installed, before it knows that version matches, so it stays plain data
    (``_native.runtime_info()`` is the typed :class:`sdfm.reports.RuntimeInfo`)."""
    return _native.runtime_info().to_dict()


def set_threads(n: int) -> None:
    """Sets libtorch's CPU thread count for this process (``n`` ≥ 1), as torch.set_num_threads
    would, without importing torch."""
    _native.set_threads(int(n))


def affine_transform(points: ArrayLike, matrix: ArrayLike, device: str = "auto") -> Float32Array:
    """``points`` (N, 3) transformed by the 4×4 affine ``matrix`` (row-major), computed by
    libtorch in Rust; returns float32 (N, 3)."""
    return _native.affine_transform(_f32_rows(points, "points", 3), _f32_rows(matrix, "matrix", 4), device=device)


def refuse_overwriting_inputs(inputs: list[tuple[str, Any]], outputs: list[tuple[str, Any]]) -> None:
    """Raises :class:`errors.SdfmValueError` naming both when an output path is one of the inputs
    (the same file by any path, hard links included) or lies inside an input folder — the check
    every sdfm writer makes before any work. Pairs are (what, path); a path of None or "" is
    skipped (an optional input not given)."""
    def given(pairs):
        return [(str(what), str(path)) for what, path in pairs if path]

    _native.refuse_overwriting_inputs(given(inputs), given(outputs))
