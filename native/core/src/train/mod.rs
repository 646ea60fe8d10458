//! Training loops: one file per network family.

pub mod albedo;
