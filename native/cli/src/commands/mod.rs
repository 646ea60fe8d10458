pub mod albedo;
pub mod doctor;
