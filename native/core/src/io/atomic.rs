//! Every file sdfm writes goes to a temporary name in the destination folder, is flushed to disk,
//! and is renamed into place: a reader never sees half a file, a crash leaves the old one.

use crate::{Error, Result};
use std::io::{BufWriter, Write};
use std::path::Path;

/// Writes `path` atomically through `write`, which gets a buffered writer.
pub fn write_atomic(path: &Path, write: impl FnOnce(&mut dyn Write) -> Result<()>) -> Result<()> {
    let tmp = temp_file_for(path)?;
    {
        let mut w = BufWriter::new(tmp.as_file());
        write(&mut w)?;
        w.flush().map_err(|e| Error::io(path, e))?;
    }
    commit(tmp, path)
}

/// A temporary file beside `path` (same folder, so the rename is atomic); dropped unused, it is
/// deleted. For writers that need random access (e.g. streaming tensor files).
pub fn temp_file_for(path: &Path) -> Result<tempfile::NamedTempFile> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let prefix = temp_prefix(path.file_name().and_then(|n| n.to_str()).unwrap_or("sdfm"));
    remove_orphans(dir, &prefix);
    // The writer's process id in the name, so a later writer can tell a temporary whose process
    // was killed (SIGKILL runs no destructor: 138 MB left per killed build) from a live one.
    tempfile::Builder::new()
        .prefix(&format!("{prefix}{}.", std::process::id()))
        .suffix(".tmp")
        .tempfile_in(dir)
        // Named after the file asked for: "/proc: No such file or directory" misled.
        .map_err(|e| Error::io(path, std::io::Error::new(e.kind(), format!("cannot write a temporary file in {}: {e}", dir.display()))))
}

/// Longest final name kept whole in a temporary's name: `.<name>.<pid>.<6 random>.tmp` adds at
/// most 29 bytes, and a file system's names stop at 255.
const NAME_KEPT: usize = 255 - 29;

/// `.<name>.` for a name that fits, else its first bytes and a hash of the whole name (a legal
/// output name of 245 bytes failed: its temporary's name passed the 255-byte limit).
fn temp_prefix(name: &str) -> String {
    if name.len() <= NAME_KEPT {
        return format!(".{name}.");
    }
    let mut head = 160;
    while !name.is_char_boundary(head) {
        head -= 1;
    }
    format!(".{}~{:08x}.", &name[..head], crc32fast::hash(name.as_bytes()))
}

/// Removes `<prefix><pid>.<random>.tmp` files in `dir` whose process no longer runs.
fn remove_orphans(dir: &Path, prefix: &str) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(rest) = name.to_str().and_then(|n| n.strip_prefix(prefix)).and_then(|r| r.strip_suffix(".tmp")) else { continue };
        let Some(pid) = rest.split('.').next().and_then(|p| p.parse::<i32>().ok()) else { continue };
        if pid > 0 && !process_runs(pid) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

fn process_runs(pid: i32) -> bool {
    // SAFETY: signal 0 only checks that the process exists (EPERM: it does, under another user).
    unsafe { libc::kill(pid, 0) == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM) }
}

/// Flushes `tmp` to disk and renames it to `path`.
pub fn commit(tmp: tempfile::NamedTempFile, path: &Path) -> Result<()> {
    // Temporary files are created owner-only (0600); the result is an ordinary file.
    use std::os::unix::fs::PermissionsExt;
    tmp.as_file().set_permissions(std::fs::Permissions::from_mode(0o644)).map_err(|e| Error::io(path, e))?;
    tmp.as_file().sync_all().map_err(|e| Error::io(path, e))?;
    tmp.persist(path).map_err(|e| Error::io(path, e.error))?;
    Ok(())
}

