//! Files: atomic writes here; mesh and image formats in their own files.

pub mod atomic;

pub mod image;
#[cfg(test)]
mod image_fuzz_tests;
pub mod tensor_file;
pub mod weights;

pub mod obj;
pub mod ply;
pub mod prefetch;

pub use atomic::{write_atomic, write_atomic_bytes};
