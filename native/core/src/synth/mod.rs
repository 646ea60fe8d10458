//! The built-in ground-truth face database: a procedural template, random identities, a
//! nonlinear face rig with 23 named expressions (plus neutral), albedo, textures, dynamic
//! performances and 2D landmarks, written as a dataset file. Because it knows the truth, it is
//! the yardstick of the evaluation: [`SynthDatabase`] rebuilds any subject's rig from a dataset's
//! `source` metadata and evaluates it for arbitrary blendweights.

pub mod albedo;
pub mod curve;
pub mod expressions;
pub mod head;
pub mod head_albedo;
pub mod head_database;
pub mod head_rig;
pub mod identity;
pub mod landmarks;
pub mod performance;
pub mod random;
pub mod rig;
pub mod template;
pub mod texture;

pub use expressions::{expression_index, one_hot, Drives, Onsets, CONFLICTING_PAIRS, EXPRESSIONS};
pub use identity::{Detail, Identity, SHAPE_PARAMETERS};
pub use rig::{Rig, Shape};
pub use template::Template;

use crate::dataset::{Dataset, DatasetHeader, DatasetMeta, DatasetWriter, Sample, Splits, Unit};
use crate::progress::{check, Progress};
use crate::settings::{Key, Settings};
use crate::{Error, Result};
use performance::LinearModel;
use random::{derive, Rng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use texture::IdentityTexture;

/// Version of the generator's output; a rig rebuilt from a dataset must have the same one.
/// 2: identity-dependent onsets (`Onsets`), the surface detail as an option (0.05 mm by
/// default, was 0.6), a "combinations" sequence per dynamic subject and true weights in a tensor.
pub const GENERATOR_VERSION: u32 = 2;
const GENERATOR: &str = "sdfm.synth";

/// What to generate. Defaults are a demo-sized database; [`SynthConfig::paper`] is paper scale.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SynthConfig {
    pub subjects: usize,
    /// Approximate template vertex count.
    pub vertices: usize,
    /// Side of the albedo textures (0: no textures).
    pub texture_size: usize,
    pub seed: u64,
    /// Subjects with dynamic performances (a speech, a workout and a combinations sequence
    /// each); [`SynthConfig::dynamic_subjects_for`] by default.
    pub dynamic_subjects: usize,
    /// Frames per dynamic subject: a quarter speech, a quarter workout, half combinations.
    pub frames_per_subject: usize,
    /// RMS (mm) of each identity's surface-detail field, and its number of waves.
    pub detail_rms: f32,
    pub detail_waves: usize,
    /// Width and height in pixels of the landmark images.
    pub image_size: [u32; 2],
    /// Standard deviation of the landmark pixel noise.
    pub landmark_noise: f32,
    /// Unit of the written positions (the rig works in mm).
    pub unit: Unit,
    pub validation_fraction: f32,
    pub test_fraction: f32,
    /// The head: `procedural` (the template and rig above), `ict` (ICT-FaceKit's scanned head,
    /// built in: `head.rs`) or a FaceXModel folder's path (read at full precision).
    pub head: String,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            subjects: 50,
            vertices: 10_000,
            texture_size: 256,
            seed: 0,
            dynamic_subjects: SynthConfig::dynamic_subjects_for(50),
            frames_per_subject: FRAMES_PER_DYNAMIC_SUBJECT,
            detail_rms: identity::DEFAULT_DETAIL_RMS_MM,
            detail_waves: Detail::default().waves,
            image_size: [640, 480],
            landmark_noise: 1.0,
            unit: Unit::Mm,
            validation_fraction: 0.1,
            test_fraction: 0.1,
            head: "procedural".into(),
        }
    }
}

/// The share of subjects with dynamic performances by default, and their frames. The quality
/// bar's 300 subjects get 60 × 120 = 7,200 frames (the paper had 7,300 beside 5,376 statics),
/// 3,600 of them combinations with true weights, with about six dynamic subjects in the test
/// split; the frames double the bar database's static samples (7,200) rather than multiplying
/// them, for #21's training budget (≤ 30 min on 2 cores). Measured: docs/synth.md.
pub const DYNAMIC_SHARE: f32 = 0.2;
pub const FRAMES_PER_DYNAMIC_SUBJECT: usize = 120;

impl SynthConfig {
    /// The default number of dynamic subjects for a database of `subjects` (one in five, at
    /// least one).
    pub fn dynamic_subjects_for(subjects: usize) -> usize {
        ((subjects as f32 * DYNAMIC_SHARE).round() as usize).clamp(subjects.min(1), subjects)
    }

    /// The paper's database (§3.2): 224 subjects × 24 expressions on a 49k-vertex template with
    /// 1024² textures, 17 dynamic subjects with ~7,300 frames.
    pub fn paper() -> Self {
        SynthConfig { subjects: 224, vertices: 49_000, texture_size: 1024, dynamic_subjects: 17, frames_per_subject: 430, ..Default::default() }
    }