/// The files a multi-file output (a dataset export, an OBJ sequence) is about to create, noted
/// before it starts: if the run fails (disk full, cancelled) they are removed again, with the
/// folders it created, so only what was there before stays. Each file is still written atomically.
pub struct NewFiles {
    files: Vec<std::path::PathBuf>,
    /// The top-most folders that did not exist.
    dirs: Vec<std::path::PathBuf>,
}

impl NewFiles {
    pub fn new(paths: impl IntoIterator<Item = std::path::PathBuf>) -> Self {
        let (mut files, mut dirs) = (Vec::new(), std::collections::BTreeSet::new());
        for p in paths.into_iter().filter(|p| !p.exists()) {
            let top = p.ancestors().skip(1).take_while(|a| !a.as_os_str().is_empty() && !a.exists()).last();
            if let Some(top) = top {
                dirs.insert(top.to_path_buf());
            }
            files.push(p);
        }
        NewFiles { files, dirs: dirs.into_iter().collect() }
    }

    /// `result`, after removing what this output created when it is an error.
    pub fn keep_if_ok<T>(&self, result: Result<T>) -> Result<T> {
        if result.is_err() {
            for f in &self.files {
                let _ = std::fs::remove_file(f);
            }
            for d in &self.dirs {
                let _ = std::fs::remove_dir_all(d);
            }
        }
        result
    }
}

pub fn write_atomic_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(path, |w| w.write_all(bytes).map_err(|e| Error::io(path, e)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unwritable_folder_names_the_file_asked_for() {
        let e = write_atomic_bytes(Path::new("/proc/x"), b"x").unwrap_err().to_string();
        assert!(e.starts_with("/proc/x:") && e.contains("temporary file in /proc"), "{e}");
    }

    #[test]
    fn temporaries_of_killed_writers_are_removed_by_the_next_write() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.sdfmdata");
        // A child that exits: its pid names a process that no longer runs.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        let orphan = dir.path().join(format!(".d.sdfmdata.{dead}.abc123.tmp"));
        let live = dir.path().join(format!(".d.sdfmdata.{}.xyz789.tmp", std::process::id()));
        let other = dir.path().join(format!(".other.bin.{dead}.abc123.tmp"));
        for f in [&orphan, &live, &other] {
            std::fs::write(f, b"partial").unwrap();
        }
        write_atomic_bytes(&path, b"new").unwrap();
        assert!(!orphan.exists(), "the killed writer's temporary stays");
        assert!(live.exists() && other.exists(), "a live writer's or another file's temporary was removed");
    }

    #[test]
    fn the_longest_legal_names_get_temporaries_that_fit() {
        let dir = tempfile::tempdir().unwrap();
        for len in [200, 226, 227, 245, 255] {
            let name = format!("{}.obj", "é".repeat((len - 4) / 2)) + &"x".repeat((len - 4) % 2);
            assert_eq!(name.len(), len);
            let path = dir.path().join(&name);
            write_atomic_bytes(&path, b"v 0 0 0\n").unwrap_or_else(|e| panic!("{len} bytes: {e}"));
            assert_eq!(std::fs::read(&path).unwrap(), b"v 0 0 0\n");
        }
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 5, "a temporary stayed");
        // Orphans of long names are still found by the same prefix.
        let long = "a".repeat(250);
        assert_eq!(temp_prefix(&long), temp_prefix(&long));
        assert_ne!(temp_prefix(&long), temp_prefix(&format!("{}b", &long[..249])));
    }

    #[test]
    fn failed_write_leaves_old_file_and_no_temporaries() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.bin");
        write_atomic_bytes(&path, b"old").unwrap();
        let err = write_atomic(&path, |w| {
            w.write_all(b"partial").unwrap();
            Err(Error::invalid("test", 1, "fail on purpose"))
        });
        assert!(err.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 1, "temporary left behind: {names:?}");
        use std::os::unix::fs::PermissionsExt;
        assert_eq!(std::fs::metadata(&path).unwrap().permissions().mode() & 0o777, 0o644);
    }
}
