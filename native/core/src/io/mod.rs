//! Files: atomic writes here; mesh and image formats, mesh sequences, tensor files and weights
//! in their own files.

pub mod atomic;
pub mod overwrite;

pub mod image;
#[cfg(test)]
mod image_fuzz_tests;
pub mod tensor_file;
pub mod weights;

pub mod mesh_file;
pub mod mesh_sequence;
pub mod obj;
pub mod ply;
pub mod prefetch;

pub use atomic::{write_atomic, write_atomic_bytes};

/// The size of `path` after checking that it is a regular file (links followed): reading a
/// folder fails late and unclearly, and opening a FIFO blocks until a writer appears.
pub fn regular_file_len(path: &std::path::Path) -> crate::Result<u64> {
    use std::os::unix::fs::FileTypeExt;
    let meta = std::fs::metadata(path).map_err(|e| crate::Error::io(path, e))?;
    let t = meta.file_type();
    let kind = if t.is_file() {
        return Ok(meta.len());
    } else if t.is_dir() {
        "a folder"
    } else if t.is_fifo() {
        "a FIFO (named pipe)"
    } else if t.is_socket() {
        "a socket"
    } else {
        "a device"
    };
    Err(crate::Error::format(path, None, format!("is {kind}, not a regular file")))
}

#[cfg(test)]
mod tests {
    #[test]
    fn only_regular_files_pass_and_nothing_blocks() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("f.obj");
        std::fs::write(&file, b"v 0 0 0\n").unwrap();
        assert_eq!(super::regular_file_len(&file).unwrap(), 8);
        let fifo = dir.path().join("fifo.obj");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        std::os::unix::fs::symlink(dir.path().join("nothing"), dir.path().join("dangling.obj")).unwrap();
        std::os::unix::fs::symlink(dir.path().join("loop.obj"), dir.path().join("loop.obj")).unwrap();
        for (name, says) in [("fifo.obj", "FIFO"), ("dangling.obj", "No such file"), ("loop.obj", "symbolic links"), ("", "a folder")] {
            let e = super::regular_file_len(&dir.path().join(name)).unwrap_err().to_string();
            assert!(e.contains(&dir.path().join(name).display().to_string()) && e.contains(says), "{e}");
        }
    }
}