    pub fn validate(&self) -> Result<()> {
        if self.subjects == 0 {
            return Err(Error::invalid("subjects", 0, "need at least one subject"));
        }
        if self.dynamic_subjects > self.subjects {
            return Err(Error::invalid("dynamic_subjects", self.dynamic_subjects, format!("more than the {} subjects", self.subjects)));
        }
        if self.dynamic_subjects > 0 && self.frames_per_subject < 3 {
            return Err(Error::invalid("frames_per_subject", self.frames_per_subject, "need at least 3 frames (one per sequence)"));
        }
        if !(0.0..=5.0).contains(&self.detail_rms) {
            return Err(Error::invalid("detail_rms", self.detail_rms, "expected 0 to 5 mm"));
        }
        if self.detail_waves > 1000 {
            return Err(Error::invalid("detail_waves", self.detail_waves, "expected at most 1000 waves"));
        }
        if self.texture_size != 0 && !(4..=texture::MAX_TEXTURE_SIZE).contains(&self.texture_size) {
            return Err(Error::invalid("texture_size", self.texture_size, format!("expected 0 (none) or 4 to {}", texture::MAX_TEXTURE_SIZE)));
        }
        if self.image_size[0] < 32 || self.image_size[1] < 32 {
            return Err(Error::invalid("image_size", format!("{:?}", self.image_size), "expected at least 32×32 pixels"));
        }
        if self.unit.to_mm().is_none() {
            return Err(Error::invalid("unit", "unknown", "the generator knows its unit: use mm, cm or m"));
        }
        if !(0.0..0.5).contains(&self.validation_fraction) || !(0.0..0.5).contains(&self.test_fraction) {
            return Err(Error::invalid("validation_fraction/test_fraction", format!("{}/{}", self.validation_fraction, self.test_fraction), "expected each in [0, 0.5)"));
        }
        if !(0.0..=50.0).contains(&self.landmark_noise) {
            return Err(Error::invalid("landmark_noise", self.landmark_noise, "expected 0 to 50 pixels"));
        }
        head::HeadSource::parse(&self.head)?;
        Ok(())
    }

    fn mm_per_unit(&self) -> f32 {
        self.unit.to_mm().unwrap_or(1.0)
    }

    /// Subjects that get dynamic performances: spread evenly over all subjects.
    pub fn dynamic_subject_indices(&self) -> Vec<usize> {
        (0..self.dynamic_subjects).map(|k| k * self.subjects / self.dynamic_subjects.max(1)).collect()
    }

    pub fn splits(&self) -> Splits {
        let n = self.subjects;
        let count = |f: f32| if n >= 3 { ((n as f32 * f).round() as usize).max((f > 0.0) as usize) } else { 0 };
        Splits::by_seed(n, count(self.validation_fraction), count(self.test_fraction), self.seed)
    }
}

impl Settings for SynthConfig {
    const TITLE: &'static str = "Built-in database (`sdfm synth`)";
    const USED_BY: &'static str = "`sdfm synth` (its flags set `subjects` … `detail_waves`; `--paper` is \
        `SynthConfig::paper`), `sdfm.synth.generate(…)` in Python; every dataset it writes keeps them \
        (its `source.config`), from which the database's rig is rebuilt.";
    /// Each key's meaning and the measured reason for its default (docs/config.md is rendered from it).
    const KEYS: &'static [Key] = &[
        Key {
            name: "subjects",
            meaning: "Number of subjects (the paper: 224).",
            why: "",
        },
        Key {
            name: "vertices",
            meaning: "Approximate template vertex count (the paper: 49,000).",
            why: "",
        },
        Key {
            name: "texture_size",
            meaning: "Side of the albedo textures in pixels, 0 for none (the paper: 1024).",
            why: "",
        },
        Key {
            name: "seed",
            meaning: "Seeds every identity, performance, camera and the subject split.",
            why: "",
        },
        Key {
            name: "dynamic_subjects",
            meaning: "Subjects with dynamic performances (a speech, a workout and a combinations sequence each), \
                      spread evenly over the subjects (the paper: 17). The CLI's default is one in five of \
                      `--subjects` (`SynthConfig::dynamic_subjects_for`).",
            why: "Why one in five: the quality bar's 300 subjects get 60 × 120 = 7,200 frames beside 7,200 statics \
                  (the paper: 7,300 beside 5,376), 8 of its 30 test subjects with frames; that doubles the version-1 \
                  bar database's samples (8,160) and no more, for issue 21's training budget (docs/synth.md).",
        },
        Key {
            name: "frames_per_subject",
            meaning: "Frames per dynamic subject: a quarter speech, a quarter workout, half combinations of expressions \
                      with their true weights.",
            why: "Why 120: with one subject in five the frames double the bar's static samples rather than multiply \
                  them (see `dynamic_subjects`).",
        },
        Key {
            name: "detail_rms",
            meaning: "RMS in mm of each identity's surface-detail field: fine structure no identity code holds, a floor \
                      under every model's error.",
            why: "Why 0.05 mm: PCA-32 fitted to the bar's 270 training neutrals reconstructs the 30 held-out test \
                  neutrals to 0.079 mm RMS per vertex (300 × 3k, seed 91; 0.071 at 300 × 600), under the 0.1 mm the \
                  bar allows; 0.1 mm gave 0.111, and version 1's 0.6 mm gave 0.470, 87 % of the bar's total error \
                  (docs/synth.md).",
        },
        Key {
            name: "detail_waves",
            meaning: "Number of random plane waves (wavelengths 25–90 mm) in the surface-detail field.",
            why: "",
        },
        Key {
            name: "image_size",
            meaning: "Width and height in pixels of the images the landmarks are projected into.",
            why: "",
        },
        Key {
            name: "landmark_noise",
            meaning: "Standard deviation in pixels of the noise added to the projected 2D landmarks.",
            why: "",
        },
        Key {
            name: "unit",
            meaning: "Unit of the written positions (`mm`, `cm`, `m`; the rig works in mm).",
            why: "",
        },
        Key {
            name: "validation_fraction",
            meaning: "Share of the subjects in the validation split (at least one from three subjects on).",
            why: "",
        },
        Key {
            name: "test_fraction",
            meaning: "Share of the subjects in the test split (at least one from three subjects on).",
            why: "",
        },
        Key {
            name: "head",
            meaning: "The head: `procedural` (the generated template and its ground-truth rig), `ict` (ICT-FaceKit's \
                      scanned head, built in: native/core/assets/ict-facekit) or a FaceXModel folder's path (read at \
                      full precision). The ICT head's database has ICT's 57 ARKit-named expressions through its \
                      nonlinear ground-truth rig (synth/head_rig.rs), each identity's albedo (per vertex, and its face \
                      texture at `texture_size`) and dynamic performances on ARKit's names (speech, workout and \
                      combinations as on the procedural head, with saccades) with their true weights.",
            why: "Why procedural: the yardstick, the demo and every figure are measured on it; the ICT head's rig is \
                  new and no model has been trained and probed on it at scale yet.",
        },
    ];

    fn validate(&self) -> Result<()> {
        SynthConfig::validate(self)
    }
}

