"""Type aliases of the public API's annotations (the package ships py.typed)."""

import os
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

PathLike = str | os.PathLike[str]
ArrayLike = npt.ArrayLike
Float32Array = npt.NDArray[np.float32]
Int32Array = npt.NDArray[np.int32]
# progress(stage, done, total, message) -> True cancels (sdfm.errors.SdfmCancelled)
Progress = Callable[[str, int, int, str | None], bool | None]


def f32(a: ArrayLike) -> Float32Array:
    """The one float32 conversion of arrays entering sdfm: C-contiguous float32, no copy when the
    array already is (the slider path's blendweights are made float32 by the add-on)."""
    return np.ascontiguousarray(a, dtype=np.float32)
