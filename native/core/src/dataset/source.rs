//! The importer interface: what an importer knows before reading (`SourcePlan`) and the shapes
//! it loads on demand (`ShapeSource`). Importers (generic.rs, facewarehouse.rs, ict.rs)
//! implement it; build.rs consumes it.

use crate::dataset::format::{Camera, Splits, Unit};
use crate::mesh::Mesh;
use crate::Result;

/// Which shape of a subject to load.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ShapeKey {
    Neutral,
    /// Index into the dataset's expression list.
    Expression(usize),
    /// Index into the subject's `frames`.
    Frame(usize),
}

/// A dynamic frame of a subject: indices into `SourcePlan::sequences` and the frame number.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FramePlan {
    pub sequence: u32,
    pub frame: u32,
}

#[derive(Clone, Debug)]
pub struct SubjectPlan {
    pub name: String,
    /// Which of the dataset's expressions this subject has.
    pub expressions: Vec<bool>,
    pub frames: Vec<FramePlan>,
}

/// Everything an importer knows before reading the shapes.
#[derive(Clone, Debug)]
pub struct SourcePlan {
    /// "generic", "facewarehouse", "ict-facekit", …
    pub importer: String,
    pub expressions: Vec<String>,
    pub subjects: Vec<SubjectPlan>,
    pub sequences: Vec<String>,
    pub unit: Unit,
    /// The template topology (triangles, UVs); positions are unused.
    pub template: Mesh,
    /// Splits the source prescribes (manifest, a dataset's protocol); else drawn from the seed.
    pub splits: Option<Splits>,
    pub landmark_layout: Option<String>,
    pub landmark_vertices: Option<Vec<u32>>,
    pub image_size: Option<[u32; 2]>,
    /// How many shapes carry a texture to store, and its side in pixels.
    pub texture_count: usize,
    pub texture_size: usize,
    /// Vertices known to be rigid, if the source names them.
    pub stable_vertices: Option<Vec<u32>>,
    /// Provenance recorded in the file.
    pub source: serde_json::Value,
}

/// One loaded shape, in the source's own space.
#[derive(Clone, Debug, Default)]
pub struct LoadedShape {
    pub positions: Vec<[f32; 3]>,
    /// Linear albedo per vertex.
    pub albedo: Option<Vec<[f32; 3]>>,
    pub landmarks: Option<Vec<[f32; 2]>>,
    pub camera: Option<Camera>,
    /// sRGB 8-bit texture to store (only for shapes the plan counts).
    pub texture: Option<Vec<u8>>,
    /// Blendweights the source gives for a dynamic frame (else they are fitted).
    pub weights: Option<Vec<f32>>,
    /// Where it came from, for messages.
    pub origin: String,
}

/// An importer: a plan, and shapes loaded on demand (from any thread).
pub trait ShapeSource: Sync {
    fn plan(&self) -> &SourcePlan;
    fn load(&self, subject: usize, key: ShapeKey) -> Result<LoadedShape>;
    /// Hints that these shapes are loaded next (files: read-ahead, see `io::prefetch`).
    fn prefetch(&self, _subject: usize, _keys: &[ShapeKey]) {}
    /// Every folder and file the source reads, so `build` refuses an output that is one of them
    /// or lies inside one (`io::overwrite`); empty for a source that reads no files.
    fn inputs(&self) -> Vec<std::path::PathBuf> {
        Vec::new()
    }
}
