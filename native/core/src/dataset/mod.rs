//! Registered face data: the dataset file format (`format`); importers (`generic`,
//! `facewarehouse`, `ict`) implement the interface in `source`, `build` turns any of them into a
//! dataset file, and `presets` picks the importer for a folder; stabilisation and blendweight
//! fitting live beside them (one file each).

pub mod albedo_texture;
pub mod blendweight_fit;
pub mod build;
pub mod export;
pub mod facewarehouse;
pub mod format;
pub mod generic;
pub mod ict;
pub mod presets;
pub mod source;
pub mod stabilize;
pub mod summary;
#[cfg(test)]
pub(crate) mod testing;
#[cfg(test)]
mod manifest_fuzz_tests;

pub use format::{Camera, Dataset, DatasetHeader, DatasetMeta, DatasetWriter, Sample, Split, Splits, Unit};
