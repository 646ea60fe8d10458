use super::reports::{Field, RuntimeInfo};
use pyo3::prelude::*;

/// The facts of `sdfm doctor`.
#[pyfunction]
fn runtime_info(py: Python<'_>) -> PyResult<RuntimeInfo> {
    super::bridge::guarded(py, || Ok(sdfm::doctor::info().field()))
}

/// Sets libtorch's intra-op thread pool size (process-wide); the add-on's Threads preference,
/// without `import torch` (which the CPU runtime cannot do).
#[pyfunction]
fn set_threads(py: Python<'_>, n: i32) -> PyResult<()> {
    super::bridge::guarded(py, || {
        if n < 1 {
            return Err(sdfm::Error::invalid("threads", n, "expected at least 1"));
        }
        tch::set_num_threads(n);
        Ok(())
    })
}

/// Panics inside Rust on purpose: tests use it to show a panic never crosses into Python.
#[pyfunction]
fn _debug_panic(py: Python<'_>) -> PyResult<()> {
    super::bridge::guarded(py, || -> sdfm::Result<()> { panic!("deliberate panic for testing") })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(runtime_info, m)?)?;
    m.add_function(wrap_pyfunction!(set_threads, m)?)?;
    m.add_function(wrap_pyfunction!(_debug_panic, m)?)?;
    Ok(())
}
