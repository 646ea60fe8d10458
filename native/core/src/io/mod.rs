//! Files: atomic writes here; mesh and image formats in their own files.

pub mod atomic;

pub mod tensor_file;

pub use atomic::{write_atomic, write_atomic_bytes};