/// The sequences of one dynamic subject: (kind, frames).
fn sequence_plan(config: &SynthConfig) -> [(&'static str, usize); 3] {
    let f = config.frames_per_subject;
    let quarter = (f / 4).max(1);
    [("speech", quarter), ("workout", quarter), ("combinations", f - 2 * quarter)]
}

/// What `generate` wrote.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SynthSummary {
    pub path: PathBuf,
    pub subjects: usize,
    pub expressions: usize,
    pub static_samples: usize,
    pub dynamic_frames: usize,
    pub sequences: usize,
    pub vertices: usize,
    pub triangles: usize,
    pub textures: usize,
    pub texture_size: usize,
    pub seconds: f64,
    pub bytes: u64,
}

/// The ground truth of a generated database: its template and identities (procedural), or the
/// ICT head and its identities' coefficients, from which any subject's rig is rebuilt exactly.
#[derive(Clone, Debug)]
pub struct SynthDatabase {
    pub config: SynthConfig,
    pub truth: Truth,
}

/// What a [`SynthDatabase`]'s rigs are built on.
#[derive(Clone, Debug)]
pub enum Truth {
    /// The procedural template and its identities ([`Rig`]).
    Procedural { template: Arc<Template>, identities: Vec<Identity> },
    /// ICT-FaceKit's head and each subject's identity coefficients ([`head_rig::HeadRig`]).
    Head { layout: Arc<head_rig::RigLayout>, coefficients: Vec<Vec<f32>> },
}

/// The rig an ICT-head dataset's `source.rig` names; one written before it (a linear truth) or
/// by another version is refused rather than given a truth it was not made with (2: each
/// identity's gaze range spread over 0.5–1.5× ARKit's, where 1 had 0.6–1.4×).
pub const HEAD_RIG: &str = "sdfm.synth.head_rig 2";

impl SynthDatabase {
    /// The procedural database `config` describes (the ICT head's: [`SynthDatabase::on_head`]).
    pub fn new(config: &SynthConfig) -> Result<Self> {
        config.validate()?;
        if head::HeadSource::parse(&config.head)? != head::HeadSource::Procedural {
            return Err(Error::invalid("head", &config.head, "a database on the ICT head is rebuilt from its dataset's source (SynthDatabase::from_source), which holds its identities"));
        }
        let template = Arc::new(Template::new(config.vertices)?);
        let detail = Detail { rms_mm: config.detail_rms, waves: config.detail_waves };
        let identities = (0..config.subjects).map(|s| Identity { detail, ..Identity::random(config.seed, s) }).collect();
        Ok(SynthDatabase { config: config.clone(), truth: Truth::Procedural { template, identities } })
    }

    /// The database on an ICT head (`layout`'s) with one identity per row of `coefficients`.
    pub fn on_head(config: &SynthConfig, layout: Arc<head_rig::RigLayout>, coefficients: Vec<Vec<f32>>) -> Self {
        SynthDatabase { config: config.clone(), truth: Truth::Head { layout, coefficients } }
    }

    /// The procedural template and identities, or an error naming the head.
    pub fn procedural(&self) -> Result<(&Arc<Template>, &[Identity])> {
        match &self.truth {
            Truth::Procedural { template, identities } => Ok((template, identities)),
            Truth::Head { .. } => Err(Error::invalid("head", &self.config.head, "this database's rig is the ICT head's (head_rig::HeadRig), not the procedural one")),
        }
    }

    /// The rig's expression names, in blendweight order.
    pub fn expression_names(&self) -> Vec<String> {
        match &self.truth {
            Truth::Procedural { .. } => EXPRESSIONS.iter().map(|s| s.to_string()).collect(),
            Truth::Head { layout, .. } => layout.head.expressions.clone(),
        }
    }

