pub mod doctor;
pub mod model;
pub mod train;
