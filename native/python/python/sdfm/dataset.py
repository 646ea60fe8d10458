"""Dataset files: build one from folders of registered meshes (generic layout, FaceWarehouse) or
from the ICT-FaceKit model, inspect it, export it back to folders, and read OBJ/PLY meshes as
numpy arrays. The layouts are described in docs/dataset-import.md."""

import os

from . import _native
from ._types import Float32Array, Int32Array, PathLike, Progress
from .reports import BuildReport, DatasetInfo, ExportReport

__all__ = ["build", "import_ict", "info", "export", "read_obj", "read_mesh"]


def build(in_dir: PathLike, out_file: PathLike, manifest: PathLike | None = None, preset: str = "generic",
          seed: int = 0, unit: str | None = None, stabilize: str = "rigid", bounded: bool = False,
          validation: int | None = None, test: int | None = None, paper_split: bool = False,
          store_textures: bool = True, progress: Progress | None = None, follow_links: bool = False) -> BuildReport:
    """Imports the folder ``in_dir`` into the dataset file ``out_file``; returns the build report
    (samples, subjects, splits, per-shape stabilisation residuals, linear-fit residuals).

    ``preset`` is ``"generic"`` or ``"facewarehouse"`` (``paper_split``: last 10 subjects test);
    ``stabilize`` is ``"off"``, ``"rigid"`` or ``"similarity"``; ``bounded`` keeps fitted
    blendweights of dynamic frames in [0, 1]; ``progress(stage, done, total, message)`` is called
    as work advances (returning True cancels). A mesh or texture that a symbolic link inside
    ``in_dir`` points at outside it is refused unless ``follow_links``."""
    return _native.dataset_build(
        os.fspath(in_dir), os.fspath(out_file), manifest=None if manifest is None else os.fspath(manifest),
        preset=preset, seed=seed, unit=unit, stabilize=stabilize, bounded=bounded, validation=validation,
        test=test, paper_split=paper_split, store_textures=store_textures, follow_links=follow_links,
        progress=progress)


def import_ict(model_dir: PathLike, out_file: PathLike, subjects: int, crop: str = "full",
               expressions: list[str] | None = None, seed: int = 0, validation: int | None = None,
               test: int | None = None, progress: Progress | None = None) -> BuildReport:
    """Samples ``subjects`` identities (Gaussian coefficients from ``seed``) from an ICT-FaceKit
    ``FaceXModel`` folder, each with its expression shapes; ``crop`` is ``"full"``, ``"face"`` or
    ``"face+head"``; ``expressions`` a subset in order. Returns the build report."""
    return _native.dataset_import_ict(
        os.fspath(model_dir), os.fspath(out_file), subjects=subjects, crop=crop,
        expressions=None if expressions is None else list(expressions), seed=seed, validation=validation,
        test=test, progress=progress)


def info(path: PathLike) -> DatasetInfo:
    """Counts, expressions, splits, unit and size of a dataset file."""
    return _native.dataset_info(os.fspath(path))


def export(path: PathLike, out_dir: PathLike, progress: Progress | None = None) -> ExportReport:
    """Writes a dataset file out as folders in the generic layout; returns the counts written."""
    return _native.dataset_export(os.fspath(path), os.fspath(out_dir), progress=progress)


def read_mesh(path: PathLike) -> dict[str, Float32Array | Int32Array | None]:
    """An OBJ or PLY mesh as numpy arrays: ``vertices`` float32 (V, 3), ``triangles`` int32 (F, 3)
    (polygons fan-triangulated), ``uvs`` float32 (U, 2), ``triangle_uvs`` int32 (F, 3) (empty
    without UVs), ``colors`` float32 (V, 3) linear RGB or ``None``."""
    vertices, triangles, uvs, triangle_uvs, colors = _native.read_mesh(os.fspath(path))
    return {"vertices": vertices, "triangles": triangles, "uvs": uvs, "triangle_uvs": triangle_uvs, "colors": colors}


read_obj = read_mesh
