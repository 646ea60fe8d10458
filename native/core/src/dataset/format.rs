//! The dataset file (docs/dataset-format.md): registered faces as displacements from the reference
//! mesh R (the mean neutral) and albedo deltas from the mean albedo, one blendweight vector per
//! sample, static expressions and dynamic frames alike. Written sample by sample (never all in
//! RAM), read memory-mapped.

use crate::io::tensor_file::{DType, StreamingTensorFile, TensorFile, TensorSpec};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub const FORMAT: &str = "sdfm-dataset";
pub const FORMAT_VERSION: u32 = 1;
const META_KEY: &str = "sdfm";
/// Optional (N, E) tensor: each sample's true blendweights, where a generator knows them.
const TRUE_BLENDWEIGHTS: &str = "true_blendweights";

/// Length unit of positions; errors are reported in mm whenever it is known.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Unit {
    Mm,
    Cm,
    M,
    #[default]
    Unknown,
}

impl Unit {
    /// Millimetres per unit, if known.
    pub fn to_mm(self) -> Option<f32> {
        match self {
            Unit::Mm => Some(1.0),
            Unit::Cm => Some(10.0),
            Unit::M => Some(1000.0),
            Unit::Unknown => None,
        }
    }
    /// The name errors are reported in: "mm" when convertible, else "model units".
    pub fn report_name(self) -> &'static str {
        if self.to_mm().is_some() {
            "mm"
        } else {
            "model units"
        }
    }
}

impl std::str::FromStr for Unit {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "mm" => Ok(Unit::Mm),
            "cm" => Ok(Unit::Cm),
            "m" => Ok(Unit::M),
            "unknown" => Ok(Unit::Unknown),
            _ => Err(Error::invalid("unit", s, "expected mm, cm, m or unknown")),
        }
    }
}

/// Subject indices of each split.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Splits {
    pub train: Vec<u32>,
    pub validation: Vec<u32>,
    pub test: Vec<u32>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    Train,
    Validation,
    Test,
}

impl Splits {
    pub fn subjects(&self, split: Split) -> &[u32] {
        match split {
            Split::Train => &self.train,
            Split::Validation => &self.validation,
            Split::Test => &self.test,
        }
    }

    /// A reproducible split of `n` subjects: shuffled by `seed`, then `validation` and `test`
    /// subjects taken off the end (each at least one when n ≥ 3).
    pub fn by_seed(n: usize, validation: usize, test: usize, seed: u64) -> Splits {
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut state = seed ^ 0x9e37_79b9_7f4a_7c15;
        for i in (1..order.len()).rev() {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let j = ((state >> 33) % (i as u64 + 1)) as usize;
            order.swap(i, j);
        }
        let test_set: Vec<u32> = order.split_off(order.len().saturating_sub(test));
        let val_set: Vec<u32> = order.split_off(order.len().saturating_sub(validation));
        let sorted = |mut v: Vec<u32>| {
            v.sort_unstable();
            v
        };
        Splits { train: sorted(order), validation: sorted(val_set), test: sorted(test_set) }
    }
}

/// Why `name` cannot be an expression name, if it cannot: names become CSV columns (`sdfm fit`,
/// `sdfm edit`), shape key and slider labels, and file stems, so they are non-empty single-line
/// text without separators, quotes or surrounding spaces.
pub fn check_expression_name(name: &str) -> std::result::Result<(), &'static str> {
    if name.is_empty() {
        Err("an expression name cannot be empty")
    } else if name.chars().any(|c| c.is_control() || matches!(c, ',' | '"' | '\'' | '/' | '\\')) {
        Err("an expression name cannot hold commas, quotes, slashes, newlines or other control characters")
    } else if name.chars().any(is_format_char) {
        Err(INVISIBLE)
    } else if name.trim() != name {
        Err("an expression name cannot start or end with spaces")
    } else {
        Ok(())
    }
}

const INVISIBLE: &str = "a name cannot hold invisible format characters (Unicode category Cf: bidirectional overrides such as U+202E, zero-width spaces and joiners), which make one name display as another";

/// Unicode's format characters (general category Cf, Unicode 15): invisible, and the
/// bidirectional ones reorder how the text around them displays (U+202E shows `abc\u{202E}fed`
/// as "abcdef").
pub fn is_format_char(c: char) -> bool {
    matches!(c as u32,
        0xAD | 0x600..=0x605 | 0x61C | 0x6DD | 0x70F | 0x890..=0x891 | 0x8E2 | 0x180E | 0x200B..=0x200F | 0x202A..=0x202E
        | 0x2060..=0x2064 | 0x2066..=0x206F | 0xFEFF | 0xFFF9..=0xFFFB | 0x110BD | 0x110CD | 0x13430..=0x1343F
        | 0x1BCA0..=0x1BCA3 | 0x1D173..=0x1D17A | 0xE0001 | 0xE0020..=0xE007F)
}

/// Why `name` cannot be a subject name, if it cannot: subjects become folder names (`dataset
/// export`), report rows and Blender labels.
pub fn check_subject_name(name: &str) -> std::result::Result<(), &'static str> {
    if name.is_empty() {
        Err("a subject name cannot be empty")
    } else if name.chars().any(char::is_control) {
        Err("a subject name cannot hold newlines or other control characters")
    } else if name.chars().any(is_format_char) {
        Err(INVISIBLE)
    } else {
        Ok(())
    }
}

/// The metadata's name lists and per-file fields, checked as a whole: each name valid and
/// unique within its list (a subject twice would split one person's data across two indices),
/// `image_size` positive. `path` names the file in the error.
pub fn check_meta(path: &Path, meta: &DatasetMeta) -> Result<()> {
    let at = |field: &str, i: usize| Some(format!("metadata '{field}[{i}]'"));
    for (field, names, check) in [
        ("expressions", &meta.expressions, check_expression_name as fn(&str) -> std::result::Result<(), &'static str>),
        ("subjects", &meta.subjects, check_subject_name),
        ("sequences", &meta.sequences, check_subject_name),
    ] {
        let mut first = std::collections::HashMap::new();
        for (i, name) in names.iter().enumerate() {
            check(name).map_err(|why| Error::format(path, at(field, i), format!("{name:?}: {why}")))?;
            if let Some(j) = first.insert(name.as_str(), i) {
                return Err(Error::format(path, at(field, i), format!("{name:?} is also {field}[{j}]: names in a dataset are unique")));
            }
        }
    }
    if let Some(size) = meta.image_size {
        if size.contains(&0) {
            return Err(Error::format(path, Some("metadata 'image_size'".into()), format!("{size:?}: an image is at least 1×1 pixels")));
        }
    }
    Ok(())
}

/// The JSON metadata of a dataset file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetMeta {
    pub format: String,
    pub version: u32,
    pub unit: Unit,
    /// Blendweight names in vector order. `neutral` is the zero vector, not an entry.
    pub expressions: Vec<String>,
    pub subjects: Vec<String>,
    pub splits: Splits,
    /// Names of dynamic sequences (indices stored per sample).
    #[serde(default)]
    pub sequences: Vec<String>,
    /// The seed that generated or split the data, if any.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Landmark layout name, e.g. "ibug68", when samples carry 2D landmarks.
    #[serde(default)]
    pub landmark_layout: Option<String>,
    /// Width and height in pixels of the images landmarks refer to.
    #[serde(default)]
    pub image_size: Option<[u32; 2]>,
    /// Provenance: generator parameters, importer and folder, ground truth, … (free-form).
    #[serde(default)]
    pub source: serde_json::Value,
}

impl DatasetMeta {
    pub fn new(unit: Unit, expressions: Vec<String>, subjects: Vec<String>, splits: Splits) -> Self {
        DatasetMeta {
            format: FORMAT.into(),
            version: FORMAT_VERSION,
            unit,
            expressions,
            subjects,
            splits,
            sequences: Vec::new(),
            seed: None,
            landmark_layout: None,
            image_size: None,
            source: serde_json::Value::Null,
        }
    }
}

