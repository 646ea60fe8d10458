//! numpy ↔ Rust: shapes checked here so core functions see plain slices (no per-vertex loops).

use numpy::{Element, PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

/// The values of a C-contiguous array as a slice; `name` is used in the error.
pub fn contiguous<'a, T: Element>(py: Python<'_>, array: &'a PyReadonlyArrayDyn<'_, T>, name: &str) -> PyResult<&'a [T]> {
    array
        .as_slice()
        .map_err(|_| super::bridge::invalid(py, sdfm::Error::invalid(name, "non-contiguous array", "expected C-contiguous")))
}

/// A C-contiguous array of shape (rows, `cols`) (float32 points, int32 triangles) as a slice;
/// `name` is used in errors.
pub fn rows<'a, T: Element>(py: Python<'_>, array: &'a PyReadonlyArrayDyn<'_, T>, name: &str, cols: usize) -> PyResult<&'a [T]> {
    let shape = array.shape();
    if shape.len() != 2 || shape[1] != cols {
        return Err(super::bridge::invalid(py, sdfm::Error::invalid(name, format!("shape {shape:?}"), format!("expected (N, {cols})"))));
    }
    contiguous(py, array, name)
}

/// `values` as a numpy array of `shape`.
pub fn array<'py, T: Element>(py: Python<'py>, values: Vec<T>, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, values).reshape(shape)?.into_any())
}

/// `values` as a float32 array of shape (len / cols, cols).
pub fn to_rows<'py>(py: Python<'py>, values: Vec<f32>, cols: usize) -> PyResult<Bound<'py, PyAny>> {
    let n = values.len() / cols;
    array(py, values, &[n, cols])
}
