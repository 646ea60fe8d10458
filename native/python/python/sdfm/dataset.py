"""Dataset files: build one from folders of registered meshes (generic layout, FaceWarehouse) or
from the ICT-FaceKit model, inspect it, export it back to folders, and read OBJ/PLY meshes as
numpy arrays. The layouts are described in docs/dataset-import.md."""

import json
import os

from . import _native

__all__ = ["build", "import_ict", "info", "export", "read_obj", "read_mesh"]


def build(in_dir, out_file, manifest=None, preset="generic", seed=0, unit=None, stabilize="rigid",
          bounded=False, validation=None, test=None, paper_split=False, store_textures=True):
    """Imports the folder ``in_dir`` into the dataset file ``out_file``; returns the build report
    (samples, subjects, splits, per-shape stabilisation residuals, linear-fit residuals) as a dict.

    ``preset`` is ``"generic"`` or ``"facewarehouse"`` (``paper_split``: last 10 subjects test);
    ``stabilize`` is ``"off"``, ``"rigid"`` or ``"similarity"``; ``bounded`` keeps fitted
    blendweights of dynamic frames in [0, 1]."""
    return json.loads(_native.dataset_build(
        os.fspath(in_dir), os.fspath(out_file), None if manifest is None else os.fspath(manifest), preset, seed,
        unit, stabilize, bounded, validation, test, paper_split, store_textures))


def import_ict(model_dir, out_file, subjects, crop="full", expressions=None, seed=0, validation=None, test=None):
    """Samples ``subjects`` identities (Gaussian coefficients from ``seed``) from an ICT-FaceKit
    ``FaceXModel`` folder, each with its expression shapes; ``crop`` is ``"full"``, ``"face"`` or
    ``"face+head"``; ``expressions`` a subset in order. Returns the build report as a dict."""
    return json.loads(_native.dataset_import_ict(
        os.fspath(model_dir), os.fspath(out_file), subjects, crop,
        None if expressions is None else list(expressions), seed, validation, test))


def info(path):
    """Counts, expressions, splits, unit and size of a dataset file, as a dict."""
    return json.loads(_native.dataset_info_json(os.fspath(path)))


def export(path, out_dir):
    """Writes a dataset file out as folders in the generic layout; returns counts as a dict."""
    return json.loads(_native.dataset_export(os.fspath(path), os.fspath(out_dir)))


def read_mesh(path):
    """An OBJ or PLY mesh as numpy arrays: ``vertices`` float32 (V, 3), ``triangles`` int32 (F, 3)
    (polygons fan-triangulated), ``uvs`` float32 (U, 2), ``triangle_uvs`` int32 (F, 3) (empty
    without UVs), ``colors`` float32 (V, 3) linear RGB or ``None``."""
    vertices, triangles, uvs, triangle_uvs, colors = _native.read_mesh(os.fspath(path))
    return {"vertices": vertices, "triangles": triangles, "uvs": uvs, "triangle_uvs": triangle_uvs, "colors": colors}


read_obj = read_mesh
