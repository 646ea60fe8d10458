//! The one check every command that writes makes before any work: no output may be one of its
//! inputs (the same file, through links and hard links), nor lie inside an input folder, so
//! `sdfm train ds.sdfmdata --out ds.sdfmdata` or `dataset build src --out src/s1/x.obj` is
//! refused with both paths named and the input left byte-identical.

use crate::{Error, Result};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

/// A path a command reads or writes, with the flag or argument that named it (for the message):
/// `("--out", Some(path))`, `("dataset", Some(path))`; `None` for an optional one not given.
pub type Named<'a> = (&'a str, Option<&'a Path>);

/// Refuses (a usage error naming both) when an output is an input file or folder, the same file
/// reached another way (device and inode: links, `..`, hard links), or lies inside an input folder.
/// Outputs that are folders are checked the same way; an input inside an output folder is allowed
/// (a resumed checkpoint in its own checkpoint folder): list the files written there as outputs.
pub fn refuse_overwriting_inputs(inputs: &[Named<'_>], outputs: &[Named<'_>]) -> Result<()> {
    let inputs: Vec<(&str, &Path, FileId)> = inputs.iter().filter_map(|&(what, path)| path.and_then(|p| file_id(p).map(|id| (what, p, id)))).collect();
    for (out_what, out_path) in outputs.iter().filter_map(|&(w, p)| p.map(|p| (w, p))) {
        let resolved = resolve_existing_part(out_path);
        for (depth, ancestor) in resolved.ancestors().enumerate() {
            let Some(id) = file_id(ancestor) else { continue };
            if let Some((in_what, in_path, _)) = inputs.iter().find(|i| i.2 == id) {
                let relation = if depth == 0 { "is the same file as" } else { "lies inside the input folder" };
                return Err(Error::invalid(
                    out_what,
                    out_path.display(),
                    format!("{relation} {in_what} {} — sdfm never writes over its input; choose another output", in_path.display()),
                ));
            }
        }
    }
    Ok(())
}

#[derive(Clone, Copy, PartialEq, Eq)]
struct FileId {
    dev: u64,
    ino: u64,
}

/// The file (links followed) at `path`, if it exists.
fn file_id(path: &Path) -> Option<FileId> {
    std::fs::metadata(path).ok().map(|m| FileId { dev: m.dev(), ino: m.ino() })
}

/// `path` with its longest existing prefix made canonical (links and `..` resolved) and the rest
/// appended: an output that does not exist yet may still land inside an input folder.
fn resolve_existing_part(path: &Path) -> PathBuf {
    let absolute = if path.is_absolute() { path.to_path_buf() } else { std::env::current_dir().map(|d| d.join(path)).unwrap_or_else(|_| path.to_path_buf()) };
    let mut missing = Vec::new();
    let mut existing = absolute.as_path();
    loop {
        if let Ok(canonical) = existing.canonicalize() {
            return missing.iter().rev().fold(canonical, |p, name| p.join(name));
        }
        match (existing.parent(), existing.file_name()) {
            (Some(parent), Some(name)) => {
                missing.push(name.to_os_string());
                existing = parent;
            }
            // A trailing `..` of a missing folder: nothing to resolve against.
            _ => return absolute,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check<P: AsRef<Path>, Q: AsRef<Path>>(inputs: &[(&str, P)], outputs: &[(&str, Q)]) -> Result<()> {
        let i: Vec<(&str, Option<&Path>)> = inputs.iter().map(|(w, p)| (*w, Some(p.as_ref()))).collect();
        let o: Vec<(&str, Option<&Path>)> = outputs.iter().map(|(w, p)| (*w, Some(p.as_ref()))).collect();
        refuse_overwriting_inputs(&i, &o)
    }

    #[test]
    fn the_same_file_by_any_path_is_refused_naming_both() {
        let dir = tempfile::tempdir().unwrap();
        let ds = dir.path().join("ds.sdfmdata");
        std::fs::write(&ds, b"data").unwrap();
        let link = dir.path().join("link.sdfm");
        std::os::unix::fs::symlink(&ds, &link).unwrap();
        let hard = dir.path().join("hard.sdfm");
        std::fs::hard_link(&ds, &hard).unwrap();
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        let dotted = dir.path().join("sub/../ds.sdfmdata");
        for out in [&ds, &link, &hard, &dotted] {
            let e = check(&[("dataset", &ds)], &[("--out", out)]).unwrap_err();
            let text = e.to_string();
            assert!(matches!(e, Error::Invalid { .. }) && text.contains(&out.display().to_string()) && text.contains(&ds.display().to_string()) && text.contains("same file"), "{text}");
        }
        assert_eq!(std::fs::read(&ds).unwrap(), b"data");
        check(&[("dataset", &ds)], &[("--out", &dir.path().join("model.sdfm"))]).unwrap();
    }

    #[test]
    fn an_output_inside_an_input_folder_is_refused_even_before_it_exists() {
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("src");
        std::fs::create_dir_all(src.join("s003")).unwrap();
        let linked = dir.path().join("alias");
        std::os::unix::fs::symlink(&src, &linked).unwrap();
        for out in [src.join("s003/mouth_right.obj"), src.join("new/deeper/x.sdfmdata"), linked.join("x.sdfmdata"), src.clone()] {
            let e = check(&[("input folder", &src)], &[("--out", &out)]).unwrap_err().to_string();
            assert!(e.contains(&src.display().to_string()) && e.contains(&out.display().to_string()), "{e}");
        }
        // Beside the folder, or a folder holding an input (a checkpoint folder resumed from): fine.
        check(&[("input folder", &src)], &[("--out", &dir.path().join("src.sdfmdata"))]).unwrap();
        check(&[("--resume", &src.join("s003"))], &[("--checkpoint-dir", &src)]).unwrap();
    }

    #[test]
    fn missing_inputs_and_relative_outputs_are_fine() {
        let dir = tempfile::tempdir().unwrap();
        check(&[("dataset", &dir.path().join("nothing"))], &[("--out", &dir.path().join("nothing"))]).unwrap();
        check(&[("dataset", Path::new("/"))], &[("--out", Path::new("relative/x"))]).unwrap_err();
    }
}