/// A pinhole camera: intrinsics (fx, fy, cx, cy) in pixels and a row-major world→camera matrix.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    pub intrinsics: [f32; 4],
    pub world_to_camera: [f32; 16],
}

impl Camera {
    fn to_row(self) -> [f32; 20] {
        let mut r = [0.0; 20];
        r[..4].copy_from_slice(&self.intrinsics);
        r[4..].copy_from_slice(&self.world_to_camera);
        r
    }
    fn from_row(r: &[f32]) -> Self {
        Camera { intrinsics: r[..4].try_into().unwrap(), world_to_camera: r[4..20].try_into().unwrap() }
    }
}

/// What is fixed for the whole file: template topology, R, mean albedo, counts.
#[derive(Clone, Debug)]
pub struct DatasetHeader {
    pub meta: DatasetMeta,
    /// R: the mean neutral, (V, 3).
    pub reference: Vec<[f32; 3]>,
    /// Mean linear albedo (V, 3); `None` for geometry-only datasets.
    pub mean_albedo: Option<Vec<[f32; 3]>>,
    pub triangles: Vec<[u32; 3]>,
    pub uvs: Vec<[f32; 2]>,
    pub triangle_uvs: Vec<[u32; 3]>,
    /// Template vertex of each landmark (layout in `meta.landmark_layout`).
    pub landmark_vertices: Option<Vec<u32>>,
    pub sample_count: usize,
    /// How many samples carry a ground-truth albedo texture (0: none).
    pub texture_count: usize,
    /// Side of the square textures in pixels.
    pub texture_size: usize,
}

/// One registered face: a static expression (`sequence == -1`) or a dynamic frame.
#[derive(Clone, Debug)]
pub struct Sample<'a> {
    pub subject: u32,
    pub sequence: i32,
    pub frame: i32,
    pub blendweights: &'a [f32],
    /// Absolute positions in canonical space (V, 3).
    pub positions: &'a [[f32; 3]],
    /// Linear albedo (V, 3); required when the header has a mean albedo.
    pub albedo: Option<&'a [[f32; 3]]>,
    /// Residual of the linear blendshape fit (dynamic frames; 0 for static shapes).
    pub linear_fit_residual: f32,
    /// Projected landmarks in pixels, required when the header has landmark vertices.
    pub landmarks: Option<&'a [[f32; 2]]>,
    pub camera: Option<Camera>,
    /// Ground-truth albedo texture, sRGB 8-bit, top row first, T×T×3.
    pub texture: Option<&'a [u8]>,
}

fn specs(h: &DatasetHeader) -> Vec<TensorSpec> {
    let (v, n, e) = (h.reference.len(), h.sample_count, h.meta.expressions.len());
    let mut s = vec![
        TensorSpec::new("reference", DType::F32, &[v, 3]),
        TensorSpec::new("uvs", DType::F32, &[h.uvs.len(), 2]),
        TensorSpec::new("triangles", DType::I32, &[h.triangles.len(), 3]),
        TensorSpec::new("triangle_uvs", DType::I32, &[h.triangle_uvs.len(), 3]),
        TensorSpec::new("displacements", DType::F32, &[n, v, 3]),
        TensorSpec::new("blendweights", DType::F32, &[n, e]),
        TensorSpec::new("subject", DType::I32, &[n]),
        TensorSpec::new("sequence", DType::I32, &[n]),
        TensorSpec::new("frame", DType::I32, &[n]),
        TensorSpec::new("linear_fit_residual", DType::F32, &[n]),
        TensorSpec::new("camera", DType::F32, &[n, 20]),
    ];
    if h.mean_albedo.is_some() {
        s.push(TensorSpec::new("mean_albedo", DType::F32, &[v, 3]));
        s.push(TensorSpec::new("albedo_deltas", DType::F32, &[n, v, 3]));
    }
    if let Some(lv) = &h.landmark_vertices {
        s.push(TensorSpec::new("landmark_vertices", DType::I32, &[lv.len()]));
        s.push(TensorSpec::new("landmarks", DType::F32, &[n, lv.len(), 2]));
    }
    if h.texture_count > 0 {
        s.push(TensorSpec::new("texture_sample", DType::I32, &[h.texture_count]));
        s.push(TensorSpec::new("textures", DType::U8, &[h.texture_count, h.texture_size, h.texture_size, 3]));
    }
    s
}

/// Each sample's sequence index names one of the metadata's sequences (−1: static), a dynamic
/// frame has a frame number, and a camera row is either all NaN (no camera) or finite with
/// positive focal lengths.
fn check_samples(path: &Path, meta: &DatasetMeta, sequence: &[i32], frame: &[i32], camera: &[f32]) -> Result<()> {
    let at = |name: &str, i: usize| Some(format!("tensor '{name}' [{i}]"));
    for (i, (&q, &f)) in sequence.iter().zip(frame).enumerate() {
        if q < -1 || q >= 0 && q as usize >= meta.sequences.len() {
            return Err(Error::format(path, at("sequence", i), format!("sequence index {q} out of range -1..{} (metadata 'sequences' has {})", meta.sequences.len(), meta.sequences.len())));
        }
        if q >= 0 && f < 0 {
            return Err(Error::format(path, at("frame", i), format!("frame {f} of a dynamic sample (sequence {q}): frame numbers are 0 or more")));
        }
    }
    for (i, row) in camera.chunks_exact(20).enumerate() {
        if let Some((k, why)) = camera_problem(row) {
            return Err(Error::format(path, Some(format!("tensor 'camera' [{i}, {k}]")), why));
        }
    }
    Ok(())
}

/// What is wrong with a stored camera row (fx, fy, cx, cy, world→camera 4×4), if anything, and
/// at which column: all NaN is "no camera"; otherwise every value finite, focal lengths positive.
fn camera_problem(row: &[f32]) -> Option<(usize, String)> {
    if row.iter().all(|v| v.is_nan()) {
        return None;
    }
    if let Some(k) = row.iter().position(|v| !v.is_finite()) {
        return Some((k, format!("{}: a camera is all finite, or all NaN for none", row[k])));
    }
    row[..2].iter().position(|&f| f <= 0.0).map(|k| (k, format!("focal length {}: it must be positive", row[k])))
}

fn check_finite(path: &Path, what: &str, index: usize, values: &[f32]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::format(path, Some(format!("sample {index}, {what}[{i}]")), format!("value {} is not finite", values[i]))),
    }
}

/// Writes a dataset file sample by sample; nothing appears at `path` until [`finish`](Self::finish).
pub struct DatasetWriter {
    path: PathBuf,
    file: StreamingTensorFile,
    reference: Vec<[f32; 3]>,
    mean_albedo: Option<Vec<[f32; 3]>>,
    landmark_count: Option<usize>,
    texture_count: usize,
    texture_bytes: usize,
    expressions: usize,
    subjects: usize,
    written: usize,
    textures_written: usize,
    sample_count: usize,
    /// Whether the file records each sample's true blendweights (`true_blendweights`, (N, E)).
    true_blendweights: bool,
}

impl DatasetWriter {
    pub fn create(path: &Path, header: DatasetHeader) -> Result<Self> {
        Self::create_with(path, header, false)
    }

    /// A writer that also records each sample's true blendweights (the tensor
    /// `true_blendweights`): a generator that knows them pushes every dynamic frame with
    /// [`push_with_true_blendweights`](Self::push_with_true_blendweights); a static sample's are
    /// its blendweights.
    pub fn create_with_true_blendweights(path: &Path, header: DatasetHeader) -> Result<Self> {
        Self::create_with(path, header, true)
    }

