//! sdfm — Semantic Deep Face Models (Chandran, Bradley, Gross, Beeler, 3DV 2020).
//!
//! The modules follow the data flow: `io` (files) → `synth` / `dataset` (registered faces) →
//! `model` (the two VAEs and the joint decoder) → `train` → `apps` and `eval`.
//! Everything long-running reports through [`progress::Progress`]; every fallible call returns
//! [`Result`] whose [`Error`] names the file, field and value.

pub mod apps;
pub mod bench;
pub mod dataset;
pub mod device;
pub mod error;
pub mod eval;
pub mod io;
pub mod mesh;
pub mod model;
pub mod progress;
pub mod runtime;
pub mod synth;
pub mod tensor_ops;
pub mod texture;
pub mod train;

pub use error::{Error, Result};

/// The crate's version, shared by the CLI, the Python module and file metadata.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
