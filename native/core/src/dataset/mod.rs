//! Registered face data: the dataset file format; importers, stabilisation and blendweight
//! fitting live beside it (one file each).

pub mod albedo_texture;
pub mod blendweight_fit;
pub mod build;
pub mod export;
pub mod facewarehouse;
pub mod format;
pub mod generic;
pub mod ict;
pub mod stabilize;
pub mod summary;
#[cfg(test)]
pub(crate) mod testing;
#[cfg(test)]
mod manifest_fuzz_tests;

pub use format::{Camera, Dataset, DatasetHeader, DatasetMeta, DatasetWriter, Sample, Split, Splits, Unit};
