//! Training: the geometry VAEs and joint decoder end to end (`geometry`), Adam with exportable
//! state (`optimizer`), exact-resume checkpoints and the epoch history they keep (`checkpoint`),
//! the linear start of the shortcuts (`linear_start`); the albedo super-resolution (`albedo`)
//! and its linear-filter start (`linear_fit`). The quality bar the model must pass is
//! `eval::quality_bar`.

pub mod checkpoint;
pub mod geometry;
pub mod linear_start;
pub mod optimizer;

pub use checkpoint::EpochStats;
pub use geometry::{train, TrainOptions, TrainReport};

pub mod albedo;
pub mod linear_fit;
