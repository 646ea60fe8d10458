//! A dataset file's summary (`sdfm dataset info`): counts, expressions, splits, units, size.

use crate::dataset::format::{Dataset, Splits, Unit};
use crate::{Error, Result};
use serde::Serialize;
use std::path::Path;

#[derive(Clone, Debug, Serialize)]
pub struct DatasetInfo {
    pub path: String,
    pub size_bytes: u64,
    pub version: u32,
    pub unit: Unit,
    pub vertices: usize,
    pub triangles: usize,
    pub uvs: usize,
    pub samples: usize,
    pub static_shapes: usize,
    pub dynamic_frames: usize,
    pub subjects: Vec<String>,
    pub expressions: Vec<String>,
    pub sequences: Vec<String>,
    pub splits: Splits,
    pub has_albedo: bool,
    pub landmarks: usize,
    pub landmark_layout: Option<String>,
    pub textures: usize,
    pub texture_size: Option<usize>,
    pub seed: Option<u64>,
    pub importer: Option<String>,
    /// The head a synthetic database was generated on, as `--head` named it (`ict`, or a
    /// FaceXModel folder; its sha256 and parts are in the header's `source.head`), or None for the
    /// procedural head and for imported or built datasets.
    pub head: Option<String>,
    /// Largest linear-fit residual of the dynamic frames, in the dataset's unit.
    pub max_linear_fit_residual: f32,
    /// Mean linear-fit residual (RMS per frame) over the dynamic frames; 0 without any.
    pub mean_linear_fit_residual: f32,
    /// What opening the file found of its whole-file checksum (a corrupt file does not open).
    pub checksum: String,
}

pub fn info(path: &Path) -> Result<DatasetInfo> {
    let d = Dataset::open(path)?;
    let size_bytes = std::fs::metadata(path).map_err(|e| Error::io(path, e))?.len();
    let n = d.sample_count();
    let static_shapes = (0..n).filter(|&i| d.is_static(i)).count();
    let m = d.meta();
    Ok(DatasetInfo {
        path: path.display().to_string(),
        size_bytes,
        version: m.version,
        unit: m.unit,
        vertices: d.vertex_count(),
        triangles: d.triangles().len(),
        uvs: d.uvs().len(),
        samples: n,
        static_shapes,
        dynamic_frames: n - static_shapes,
        subjects: m.subjects.clone(),
        expressions: m.expressions.clone(),
        sequences: m.sequences.clone(),
        splits: m.splits.clone(),
        has_albedo: d.has_albedo(),
        landmarks: d.landmark_vertices().map_or(0, <[u32]>::len),
        landmark_layout: m.landmark_layout.clone(),
        textures: (0..n).filter(|&i| d.texture(i).is_some()).count(),
        texture_size: d.texture_size(),
        seed: m.seed,
        importer: m.source.get("importer").and_then(|v| v.as_str()).map(String::from),
        head: m.source.get("head").and_then(|h| h.get("origin")).and_then(|v| v.as_str()).map(String::from),
        max_linear_fit_residual: (0..n).map(|i| d.linear_fit_residual(i)).fold(0.0, f32::max),
        mean_linear_fit_residual: if n == static_shapes { 0.0 } else { (0..n).filter(|&i| !d.is_static(i)).map(|i| d.linear_fit_residual(i) as f64).sum::<f64>() as f32 / (n - static_shapes) as f32 },
        checksum: d.seal().describe().to_string(),
    })
}