    pub fn vertex_count(&self) -> usize {
        match &self.truth {
            Truth::Procedural { template, .. } => template.vertex_count(),
            Truth::Head { layout, .. } => layout.head.vertex_count(),
        }
    }

    /// Rebuilds the database a dataset's `source` metadata describes (written by [`generate`]
    /// or [`head_database::generate`]).
    pub fn from_source(source: &serde_json::Value) -> Result<Self> {
        let generator = source.get("generator").and_then(|g| g.as_str()).unwrap_or("");
        if generator != GENERATOR {
            return Err(Error::invalid("source.generator", format!("'{generator}'"), format!("not made by {GENERATOR}: no ground-truth rig")));
        }
        let version = source.get("generator_version").and_then(|v| v.as_u64()).unwrap_or(0);
        if version != GENERATOR_VERSION as u64 {
            return Err(Error::invalid(
                "source.generator_version",
                version,
                format!("this sdfm rebuilds version {GENERATOR_VERSION} rigs only (version 2 moved the rig's onsets with the identity and changed the surface detail), so this database has no ground truth here; regenerate it with `sdfm synth` (same --subjects, --vertices and --seed)"),
            ));
        }
        let config: SynthConfig = serde_json::from_value(source.get("config").cloned().unwrap_or_default()).map_err(|e| Error::invalid("source.config", "JSON", e.to_string()))?;
        if head::HeadSource::parse(&config.head)? != head::HeadSource::Procedural {
            return SynthDatabase::from_head_source(source, config);
        }
        let db = SynthDatabase::new(&config)?;
        if let Some(stored) = source.get("identities") {
            let stored: Vec<Identity> = serde_json::from_value(stored.clone()).map_err(|e| Error::invalid("source.identities", "JSON", e.to_string()))?;
            if stored != db.procedural()?.1 {
                return Err(Error::invalid("source.identities", format!("{} identities", stored.len()), "differ from the ones this sdfm draws from the seed"));
            }
        }
        Ok(db)
    }

    /// An ICT-head database from its `source`: the head (its sha256 must match), the rig's
    /// version and each subject's identity coefficients.
    fn from_head_source(source: &serde_json::Value, config: SynthConfig) -> Result<Self> {
        let rig = source.get("rig").and_then(|r| r.as_str()).unwrap_or("none (a linear truth)");
        if rig != HEAD_RIG {
            return Err(Error::invalid("source.rig", rig, format!("this sdfm rebuilds the ICT head's rig {HEAD_RIG} only: regenerate the dataset with `sdfm synth --head {}` (same --subjects and --seed)", config.head)));
        }
        let layout = match head::HeadSource::parse(&config.head)? {
            head::HeadSource::Builtin => head_rig::builtin_layout()?,
            source => Arc::new(head_rig::RigLayout::new(Arc::new(head::Head::open(&source, &crate::progress::Silent)?.ok_or_else(|| Error::invalid("head", &config.head, "not an ICT head"))?))),
        };
        let want = source.pointer("/head/sha256").and_then(|s| s.as_str()).unwrap_or("");
        if want != layout.head.checksum {
            return Err(Error::invalid("source.head.sha256", want, format!("the head {} read here has {}: not the head this dataset was made on", config.head, layout.head.checksum)));
        }
        let coefficients: Vec<Vec<f32>> = serde_json::from_value(source.get("identity_coefficients").cloned().unwrap_or_default()).map_err(|e| Error::invalid("source.identity_coefficients", "JSON", e.to_string()))?;
        if coefficients.len() != config.subjects {
            return Err(Error::invalid("source.identity_coefficients", format!("{} rows", coefficients.len()), format!("expected one per subject ({})", config.subjects)));
        }
        Ok(SynthDatabase::on_head(&config, layout, coefficients))
    }

    /// Rebuilds the database behind a dataset file made by `sdfm synth`.
    pub fn from_dataset(dataset: &Dataset) -> Result<Self> {
        SynthDatabase::from_source(&dataset.meta().source).map_err(|e| Error::format(dataset.path(), Some("metadata 'source'".into()), e.to_string()))
    }

    fn no_subject(&self, subject: usize, count: usize) -> Error {
        Error::invalid("subject", subject, format!("the database has {count} subjects"))
    }

    /// The procedural rig of `subject`.
    pub fn rig(&self, subject: usize) -> Result<Rig> {
        let (template, identities) = self.procedural()?;
        let id = identities.get(subject).ok_or_else(|| self.no_subject(subject, identities.len()))?;
        Ok(Rig::new(template.clone(), id.clone()))
    }

    /// The ICT head's rig of `subject`.
    pub fn head_rig(&self, subject: usize) -> Result<head_rig::HeadRig> {
        match &self.truth {
            Truth::Head { layout, coefficients } => Ok(head_rig::HeadRig::new(layout.clone(), coefficients.get(subject).ok_or_else(|| self.no_subject(subject, coefficients.len()))?)),
            Truth::Procedural { .. } => Err(Error::invalid("head", &self.config.head, "the procedural database has no ICT head rig")),
        }
    }

