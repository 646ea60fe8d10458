//! numpy ↔ Rust: shapes checked here so core functions see plain slices (no per-vertex loops).

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

/// A C-contiguous float32 array of shape (rows, `cols`) as a slice; `name` is used in errors.
pub fn rows<'a>(py: Python<'_>, array: &'a PyReadonlyArrayDyn<'_, f32>, name: &str, cols: usize) -> PyResult<&'a [f32]> {
    let shape = array.shape();
    if shape.len() != 2 || shape[1] != cols {
        return Err(super::bridge::invalid(py, sdfm::Error::invalid(name, format!("shape {shape:?}"), format!("expected (N, {cols})"))));
    }
    array
        .as_slice()
        .map_err(|_| super::bridge::invalid(py, sdfm::Error::invalid(name, "non-contiguous array", "expected C-contiguous")))
}

/// `values` as a float32 array of shape (len / cols, cols).
pub fn to_rows<'py>(py: Python<'py>, values: Vec<f32>, cols: usize) -> PyResult<Bound<'py, PyAny>> {
    let n = values.len() / cols;
    Ok(PyArray1::from_vec(py, values).reshape([n, cols])?.into_any())
}