    fn create_with(path: &Path, header: DatasetHeader, true_blendweights: bool) -> Result<Self> {
        let v = header.reference.len();
        let bad = |field: &str, value: String, msg: &str| Err(Error::invalid(field, value, msg));
        if v == 0 {
            return bad("reference", "0 vertices".into(), "the template has no vertices");
        }
        if let Some(m) = &header.mean_albedo {
            if m.len() != v {
                return bad("mean_albedo", format!("{} vertices", m.len()), "must match the reference mesh");
            }
        }
        if let Some(t) = header.triangles.iter().flatten().find(|&&i| i as usize >= v) {
            return bad("triangles", t.to_string(), "vertex index out of range");
        }
        if !header.triangle_uvs.is_empty() && header.triangle_uvs.len() != header.triangles.len() {
            return bad("triangle_uvs", header.triangle_uvs.len().to_string(), "needs one entry per triangle");
        }
        if let Some(t) = header.triangle_uvs.iter().flatten().find(|&&i| i as usize >= header.uvs.len()) {
            return bad("triangle_uvs", t.to_string(), "uv index out of range");
        }
        let names = &header.meta.expressions;
        if names.iter().any(|n| n == "neutral") {
            return bad("expressions", "neutral".into(), "neutral is the zero blendweight vector, not an entry");
        }
        check_meta(path, &header.meta)?;
        check_finite(path, "reference", 0, bytemuck::cast_slice(&header.reference))?;
        let mut meta = BTreeMap::new();
        meta.insert(META_KEY.to_string(), serde_json::to_string(&header.meta).expect("meta serialises"));
        let mut tensors = specs(&header);
        if true_blendweights {
            tensors.push(TensorSpec::new(TRUE_BLENDWEIGHTS, DType::F32, &[header.sample_count, names.len()]));
        }
        let file = StreamingTensorFile::create(path, tensors, &meta)?;
        file.write("reference", 0, bytemuck::cast_slice(&header.reference))?;
        file.write("uvs", 0, bytemuck::cast_slice(&header.uvs))?;
        file.write("triangles", 0, bytemuck::cast_slice(&header.triangles))?;
        file.write("triangle_uvs", 0, bytemuck::cast_slice(&header.triangle_uvs))?;
        if let Some(m) = &header.mean_albedo {
            file.write("mean_albedo", 0, bytemuck::cast_slice(m))?;
        }
        if let Some(lv) = &header.landmark_vertices {
            if let Some(bad_v) = lv.iter().find(|&&i| i as usize >= v) {
                return Err(Error::invalid("landmark_vertices", bad_v, "vertex index out of range"));
            }
            file.write("landmark_vertices", 0, bytemuck::cast_slice(lv))?;
        }
        Ok(DatasetWriter {
            path: path.to_path_buf(),
            file,
            landmark_count: header.landmark_vertices.as_ref().map(Vec::len),
            texture_count: header.texture_count,
            texture_bytes: header.texture_size * header.texture_size * 3,
            expressions: header.meta.expressions.len(),
            subjects: header.meta.subjects.len(),
            reference: header.reference,
            mean_albedo: header.mean_albedo,
            written: 0,
            textures_written: 0,
            sample_count: header.sample_count,
            true_blendweights,
        })
    }

    /// Appends one sample; returns its index.
    pub fn push(&mut self, s: &Sample) -> Result<usize> {
        self.push_with_true_blendweights(s, None)
    }

    /// Appends one sample with its true blendweights (`None`: its blendweights are the truth, as
    /// for a static sample); returns its index. A writer made by [`create`](Self::create) refuses
    /// true weights it cannot record, one made by
    /// [`create_with_true_blendweights`](Self::create_with_true_blendweights) a dynamic frame
    /// without them.
    pub fn push_with_true_blendweights(&mut self, s: &Sample, true_blendweights: Option<&[f32]>) -> Result<usize> {
        let i = self.written;
        let at = |what: &str| Some(format!("sample {i}, {what}"));
        if i >= self.sample_count {
            return Err(Error::invalid("sample", i, format!("the header declared {} samples", self.sample_count)));
        }
        if s.positions.len() != self.reference.len() {
            return Err(Error::format(&self.path, at("positions"), format!("{} vertices, the template has {}", s.positions.len(), self.reference.len())));
        }
        if s.blendweights.len() != self.expressions {
            return Err(Error::format(&self.path, at("blendweights"), format!("{} weights, the dataset has {} expressions", s.blendweights.len(), self.expressions)));
        }
        if s.subject as usize >= self.subjects {
            return Err(Error::format(&self.path, at("subject"), format!("index {} but {} subjects", s.subject, self.subjects)));
        }
        check_finite(&self.path, "positions", i, bytemuck::cast_slice(s.positions))?;
        check_finite(&self.path, "blendweights", i, s.blendweights)?;
        if let Some((k, why)) = s.camera.and_then(|c| camera_problem(&c.to_row())) {
            return Err(Error::format(&self.path, at(&format!("camera [{k}]")), why));
        }
        let truth = match (self.true_blendweights, true_blendweights) {
            (false, None) => None,
            (false, Some(_)) => return Err(Error::format(&self.path, at(TRUE_BLENDWEIGHTS), "given, but the writer was not created to record true blendweights")),
            (true, Some(t)) => Some(t),
            (true, None) if s.sequence < 0 => Some(s.blendweights),
            (true, None) => return Err(Error::format(&self.path, at(TRUE_BLENDWEIGHTS), "missing for a dynamic frame, but the dataset records true blendweights")),
        };
        if let Some(t) = truth {
            if t.len() != self.expressions {
                return Err(Error::format(&self.path, at(TRUE_BLENDWEIGHTS), format!("{} weights, the dataset has {} expressions", t.len(), self.expressions)));
            }
            check_finite(&self.path, TRUE_BLENDWEIGHTS, i, t)?;
        }
        let d: Vec<[f32; 3]> = s.positions.iter().zip(&self.reference).map(|(p, r)| [p[0] - r[0], p[1] - r[1], p[2] - r[2]]).collect();
        let row = |n: usize| n * i;
        self.file.write("displacements", row(self.reference.len() * 12), bytemuck::cast_slice(&d))?;
        self.file.write("blendweights", row(self.expressions * 4), bytemuck::cast_slice(s.blendweights))?;
        if let Some(t) = truth {
            self.file.write(TRUE_BLENDWEIGHTS, row(self.expressions * 4), bytemuck::cast_slice(t))?;
        }
        self.file.write("subject", row(4), &(s.subject as i32).to_le_bytes())?;
        self.file.write("sequence", row(4), &s.sequence.to_le_bytes())?;
        self.file.write("frame", row(4), &s.frame.to_le_bytes())?;
        self.file.write("linear_fit_residual", row(4), &s.linear_fit_residual.to_le_bytes())?;
        let cam = s.camera.map(Camera::to_row).unwrap_or([f32::NAN; 20]);
        self.file.write("camera", row(80), bytemuck::cast_slice(&cam))?;
        if let Some(mean) = &self.mean_albedo {
            let albedo = s.albedo.ok_or_else(|| Error::format(&self.path, at("albedo"), "missing, but the dataset has albedo"))?;
            if albedo.len() != mean.len() {
                return Err(Error::format(&self.path, at("albedo"), format!("{} vertices, the template has {}", albedo.len(), mean.len())));
            }
            check_finite(&self.path, "albedo", i, bytemuck::cast_slice(albedo))?;
            let t: Vec<[f32; 3]> = albedo.iter().zip(mean).map(|(a, m)| [a[0] - m[0], a[1] - m[1], a[2] - m[2]]).collect();
            self.file.write("albedo_deltas", row(mean.len() * 12), bytemuck::cast_slice(&t))?;
        }
        if let Some(count) = self.landmark_count {
            let lm = s.landmarks.ok_or_else(|| Error::format(&self.path, at("landmarks"), "missing, but the dataset has landmarks"))?;
            if lm.len() != count {
                return Err(Error::format(&self.path, at("landmarks"), format!("{} points, expected {count}", lm.len())));
            }
            self.file.write("landmarks", row(count * 8), bytemuck::cast_slice(lm))?;
        }
        if let Some(tex) = s.texture {
            let t = self.textures_written;
            if t >= self.texture_count {
                return Err(Error::format(&self.path, at("texture"), format!("more textures than the {} declared", self.texture_count)));
            }
            if tex.len() != self.texture_bytes {
                return Err(Error::format(&self.path, at("texture"), format!("{} bytes, expected {}", tex.len(), self.texture_bytes)));
            }
            self.file.write("textures", t * self.texture_bytes, tex)?;
            self.file.write("texture_sample", t * 4, &(i as i32).to_le_bytes())?;
            self.textures_written += 1;
        }
        self.written += 1;
        Ok(i)
    }

