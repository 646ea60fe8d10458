use pyo3::prelude::*;

/// The facts of `sdfm doctor` as a JSON string (the Python side turns it into a dict).
#[pyfunction]
fn runtime_info_json(py: Python<'_>) -> PyResult<String> {
    super::bridge::guarded(py, || Ok(serde_json::to_string(&sdfm::runtime::info()).expect("serialises")))
}

/// Panics inside Rust on purpose: tests use it to show a panic never crosses into Python.
#[pyfunction]
fn _debug_panic(py: Python<'_>) -> PyResult<()> {
    super::bridge::guarded(py, || -> sdfm::Result<()> { panic!("deliberate panic for testing") })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(runtime_info_json, m)?)?;
    m.add_function(wrap_pyfunction!(_debug_panic, m)?)?;
    Ok(())
}
