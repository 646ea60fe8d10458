//! Training: the geometry VAEs and joint decoder end to end (`geometry`), Adam with exportable
//! state (`optimizer`), exact-resume checkpoints (`checkpoint`), the linear start of the shortcuts (`linear_start`), and the linear baseline the
//! model must beat (`baseline`).

pub mod baseline;
pub mod checkpoint;
pub mod geometry;
pub mod linear_start;
pub mod optimizer;

pub use geometry::{train, EpochStats, TrainOptions, TrainReport};

#[cfg(test)]
pub(crate) mod test_data;

pub mod albedo;
pub mod linear_fit;
