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

/// The largest coordinate a mesh file may hold in any unit: 10⁶ (a kilometre in mm, 1 000 km in
/// m); a face is centimetres to decimetres across. Finite values beyond it (1e30, 3e38) are a
/// corrupt or hostile file, and overflow to inf in the first squared distance.
pub const COORDINATE_BOUND: f32 = 1e6;
/// The largest UV coordinate: UDIM tiles reach u < 10, v < 100.
pub const UV_BOUND: f32 = 1e4;

/// Why a vertex colour as a file stores it (0–1, before the sRGB decode clamps it) is refused,
/// if it is: outside [0, 1] (a file of 0–255 colours says so).
pub fn check_colour(c: &[f32]) -> std::result::Result<(), String> {
    match c.iter().find(|v| !(0.0..=1.0).contains(*v)) {
        None => Ok(()),
        Some(v) => Err(format!("vertex colour {v} is outside [0, 1]{}", if *v > 1.0 { " (0–255 colours? OBJ and float PLY colours are 0–1)" } else { "" })),
    }
}

/// Refuses values no real mesh holds, naming the file, the field, the element and the value:
/// a coordinate beyond ±[`COORDINATE_BOUND`], a UV beyond ±[`UV_BOUND`] (colours:
/// [`check_colour`], per line while parsing).
pub fn check_plausible(path: &std::path::Path, mesh: &crate::mesh::Mesh) -> crate::Result<()> {
    use crate::Error;
    let beyond = |values: &[f32], bound: f32| values.iter().position(|v| v.abs() > bound);
    if let Some(k) = beyond(bytemuck::cast_slice(&mesh.positions), COORDINATE_BOUND) {
        let v = mesh.positions[k / 3][k % 3];
        return Err(Error::format(path, Some(format!("vertex {}", k / 3 + 1)), format!("coordinate {v:e} is beyond ±{COORDINATE_BOUND:e}, the bound for any unit (mm, cm, m)")));
    }
    if let Some(k) = beyond(bytemuck::cast_slice(&mesh.uvs), UV_BOUND) {
        let v = mesh.uvs[k / 2][k % 2];
        return Err(Error::format(path, Some(format!("texture coordinate {}", k / 2 + 1)), format!("{v:e} is beyond ±{UV_BOUND:e}")));
    }
    Ok(())
}

/// The longest line a text format sdfm reads may hold (1 MiB): an OBJ face line of 100 000
/// corners is about 1.5 MB shorter than that per 1 000 lines it replaces; real files stay far below.
pub const MAX_LINE_BYTES: usize = 1 << 20;

/// A text file's bytes, read in chunks and refused at the first line longer than `max_line`
/// before the rest is read: a 2 GB file that is one line (a sparse file of zeros) fails after
/// `max_line` bytes in constant memory, where reading it whole took 2.2 GB resident.
pub fn read_text_bounded(path: &std::path::Path, max_line: usize) -> crate::Result<Vec<u8>> {
    use std::io::Read;
    let io = |e| crate::Error::io(path, e);
    let len = regular_file_len(path)?;
    let mut file = std::fs::File::open(path).map_err(io)?;
    // Reserved, not touched: a sparse file's size costs address space, not memory.
    let mut bytes = Vec::with_capacity(usize::try_from(len).unwrap_or(0));
    let (mut line, mut line_start) = (1usize, 0usize);
    let mut chunk = vec![0u8; (1 << 20).min(max_line.max(1))];
    loop {
        let n = file.read(&mut chunk).map_err(io)?;
        if n == 0 {
            return Ok(bytes);
        }
        let base = bytes.len();
        bytes.extend_from_slice(&chunk[..n]);
        let too_long = |line: usize| crate::Error::format(path, Some(format!("line {line}")), format!("longer than {max_line} bytes (a {len}-byte file): not a text file of this format"));
        for at in memchr::memchr_iter(b'\n', &chunk[..n]) {
            if base + at - line_start > max_line {
                return Err(too_long(line));
            }
            line += 1;
            line_start = base + at + 1;
        }
        if bytes.len() - line_start > max_line {
            return Err(too_long(line));
        }
    }
}

/// A line-based text file (CSV, landmark and name-map files) as UTF-8, through
/// [`read_text_bounded`] at [`MAX_LINE_BYTES`]: a 2 GB file that is one line is refused at its
/// first line in constant memory.
pub fn read_text_lines(path: &std::path::Path) -> crate::Result<String> {
    utf8_text(path, read_text_bounded(path, MAX_LINE_BYTES)?)
}

/// The largest JSON document of one entry per frame sdfm reads (a performance or a landmark
/// track, 1 GiB: hours at 60 fps): such a file may be one line, so it is bounded as a whole.
pub const MAX_TRACK_DOCUMENT_BYTES: u64 = 1 << 30;
/// The largest small JSON or TOML document (a camera, a settings file): 1 MiB.
pub const MAX_SMALL_DOCUMENT_BYTES: u64 = 1 << 20;

/// A whole-document text file (JSON, TOML: one line may hold all of it) as UTF-8, refused by
/// its size before anything is read when it is longer than `max_bytes`.
pub fn read_text_document(path: &std::path::Path, max_bytes: u64) -> crate::Result<String> {
    use std::io::Read;
    let io = |e| crate::Error::io(path, e);
    let too_long = |len: u64| crate::Error::format(path, None, format!("{len} bytes: sdfm reads at most {max_bytes} bytes from a file of this kind"));
    let len = regular_file_len(path)?;
    if len > max_bytes {
        return Err(too_long(len));
    }
    let mut bytes = Vec::with_capacity(len as usize);
    // Bounded again while reading: the file may grow after its size was taken.
    std::fs::File::open(path).map_err(io)?.take(max_bytes + 1).read_to_end(&mut bytes).map_err(io)?;
    if bytes.len() as u64 > max_bytes {
        return Err(too_long(bytes.len() as u64));
    }
    utf8_text(path, bytes)
}