    /// Ground-truth mesh (in the database's unit) and linear albedo (empty on the ICT head,
    /// which has no per-vertex albedo) of `subject` for any blendweight vector in the rig's
    /// expression order (clamped to the hard range [−1, 2]).
    pub fn evaluate(&self, subject: usize, blendweights: &[f32]) -> Result<Shape> {
        let mut shape = match &self.truth {
            Truth::Procedural { .. } => self.rig(subject)?.evaluate(blendweights)?,
            Truth::Head { .. } => Shape { positions: self.head_rig(subject)?.positions(blendweights)?, albedo: Vec::new() },
        };
        scale_positions(&mut shape.positions, self.config.mm_per_unit());
        Ok(shape)
    }

    /// Ground-truth positions of `subject` (flat, n × 3V, in the database's unit) for n
    /// blendweight vectors (rows in the rig's expression order): the rig is built once for all
    /// rows, which are evaluated in parallel.
    pub fn positions_of(&self, subject: usize, blendweights: &[f32]) -> Result<Vec<f32>> {
        Ok(self.shapes_of(subject, blendweights, false)?.0)
    }

    /// Whether [`Self::shapes_of`] gives albedo (the procedural head's, which changes with the
    /// expression); the ICT head's albedo is each identity's, the same in every expression.
    pub fn rig_gives_albedo(&self) -> bool {
        matches!(self.truth, Truth::Procedural { .. })
    }

    /// [`Self::positions_of`] and, with `albedo` (on the procedural head), the linear albedo of
    /// the same rows (flat, n × 3V), each row evaluated once.
    pub fn shapes_of(&self, subject: usize, blendweights: &[f32], albedo: bool) -> Result<(Vec<f32>, Option<Vec<f32>>)> {
        let e = match &self.truth {
            Truth::Procedural { .. } => EXPRESSIONS.len(),
            Truth::Head { layout, .. } => layout.head.expressions.len(),
        };
        if blendweights.len() % e != 0 {
            return Err(Error::invalid("blendweights", format!("{} values", blendweights.len()), format!("expected rows of the rig's {e} expressions")));
        }
        let rows: Vec<Shape> = match &self.truth {
            Truth::Procedural { .. } => {
                let rig = self.rig(subject)?;
                blendweights.par_chunks(e).map(|b| if albedo { rig.evaluate(b) } else { rig.positions(b).map(|positions| Shape { positions, albedo: Vec::new() }) }).collect::<Result<_>>()?
            }
            Truth::Head { .. } => {
                let rig = self.head_rig(subject)?;
                blendweights.par_chunks(e).map(|b| rig.positions(b).map(|positions| Shape { positions, albedo: Vec::new() })).collect::<Result<_>>()?
            }
        };
        let albedo = albedo && self.rig_gives_albedo();
        let mm = self.config.mm_per_unit();
        let mut positions = Vec::with_capacity(rows.len() * self.vertex_count() * 3);
        let mut albedos = albedo.then(Vec::new);
        for mut row in rows {
            scale_positions(&mut row.positions, mm);
            positions.extend(row.positions.into_iter().flatten());
            if let Some(a) = &mut albedos {
                a.extend(row.albedo.into_iter().flatten());
            }
        }
        Ok((positions, albedos))
    }

    /// Ground-truth texture (sRGB 8-bit, `size`², top row first) of `subject` for `blendweights`
    /// (the procedural head's).
    pub fn texture(&self, subject: usize, blendweights: &[f32], size: usize) -> Result<Vec<u8>> {
        expressions::check_blendweights(blendweights)?;
        let rig = self.rig(subject)?;
        Ok(IdentityTexture::new(&rig, size)?.render(&rig, &rig.drives(blendweights)))
    }

    /// The `source` metadata of a dataset made from this database (without sequences).
    fn source(&self, sequences: Vec<serde_json::Value>) -> Result<serde_json::Value> {
        let (template, identities) = self.procedural()?;
        Ok(serde_json::json!({
            "generator": GENERATOR,
            "generator_version": GENERATOR_VERSION,
            "sdfm_version": crate::VERSION,
            "config": self.config,
            "shape_parameters": SHAPE_PARAMETERS,
            "identities": identities,
            "hard_range": [expressions::HARD_RANGE.0, expressions::HARD_RANGE.1],
            "static_order": "subject-major; the neutral (all-zero blendweights) then each expression at weight 1",
            "dynamic_blendweights": "least-squares fit of the subject's linear blendshape model; the true weights are in the tensor true_blendweights",
            "camera": "world→camera to OpenCV camera space (x right, y down, z forward); pixel = (fx·x/z + cx, fy·y/z + cy), origin top-left",
            "template": {"columns": template.columns, "rows": template.rows},
            "sequences": sequences,
        }))
    }
}

fn scale_positions(p: &mut [[f32; 3]], mm_per_unit: f32) {
    if mm_per_unit != 1.0 {
        for q in p {
            *q = q.map(|v| v / mm_per_unit);
        }
    }
}

/// Everything pushed for one sample.
struct Rendered {
    subject: u32,
    sequence: i32,
    frame: i32,
    blendweights: Vec<f32>,
    /// The rig's weights of a dynamic frame (`blendweights` holds the fitted ones).
    true_blendweights: Option<Vec<f32>>,
    shape: Shape,
    residual: f32,
    landmarks: Vec<[f32; 2]>,
    camera: crate::dataset::Camera,
    texture: Option<Vec<u8>>,
}

