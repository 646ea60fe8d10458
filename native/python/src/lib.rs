//! `sdfm._native`: pyo3 bindings of the core. Each file mirrors one core module; every entry point
//! runs through [`bridge::guarded`], which releases the GIL, turns `sdfm::Error` into the
//! `sdfm.errors` classes and catches panics, so nothing in Rust can take Blender down.

mod apps;
mod arrays;
mod bench;
mod bridge;
mod model;
mod progress;
mod reports;
mod dataset;
mod runtime;
mod synth;
mod tensor_ops;
mod texture;

use pyo3::prelude::*;

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", sdfm::VERSION)?;
    runtime::register(m)?;
    tensor_ops::register(m)?;
    model::register(m)?;
    dataset::register(m)?;
    synth::register(m)?;
    apps::register(m)?;
    texture::register(m)?;
    bench::register(m)?;
    reports::register(m)?;
    Ok(())
}
