pub mod doctor;
pub mod synth;
