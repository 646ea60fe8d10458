//! The inverse of the generic importer: a dataset file written out as plain folders (one per
//! subject, an OBJ per expression with UVs and `v x y z r g b` colours, dynamic frames with their
//! blendweights.csv, PNG textures, landmark and camera files, a manifest.json), so data can be
//! inspected in any tool and round trips tested.

use crate::dataset::albedo_texture::write_png_srgb8;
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

/// Where sample `i` goes: (mesh path, `Some((subject, sequence, frame))` for frames).
fn destination(d: &Dataset, out: &Path, i: usize) -> (PathBuf, Option<(u32, String, u32)>) {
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
    let frame = d.frame(i).unwrap_or(i as u32);
    (dir.join("dynamic").join(&seq).join(format!("{frame:06}.obj")), Some((d.subject(i), seq, frame)))
}

/// Writes the dataset at `path` into `out` in the generic layout.
pub fn export_dataset(path: &Path, out: &Path, progress: &dyn Progress) -> Result<ExportReport> {
    let d = Dataset::open(path)?;
    let meta = d.meta();
    for s in &meta.subjects {
        safe_name("subject", s)?;
    }
    for e in meta.expressions.iter().chain(&meta.sequences) {
        safe_name("expression or sequence", e)?;
    }
    let n = d.sample_count();
    let places: Vec<(PathBuf, Option<(u32, String, u32)>)> = (0..n).map(|i| destination(&d, out, i)).collect();
    let mut seen: BTreeMap<&Path, usize> = BTreeMap::new();
    for (i, (p, _)) in places.iter().enumerate() {
        if let Some(j) = seen.insert(p, i) {
            return Err(Error::format(path, Some(format!("sample {i}")), format!("goes to {} like sample {j} (same subject and expression or frame)", p.display())));
        }
    }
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
                write_png_srgb8(&beside("png"), size, tex)?;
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
