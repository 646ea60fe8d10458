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
}

/// Imports the folder `input` (generic layout or a preset) into the dataset file `out`.
pub fn build_folder(input: &Path, out: &Path, import: &FolderImport, opts: &BuildOptions, progress: &dyn Progress) -> Result<BuildReport> {
    progress.start("scan", 0);
    match import.preset {
        Preset::Generic => {
            if import.protocol_test.is_some() {
                return Err(Error::invalid("protocol", "paper", "only the facewarehouse preset has a protocol split"));
            }
            let folder = generic::FolderOptions { store_textures: import.store_textures, ..Default::default() };
            let src = generic::FolderSource::open(input, import.manifest.as_deref(), &folder)?;
            build(&src, out, opts, progress)
        }
        Preset::FaceWarehouse => {
            let fw = facewarehouse::FaceWarehouseOptions { protocol_test: import.protocol_test, store_textures: import.store_textures };
            let src = facewarehouse::open_facewarehouse(input, &fw)?;
            build(&src, out, opts, progress)
        }
    }
}
