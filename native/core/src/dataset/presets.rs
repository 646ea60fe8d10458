//! The folder layouts `sdfm dataset build` and `sdfm.dataset.build` read: a preset picks the
//! importer, `build::build` does the rest.

use crate::dataset::build::{build, BuildOptions, BuildReport};
use crate::dataset::{facewarehouse, generic};
use crate::progress::Progress;
use crate::{Error, Result};
use std::path::Path;

/// Folder layouts `build_folder` reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Preset {
    #[default]
    Generic,
    FaceWarehouse,
}

impl std::str::FromStr for Preset {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "generic" => Ok(Preset::Generic),
            "facewarehouse" => Ok(Preset::FaceWarehouse),
            _ => Err(Error::invalid("preset", s, "expected generic or facewarehouse")),
        }
    }
}

/// How `build_folder` reads its input.
#[derive(Clone, Debug, Default)]
pub struct FolderImport {
    pub preset: Preset,
    /// Manifest path (generic layout; default: `manifest.toml|json` in the folder, if any).
    pub manifest: Option<std::path::PathBuf>,
    /// FaceWarehouse: test on the last k subjects (the paper's §4.1: 10), train on the rest.
    pub protocol_test: Option<usize>,
    pub store_textures: bool,
    /// Read meshes and textures that symbolic links inside the folder point at outside it (by
    /// default refused: a linked subject or mesh from elsewhere was built in without a word).
    pub follow_links: bool,
}

/// Imports the folder `input` (generic layout or a preset) into the dataset file `out`.
pub fn build_folder(input: &Path, out: &Path, import: &FolderImport, opts: &BuildOptions, progress: &dyn Progress) -> Result<BuildReport> {
    // Before the folder is scanned; `build` checks again with every file the importer found.
    crate::io::overwrite::refuse_overwriting_inputs(&[("input folder", Some(input)), ("manifest", import.manifest.as_deref())], &[("output", Some(out))])?;
    progress.start("scan", 0);
    match import.preset {
        Preset::Generic => {
            if import.protocol_test.is_some() {
                return Err(Error::invalid("protocol", "paper", "only the facewarehouse preset has a protocol split"));
            }
            let folder = generic::FolderOptions { store_textures: import.store_textures, ..Default::default() };
            let src = generic::FolderSource::open(input, import.manifest.as_deref(), &folder)?;
            if !import.follow_links {
                src.refuse_links_outside(input)?;
            }
            build(&src, out, opts, progress)
        }
        Preset::FaceWarehouse => {
            let fw = facewarehouse::FaceWarehouseOptions { protocol_test: import.protocol_test, store_textures: import.store_textures };
            let src = facewarehouse::open_facewarehouse(input, &fw)?;
            if !import.follow_links {
                src.refuse_links_outside(input)?;
            }
            build(&src, out, opts, progress)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::testing::{generic_folder, grid};

    fn import(follow_links: bool) -> FolderImport {
        FolderImport { follow_links, ..FolderImport::default() }
    }

    #[test]
    fn links_out_of_the_input_folder_are_refused_unless_allowed() {
        let dir = tempfile::tempdir().unwrap();
        let (src, elsewhere) = (dir.path().join("src"), dir.path().join("elsewhere"));
        generic_folder(&src, &grid(5, 5), 3, 2);
        generic_folder(&elsewhere, &grid(5, 5), 4, 2);
        // A mesh linked from elsewhere, then a whole subject folder.
        let mesh = src.join("subject_1/e0.obj");
        std::fs::remove_file(&mesh).unwrap();
        std::os::unix::fs::symlink(elsewhere.join("subject_1/e0.obj"), &mesh).unwrap();
        std::os::unix::fs::symlink(elsewhere.join("subject_3"), src.join("subject_3")).unwrap();
        let out = dir.path().join("d.sdfmdata");
        let e = build_folder(&src, &out, &import(false), &BuildOptions::default(), &crate::progress::Silent).unwrap_err().to_string();
        assert!(e.contains("symbolic link") && e.contains("--follow-links") && e.contains("elsewhere"), "{e}");
        assert!(!out.exists());
        std::fs::remove_file(src.join("subject_3")).unwrap();
        let e = build_folder(&src, &out, &import(false), &BuildOptions::default(), &crate::progress::Silent).unwrap_err().to_string();
        assert!(e.starts_with(&mesh.display().to_string()) && e.contains(&elsewhere.join("subject_1/e0.obj").display().to_string()), "{e}");
        // A link that stays inside the folder is fine; with the flag, outside ones too.
        std::os::unix::fs::symlink(elsewhere.join("subject_3"), src.join("subject_3")).unwrap();
        let report = build_folder(&src, &out, &import(true), &BuildOptions::default(), &crate::progress::Silent).unwrap();
        assert_eq!(report.subjects, 4);
    }

    #[test]
    fn a_build_never_writes_into_its_input_folder_or_over_a_mesh() {
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("src");
        generic_folder(&src, &grid(5, 5), 3, 2);
        let mesh = src.join("subject_1/e1.obj");
        let before = std::fs::read(&mesh).unwrap();
        for out in [mesh.clone(), src.join("d.sdfmdata")] {
            let e = build_folder(&src, &out, &import(false), &BuildOptions::default(), &crate::progress::Silent).unwrap_err();
            assert!(matches!(e, Error::Invalid { .. }) && e.to_string().contains(&src.display().to_string()), "{e}");
        }
        assert_eq!(std::fs::read(&mesh).unwrap(), before);
        assert!(!src.join("d.sdfmdata").exists());
    }
}