/// Generates the database `config` describes on the procedural head into the dataset file
/// `out_path` (any head: [`head_database::generate`]).
pub fn generate(config: &SynthConfig, out_path: &Path, progress: &dyn Progress) -> Result<SynthSummary> {
    let start = std::time::Instant::now();
    let db = SynthDatabase::new(config)?;
    let template = db.procedural()?.0;
    let subjects = config.subjects;
    let chunk = rayon::current_num_threads().max(1) * 2;
    let (reference, mean_albedo) = mean_neutral(&db, chunk, progress)?;
    let static_count = subjects * (EXPRESSIONS.len() + 1);
    let performances = PerformancePlan::new(config, static_count, &performance::Vocabulary::Procedural);
    let dynamic_count = config.dynamic_subject_indices().len() * config.frames_per_subject;
    let textures = config.texture_size > 0;
    let header = DatasetHeader {
        meta: dataset_meta(&db, performances.sequences, performances.names)?,
        reference,
        mean_albedo: Some(mean_albedo),
        triangles: template.triangles.clone(),
        uvs: template.uvs.clone(),
        triangle_uvs: template.triangles.clone(),
        landmark_vertices: Some(landmarks::landmark_vertices(template)),
        sample_count: static_count + dynamic_count,
        texture_count: if textures { static_count } else { 0 },
        texture_size: config.texture_size,
    };
    let mut writer = DatasetWriter::create_with_true_blendweights(out_path, header)?;
    let observer = Observer { config, landmark_vertices: landmarks::landmark_vertices(template) };
    write_statics(&db, &observer, &mut writer, chunk, progress)?;
    write_performances(&db, &observer, &performances.trajectories, static_count, dynamic_count, &mut writer, chunk, progress)?;
    writer.finish()?;
    let bytes = std::fs::metadata(out_path).map_err(|e| Error::io(out_path, e))?.len();
    Ok(SynthSummary {
        path: out_path.to_path_buf(),
        subjects,
        expressions: EXPRESSIONS.len(),
        static_samples: static_count,
        dynamic_frames: dynamic_count,
        sequences: performances.trajectories.len(),
        vertices: template.vertex_count(),
        triangles: template.triangles.len(),
        textures: if textures { static_count } else { 0 },
        texture_size: config.texture_size,
        seconds: start.elapsed().as_secs_f64(),
        bytes,
    })
}

/// R = the mean neutral (in the written unit) and the mean neutral albedo, over all subjects,
/// before any sample is written.
fn mean_neutral(db: &SynthDatabase, chunk: usize, progress: &dyn Progress) -> Result<(Vec<[f32; 3]>, Vec<[f32; 3]>)> {
    let subjects = db.config.subjects;
    progress.start("neutrals", subjects as u64);
    let v = db.vertex_count();
    let mut sum_p = vec![[0.0f64; 3]; v];
    let mut sum_a = vec![[0.0f64; 3]; v];
    for first in (0..subjects).step_by(chunk) {
        check(progress)?;
        let part: Vec<Shape> = (first..(first + chunk).min(subjects)).into_par_iter().map(|s| db.rig(s).and_then(|r| r.evaluate(&[0.0; 23]))).collect::<Result<_>>()?;
        for shape in &part {
            for i in 0..v {
                for k in 0..3 {
                    sum_p[i][k] += shape.positions[i][k] as f64;
                    sum_a[i][k] += shape.albedo[i][k] as f64;
                }
            }
        }
        progress.advance(part.len() as u64);
    }
    let mm = db.config.mm_per_unit();
    let reference = sum_p.iter().map(|p| p.map(|x| (x / subjects as f64) as f32 / mm)).collect();
    let mean_albedo = sum_a.iter().map(|p| p.map(|x| (x / subjects as f64) as f32)).collect();
    Ok((reference, mean_albedo))
}

/// The dynamic subjects' sequences: their metadata, names and true weight trajectories (each
/// seeded by its name), in the order the frames are written after the static samples.
struct PerformancePlan {
    sequences: Vec<serde_json::Value>,
    names: Vec<String>,
    /// (subject, the rig's weights of each frame).
    trajectories: Vec<(usize, Vec<Vec<f32>>)>,
}

impl PerformancePlan {
    fn new(config: &SynthConfig, static_count: usize, vocabulary: &performance::Vocabulary) -> Self {
        let mut plan = PerformancePlan { sequences: Vec::new(), names: Vec::new(), trajectories: Vec::new() };
        let mut first_sample = static_count;
        for s in config.dynamic_subject_indices() {
            for (kind, frames) in sequence_plan(config) {
                let name = format!("s{s:03}/{kind}");
                let truth = performance::trajectory_on(vocabulary, kind, frames, &mut Rng::new(derive(config.seed, &name, s as u64)));
                plan.sequences.push(serde_json::json!({"name": name, "subject": s, "kind": kind, "frames": frames, "first_sample": first_sample, "fps": 30}));
                plan.names.push(name);
                plan.trajectories.push((s, truth));
                first_sample += frames;
            }
        }
        plan
    }
}

