//! FaceWarehouse (Cao et al. 2014) as a preset of the generic importer: `Tester_N/Blendshape/
//! shape_0.obj … shape_46.obj`, shape_0 the neutral, names kept as they are; optionally the
//! paper's §4.1 protocol (first 140 subjects train, last 10 test).

use crate::dataset::format::{Splits, Unit};
use crate::dataset::generic::{meshes_by_stem, FolderOptions, FolderSource, Manifest, ScannedSubject};
use crate::{Error, Result};
use std::collections::BTreeMap;
use std::path::Path;

/// Blendshapes per subject in the release (the neutral and 46 expressions).
pub const SHAPES: usize = 47;

/// The paper's protocol for `n` subjects: the last `test` (10) test, the rest train.
pub fn paper_protocol(n: usize, test: usize) -> Result<Splits> {
    if n <= test {
        return Err(Error::invalid("subjects", n, format!("the protocol tests on the last {test} subjects and needs more")));
    }
    Ok(Splits { train: (0..(n - test) as u32).collect(), validation: vec![], test: ((n - test) as u32..n as u32).collect() })
}

#[derive(Clone, Debug, Default)]
pub struct FaceWarehouseOptions {
    /// Test on the last `Some(k)` subjects (the paper: 10), train on the rest.
    pub protocol_test: Option<usize>,
    pub store_textures: bool,
}

/// Subjects `Tester_<n>` in numeric order.
pub fn scan_facewarehouse(root: &Path) -> Result<Vec<ScannedSubject>> {
    let mut testers: Vec<(u32, std::path::PathBuf)> = std::fs::read_dir(root)
        .map_err(|e| Error::io(root, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .filter_map(|p| p.file_name()?.to_str()?.strip_prefix("Tester_")?.parse().ok().map(|n| (n, p.clone())))
        .collect();
    testers.sort();
    if testers.is_empty() {
        return Err(Error::format(root, None, "empty folder: no Tester_N subject folders (FaceWarehouse layout)"));
    }
    testers
        .into_iter()
        .map(|(_, dir)| {
            let shapes = dir.join("Blendshape");
            let statics = if shapes.is_dir() { meshes_by_stem(&shapes)? } else { BTreeMap::new() };
            if statics.is_empty() {
                return Err(Error::format(&shapes, None, "empty folder: no shape_K.obj meshes"));
            }
            let name = dir.file_name().unwrap().to_string_lossy().into_owned();
            Ok(ScannedSubject { name, dir: shapes, statics, sequences: BTreeMap::new() })
        })
        .collect()
}

/// The FaceWarehouse folder at `root` as an importer.
pub fn open_facewarehouse(root: &Path, opts: &FaceWarehouseOptions) -> Result<FolderSource> {
    let subjects = scan_facewarehouse(root)?;
    let splits = opts.protocol_test.map(|t| paper_protocol(subjects.len(), t)).transpose()?;
    let folder = FolderOptions {
        importer: "facewarehouse".into(),
        neutral: "shape_0".into(),
        expressions: Some((1..SHAPES).map(|k| format!("shape_{k}")).collect()),
        splits,
        unit: Unit::Unknown,
        store_textures: opts.store_textures,
    };
    FolderSource::new(subjects, &Manifest::default(), &folder, root)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::dataset::build::{build, BuildOptions};
    use crate::dataset::source::ShapeSource;
    use crate::dataset::format::Dataset;
    use crate::dataset::testing::{add, expression_delta, grid, neutral, write_shape};
    use crate::mesh::Mesh;
    use crate::progress::Silent;

    /// `Tester_1 … Tester_<testers>`, each with all 47 shapes of `base`.
    pub(crate) fn write_release(root: &Path, base: &Mesh, testers: usize) {
        for t in 1..=testers {
            let n = neutral(base, t);
            for k in 0..SHAPES {
                let p = if k == 0 { n.clone() } else { add(&n, &expression_delta(&n, k), 1.0) };
                write_shape(&root.join(format!("Tester_{t}/Blendshape/shape_{k}.obj")), base, p, None);
            }
        }
    }

    #[test]
    fn tester_folders_with_the_paper_protocol() {
        let outs = tempfile::tempdir().unwrap(); // builds refuse outputs inside their input folder
        let dir = tempfile::tempdir().unwrap();
        // Numeric, not lexicographic, order: Tester_10 comes after Tester_9.
        write_release(dir.path(), &grid(3, 3), 12);
        let src = open_facewarehouse(dir.path(), &FaceWarehouseOptions { protocol_test: Some(10), ..Default::default() }).unwrap();
        let names: Vec<&str> = src.plan().subjects.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(&names[..3], ["Tester_1", "Tester_2", "Tester_3"]);
        assert_eq!(names[11], "Tester_12");
        let out = outs.path().join("fw.sdfmdata");
        build(&src, &out, &BuildOptions::default(), &Silent).unwrap();
        let d = Dataset::open(&out).unwrap();
        assert_eq!(d.expression_count(), 46);
        assert_eq!((d.meta().expressions[0].as_str(), d.meta().expressions[45].as_str()), ("shape_1", "shape_46"));
        assert_eq!(d.meta().splits.train, vec![0, 1]);
        assert_eq!(d.meta().splits.test, (2..12).collect::<Vec<u32>>());
        assert_eq!(d.sample_count(), 12 * SHAPES);
        assert_eq!(d.meta().source["importer"], "facewarehouse");
        // Too few subjects for the protocol, and a missing neutral, are clear errors.
        assert!(paper_protocol(10, 10).unwrap_err().to_string().contains("last 10"));
        std::fs::remove_file(dir.path().join("Tester_3/Blendshape/shape_0.obj")).unwrap();
        let e = open_facewarehouse(dir.path(), &FaceWarehouseOptions::default()).err().unwrap().to_string();
        assert!(e.contains("Tester_3/Blendshape/shape_0.obj") && e.contains("missing"), "{e}");
    }
}
