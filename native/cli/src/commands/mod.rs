pub mod doctor;
pub mod dataset;
