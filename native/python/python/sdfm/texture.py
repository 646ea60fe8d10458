"""Albedo textures (§3.4): per-vertex linear albedo rasterised into the UV layout, super-resolved
with a trained file, written as PNG (sRGB 8-bit) or EXR (linear).

Images are float32 (H, W, 3) linear RGB in [0, 1], top row first (UV (0, 0) is the bottom-left
corner; the flip happens once, in Rust). Index arrays are int32 (F, 3).
"""

import json
from typing import Any

import numpy as np

from . import errors
from ._types import ArrayLike, Float32Array, PathLike
from ._loader import load_native
from .reports import StepLosses

_native = load_native()

__all__ = ["rasterize_albedo", "SuperResolver", "train_albedo", "write_image", "read_image"]


def _rows(array, name, cols, dtype):
    a = np.ascontiguousarray(array, dtype=dtype)
    if a.ndim != 2 or a.shape[1] != cols:
        raise errors.SdfmValueError(f"invalid {name} = shape {a.shape}: expected (N, {cols})")
    return a


def _layout(uvs, triangle_uvs, triangles):
    return (
        _rows(uvs, "uvs", 2, np.float32),
        _rows(triangle_uvs, "triangle_uvs", 3, np.int32),
        _rows(triangles, "triangles", 3, np.int32),
    )


def _image(image, name):
    a = np.ascontiguousarray(image, dtype=np.float32)
    if a.ndim != 3 or a.shape[2] != 3:
        raise errors.SdfmValueError(f"invalid {name} = shape {a.shape}: expected (H, W, 3)")
    return a


def rasterize_albedo(albedo: ArrayLike, uvs: ArrayLike, triangle_uvs: ArrayLike, triangles: ArrayLike, size: int,
                     gutter: int | None = None) -> tuple[Float32Array, np.ndarray]:
    """Per-vertex linear ``albedo`` (V, 3) as a ``size``² UV texture (barycentric within each
    triangle). ``gutter``: texels of dilation around UV islands (None: fill the whole image).
    Returns ``(image (size, size, 3) float32, coverage (size, size) bool)``; coverage is before
    dilation."""
    image, coverage = _native.rasterize_albedo(
        _rows(albedo, "albedo", 3, np.float32), *_layout(uvs, triangle_uvs, triangles), size=int(size),
        gutter=-1 if gutter is None else int(gutter)
    )
    return image, coverage.astype(bool)


class SuperResolver:
    """A trained super-resolution file (``sdfm train-albedo`` or :func:`train_albedo`)."""

    def __init__(self, path: PathLike, device: str = "auto") -> None:
        self._native = _native.SuperResolver(str(path), device=device)
        self.metadata = json.loads(self._native.metadata_json())

    def upscale(self, low: ArrayLike) -> Float32Array:
        """A' = A_up + G_Res(A_up) for a low-resolution linear texture (h, w, 3)."""
        return self._native.upscale(_image(low, "low"))

    def texture(self, albedo: ArrayLike, uvs: ArrayLike, triangle_uvs: ArrayLike, triangles: ArrayLike) -> Float32Array:
        """The super-resolved (T, T, 3) texture of per-vertex linear ``albedo`` (V, 3)."""
        return self._native.texture(_rows(albedo, "albedo", 3, np.float32), *_layout(uvs, triangle_uvs, triangles))


def train_albedo(albedos: ArrayLike, textures: ArrayLike, uvs: ArrayLike, triangle_uvs: ArrayLike, triangles: ArrayLike,
                 out: PathLike, config: dict[str, Any] | None = None, vgg: PathLike | None = None,
                 device: str = "auto") -> list[StepLosses]:
    """Trains the super-resolution network on in-memory pairs (albedos (N, V, 3), linear
    textures (N, T, T, 3)) and writes it to ``out``; ``config`` is a dict of training settings
    (docs/config.md, albedo super-resolution training). Returns the per-step losses."""
    a = np.ascontiguousarray(albedos, dtype=np.float32)
    t = np.ascontiguousarray(textures, dtype=np.float32)
    return _native.train_albedo(
        a, t, *_layout(uvs, triangle_uvs, triangles), out=str(out), config_json=json.dumps(config or {}),
        vgg=None if vgg is None else str(vgg), device=device
    )


def write_image(path: PathLike, image: ArrayLike, exr_precision: str = "half") -> None:
    """Writes a linear (H, W, 3) image: ``.png`` sRGB 8-bit, ``.exr`` linear half or float."""
    _native.write_image(str(path), _image(image, "image"), exr_precision=exr_precision)


def read_image(path: PathLike) -> Float32Array:
    """Reads a ``.png`` (sRGB, decoded to linear) or ``.exr`` (linear) as float32 (H, W, 3).

    A colour texture reader: an EXR sample that is NaN, ±inf or beyond ±1e4 is an error (depth
    or position passes are not colour; read them with an EXR library)."""
    return _native.read_image(str(path))