    pub fn finish(self) -> Result<()> {
        if self.written != self.sample_count || self.textures_written != self.texture_count {
            return Err(Error::invalid(
                "dataset",
                format!("{} samples, {} textures written", self.written, self.textures_written),
                format!("the header declared {} samples and {} textures", self.sample_count, self.texture_count),
            ));
        }
        self.file.finish()
    }
}

/// A dataset file, memory-mapped. Small per-sample arrays are copied on open; displacements,
/// albedo and textures are read from the mapping on demand.
#[derive(Debug)]
pub struct Dataset {
    file: TensorFile,
    meta: DatasetMeta,
    vertex_count: usize,
    sample_count: usize,
    subject: Vec<u32>,
    sequence: Vec<i32>,
    frame: Vec<i32>,
    /// sample → index into `textures`, or -1
    texture_of: Vec<i32>,
    neutral_of: Vec<Option<usize>>,
    /// Dynamic frame → true blendweights, from the `source.sequences[].true_blendweights`
    /// metadata of files written before the `true_blendweights` tensor.
    recorded_true_blendweights: std::collections::HashMap<usize, Vec<f32>>,
}

impl Dataset {
    /// Opens a dataset memory-mapped: the header and small arrays are read, the rest on demand.
    pub fn open(path: &Path) -> Result<Self> {
        Self::from_file(path, TensorFile::open(path)?)
    }

    /// Opens a dataset read wholly into memory, for long runs (training, evaluation): a file
    /// rewritten in place meanwhile (by `cp`, not sdfm's rename) cannot then kill the run with a
    /// SIGBUS from its mapping. Maps it instead when the memory cannot be reserved.
    pub fn open_in_memory(path: &Path) -> Result<Self> {
        Self::from_file(path, TensorFile::read(path)?)
    }

    fn from_file(path: &Path, file: TensorFile) -> Result<Self> {
        let meta: DatasetMeta = file.metadata_json(META_KEY)?;
        if meta.format != FORMAT {
            return Err(Error::format(path, Some("metadata 'format'".into()), format!("is '{}', expected '{FORMAT}'", meta.format)));
        }
        if meta.version != FORMAT_VERSION {
            return Err(Error::format(
                path,
                Some("metadata 'version'".into()),
                format!("is {}, this sdfm reads version {FORMAT_VERSION}; rebuild the dataset with this sdfm", meta.version),
            ));
        }
        let v = file.shape("reference").map(|s| s[0]).ok_or_else(|| Error::format(path, Some("tensor 'reference'".into()), "missing"))?;
        let n = file.shape("displacements").map(|s| s[0]).ok_or_else(|| Error::format(path, Some("tensor 'displacements'".into()), "missing"))?;
        let e = meta.expressions.len();
        file.f32s("reference", &[Some(v), Some(3)])?;
        file.f32s("displacements", &[Some(n), Some(v), Some(3)])?;
        file.f32s("blendweights", &[Some(n), Some(e)])?;
        if file.has(TRUE_BLENDWEIGHTS) {
            file.f32s(TRUE_BLENDWEIGHTS, &[Some(n), Some(e)])?;
        }
        let uv_count = file.shape("uvs").map(|s| s[0]).unwrap_or(0);
        file.f32s("uvs", &[Some(uv_count), Some(2)])?;
        let tri = file.i32s("triangles", &[None, Some(3)])?;
        if let Some(bad) = tri.iter().find(|&&i| i < 0 || i as usize >= v) {
            return Err(Error::format(path, Some("tensor 'triangles'".into()), format!("vertex index {bad} out of range 0..{v}")));
        }
        let tri_uv = file.i32s("triangle_uvs", &[None, Some(3)])?;
        if let Some(bad) = tri_uv.iter().find(|&&i| i < 0 || i as usize >= uv_count) {
            return Err(Error::format(path, Some("tensor 'triangle_uvs'".into()), format!("uv index {bad} out of range 0..{uv_count}")));
        }
        let subject_i = file.i32s("subject", &[Some(n)])?;
        if let Some(bad) = subject_i.iter().find(|&&s| s < 0 || s as usize >= meta.subjects.len()) {
            return Err(Error::format(path, Some("tensor 'subject'".into()), format!("subject index {bad} out of range 0..{}", meta.subjects.len())));
        }
        let mut split_of: Vec<Option<&str>> = vec![None; meta.subjects.len()];
        for (split, ids) in [("train", &meta.splits.train), ("validation", &meta.splits.validation), ("test", &meta.splits.test)] {
            for &s in ids.iter() {
                let Some(slot) = split_of.get_mut(s as usize) else {
                    return Err(Error::format(path, Some(format!("metadata 'splits.{split}'")), format!("subject {s} out of range")));
                };
                // A subject in two splits reports validation on its own training data.
                if let Some(other) = slot.replace(split) {
                    return Err(Error::format(path, Some(format!("metadata 'splits.{split}'")), format!("subject {s} ('{}') is also in splits.{other}", meta.subjects[s as usize])));
                }
            }
        }
        let subject: Vec<u32> = subject_i.iter().map(|&s| s as u32).collect();
        let sequence = file.i32s("sequence", &[Some(n)])?.to_vec();
        let frame = file.i32s("frame", &[Some(n)])?.to_vec();
        file.f32s("linear_fit_residual", &[Some(n)])?;
        file.f32s("camera", &[Some(n), Some(20)])?;
        if file.has("mean_albedo") {
            file.f32s("mean_albedo", &[Some(v), Some(3)])?;
            file.f32s("albedo_deltas", &[Some(n), Some(v), Some(3)])?;
        }
        if file.has("landmark_vertices") {
            let lv = file.i32s("landmark_vertices", &[None])?;
            if let Some(bad) = lv.iter().find(|&&i| i < 0 || i as usize >= v) {
                return Err(Error::format(path, Some("tensor 'landmark_vertices'".into()), format!("vertex {bad} out of range")));
            }
            file.f32s("landmarks", &[Some(n), Some(lv.len()), Some(2)])?;
        }
        let mut texture_of = vec![-1; n];
        if file.has("texture_sample") {
            let ts = file.i32s("texture_sample", &[None])?;
            let t = ts.len();
            let size = file.shape("textures").map(|s| s[1]).unwrap_or(0);
            file.u8s("textures", &[Some(t), Some(size), Some(size), Some(3)])?;
            for (k, &s) in ts.iter().enumerate() {
                if s < 0 || s as usize >= n {
                    return Err(Error::format(path, Some("tensor 'texture_sample'".into()), format!("sample {s} out of range")));
                }
                texture_of[s as usize] = k as i32;
            }
        }
        // Every float a trainer or decoder reads must be finite (the camera's NaN rows mean "no
        // camera"): one parallel pass at open, at memory speed, instead of a NaN found deep in
        // training as an eigensolver failure or a subject "without a neutral".
        for name in ["reference", "displacements", "blendweights", TRUE_BLENDWEIGHTS, "uvs", "linear_fit_residual", "mean_albedo", "albedo_deltas", "landmarks"] {
            if file.has(name) {
                let shape = file.shape(name).unwrap_or(&[]).to_vec();
                crate::io::weights::check_finite(path, name, &shape, file.f32s(name, &vec![None; shape.len()])?)?;
            }
        }
        check_meta(path, &meta)?;
        check_samples(path, &meta, &sequence, &frame, file.f32s("camera", &[Some(n), Some(20)])?)?;
        let blend = file.f32s("blendweights", &[Some(n), Some(e)])?;
        let mut neutral_of = vec![None; meta.subjects.len()];
        for i in 0..n {
            if sequence[i] < 0 && blend[i * e..(i + 1) * e].iter().all(|&w| w == 0.0) && neutral_of[subject[i] as usize].is_none() {
                neutral_of[subject[i] as usize] = Some(i);
            }
        }
        let recorded_true_blendweights = if file.has(TRUE_BLENDWEIGHTS) { Default::default() } else { recorded_true_blendweights(path, &meta, n)? };
        Ok(Dataset { file, meta, vertex_count: v, sample_count: n, subject, sequence, frame, texture_of, neutral_of, recorded_true_blendweights })
    }

