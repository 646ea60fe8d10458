//! sdfm — Semantic Deep Face Models (Chandran, Bradley, Gross, Beeler, 3DV 2020).
//!
//! Everything long-running reports through [`progress::Progress`]; every fallible call returns
//! [`Result`] whose [`Error`] names the file, field and value.
//!
//! # Layers
//! The modules follow the data flow, lowest first. A module imports only from lower layers
//! (and the crate root's `VERSION`, `Error`, `Result`); modules on one line are peers that do
//! not import each other. Test code keeps the same order (exceptions, each with its reason, are
//! listed in `tests/layers.rs`). No two files import each other, directly or round a circle
//! (a file's own tests, which use what they test, aside). `tests/layers.rs` reads this list and
//! fails on any `use crate::…`, `super::…` or `crate::x::` path against it.
//!
//! 1. `error`, `random`, `runtime` — the error type; seeded SplitMix64; finding and loading libtorch
//! 2. `device`, `progress`, `tensor_ops`, `mesh`, `settings` — devices, progress and cancelling, tensor ↔ host, mesh geometry; how every configuration loads, overrides, validates and documents its keys
//! 3. `doctor` — what libtorch, CUDA and device this process has (`sdfm doctor`)
//! 4. `io` — file formats (OBJ, PLY, images, tensor files, weights), mesh sequences, atomic writes
//! 5. `dataset` — the dataset file; importers (`source` is their interface), `build`, `presets`
//! 6. `synth` — the built-in synthetic database, written as a dataset
//! 7. `model` — the two VAEs, the joint decoder, the model file
//! 8. `texture` — albedo super-resolution, UV rasterisation, albedo/texture pairs
//! 9. `train` — training the geometry model and the albedo networks; checkpoints
//! 10. `apps`, `bench` — what users run on a trained model (fit, retarget, edit, capture, ARKit); benchmarks
//! 11. `eval`, `config_reference` — reports comparing models with the baselines; the quality bar; docs/config.md rendered from every configuration type

pub mod apps;
pub mod bench;
pub mod config_reference;
pub mod dataset;
pub mod device;
pub mod doctor;
pub mod error;
pub mod eval;
pub mod io;
pub mod mesh;
pub mod model;
pub mod progress;
pub mod random;
pub mod runtime;
pub mod settings;
pub mod synth;
pub mod tensor_ops;
pub mod texture;
pub mod train;

pub use error::{Error, Result};

/// The crate's version, shared by the CLI, the Python module and file metadata.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
