//! Bindings of `sdfm::bench`: this machine's read bandwidth, measured in the caller's process so
//! a benchmark can set its floors from the same run.

use pyo3::prelude::*;

/// Best-of-`runs` read bandwidth in bytes per second over a `megabytes` buffer.
#[pyfunction]
#[pyo3(signature = (*, megabytes = 256, runs = 3))]
fn read_bandwidth(py: Python<'_>, megabytes: usize, runs: usize) -> PyResult<f64> {
    super::bridge::guarded(py, || {
        if megabytes == 0 {
            return Err(sdfm::Error::invalid("megabytes", megabytes, "must be at least 1"));
        }
        Ok(sdfm::bench::bandwidth::read_bandwidth(megabytes, runs))
    })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(read_bandwidth, m)?)?;
    Ok(())
}
