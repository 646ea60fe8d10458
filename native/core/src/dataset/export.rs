//! The inverse of the generic importer: a dataset file written out as plain folders (one per
//! subject, an OBJ per expression with UVs and `v x y z r g b` colours, dynamic frames with their
//! blendweights.csv, PNG textures, landmark and camera files, a manifest.json), so data can be
//! inspected in any tool and round trips tested.

use crate::io::image::write_png_srgb8;
use crate::dataset::format::Dataset;
use crate::io::obj::write_obj;
use crate::mesh::Mesh;
use crate::progress::{check, Progress};
use crate::{Error, Result};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Sequence that holds static samples whose blendweights are not one-hot.
pub const MIXED_STATICS: &str = "static_mixtures";

#[derive(Clone, Debug, serde::Serialize)]
pub struct ExportReport {
    pub subjects: usize,
    pub meshes: usize,
    pub textures: usize,
}

fn safe_name(kind: &str, name: &str) -> Result<()> {
    if name.is_empty() || name == "." || name == ".." || name.contains(['/', '\\', '\0']) || name.starts_with('.') {
        return Err(Error::invalid(kind, name, "cannot be used as a file or folder name"));
    }
    Ok(())
}

/// Where a sample goes: its mesh path, and `Some((subject, sequence, frame))` for frames.
type Place = (PathBuf, Option<(u32, String, u32)>);

fn destination(d: &Dataset, out: &Path, i: usize) -> Place {
    let meta = d.meta();
    let subject = &meta.subjects[d.subject(i) as usize];
    let dir = out.join(subject);
    let w = d.blendweights(i);
    if d.is_static(i) {
        let nonzero: Vec<usize> = (0..w.len()).filter(|&k| w[k] != 0.0).collect();
        match nonzero.as_slice() {
            [] => return (dir.join("neutral.obj"), None),
            [k] if w[*k] == 1.0 => return (dir.join(format!("{}.obj", meta.expressions[*k])), None),
            _ => return (dir.join("dynamic").join(MIXED_STATICS).join(format!("{i:06}.obj")), Some((d.subject(i), MIXED_STATICS.to_string(), i as u32))),
        }
    }
    let seq = d.sequence(i).and_then(|s| meta.sequences.get(s as usize).cloned()).unwrap_or_else(|| format!("sequence_{}", d.sequence(i).unwrap_or(0)));
    let seq = sequence_folder(&meta.subjects[d.subject(i) as usize], &seq).to_string();
    let frame = d.frame(i).unwrap_or(i as u32);
    (dir.join("dynamic").join(&seq).join(format!("{frame:06}.obj")), Some((d.subject(i), seq, frame)))
}

/// The folder of a sequence under `<subject>/dynamic/`: dataset-wide names such as the built-in
/// database's `s000/speech` lose their subject prefix, since the folder already names it.
fn sequence_folder<'a>(subject: &str, sequence: &'a str) -> &'a str {
    sequence.strip_prefix(subject).and_then(|rest| rest.strip_prefix('/')).unwrap_or(sequence)
}

/// Writes the dataset at `path` into `out` in the generic layout.
pub fn export_dataset(path: &Path, out: &Path, progress: &dyn Progress) -> Result<ExportReport> {
    crate::io::overwrite::refuse_overwriting_inputs(&[("dataset", Some(path))], &[("output folder", Some(out))])?;
    let d = Dataset::open(path)?;
    let meta = d.meta();
    for s in &meta.subjects {
        safe_name("subject", s)?;
    }
    for e in &meta.expressions {
        safe_name("expression", e)?;
    }
    for i in (0..d.sample_count()).filter(|&i| !d.is_static(i)) {
        if let Some(seq) = d.sequence(i).and_then(|s| meta.sequences.get(s as usize)) {
            safe_name("sequence", sequence_folder(&meta.subjects[d.subject(i) as usize], seq))?;
        }
    }
    let n = d.sample_count();
    let places: Vec<Place> = (0..n).map(|i| destination(&d, out, i)).collect();
    let mut seen: BTreeMap<&Path, usize> = BTreeMap::new();
    for (i, (p, _)) in places.iter().enumerate() {
        if let Some(j) = seen.insert(p, i) {
            return Err(Error::format(path, Some(format!("sample {i}")), format!("goes to {} like sample {j} (same subject and expression or frame)", p.display())));
        }
    }
    let suffixes = ["obj", "landmarks.txt", "camera.json", "png"];
    let blendweights = places.iter().filter(|(_, f)| f.is_some()).filter_map(|(p, _)| p.parent()).map(|d| d.join("blendweights.csv"));
    let outputs = crate::io::atomic::NewFiles::new(places.iter().flat_map(|(p, _)| suffixes.map(|s| p.with_extension(s))).chain(blendweights).chain([out.join("manifest.json")]));
    // On a failure (disk full: 564 partial files were left) what this export created goes again.
    outputs.keep_if_ok(write_export(&d, out, &places, progress))
}

