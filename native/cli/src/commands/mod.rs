pub mod doctor;
pub mod apps;
