pub mod doctor;
pub mod apps;
pub mod synth;
pub mod eval;
pub mod dataset;
pub mod model;
pub mod train;
pub mod decode;
