pub mod doctor;
pub mod apps;
pub mod synth;
