//! Files: atomic writes here; mesh and image formats in their own files.

pub mod atomic;

pub mod image;
pub mod tensor_file;
pub mod weights;

pub mod obj;
pub mod ply;
pub mod vertex_color;

pub use atomic::{write_atomic, write_atomic_bytes};