    pub fn path(&self) -> &Path {
        self.file.path()
    }
    /// What opening the file found of its whole-file checksum (checked then; a corrupt file does
    /// not open): `sdfm dataset info --verify` says it.
    pub fn seal(&self) -> crate::io::tensor_file::Seal {
        self.file.seal()
    }
    pub fn meta(&self) -> &DatasetMeta {
        &self.meta
    }
    pub fn vertex_count(&self) -> usize {
        self.vertex_count
    }
    pub fn sample_count(&self) -> usize {
        self.sample_count
    }
    pub fn expression_count(&self) -> usize {
        self.meta.expressions.len()
    }
    pub fn has_albedo(&self) -> bool {
        self.file.has("mean_albedo")
    }
    pub fn has_landmarks(&self) -> bool {
        self.file.has("landmark_vertices")
    }
    pub fn texture_size(&self) -> Option<usize> {
        self.file.shape("textures").map(|s| s[1])
    }

    fn f32_rows<const K: usize>(&self, name: &str) -> &[[f32; K]] {
        // Shapes were validated in `open`.
        let rank = self.file.shape(name).map_or(0, <[usize]>::len);
        bytemuck::cast_slice(self.file.f32s(name, &vec![None; rank]).expect("validated in open"))
    }

    pub fn reference(&self) -> &[[f32; 3]] {
        self.f32_rows("reference")
    }
    pub fn mean_albedo(&self) -> Option<&[[f32; 3]]> {
        self.has_albedo().then(|| self.f32_rows("mean_albedo"))
    }
    pub fn triangles(&self) -> &[[u32; 3]] {
        bytemuck::cast_slice(self.file.i32s("triangles", &[None, Some(3)]).expect("validated in open"))
    }
    pub fn uvs(&self) -> &[[f32; 2]] {
        self.f32_rows("uvs")
    }
    pub fn triangle_uvs(&self) -> &[[u32; 3]] {
        bytemuck::cast_slice(self.file.i32s("triangle_uvs", &[None, Some(3)]).expect("validated in open"))
    }
    pub fn landmark_vertices(&self) -> Option<&[u32]> {
        self.has_landmarks().then(|| bytemuck::cast_slice(self.file.i32s("landmark_vertices", &[None]).expect("validated in open")))
    }

    /// All displacements, (N, V, 3) flattened: the training data, straight from the mapping.
    pub fn displacements(&self) -> &[f32] {
        self.file.f32s("displacements", &[None, None, None]).expect("validated in open")
    }
    pub fn displacement(&self, i: usize) -> &[[f32; 3]] {
        let v = self.vertex_count;
        bytemuck::cast_slice(&self.displacements()[i * v * 3..(i + 1) * v * 3])
    }
    /// All albedo deltas, (N, V, 3) flattened.
    pub fn albedo_deltas(&self) -> Option<&[f32]> {
        self.has_albedo().then(|| self.file.f32s("albedo_deltas", &[None, None, None]).expect("validated in open"))
    }
    pub fn albedo_delta(&self, i: usize) -> Option<&[[f32; 3]]> {
        let v = self.vertex_count;
        self.albedo_deltas().map(|a| bytemuck::cast_slice(&a[i * v * 3..(i + 1) * v * 3]))
    }
    /// Absolute positions of sample `i` (R + d).
    pub fn positions(&self, i: usize) -> Vec<[f32; 3]> {
        self.reference().iter().zip(self.displacement(i)).map(|(r, d)| [r[0] + d[0], r[1] + d[1], r[2] + d[2]]).collect()
    }
    /// Linear albedo of sample `i` (mean + delta).
    pub fn albedo(&self, i: usize) -> Option<Vec<[f32; 3]>> {
        Some(self.mean_albedo()?.iter().zip(self.albedo_delta(i)?).map(|(m, t)| [m[0] + t[0], m[1] + t[1], m[2] + t[2]]).collect())
    }
    /// All blendweights, (N, E) flattened.
    pub fn all_blendweights(&self) -> &[f32] {
        self.file.f32s("blendweights", &[None, None]).expect("validated in open")
    }
    pub fn blendweights(&self, i: usize) -> &[f32] {
        let e = self.expression_count();
        &self.all_blendweights()[i * e..(i + 1) * e]
    }
    /// The true blendweights of sample `i`: a static sample's blendweights, a dynamic frame's
    /// where the dataset knows them (the built-in database's rig drove it), `None` for a frame
    /// that only has weights fitted to it (captures).
    pub fn true_blendweights(&self, i: usize) -> Option<&[f32]> {
        let e = self.expression_count();
        if self.file.has(TRUE_BLENDWEIGHTS) {
            Some(&self.file.f32s(TRUE_BLENDWEIGHTS, &[None, None]).expect("validated in open")[i * e..(i + 1) * e])
        } else if self.is_static(i) {
            Some(self.blendweights(i))
        } else {
            self.recorded_true_blendweights.get(&i).map(Vec::as_slice)
        }
    }
    pub fn subject(&self, i: usize) -> u32 {
        self.subject[i]
    }
    /// Sequence index of a dynamic frame, `None` for a static expression.
    pub fn sequence(&self, i: usize) -> Option<u32> {
        (self.sequence[i] >= 0).then_some(self.sequence[i] as u32)
    }
    pub fn frame(&self, i: usize) -> Option<u32> {
        (self.frame[i] >= 0).then_some(self.frame[i] as u32)
    }
    pub fn is_static(&self, i: usize) -> bool {
        self.sequence[i] < 0
    }
    pub fn linear_fit_residual(&self, i: usize) -> f32 {
        self.file.f32s("linear_fit_residual", &[None]).expect("validated in open")[i]
    }
    /// The static sample with all-zero blendweights of `subject`.
    pub fn neutral_of(&self, subject: u32) -> Option<usize> {
        self.neutral_of.get(subject as usize).copied().flatten()
    }
    pub fn landmarks(&self, i: usize) -> Option<&[[f32; 2]]> {
        let lv = self.landmark_vertices()?.len();
        let all: &[[f32; 2]] = bytemuck::cast_slice(self.file.f32s("landmarks", &[None, None, None]).expect("validated in open"));
        Some(&all[i * lv..(i + 1) * lv])
    }
    pub fn camera(&self, i: usize) -> Option<Camera> {
        let row = &self.file.f32s("camera", &[None, None]).expect("validated in open")[i * 20..(i + 1) * 20];
        row.iter().all(|v| v.is_finite()).then(|| Camera::from_row(row))
    }
    /// Ground-truth texture of sample `i`, sRGB 8-bit, top row first.
    pub fn texture(&self, i: usize) -> Option<&[u8]> {
        let k = usize::try_from(self.texture_of[i]).ok()?;
        let size = self.texture_size()?;
        let bytes = size * size * 3;
        Some(&self.file.u8s("textures", &[None, None, None, None]).expect("validated in open")[k * bytes..(k + 1) * bytes])
    }
    /// Indices of the samples whose subject is in `split`.
    pub fn samples_in(&self, split: Split) -> Vec<usize> {
        let subjects = self.meta.splits.subjects(split);
        (0..self.sample_count).filter(|&i| subjects.contains(&self.subject[i])).collect()
    }
    /// Indices of the samples of `subject`.
    pub fn samples_of(&self, subject: u32) -> Vec<usize> {
        (0..self.sample_count).filter(|&i| self.subject[i] == subject).collect()
    }
    /// The static sample of `subject` that is one-hot on expression `e`.
    pub fn one_hot_sample(&self, subject: u32, e: usize) -> Option<usize> {
        self.samples_of(subject).into_iter().find(|&i| self.is_static(i) && self.blendweights(i).iter().enumerate().all(|(k, &w)| if k == e { w == 1.0 } else { w == 0.0 }))
    }
}

