pub mod albedo;
pub mod doctor;
pub mod eval;
pub mod dataset;
pub mod model;
pub mod train;
