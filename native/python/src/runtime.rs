use pyo3::prelude::*;

/// The facts of `sdfm doctor` as a JSON string (the Python side turns it into a dict).
#[pyfunction]
fn runtime_info_json(py: Python<'_>) -> PyResult<String> {
    super::bridge::guarded(py, || Ok(serde_json::to_string(&sdfm::doctor::info()).expect("serialises")))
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
    m.add_function(wrap_pyfunction!(runtime_info_json, m)?)?;
    m.add_function(wrap_pyfunction!(set_threads, m)?)?;
    m.add_function(wrap_pyfunction!(_debug_panic, m)?)?;
    Ok(())
}