/// The dataset's metadata: expressions, subjects, splits, seed, landmark layout and the source
/// a [`SynthDatabase`] is rebuilt from.
fn dataset_meta(db: &SynthDatabase, sequences: Vec<serde_json::Value>, sequence_names: Vec<String>) -> Result<DatasetMeta> {
    let config = &db.config;
    let names: Vec<String> = EXPRESSIONS.iter().map(|s| s.to_string()).collect();
    let mut meta = DatasetMeta::new(config.unit, names, (0..config.subjects).map(|s| format!("s{s:03}")).collect(), config.splits());
    meta.sequences = sequence_names;
    meta.seed = Some(config.seed);
    meta.landmark_layout = Some(landmarks::LAYOUT.into());
    meta.image_size = Some(config.image_size);
    meta.source = db.source(sequences)?;
    Ok(meta)
}

/// A sample's camera and noisy 2D landmarks, which depend only on its index: reproducible in
/// parallel.
struct Observer<'a> {
    config: &'a SynthConfig,
    landmark_vertices: Vec<u32>,
}

impl Observer<'_> {
    fn observe(&self, index: usize, positions: &[[f32; 3]]) -> (crate::dataset::Camera, Vec<[f32; 2]>) {
        let config = self.config;
        let mut rng = Rng::new(derive(config.seed, "camera", index as u64));
        let camera = landmarks::random_camera(&mut rng, config.image_size, config.mm_per_unit());
        let lm = landmarks::project(&camera, self.landmark_vertices.iter().map(|&i| positions[i as usize]), &mut rng, config.landmark_noise);
        (camera, lm)
    }
}

fn push(writer: &mut DatasetWriter, r: &Rendered) -> Result<usize> {
    writer.push_with_true_blendweights(
        &Sample {
            subject: r.subject,
            sequence: r.sequence,
            frame: r.frame,
            blendweights: &r.blendweights,
            positions: &r.shape.positions,
            albedo: Some(&r.shape.albedo),
            linear_fit_residual: r.residual,
            landmarks: Some(&r.landmarks),
            camera: Some(r.camera),
            texture: r.texture.as_deref(),
        },
        r.true_blendweights.as_deref(),
    )
}

/// A subject's static shapes: the neutral, then each expression at weight 1, with their weights.
fn static_shapes(rig: &Rig) -> Result<Vec<(Vec<f32>, Shape)>> {
    std::iter::once(vec![0.0; EXPRESSIONS.len()]).chain(EXPRESSIONS.iter().map(|n| one_hot(n, 1.0))).map(|b| rig.evaluate(&b).map(|s| (b, s))).collect()
}

/// Every subject's static shapes (and textures), subject-major, rendered `chunk` subjects at a time.
fn write_statics(db: &SynthDatabase, observer: &Observer, writer: &mut DatasetWriter, chunk: usize, progress: &dyn Progress) -> Result<()> {
    let config = &db.config;
    let (subjects, mm) = (config.subjects, config.mm_per_unit());
    progress.start("expressions", subjects as u64);
    for first in (0..subjects).step_by(chunk) {
        check(progress)?;
        let part: Vec<Vec<Rendered>> = (first..(first + chunk).min(subjects))
            .into_par_iter()
            .map(|s| -> Result<Vec<Rendered>> {
                let rig = db.rig(s)?;
                let tex = if config.texture_size > 0 { Some(IdentityTexture::new(&rig, config.texture_size)?) } else { None };
                static_shapes(&rig)?
                    .into_iter()
                    .enumerate()
                    .map(|(k, (b, mut shape))| {
                        let texture = tex.as_ref().map(|t| t.render(&rig, &rig.drives(&b)));
                        scale_positions(&mut shape.positions, mm);
                        let (camera, lm) = observer.observe(s * (EXPRESSIONS.len() + 1) + k, &shape.positions);
                        Ok(Rendered { subject: s as u32, sequence: -1, frame: -1, blendweights: b, true_blendweights: None, shape, residual: 0.0, landmarks: lm, camera, texture })
                    })
                    .collect()
            })
            .collect::<Result<_>>()?;
        for subject in &part {
            for r in subject {
                push(writer, r)?;
            }
        }
        progress.advance(part.len() as u64);
    }
    Ok(())
}

