//! Registered face data: the dataset file format; importers, stabilisation and blendweight
//! fitting live beside it (one file each).

pub mod format;

pub use format::{Camera, Dataset, DatasetHeader, DatasetMeta, DatasetWriter, Sample, Split, Splits, Unit};