/// The files of [`export_dataset`] at their `places`.
fn write_export(d: &Dataset, out: &Path, places: &[Place], progress: &dyn Progress) -> Result<ExportReport> {
    let (meta, n) = (d.meta(), d.sample_count());
    progress.start("export", n as u64);
    let (triangles, uvs, triangle_uvs) = (d.triangles().to_vec(), d.uvs().to_vec(), d.triangle_uvs().to_vec());
    let textures: usize = (0..n)
        .into_par_iter()
        .map(|i| -> Result<usize> {
            check(progress)?;
            let (mesh_path, _) = &places[i];
            let mesh = Mesh { positions: d.positions(i), triangles: triangles.clone(), uvs: uvs.clone(), triangle_uvs: triangle_uvs.clone(), colors: d.albedo(i) };
            write_obj(mesh_path, &mesh)?;
            let beside = |suffix: &str| mesh_path.with_extension(suffix);
            if let Some(lm) = d.landmarks(i) {
                let text: String = lm.iter().map(|p| format!("{} {}\n", p[0], p[1])).collect();
                crate::io::write_atomic_bytes(&beside("landmarks.txt"), text.as_bytes())?;
            }
            if let Some(cam) = d.camera(i) {
                crate::io::write_atomic_bytes(&beside("camera.json"), serde_json::to_string(&cam).expect("camera serialises").as_bytes())?;
            }
            let mut wrote = 0;
            if let (Some(tex), Some(size)) = (d.texture(i), d.texture_size()) {
                write_png_srgb8(&beside("png"), size, size, tex)?;
                wrote = 1;
            }
            progress.advance(1);
            Ok(wrote)
        })
        .collect::<Result<Vec<_>>>()?
        .into_iter()
        .sum();
    // One blendweights.csv per sequence folder: the stored weights, so a rebuild keeps them.
    let mut sequences: BTreeMap<PathBuf, Vec<(u32, usize)>> = BTreeMap::new();
    for (i, (p, frame)) in places.iter().enumerate() {
        if let Some((_, _, f)) = frame {
            sequences.entry(p.parent().unwrap().to_path_buf()).or_default().push((*f, i));
        }
    }
    for (dir, frames) in &sequences {
        let mut text = format!("frame,{}\n", meta.expressions.join(","));
        for (f, i) in frames {
            let w: Vec<String> = d.blendweights(*i).iter().map(|x| x.to_string()).collect();
            text.push_str(&format!("{f},{}\n", w.join(",")));
        }
        crate::io::write_atomic_bytes(&dir.join("blendweights.csv"), text.as_bytes())?;
    }
    let names = |ids: &[u32]| ids.iter().map(|&i| meta.subjects[i as usize].clone()).collect::<Vec<_>>();
    let mut manifest = serde_json::json!({
        "expressions": meta.expressions,
        "subjects": meta.subjects,
        "unit": meta.unit,
        "splits": { "train": names(&meta.splits.train), "validation": names(&meta.splits.validation), "test": names(&meta.splits.test) },
    });
    if let Some(lv) = d.landmark_vertices() {
        manifest["landmarks"] = serde_json::json!({ "layout": meta.landmark_layout.as_deref().unwrap_or("custom"), "vertices": lv, "image_size": meta.image_size });
    }
    crate::io::write_atomic_bytes(&out.join("manifest.json"), serde_json::to_string_pretty(&manifest).expect("manifest serialises").as_bytes())?;
    Ok(ExportReport { subjects: meta.subjects.len(), meshes: n, textures })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::build::{build, BuildOptions};
    use crate::dataset::format::{Camera, DatasetHeader, DatasetMeta, DatasetWriter, Sample, Splits, Unit};
    use crate::dataset::generic::{FolderOptions, FolderSource};
    use crate::dataset::stabilize::{Stabilization, StabilizeOptions};
    use crate::dataset::testing::{add, expression_delta, grid, neutral};
    use crate::progress::Silent;

    /// Two subjects, two expressions, albedo, landmarks, cameras, textures and a dynamic sequence,
    /// written straight through `DatasetWriter` with R = the mean neutral.
    fn procedural(path: &Path) {
        let base = grid(4, 3);
        let v = base.positions.len();
        let neutrals: Vec<Vec<[f32; 3]>> = (0..2).map(|s| neutral(&base, s)).collect();
        let reference: Vec<[f32; 3]> = (0..v).map(|i| std::array::from_fn(|c| (neutrals[0][i][c] + neutrals[1][i][c]) / 2.0)).collect();
        type Row = (u32, i32, i32, Vec<f32>, Vec<[f32; 3]>);
        let mut samples: Vec<Row> = Vec::new();
        for s in 0..2u32 {
            let n = &neutrals[s as usize];
            samples.push((s, -1, -1, vec![0.0, 0.0], n.clone()));
            for k in 0..2 {
                let mut w = vec![0.0, 0.0];
                w[k] = 1.0;
                samples.push((s, -1, -1, w, add(n, &expression_delta(n, k), 1.0)));
            }
        }
        for f in 0..3 {
            let w = vec![0.25 * f as f32, 0.6];
            let n = &neutrals[1];
            let p = add(&add(n, &expression_delta(n, 0), w[0]), &expression_delta(n, 1), w[1]);
            samples.push((1, 0, 10 + f, w, p));
        }
        let mut meta = DatasetMeta::new(Unit::Mm, vec!["smile".into(), "frown".into()], vec!["ann".into(), "bob".into()], Splits { train: vec![0], validation: vec![], test: vec![1] });
        meta.sequences = vec!["talk".into()];
        meta.landmark_layout = Some("tiny2".into());
        let header = DatasetHeader {
            meta,
            reference,
            mean_albedo: Some(vec![[0.4, 0.3, 0.2]; v]),
            triangles: base.triangles.clone(),
            uvs: base.uvs.clone(),
            triangle_uvs: base.triangle_uvs.clone(),
            landmark_vertices: Some(vec![0, 7]),
            sample_count: samples.len(),
            texture_count: 2,
            texture_size: 4,
        };
        let mut w = DatasetWriter::create(path, header).unwrap();
        for (i, (s, seq, frame, bw, p)) in samples.iter().enumerate() {
            let albedo: Vec<[f32; 3]> = (0..v).map(|j| [0.1 + 0.05 * j as f32 / v as f32, 0.5, (i as f32 * 0.1).min(1.0)]).collect();
            let tex: Vec<u8> = (0..48).map(|b| (b * 5 + i * 3) as u8).collect();
            w.push(&Sample {
                subject: *s,
                sequence: *seq,
                frame: *frame,
                blendweights: bw,
                positions: p,
                albedo: Some(&albedo),
                linear_fit_residual: 0.0,
                landmarks: Some(&[[i as f32, 2.5], [100.0, 0.125]]),
                camera: (i % 2 == 0).then_some(Camera { intrinsics: [500.0, 500.0, 64.0, 48.0], world_to_camera: std::array::from_fn(|k| if k % 5 == 0 { 1.0 } else { 0.01 * i as f32 }) }),
                texture: (i == 1 || i == 7).then_some(&tex[..]),
            })
            .unwrap();
        }
        w.finish().unwrap();
    }

    /// Sample key independent of order: (subject, sequence name or expression index, frame).
    fn key(d: &Dataset, i: usize) -> (u32, String, i64) {
        let m = d.meta();
        match d.sequence(i) {
            Some(s) => (d.subject(i), m.sequences[s as usize].clone(), d.frame(i).unwrap() as i64),
            None => (d.subject(i), "static".into(), d.blendweights(i).iter().position(|&w| w == 1.0).map_or(-1, |k| k as i64)),
        }
    }

    /// Cancels after `after` steps: a run stopped half-way, as by a full disk.
    pub(crate) struct StopAfter(pub u64, pub std::sync::atomic::AtomicU64);

    impl crate::progress::Progress for StopAfter {
        fn advance(&self, n: u64) {
            self.1.fetch_add(n, std::sync::atomic::Ordering::SeqCst);
        }
        fn cancelled(&self) -> bool {
            self.1.load(std::sync::atomic::Ordering::SeqCst) >= self.0
        }
    }

    #[test]
    fn a_failed_export_leaves_no_partial_files() {
        let dir = tempfile::tempdir().unwrap();
        let original = dir.path().join("a.sdfmdata");
        procedural(&original);
        let out = dir.path().join("exp");
        let e = export_dataset(&original, &out, &StopAfter(3, Default::default())).unwrap_err();
        assert!(matches!(e, Error::Cancelled), "{e}");
        assert!(!out.exists(), "a failed export left {:?}", std::fs::read_dir(&out).map(|r| r.count()));
        // Into a folder that exists: its own files stay, the export's go.
        std::fs::create_dir(&out).unwrap();
        std::fs::write(out.join("mine.txt"), b"keep").unwrap();
        export_dataset(&original, &out, &StopAfter(3, Default::default())).unwrap_err();
        let left: Vec<_> = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(left, ["mine.txt"]);
        // The OBJ sequence writer (retarget's obj/ folder) likewise.
        let d = Dataset::open(&original).unwrap();
        let template = crate::mesh::Mesh { positions: d.reference().to_vec(), triangles: d.triangles().to_vec(), uvs: vec![], triangle_uvs: vec![], colors: None };
        let positions: Vec<f32> = (0..4).flat_map(|_| d.reference().iter().flatten().copied().collect::<Vec<_>>()).collect();
        let obj = dir.path().join("ret/obj");
        assert!(crate::io::mesh_sequence::write_obj_sequence(&obj, &template, &[0, 1, 2, 3], &positions, &StopAfter(2, Default::default())).is_err());
        assert!(!dir.path().join("ret").exists());
    }

    #[test]
    fn dataset_to_folders_and_back_gives_the_same_arrays() {
        let dir = tempfile::tempdir().unwrap();
        let original = dir.path().join("a.sdfmdata");
        procedural(&original);
        let folder = dir.path().join("folders");
        let r = export_dataset(&original, &folder, &Silent).unwrap();
        assert_eq!((r.subjects, r.meshes, r.textures), (2, 9, 2));
        assert!(folder.join("bob/dynamic/talk/000011.obj").is_file() && folder.join("ann/smile.png").is_file());
        let again = dir.path().join("b.sdfmdata");
        let src = FolderSource::open(&folder, None, &FolderOptions::default()).unwrap();
        let opts = BuildOptions { stabilize: StabilizeOptions { mode: Stabilization::Off, ..Default::default() }, ..Default::default() };
        build(&src, &again, &opts, &Silent).unwrap();
        let (a, b) = (Dataset::open(&original).unwrap(), Dataset::open(&again).unwrap());
        assert_eq!(a.meta().expressions, b.meta().expressions);
        assert_eq!(a.meta().subjects, b.meta().subjects);
        assert_eq!(a.meta().splits, b.meta().splits);
        assert_eq!(a.meta().unit, b.meta().unit);
        assert_eq!(a.meta().landmark_layout, b.meta().landmark_layout);
        assert_eq!((a.triangles(), a.uvs(), a.triangle_uvs()), (b.triangles(), b.uvs(), b.triangle_uvs()));
        assert_eq!(a.landmark_vertices(), b.landmark_vertices());
        assert_eq!(a.sample_count(), b.sample_count());
        let close = |x: &[[f32; 3]], y: &[[f32; 3]], tol: f32| x.iter().flatten().zip(y.iter().flatten()).all(|(p, q)| (p - q).abs() <= tol);
        assert!(close(a.reference(), b.reference(), 1e-4));
        for i in 0..a.sample_count() {
            let j = (0..b.sample_count()).find(|&j| key(&b, j) == key(&a, i)).unwrap_or_else(|| panic!("sample {i} {:?} lost", key(&a, i)));
            assert!(close(&a.positions(i), &b.positions(j), 1e-4), "positions of {i}");
            assert!(close(&a.albedo(i).unwrap(), &b.albedo(j).unwrap(), 1e-4), "albedo of {i}");
            assert_eq!(a.blendweights(i), b.blendweights(j));
            assert_eq!(a.landmarks(i), b.landmarks(j));
            assert_eq!(a.camera(i), b.camera(j));
            assert_eq!(a.texture(i), b.texture(j), "texture of {i}");
        }
    }
}