/// `bytes` as a String, or an error naming the line of the first byte that is not UTF-8.
fn utf8_text(path: &std::path::Path, bytes: Vec<u8>) -> crate::Result<String> {
    String::from_utf8(bytes).map_err(|e| {
        let valid = &e.as_bytes()[..e.utf8_error().valid_up_to()];
        let line = memchr::memchr_iter(b'\n', valid).count() + 1;
        crate::Error::format(path, Some(format!("line {line}")), "not UTF-8 text")
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_huge_line_is_refused_at_once_and_ordinary_text_reads_whole() {
        let dir = tempfile::tempdir().unwrap();
        let text = dir.path().join("ok.obj");
        let body: String = (0..50_000).map(|i| format!("v {i} 0 0\n")).collect();
        std::fs::write(&text, &body).unwrap();
        assert_eq!(super::read_text_bounded(&text, 64).unwrap(), body.as_bytes());
        // 2 GB of zeros without a newline (sparse: no disk used), after one good line.
        let sparse = dir.path().join("sparse.obj");
        let f = std::fs::File::create(&sparse).unwrap();
        std::io::Write::write_all(&mut &f, b"v 0 0 0\n").unwrap();
        f.set_len(2 << 30).unwrap();
        let e = super::read_text_bounded(&sparse, super::MAX_LINE_BYTES).unwrap_err().to_string();
        assert!(e.contains("sparse.obj") && e.contains("line 2") && e.contains("longer than 1048576 bytes"), "{e}");
        let e = super::read_text_bounded(&text, 5).unwrap_err().to_string();
        assert!(e.contains("line 1"), "{e}");
    }

    #[test]
    fn text_readers_bound_lines_and_documents_and_name_bad_utf8() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("t.csv");
        std::fs::write(&csv, "frame,a\n0,1\n").unwrap();
        assert_eq!(super::read_text_lines(&csv).unwrap(), "frame,a\n0,1\n");
        std::fs::write(&csv, b"frame,a\n0,1\n1,\xff\n").unwrap();
        let e = super::read_text_lines(&csv).unwrap_err().to_string();
        assert!(e.contains("t.csv") && e.contains("line 3") && e.contains("not UTF-8"), "{e}");
        let json = dir.path().join("t.json");
        std::fs::write(&json, "{\"a\": 1}").unwrap();
        assert_eq!(super::read_text_document(&json, 8).unwrap(), "{\"a\": 1}");
        let e = super::read_text_document(&json, 7).unwrap_err().to_string();
        assert!(e.contains("t.json") && e.contains("8 bytes: sdfm reads at most 7 bytes"), "{e}");
        // A 2 GB sparse document is refused by its size, before a byte is read.
        std::fs::File::create(&json).unwrap().set_len(2 << 30).unwrap();
        let e = super::read_text_document(&json, super::MAX_SMALL_DOCUMENT_BYTES).unwrap_err().to_string();
        assert!(e.contains("2147483648 bytes"), "{e}");
    }

    /// Issue 37's finite but absurd values, each refused naming the file, the element and the value.
    #[test]
    fn absurd_coordinates_colours_and_uvs_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let tri = "f 1 2 3\n";
        for (text, says) in [
            (format!("v 0 0 0\nv 1e30 0 0\nv 0 1 0\n{tri}"), "vertex 2"),
            (format!("v 0 0 0\nv 1 0 0\nv 0 3e38 0\n{tri}"), "3e38"),
            (format!("v 0 0 0 0.5 0.5 0.5\nv 1 0 0 1e30 0 0\nv 0 1 0 0 0 0\n{tri}"), "outside [0, 1]"),
            (format!("v 0 0 0 0 0 0\nv 1 0 0 255 128 0\nv 0 1 0 0 0 0\n{tri}"), "0–255 colours"),
            (format!("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1e30 0\nvt 0 1\nf 1/1 2/2 3/3\n"), "texture coordinate 2"),
        ] {
            let path = dir.path().join("absurd.obj");
            std::fs::write(&path, &text).unwrap();
            let e = crate::io::obj::read_obj(&path).unwrap_err().to_string();
            assert!(e.contains("absurd.obj") && e.contains(says), "{text}: {e}");
        }
        let ply = dir.path().join("absurd.ply");
        std::fs::write(&ply, "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1e31 0\n3 0 1 2\n").unwrap();
        let e = crate::io::ply::read_ply(&ply).unwrap_err().to_string();
        assert!(e.contains("absurd.ply") && e.contains("vertex 3") && e.contains("1e31"), "{e}");
        // A metre-scale head, UDIM UVs and full-range colours read.
        let ok = dir.path().join("ok.obj");
        std::fs::write(&ok, "v 0 0 0 1 1 1\nv 0.2 0 0 0 0 0\nv 0 0.3 0 0.5 0.5 0.5\nvt 9.5 0.5\nvt 1001.9 0\nvt 0 1\nf 1/1 2/2 3/3\n").unwrap();
        crate::io::obj::read_obj(&ok).unwrap();
    }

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