/// The true weights older files of the built-in database keep in their metadata, per sequence
/// (`source.sequences[]` entries with `first_sample` and `true_blendweights`), by sample index.
fn recorded_true_blendweights(path: &Path, meta: &DatasetMeta, n: usize) -> Result<std::collections::HashMap<usize, Vec<f32>>> {
    let mut out = std::collections::HashMap::new();
    let Some(recorded) = meta.source.get("sequences").and_then(|s| s.as_array()) else { return Ok(out) };
    for (q, entry) in recorded.iter().enumerate() {
        let (Some(first), Some(rows)) = (entry.get("first_sample").and_then(|f| f.as_u64()), entry.get("true_blendweights")) else { continue };
        let field = || Some(format!("metadata 'source.sequences[{q}].true_blendweights'"));
        let rows: Vec<Vec<f32>> = serde_json::from_value(rows.clone()).map_err(|e| Error::format(path, field(), e.to_string()))?;
        for (f, row) in rows.into_iter().enumerate() {
            let i = first as usize + f;
            if i >= n || row.len() != meta.expressions.len() || row.iter().any(|w| !w.is_finite()) {
                return Err(Error::format(path, field(), format!("frame {f} (sample {i}): expected {} finite weights of one of the {n} samples", meta.expressions.len())));
            }
            out.insert(i, row);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A two-subject, three-vertex dataset with albedo, landmarks and one texture.
    pub(crate) fn tiny(path: &Path) -> Result<()> {
        let reference = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let meta = DatasetMeta::new(Unit::Mm, vec!["smile".into()], vec!["a".into(), "b".into()], Splits { train: vec![0], validation: vec![], test: vec![1] });
        let header = DatasetHeader {
            meta,
            reference: reference.clone(),
            mean_albedo: Some(vec![[0.5; 3]; 3]),
            triangles: vec![[0, 1, 2]],
            uvs: vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
            triangle_uvs: vec![[0, 1, 2]],
            landmark_vertices: Some(vec![0, 2]),
            sample_count: 4,
            texture_count: 1,
            texture_size: 2,
        };
        let mut w = DatasetWriter::create(path, header)?;
        for s in 0..2u32 {
            for (k, b) in [[0.0f32], [1.0]].iter().enumerate() {
                let p: Vec<[f32; 3]> = reference.iter().map(|r| [r[0] + s as f32, r[1] + k as f32, r[2]]).collect();
                let tex = [9u8; 12];
                w.push(&Sample {
                    subject: s,
                    sequence: -1,
                    frame: -1,
                    blendweights: b,
                    positions: &p,
                    albedo: Some(&[[0.6; 3]; 3]),
                    linear_fit_residual: 0.0,
                    landmarks: Some(&[[1.0, 2.0], [3.0, 4.0]]),
                    camera: None,
                    texture: (s == 1 && k == 1).then_some(&tex[..]),
                })?;
            }
        }
        w.finish()
    }

    #[test]
    fn write_then_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.sdfmdata");
        tiny(&path).unwrap();
        let d = Dataset::open(&path).unwrap();
        assert_eq!((d.vertex_count(), d.sample_count(), d.expression_count()), (3, 4, 1));
        assert_eq!(d.positions(3)[1], [2.0, 1.0, 0.0]);
        assert_eq!(d.displacement(3)[1], [1.0, 1.0, 0.0]);
        assert!((d.albedo(2).unwrap()[0][0] - 0.6).abs() < 1e-6);
        assert_eq!(d.blendweights(1), &[1.0]);
        assert_eq!(d.neutral_of(1), Some(2));
        assert_eq!(d.samples_in(Split::Test), vec![2, 3]);
        assert_eq!(d.landmarks(1).unwrap()[1], [3.0, 4.0]);
        assert_eq!(d.texture(3).unwrap(), &[9u8; 12]);
        assert!(d.texture(0).is_none());
        assert!(d.camera(0).is_none());
        assert_eq!(d.triangles(), &[[0, 1, 2]]);
    }

    /// `bytes` (a tensor file) with the `k`-th f32 of tensor `name` set to `value`, resealed (what
    /// is tested is the value, not the checksum).
    pub(crate) fn poke_f32(bytes: &mut [u8], name: &str, k: usize, value: f32) {
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
        let at = 8 + n + header[name]["data_offsets"][0].as_u64().unwrap() as usize + 4 * k;
        bytes[at..at + 4].copy_from_slice(&value.to_le_bytes());
        crate::io::tensor_file::reseal(bytes);
    }

    #[test]
    fn a_dataset_opened_in_memory_survives_being_overwritten_in_place_during_a_run() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.sdfmdata");
        crate::dataset::testing::write(&path, 4, 3, true);
        let d = Dataset::open_in_memory(&path).unwrap();
        let before: Vec<[f32; 3]> = d.displacement(d.sample_count() - 1).to_vec();
        // `cp small.sdfmdata d.sdfmdata` during training: same inode, truncated. With the mapping
        // the next validation read was a SIGBUS (exit 135).
        std::fs::write(&path, b"not a dataset any more").unwrap();
        assert_eq!(d.displacement(d.sample_count() - 1), &before[..]);
        assert_eq!(d.seal(), crate::io::tensor_file::Seal::Checked);
    }

    #[test]
    fn non_finite_values_are_refused_at_open_naming_file_tensor_and_index() {
        let dir = tempfile::tempdir().unwrap();
        let good = dir.path().join("good.sdfmdata");
        crate::dataset::testing::write(&good, 4, 3, true);
        let bytes = std::fs::read(&good).unwrap();
        let v = Dataset::open(&good).unwrap().vertex_count();
        for (name, k, value, index) in [
            ("displacements", 2 * v * 3 + 5 * 3 + 1, f32::NAN, format!("[2, 5, 1]")),
            ("blendweights", 1, f32::INFINITY, "[0, 1]".to_string()),
            ("reference", 0, f32::NAN, "[0, 0]".to_string()),
            ("albedo_deltas", 7, f32::NEG_INFINITY, "[0, 2, 1]".to_string()),
        ] {
            let mut b = bytes.clone();
            poke_f32(&mut b, name, k, value);
            let path = dir.path().join(format!("{name}.sdfmdata"));
            std::fs::write(&path, b).unwrap();
            let e = Dataset::open(&path).unwrap_err().to_string();
            assert!(e.contains(&format!("{name}.sdfmdata")) && e.contains(&format!("tensor '{name}'")) && e.contains(&index) && e.contains("not finite"), "{e}");
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { cases: std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(64), ..Default::default() })]

        /// Values, not bytes: any float of any tensor set to a hostile value gives an error
        /// naming the file, tensor and index when it is not finite, and a readable dataset
        /// otherwise (the file resealed: the checksum has its own tests).
        #[test]
        fn hostile_values_in_any_tensor(which in 0usize..6, at in proptest::prelude::any::<proptest::sample::Index>(), value in proptest::sample::select(vec![f32::NAN, -f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::MAX, -0.0, 1e-45, 1e30])) {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("d.sdfmdata");
            crate::dataset::testing::write(&path, 3, 2, true);
            let name = ["reference", "displacements", "blendweights", "mean_albedo", "albedo_deltas", "linear_fit_residual"][which];
            let count: usize = Dataset::open(&path).unwrap().file.shape(name).unwrap().iter().product();
            let mut bytes = std::fs::read(&path).unwrap();
            poke_f32(&mut bytes, name, at.index(count), value);
            std::fs::write(&path, bytes).unwrap();
            match Dataset::open(&path) {
                Err(e) => {
                    let e = e.to_string();
                    proptest::prop_assert!(!value.is_finite() && e.contains("d.sdfmdata") && e.contains(name) && e.contains("not finite"), "{}", e);
                }
                Ok(d) => {
                    proptest::prop_assert!(value.is_finite());
                    proptest::prop_assert_eq!(d.seal(), crate::io::tensor_file::Seal::Checked);
                }
            }
        }
    }

    /// Issue 37: every way of tampering with a dataset (a data byte, the unit, two tensor entries
    /// swapped, truncation) is refused by every open; a dataset without the checksum opens with a
    /// warning naming it.
    #[test]
    fn a_tampered_dataset_is_refused_by_every_open_and_an_unsealed_one_warns() {
        use crate::io::tensor_file::{tampered, without_checksum, Seal};
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.sdfmdata");
        crate::dataset::testing::write(&path, 4, 3, false);
        assert_eq!(Dataset::open(&path).unwrap().seal(), Seal::Checked);
        let good = std::fs::read(&path).unwrap();
        let bad = dir.path().join("bad.sdfmdata");
        for (case, bytes) in tampered(&good, |m| m["unit"] = "m".into()) {
            std::fs::write(&bad, &bytes).unwrap();
            for e in [Dataset::open(&bad).unwrap_err(), Dataset::open_in_memory(&bad).unwrap_err(), crate::dataset::summary::info(&bad).unwrap_err()] {
                let e = e.to_string();
                assert!(e.contains("bad.sdfmdata") && (case == "truncated" || e.contains("'file_crc32'") && e.contains("corrupt")), "{case}: {e}");
            }
        }
        std::fs::write(&bad, without_checksum(&good)).unwrap();
        let (d, warned) = crate::progress::collecting_warnings(|| Dataset::open_in_memory(&bad).unwrap());
        assert_eq!((d.seal(), d.sample_count()), (Seal::Unverified, Dataset::open(&path).unwrap().sample_count()));
        assert!(warned.len() == 1 && warned[0].contains("bad.sdfmdata") && warned[0].contains("unverified"), "{warned:?}");
    }

    #[test]
    fn bad_samples_are_rejected_and_nothing_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.sdfmdata");
        let meta = DatasetMeta::new(Unit::Mm, vec!["smile".into()], vec!["a".into()], Splits::default());
        let header = DatasetHeader {
            meta,
            reference: vec![[0.0; 3]; 3],
            mean_albedo: None,
            triangles: vec![[0, 1, 2]],
            uvs: vec![],
            triangle_uvs: vec![],
            landmark_vertices: None,
            sample_count: 2,
            texture_count: 0,
            texture_size: 0,
        };
        let mut w = DatasetWriter::create(&path, header.clone()).unwrap();
        let base = Sample {
            subject: 0,
            sequence: -1,
            frame: -1,
            blendweights: &[0.0],
            positions: &[[0.0; 3]; 3],
            albedo: None,
            linear_fit_residual: 0.0,
            landmarks: None,
            camera: None,
            texture: None,
        };
        let nan = [[f32::NAN, 0.0, 0.0], [0.0; 3], [0.0; 3]];
        let err = w.push(&Sample { positions: &nan, ..base.clone() }).unwrap_err().to_string();
        assert!(err.contains("bad.sdfmdata") && err.contains("not finite"), "{err}");
        let err = w.push(&Sample { positions: &[[0.0; 3]; 2], ..base.clone() }).unwrap_err().to_string();
        assert!(err.contains("2 vertices") && err.contains("3"), "{err}");
        assert!(w.push(&Sample { blendweights: &[0.0, 1.0], ..base.clone() }).is_err());
        w.push(&base).unwrap();
        assert!(w.finish().is_err(), "finish accepted a missing sample");
        assert!(!path.exists());
        let mut dup = header;
        dup.meta.expressions = vec!["smile".into(), "smile".into()];
        assert!(DatasetWriter::create(&path, dup.clone()).err().unwrap().to_string().contains("\"smile\" is also expressions[0]"));
        dup.meta.expressions = vec!["neutral".into()];
        assert!(DatasetWriter::create(&path, dup).err().unwrap().to_string().contains("neutral"));
    }

    /// A one-expression dataset of a static neutral and two dynamic frames, written with true
    /// blendweights `truth` for the frames (or without the tensor, the older way, when `None`).
    fn with_frames(path: &Path, truth: Option<[[f32; 1]; 2]>, source: serde_json::Value) -> Result<()> {
        let mut meta = DatasetMeta::new(Unit::Mm, vec!["smile".into()], vec!["a".into()], Splits::default());
        meta.sequences = vec!["talk".into()];
        meta.source = source;
        let header = DatasetHeader { meta, reference: vec![[0.0; 3]; 3], mean_albedo: None, triangles: vec![[0, 1, 2]], uvs: vec![], triangle_uvs: vec![], landmark_vertices: None, sample_count: 3, texture_count: 0, texture_size: 0 };
        let mut w = if truth.is_some() { DatasetWriter::create_with_true_blendweights(path, header)? } else { DatasetWriter::create(path, header)? };
        let base = Sample { subject: 0, sequence: -1, frame: -1, blendweights: &[0.0], positions: &[[0.0; 3]; 3], albedo: None, linear_fit_residual: 0.0, landmarks: None, camera: None, texture: None };
        w.push(&base)?;
        for f in 0..2 {
            w.push_with_true_blendweights(&Sample { sequence: 0, frame: f, blendweights: &[0.4], ..base.clone() }, truth.as_ref().map(|t| &t[f as usize][..]))?;
        }
        w.finish()
    }

    #[test]
    fn true_blendweights_come_from_the_tensor_or_older_files_metadata_and_fitted_only_frames_have_none() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.sdfmdata");
        with_frames(&path, Some([[0.5], [0.75]]), serde_json::Value::Null).unwrap();
        let d = Dataset::open(&path).unwrap();
        assert_eq!((d.true_blendweights(0), d.true_blendweights(1), d.true_blendweights(2)), (Some(&[0.0][..]), Some(&[0.5][..]), Some(&[0.75][..])));
        assert_eq!(d.blendweights(2), &[0.4]);
        // Fitted-only captures: statics know their weights, frames do not.
        with_frames(&path, None, serde_json::Value::Null).unwrap();
        let d = Dataset::open(&path).unwrap();
        assert_eq!((d.true_blendweights(0), d.true_blendweights(1)), (Some(&[0.0][..]), None));
        // Files written before the tensor keep them per sequence in `source`.
        with_frames(&path, None, serde_json::json!({"sequences": [{"name": "talk", "first_sample": 1, "true_blendweights": [[0.25], [1.0]]}]})).unwrap();
        let d = Dataset::open(&path).unwrap();
        assert_eq!((d.true_blendweights(1), d.true_blendweights(2)), (Some(&[0.25][..]), Some(&[1.0][..])));
        with_frames(&path, None, serde_json::json!({"sequences": [{"name": "talk", "first_sample": 2, "true_blendweights": [[0.25], [1.0]]}]})).unwrap();
        let e = Dataset::open(&path).unwrap_err().to_string();
        assert!(e.contains("t.sdfmdata") && e.contains("source.sequences[0].true_blendweights") && e.contains("sample 3"), "{e}");
        // Non-finite true weights are refused at write and at open, naming the tensor.
        let e = with_frames(&path, Some([[0.5], [f32::NAN]]), serde_json::Value::Null).unwrap_err().to_string();
        assert!(e.contains("true_blendweights") && e.contains("not finite"), "{e}");
        with_frames(&path, Some([[0.5], [0.75]]), serde_json::Value::Null).unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        poke_f32(&mut bytes, "true_blendweights", 2, f32::INFINITY);
        std::fs::write(&path, bytes).unwrap();
        let e = Dataset::open(&path).unwrap_err().to_string();
        assert!(e.contains("tensor 'true_blendweights'") && e.contains("[2, 0]") && e.contains("not finite"), "{e}");
    }

    #[test]
    fn a_writer_refuses_true_weights_it_cannot_record_and_frames_without_them_when_it_records_them() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.sdfmdata");
        let header = || DatasetHeader { meta: DatasetMeta::new(Unit::Mm, vec!["smile".into()], vec!["a".into()], Splits::default()), reference: vec![[0.0; 3]; 3], mean_albedo: None, triangles: vec![[0, 1, 2]], uvs: vec![], triangle_uvs: vec![], landmark_vertices: None, sample_count: 1, texture_count: 0, texture_size: 0 };
        let frame = Sample { subject: 0, sequence: 0, frame: 0, blendweights: &[0.4], positions: &[[0.0; 3]; 3], albedo: None, linear_fit_residual: 0.0, landmarks: None, camera: None, texture: None };
        let e = DatasetWriter::create(&path, header()).unwrap().push_with_true_blendweights(&frame, Some(&[0.5])).unwrap_err().to_string();
        assert!(e.contains("true_blendweights") && e.contains("not created"), "{e}");
        let mut w = DatasetWriter::create_with_true_blendweights(&path, header()).unwrap();
        let e = w.push(&frame).unwrap_err().to_string();
        assert!(e.contains("true_blendweights") && e.contains("dynamic frame"), "{e}");
        let e = w.push_with_true_blendweights(&frame, Some(&[0.5, 0.5])).unwrap_err().to_string();
        assert!(e.contains("2 weights"), "{e}");
    }

    #[test]
    fn other_version_is_rejected() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.sdfmdata");
        tiny(&path).unwrap();
        let f = TensorFile::open(&path).unwrap();
        let mut meta: DatasetMeta = f.metadata_json(META_KEY).unwrap();
        meta.version = 99;
        let names: Vec<String> = f.names().map(String::from).collect();
        let tensors: Vec<(TensorSpec, Vec<u8>)> = names
            .iter()
            .map(|n| {
                let shape = f.shape(n).unwrap().to_vec();
                let dtype = if n == "textures" { DType::U8 } else if ["triangles", "triangle_uvs", "subject", "sequence", "frame", "landmark_vertices", "texture_sample"].contains(&n.as_str()) { DType::I32 } else { DType::F32 };
                (TensorSpec::new(n.clone(), dtype, &shape), f.bytes(n, dtype, &vec![None; shape.len()]).unwrap().to_vec())
            })
            .collect();
        let refs: Vec<(TensorSpec, &[u8])> = tensors.iter().map(|(s, b)| (s.clone(), b.as_slice())).collect();
        let out = dir.path().join("v99.sdfmdata");
        crate::io::tensor_file::write_tensor_file(&out, &BTreeMap::from([(META_KEY.to_string(), serde_json::to_string(&meta).unwrap())]), &refs).unwrap();
        let err = Dataset::open(&out).unwrap_err().to_string();
        assert!(err.contains("version") && err.contains("99"), "{err}");
    }

    /// Hand-crafted files, each consistent field by field but wrong as a whole (issue 37): the
    /// error names the file, the field and the value.
    #[test]
    fn whole_file_inconsistencies_are_refused_naming_file_field_and_value() {
        let dir = tempfile::tempdir().unwrap();
        let good = dir.path().join("good.sdfmdata");
        crate::dataset::testing::write(&good, 4, 3, true);
        let bytes = std::fs::read(&good).unwrap();
        let d = Dataset::open(&good).unwrap();
        let first_frame = (0..d.sample_count()).find(|&i| !d.is_static(i)).unwrap();
        let (subject0, expression0) = (d.meta().subjects[0].clone(), d.meta().expressions[0].clone());
        drop(d);
        use crate::io::tensor_file::with_metadata as with;
        let camera_at = |row: usize, col: usize, value: f32| {
            let mut b = bytes.clone();
            for k in 0..20 {
                poke_f32(&mut b, "camera", row * 20 + k, if k < 2 { 500.0 } else { 0.0 });
            }
            poke_f32(&mut b, "camera", row * 20 + col, value);
            b
        };
        let sequence_of = |i: usize, q: i32| {
            let mut b = bytes.clone();
            poke_f32(&mut b, "sequence", i, f32::from_le_bytes(q.to_le_bytes()));
            b
        };
        let cases: Vec<(&str, Vec<u8>, &str, String)> = vec![
            ("duplicate subject", with(&bytes, |m: &mut serde_json::Value| m["subjects"][1] = subject0.clone().into()), "subjects[1]", format!("{subject0:?} is also subjects[0]")),
            ("duplicate expression", with(&bytes, |m: &mut serde_json::Value| m["expressions"][2] = expression0.clone().into()), "expressions[2]", format!("{expression0:?} is also expressions[0]")),
            ("right-to-left override", with(&bytes, |m: &mut serde_json::Value| m["expressions"][1] = "smile\u{202E}elims".into()), "expressions[1]", "U+202E".into()),
            ("zero-width subject", with(&bytes, |m: &mut serde_json::Value| m["subjects"][2] = "s\u{200B}2".into()), "subjects[2]", "invisible".into()),
            ("image size 0", with(&bytes, |m: &mut serde_json::Value| m["image_size"] = serde_json::json!([0, 0])), "image_size", "[0, 0]".into()),
            ("sequence out of range", sequence_of(first_frame, 7), "tensor 'sequence'", "sequence index 7".into()),
            ("negative sequence", sequence_of(0, -5), "tensor 'sequence'", "sequence index -5".into()),
            ("camera inf", camera_at(1, 9, f32::INFINITY), "tensor 'camera' [1, 9]", "inf".into()),
            ("camera zero focal", camera_at(2, 1, 0.0), "tensor 'camera' [2, 1]", "focal length 0".into()),
            ("camera partly NaN", camera_at(0, 4, f32::NAN), "tensor 'camera' [0, 4]", "NaN".into()),
        ];
        for (what, file, field, value) in cases {
            let path = dir.path().join("crafted.sdfmdata");
            std::fs::write(&path, &file).unwrap();
            let e = Dataset::open(&path).err().unwrap_or_else(|| panic!("{what}: accepted")).to_string();
            assert!(e.contains("crafted.sdfmdata") && e.contains(field) && e.contains(&value), "{what}: {e}");
        }
        // A camera that is all finite with positive focal lengths reads.
        let path = dir.path().join("camera.sdfmdata");
        std::fs::write(&path, camera_at(1, 9, 3.0)).unwrap();
        assert!(Dataset::open(&path).unwrap().camera(1).is_some());
    }

    #[test]
    fn names_with_format_characters_are_refused_and_others_kept() {
        for bad in ["a\u{202E}b", "\u{200B}x", "x\u{FEFF}", "x\u{2066}y\u{2069}", "tag\u{E0041}"] {
            assert!(check_expression_name(bad).is_err() && check_subject_name(bad).is_err(), "{bad:?}");
        }
        for good in ["jawOpen", "mouth_left", "笑顔", "sourire_é", "s 01"] {
            check_expression_name(good).unwrap();
            check_subject_name(good).unwrap();
        }
    }

    #[test]
    fn splits_are_reproducible_and_disjoint() {
        let a = Splits::by_seed(20, 2, 3, 7);
        assert_eq!(a, Splits::by_seed(20, 2, 3, 7));
        assert_ne!(a, Splits::by_seed(20, 2, 3, 8));
        assert_eq!((a.train.len(), a.validation.len(), a.test.len()), (15, 2, 3));
        let mut all: Vec<u32> = a.train.iter().chain(&a.validation).chain(&a.test).copied().collect();
        all.sort();
        assert_eq!(all, (0..20).collect::<Vec<_>>());
    }
}
