pub mod doctor;
pub mod eval;
