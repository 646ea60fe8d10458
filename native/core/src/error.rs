//! The crate's one error type. Areas with richer failures convert into it, so the CLI prints it
//! and the Python bridge maps each variant to one exception class (`sdfm.errors`).

use std::path::{Path, PathBuf};

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The operating system refused a read or write.
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },

    /// A file's content is malformed; `location` is e.g. "line 12" or "tensor 'faces'".
    #[error("{}{}: {message}", path.display(), location.as_deref().map(|l| format!(" ({l})")).unwrap_or_default())]
    Format { path: PathBuf, location: Option<String>, message: String },

    /// An argument or a field has a value sdfm cannot use.
    #[error("invalid {field} = {value}: {message}")]
    Invalid { field: String, value: String, message: String },

    /// A libtorch call failed.
    #[error("torch: {0}")]
    Torch(#[from] tch::TchError),

    /// The user (or a progress callback) asked to stop.
    #[error("cancelled")]
    Cancelled,
}

impl Error {
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io { path: path.as_ref().to_path_buf(), source }
    }

    pub fn format(path: impl AsRef<Path>, location: Option<String>, message: impl Into<String>) -> Self {
        Error::Format { path: path.as_ref().to_path_buf(), location, message: message.into() }
    }

    pub fn invalid(field: impl Into<String>, value: impl std::fmt::Display, message: impl Into<String>) -> Self {
        Error::Invalid { field: field.into(), value: value.to_string(), message: message.into() }
    }
}