/// The dynamic frames after the static samples: each frame at its true weights, stored with the
/// least-squares fit of the subject's linear blendshape model as its blendweights.
#[allow(clippy::too_many_arguments)]
fn write_performances(db: &SynthDatabase, observer: &Observer, trajectories: &[(usize, Vec<Vec<f32>>)], static_count: usize, dynamic_count: usize, writer: &mut DatasetWriter, chunk: usize, progress: &dyn Progress) -> Result<()> {
    let mm = db.config.mm_per_unit();
    progress.start("performances", dynamic_count as u64);
    let mut index = static_count;
    for (q, (s, truth)) in trajectories.iter().enumerate() {
        let rig = db.rig(*s)?;
        let statics = static_shapes(&rig)?;
        let model = LinearModel::new(&statics[0].1.positions, &statics[1..].iter().map(|(_, sh)| sh.positions.clone()).collect::<Vec<_>>());
        drop(statics);
        for first in (0..truth.len()).step_by(chunk * 8) {
            check(progress)?;
            let part: Vec<Rendered> = (first..(first + chunk * 8).min(truth.len()))
                .into_par_iter()
                .map(|f| -> Result<Rendered> {
                    let mut shape = rig.evaluate(&truth[f])?;
                    let (fitted, residual_mm) = model.fit(&shape.positions);
                    scale_positions(&mut shape.positions, mm);
                    let (camera, lm) = observer.observe(index + f, &shape.positions);
                    Ok(Rendered { subject: *s as u32, sequence: q as i32, frame: f as i32, blendweights: fitted, true_blendweights: Some(truth[f].clone()), shape, residual: residual_mm / mm, landmarks: lm, camera, texture: None })
                })
                .collect::<Result<_>>()?;
            for r in &part {
                push(writer, r)?;
            }
            progress.advance(part.len() as u64);
        }
        index += truth.len();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Dataset;
    use crate::progress::Silent;

    fn tiny() -> SynthConfig {
        SynthConfig { subjects: 4, vertices: 2_000, texture_size: 32, seed: 42, dynamic_subjects: 1, frames_per_subject: 40, image_size: [256, 192], ..Default::default() }
    }

    #[test]
    fn same_seed_gives_a_byte_identical_file_and_another_seed_does_not() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b, c) = (dir.path().join("a.sdfmdata"), dir.path().join("b.sdfmdata"), dir.path().join("c.sdfmdata"));
        generate(&tiny(), &a, &Silent).unwrap();
        generate(&tiny(), &b, &Silent).unwrap();
        generate(&SynthConfig { seed: 43, ..tiny() }, &c, &Silent).unwrap();
        let (ba, bb, bc) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap(), std::fs::read(&c).unwrap());
        assert!(ba == bb, "same seed, different bytes");
        assert!(ba != bc);
    }

    #[test]
    fn dataset_holds_the_ground_truth_and_the_rig_rebuilds_from_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.sdfmdata");
        let cfg = tiny();
        let summary = generate(&cfg, &path, &Silent).unwrap();
        assert_eq!((summary.static_samples, summary.dynamic_frames, summary.sequences), (96, 40, 3));
        let d = Dataset::open(&path).unwrap();
        assert_eq!(d.sample_count(), 136);
        assert_eq!(d.meta().expressions.len(), 23);
        assert_eq!(d.meta().sequences, vec!["s000/speech", "s000/workout", "s000/combinations"]);
        assert_eq!(d.texture_size(), Some(32));
        // R is the mean neutral: the neutral displacements average to zero.
        let neutrals: Vec<usize> = (0..4).map(|s| d.neutral_of(s).unwrap()).collect();
        let mean0: f32 = neutrals.iter().map(|&i| d.displacement(i)[100][1]).sum::<f32>() / 4.0;
        assert!(mean0.abs() < 1e-3);
        // The rig rebuilt from the metadata reproduces stored samples.
        let db = SynthDatabase::from_dataset(&d).unwrap();
        let k = 3 * 24 + 1 + expression_index("smile").unwrap();
        assert_eq!(d.subject(k), 3);
        let close = |a: &[[f32; 3]], b: &[[f32; 3]]| a.iter().zip(b).all(|(p, q)| (0..3).all(|c| (p[c] - q[c]).abs() < 1e-3));
        assert!(close(&db.evaluate(3, d.blendweights(k)).unwrap().positions, &d.positions(k)));
        assert_eq!(db.texture(3, d.blendweights(k), 32).unwrap(), d.texture(k).unwrap());
        // Dynamic frames: fitted weights and a nonzero linear residual; the true weights are kept.
        let first = 96;
        assert!(!d.is_static(first) && d.frame(first + 3) == Some(3));
        let truth = d.true_blendweights(first + 3).unwrap();
        assert_ne!(truth, d.blendweights(first + 3));
        assert_eq!(d.true_blendweights(k), Some(d.blendweights(k)));
        let gt = db.evaluate(0, truth).unwrap();
        let stored = d.positions(first + 3);
        assert!(close(&gt.positions, &stored));
        let residuals: Vec<f32> = (0..40).map(|f| d.linear_fit_residual(first + f)).collect();
        assert!(residuals.iter().any(|&r| r > 0.1), "{residuals:?}");
        // Landmarks inside the image for every sample.
        for i in 0..d.sample_count() {
            assert!(d.landmarks(i).unwrap().iter().all(|q| q[0] > 0.0 && q[1] > 0.0 && q[0] < 256.0 && q[1] < 192.0));
            assert!(d.camera(i).is_some());
        }
        let mut bad = d.meta().source.clone();
        for old in [1, 99] {
            bad["generator_version"] = serde_json::json!(old);
            let e = SynthDatabase::from_source(&bad).unwrap_err().to_string();
            assert!(e.contains("generator_version") && e.contains(&old.to_string()) && e.contains("regenerate it with `sdfm synth`"), "{e}");
        }
    }

    #[test]
    fn bad_configs_are_rejected_with_the_field_named() {
        let e = SynthDatabase::new(&SynthConfig { subjects: 0, ..tiny() }).unwrap_err().to_string();
        assert!(e.contains("subjects"), "{e}");
        let e = SynthDatabase::new(&SynthConfig { texture_size: 2, ..tiny() }).unwrap_err().to_string();
        assert!(e.contains("texture_size"), "{e}");
        let e = SynthDatabase::new(&SynthConfig { dynamic_subjects: 9, ..tiny() }).unwrap_err().to_string();
        assert!(e.contains("dynamic_subjects"), "{e}");
    }
}
