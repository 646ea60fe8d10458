//! `FaceModel`: the two encoders and the joint decoder bundled with everything needed to use them
//! (expression names, unit, R, mean albedo, topology, normalisation, provenance), and the
//! inference API — encode a neutral, sample an identity, encode blendweights, decode batches of
//! frames, and a per-face `IdentityCache` for the slider path. Inference runs under
//! `tch::no_grad`.

use super::config::{Architecture, Config, Protocol, Training};
use super::decoder::Decoder;
use super::expression_vae::ExpressionEncoder;
use super::gaussian::DiagonalGaussian;
use crate::random::SplitMix64;
use crate::tensor_ops::{is_host_f32, lane_dot, to_host_f32 as to_host};
use super::identity_vae::IdentityEncoder;
use super::identity_prior::IdentityPrior;
use crate::dataset::Unit;
pub use crate::synth::head::Part;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use tch::{nn, Device, Kind, Tensor};

pub const FORMAT: &str = "sdfm-model";
/// 3: the network's `architecture` apart from the run's `training` settings (version 2 kept
/// both in one `config`; it still loads).
pub const FORMAT_VERSION: u32 = 3;

/// Held while a network is seeded and initialised: initialisation draws from torch's global
/// generator, which every thread shares.
pub(crate) static INIT_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Builds a network with torch's global generator seeded to `seed`, under [`INIT_LOCK`].
pub(crate) fn seeded_init<T>(seed: u64, build: impl FnOnce() -> T) -> T {
    let _rng = INIT_LOCK.lock().unwrap_or_else(|p| p.into_inner());
    tch::manual_seed(seed as i64);
    build()
}

/// Scalar scales: the networks see and predict displacements / `geometry_scale` and albedo
/// deltas / `albedo_scale` (RMS over the training samples), so losses and initialisation are
/// independent of the dataset's unit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalisation {
    pub geometry_scale: f32,
    pub albedo_scale: f32,
}

impl Default for Normalisation {
    fn default() -> Self {
        Normalisation { geometry_scale: 1.0, albedo_scale: 1.0 }
    }
}

/// Where a model came from (free to extend; every field optional on read).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Provenance {
    pub dataset: Option<String>,
    pub dataset_seed: Option<u64>,
    pub dataset_samples: usize,
    pub train_subjects: Vec<u32>,
    pub validation_subjects: Vec<u32>,
    pub seed: u64,
    pub epochs: usize,
    pub steps: u64,
    pub final_loss: Option<f64>,
    pub validation_error: Option<f64>,
    pub validation_unit: Option<String>,
    pub seconds: f64,
    pub device: Option<String>,
    pub sdfm_version: String,
    /// What training read ([`Protocol`]); reading a file from before it was recorded derives
    /// it from the file's training settings. None only on a model no run has trained.
    pub protocol: Option<Protocol>,
}

/// The JSON metadata of a model file (`__metadata__["sdfm"]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelMeta {
    pub format: String,
    pub version: u32,
    /// What the network is: every load and decode reads it.
    pub architecture: Architecture,
    /// How it was trained (provenance; a resumed run continues with it).
    pub training: Training,
    /// Blendweight names in vector order.
    pub expressions: Vec<String>,
    pub unit: Unit,
    pub vertex_count: usize,
    pub has_albedo: bool,
    pub normalisation: Normalisation,
    #[serde(default)]
    pub provenance: Provenance,
    /// Optional super-resolution companion: a file name relative to the model file. Its weights
    /// may instead live in this file under the `super_resolution.` prefix.
    #[serde(default)]
    pub super_resolution: Option<String>,
    /// Template vertex of each 2D landmark, in the order of `landmark_layout` (iBUG 68 for the
    /// built-in database), copied from the training dataset; absent when it had none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub landmark_vertices: Option<Vec<u32>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub landmark_layout: Option<String>,
    /// The head's parts (skin, eyes, teeth, …) as vertex, polygon and triangle ranges of the
    /// template, copied from a training dataset built on the ICT head (`source.head.parts`);
    /// empty when it had none, which [`FaceModel::parts`] reads as one skin part.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub parts: Vec<Part>,
    /// The training subjects' identity codes, which [`FaceModel::sample_identity`] blends
    /// (model/identity_prior.rs); absent from files trained before it, which sample N(0, I).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub identity_prior: Option<IdentityPrior>,
}

impl ModelMeta {
    /// Where the super-resolution companion named by the model file at `model_path` is (its name
    /// is relative to the model's folder unless absolute); `None` when it names none.
    pub fn super_resolution_path(&self, model_path: &std::path::Path) -> Option<std::path::PathBuf> {
        let path = std::path::Path::new(self.super_resolution.as_deref()?);
        Some(if path.is_absolute() { path.to_path_buf() } else { model_path.parent().unwrap_or(std::path::Path::new(".")).join(path) })
    }

    /// The architecture and the training settings together, as a run reads them.
    pub fn config(&self) -> Config {
        Config { architecture: self.architecture.clone(), training: self.training.clone() }
    }

    /// The training protocol: the one recorded, else what the training settings ask for.
    pub fn protocol(&self) -> Protocol {
        self.provenance.protocol.unwrap_or_else(|| self.training.protocol())
    }

    /// Takes the dataset's landmark definition (vertices and layout name), so that renders and
    /// fits of this model can place its landmarks.
    pub fn take_landmarks_from(&mut self, dataset: &crate::dataset::Dataset) {
        self.landmark_vertices = dataset.landmark_vertices().map(<[u32]>::to_vec);
        self.landmark_layout = self.landmark_vertices.as_ref().and(dataset.meta().landmark_layout.clone());
    }

    /// Takes the dataset's head parts (`source.head.parts`, written by `sdfm synth --head`),
    /// checked against its mesh; none when its source records no head.
    pub fn take_parts_from(&mut self, dataset: &crate::dataset::Dataset) -> Result<()> {
        let field = "metadata 'source.head.parts'";
        self.parts = match dataset.meta().source.get("head").and_then(|h| h.get("parts")) {
            None => Vec::new(),
            Some(parts) => serde_json::from_value(parts.clone()).map_err(|e| Error::format(dataset.path(), Some(field.into()), e.to_string()))?,
        };
        check_parts(&self.parts, dataset.vertex_count(), dataset.triangles().len()).map_err(|why| Error::format(dataset.path(), Some(field.into()), why))
    }
}

/// The part a model without recorded parts is: all of it, skin.
pub const WHOLE_PART: &str = "skin";

/// Why `parts` cannot be ranges of a mesh of `vertices` and `triangles`, if they cannot.
pub(crate) fn check_parts(parts: &[Part], vertices: usize, triangles: usize) -> std::result::Result<(), String> {
    for (i, p) in parts.iter().enumerate() {
        let within = |[start, end]: [usize; 2], limit: usize| start <= end && end <= limit;
        if p.name.is_empty() {
            return Err(format!("parts[{i}] has no name"));
        }
        if !within(p.vertices, vertices) {
            return Err(format!("parts[{i}] ({}) vertices {:?} are not a range of the {vertices} vertices", p.name, p.vertices));
        }
        if !within(p.triangles, triangles) {
            return Err(format!("parts[{i}] ({}) triangles {:?} are not a range of the {triangles} triangles", p.name, p.triangles));
        }
        if p.polygons[0] > p.polygons[1] {
            return Err(format!("parts[{i}] ({}) polygons {:?} end before they start", p.name, p.polygons));
        }
    }
    Ok(())
}

/// Template data fixed for a model: R, mean albedo and topology.
#[derive(Clone, Debug, PartialEq)]
pub struct Template {
    pub reference: Vec<[f32; 3]>,
    pub mean_albedo: Option<Vec<[f32; 3]>>,
    pub triangles: Vec<[u32; 3]>,
    pub uvs: Vec<[f32; 2]>,
    pub triangle_uvs: Vec<[u32; 3]>,
}

impl Template {
    pub fn from_dataset(d: &crate::dataset::Dataset) -> Self {
        Template {
            reference: d.reference().to_vec(),
            mean_albedo: d.mean_albedo().map(<[_]>::to_vec),
            triangles: d.triangles().to_vec(),
            uvs: d.uvs().to_vec(),
            triangle_uvs: d.triangle_uvs().to_vec(),
        }
    }
}

/// E_id, E_exp and D.
pub struct Network {
    pub identity: IdentityEncoder,
    pub expression: ExpressionEncoder,
    pub decoder: Decoder,
}

/// One training forward pass.
pub struct TrainOutput {
    pub geometry: Tensor,
    pub albedo: Option<Tensor>,
    pub q_id: DiagonalGaussian,
    pub q_exp: DiagonalGaussian,
}

impl Network {
    pub fn new(vs: &nn::Path, cfg: &Architecture, vertex_count: usize, expression_count: usize, has_albedo: bool) -> Self {
        Network {
            identity: IdentityEncoder::new(&(vs / "identity_encoder"), cfg, vertex_count, has_albedo),
            expression: ExpressionEncoder::new(&(vs / "expression_encoder"), cfg, expression_count),
            decoder: Decoder::new(&(vs / "decoder"), cfg, vertex_count, has_albedo),
        }
    }

    /// Training pass: both codes by reparametrisation (eq. 2, 4) with the given standard normal
    /// noise (B × n_id, B × n_exp), then D (eq. 5), with `trunk_noise` (B × n_id, scaled) on the
    /// trunk's copy of z_id (`Config::trunk_identity_noise`).
    pub fn forward_train(&self, identity_input: &Tensor, blendweights: &Tensor, eps_id: &Tensor, eps_exp: &Tensor, trunk_noise: Option<&Tensor>) -> TrainOutput {
        let q_id = self.identity.forward(identity_input);
        let q_exp = self.expression.forward(blendweights);
        let (geometry, albedo) = self.decoder.forward_with_trunk_noise(&q_id.sample_with(eps_id), &q_exp.sample_with(eps_exp), trunk_noise);
        TrainOutput { geometry, albedo, q_id, q_exp }
    }
}

/// Decoded frames, row-major: `vertices` frames×V×3 absolute positions (R + d), `albedo`
/// frames×V×3 linear RGB (mean + t) when the model has albedo.
#[derive(Clone, Debug, PartialEq)]
pub struct Decoded {
    pub frames: usize,
    pub vertices: Vec<f32>,
    pub albedo: Option<Vec<f32>>,
}

pub struct FaceModel {
    pub vs: nn::VarStore,
    pub net: Network,
    pub meta: ModelMeta,
    pub template: Template,
    /// R flattened, 1 × V·3, on the model's device.
    reference: Tensor,
    mean_albedo: Option<Tensor>,
    /// Whether one-frame CPU decodes read half-precision copies of the heads ([`Self::set_half_precision_one_frame`]).
    half_one_frame: std::sync::atomic::AtomicBool,
    /// Those copies (geometry, albedo), taken from the f32 weights at the first such decode.
    half_heads: [std::sync::OnceLock<Vec<half::f16>>; 2],
}

/// The identity part of a face's first decoder layer (W_id·z_id + b), computed once per face.
pub struct IdentityCache {
    pub z_id: Vec<f32>,
    part: Tensor,
}

/// What a decode reads per frame (row-major, frames × width).
#[derive(Clone, Copy, Debug)]
pub enum Expression<'a> {
    /// E blendweights per frame, through μ_exp (sliders, performances).
    Blendweights(&'a [f32]),
    /// n_exp expression codes per frame (edited or fitted latents).
    Code(&'a [f32]),
}

impl<'a> Expression<'a> {
    fn values(&self) -> &'a [f32] {
        match *self {
            Expression::Blendweights(v) | Expression::Code(v) => v,
        }
    }
}

/// An expression checked and on the device.
enum ExpressionInput {
    Weights(Tensor),
    Code(Tensor),
}

impl ExpressionInput {
    fn frames(&self) -> usize {
        match self {
            ExpressionInput::Weights(t) | ExpressionInput::Code(t) => t.size()[0] as usize,
        }
    }
}

/// A face (an identity) ready for fast expression changes.
pub struct FaceDecoder<'a> {
    pub model: &'a FaceModel,
    pub cache: IdentityCache,
}

fn host_tensor(values: &[f32], shape: &[i64], device: Device) -> Tensor {
    Tensor::from_slice(values).view(shape).to_device(device)
}


fn check_finite(field: &str, values: &[f32]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::invalid(field, values[i], format!("value at index {i} is not finite"))),
    }
}

impl FaceModel {
    /// A freshly initialised model (Glorot, seeded by `cfg.training.seed`) for this template.
    /// `cfg` was validated where it entered (a model or checkpoint file's metadata, training's
    /// `TrainOptions`), and is not checked again.
    pub fn new(cfg: &Config, expressions: Vec<String>, unit: Unit, template: Template, normalisation: Normalisation, device: Device) -> Result<Self> {
        let v = template.reference.len();
        if v == 0 {
            return Err(Error::invalid("reference", "0 vertices", "the template has no vertices"));
        }
        if expressions.is_empty() {
            return Err(Error::invalid("expressions", "[]", "a model needs at least one expression"));
        }
        if let Some(m) = &template.mean_albedo {
            if m.len() != v {
                return Err(Error::invalid("mean_albedo", format!("{} vertices", m.len()), format!("the reference has {v}")));
            }
        }
        for (name, s) in [("geometry_scale", normalisation.geometry_scale), ("albedo_scale", normalisation.albedo_scale)] {
            if !(s > 0.0 && s.is_finite()) {
                return Err(Error::invalid(name, s, "a normalisation scale must be positive"));
            }
        }
        let has_albedo = template.mean_albedo.is_some();
        // Models built at the same time on other threads cannot interleave their draws with ours.
        let (vs, net) = seeded_init(cfg.training.seed, || {
            let vs = nn::VarStore::new(device);
            let net = Network::new(&vs.root(), &cfg.architecture, v, expressions.len(), has_albedo);
            (vs, net)
        });
        let reference = host_tensor(bytemuck::cast_slice(&template.reference), &[1, (v * 3) as i64], device);
        let mean_albedo = template.mean_albedo.as_ref().map(|m| host_tensor(bytemuck::cast_slice(m), &[1, (v * 3) as i64], device));
        let meta = ModelMeta {
            format: FORMAT.into(),
            version: FORMAT_VERSION,
            architecture: cfg.architecture.clone(),
            training: cfg.training.clone(),
            expressions,
            unit,
            vertex_count: v,
            has_albedo,
            normalisation,
            provenance: Provenance { sdfm_version: crate::VERSION.into(), seed: cfg.training.seed, protocol: Some(cfg.training.protocol()), ..Default::default() },
            super_resolution: None,
            landmark_vertices: None,
            landmark_layout: None,
            parts: Vec::new(),
            identity_prior: None,
        };
        Ok(FaceModel { vs, net, meta, template, reference, mean_albedo, half_one_frame: false.into(), half_heads: Default::default() })
    }

    /// Whether one-frame CPU decodes (the slider path) read the heads' weights in half
    /// precision, widened to f32 in the dot: half the bytes of a decode bound by reading them
    /// (docs/benchmarks.md has the rates, and the error in the model's units: about 1e-3 of the
    /// offsets). Batches always read f32. Off by default; the add-on's live mesh turns it on.
    /// The copies are taken at the first such decode, so a model still being trained keeps it off.
    pub fn set_half_precision_one_frame(&self, on: bool) {
        self.half_one_frame.store(on, std::sync::atomic::Ordering::Relaxed);
    }

    pub fn half_precision_one_frame(&self) -> bool {
        self.half_one_frame.load(std::sync::atomic::Ordering::Relaxed)
    }

    pub fn device(&self) -> Device {
        self.vs.device()
    }
    pub fn vertex_count(&self) -> usize {
        self.meta.vertex_count
    }
    pub fn expression_count(&self) -> usize {
        self.meta.expressions.len()
    }
    pub fn n_id(&self) -> usize {
        self.meta.architecture.n_id
    }
    pub fn n_exp(&self) -> usize {
        self.meta.architecture.n_exp
    }
    pub fn has_albedo(&self) -> bool {
        self.meta.has_albedo
    }
    pub fn expressions(&self) -> &[String] {
        &self.meta.expressions
    }
    /// The head's parts as recorded, or one skin part over the whole template for a model
    /// trained on a dataset without them (and every file from before they were recorded).
    pub fn parts(&self) -> Vec<Part> {
        if !self.meta.parts.is_empty() {
            return self.meta.parts.clone();
        }
        let (v, t) = (self.vertex_count(), self.template.triangles.len());
        vec![Part { name: WHOLE_PART.into(), vertices: [0, v], polygons: [0, t], triangles: [0, t] }]
    }

    /// The identity encoder's input for neutral displacements `d` and albedo deltas `t`
    /// (host rows, B × V·3 each), normalised: B × input_dim on the device.
    ///
    /// Besides the per-modality scale, the whole vector is divided by √(input_dim) so that its
    /// norm, not each element, is ≈ 1: Adam moves every weight by ≈ lr per step, so a first
    /// layer with 3V (or 6V) inputs of unit size would change its outputs by ≈ lr·3V per step
    /// (≈ 6 at 2k vertices) and training diverges; with unit norm the change is ≈ lr·√(3V).
    pub fn identity_input(&self, displacements: &Tensor, albedo_deltas: Option<&Tensor>) -> Tensor {
        let dim = self.net.identity.input_dim as f64;
        let g = displacements / (self.meta.normalisation.geometry_scale as f64 * dim.sqrt());
        if !self.has_albedo() {
            return g;
        }
        let a = match albedo_deltas {
            Some(t) => t / (self.meta.normalisation.albedo_scale as f64 * dim.sqrt()),
            None => g.zeros_like(),
        };
        Tensor::cat(&[g, a], 1)
    }

    /// Number of frames in `values` rows of `cols`, with the field named in errors.
    fn frames_of(field: &str, values: &[f32], cols: usize, what: &str) -> Result<usize> {
        if values.is_empty() || values.len() % cols != 0 {
            return Err(Error::invalid(field, format!("{} values", values.len()), format!("expected frames × {cols} ({what})")));
        }
        check_finite(field, values)?;
        Ok(values.len() / cols)
    }

    fn z_id_tensor(&self, z_id: &[f32]) -> Result<Tensor> {
        let n = self.n_id();
        if z_id.len() != n {
            return Err(Error::invalid("z_id", format!("{} values", z_id.len()), format!("this model's identity code has n_id = {n}")));
        }
        check_finite("z_id", z_id)?;
        Ok(host_tensor(z_id, &[1, n as i64], self.device()))
    }

    /// z_id = μ_id of a neutral mesh (`vertices` V×3 flattened, absolute positions in the model's
    /// space) and its linear albedo (V×3, optional: the mean albedo is assumed without it).
    pub fn encode_identity(&self, neutral_vertices: &[f32], neutral_albedo: Option<&[f32]>) -> Result<Vec<f32>> {
        let v = self.vertex_count();
        if neutral_vertices.len() != v * 3 {
            return Err(Error::invalid(
                "vertices",
                format!("{} vertices", neutral_vertices.len() / 3),
                format!("the model has {v} vertices; the mesh must use the model's topology"),
            ));
        }
        check_finite("vertices", neutral_vertices)?;
        if let Some(a) = neutral_albedo {
            if a.len() != v * 3 {
                return Err(Error::invalid("albedo", format!("{} vertices", a.len() / 3), format!("the model has {v} vertices")));
            }
            check_finite("albedo", a)?;
        }
        tch::no_grad(|| {
            let x = host_tensor(neutral_vertices, &[1, (v * 3) as i64], self.device()) - &self.reference;
            let t = match (neutral_albedo, &self.mean_albedo) {
                (Some(a), Some(mean)) => Some(host_tensor(a, &[1, (v * 3) as i64], self.device()) - mean),
                _ => None,
            };
            to_host(&self.net.identity.mean(&self.identity_input(&x, t.as_ref())))
        })
    }

    /// A new identity from `seed` (portable: the same code on every machine): a blend of a few
    /// training subjects' codes where the file keeps them ([`IdentityPrior::sample`]), else
    /// z_id ~ N(0, I).
    pub fn sample_identity(&self, seed: u64) -> Vec<f32> {
        match &self.meta.identity_prior {
            Some(prior) => prior.sample(seed),
            None => SplitMix64(seed).normals(self.n_id()),
        }
    }

    /// z_exp = μ_exp of blendweights (frames × E flattened) → frames × n_exp.
    pub fn encode_expression(&self, blendweights: &[f32]) -> Result<Vec<f32>> {
        let b = self.blendweight_tensor(blendweights)?;
        tch::no_grad(|| to_host(&self.net.expression.mean(&b)))
    }

    fn blendweight_tensor(&self, blendweights: &[f32]) -> Result<Tensor> {
        let e = self.expression_count();
        let frames = Self::frames_of("blendweights", blendweights, e, &format!("the model has {e} expressions"))?;
        Ok(host_tensor(blendweights, &[frames as i64, e as i64], self.device()))
    }

    fn z_exp_tensor(&self, z_exp: &[f32]) -> Result<Tensor> {
        let n = self.n_exp();
        let frames = Self::frames_of("z_exp", z_exp, n, &format!("n_exp = {n}"))?;
        Ok(host_tensor(z_exp, &[frames as i64, n as i64], self.device()))
    }

    /// scale·(W·h + b) + offset for one output head, written into `out` (rows × 3V host
    /// floats). Computed as W·(scale·h) + (scale·b + offset): the scale lands on the small
    /// B × w activation and the offset on a 1 × 3V bias, so one GEMM and one bias pass produce
    /// the final values, on the CPU straight into `out`. Before, the GEMM output was scaled and offset in place
    /// (two more passes over B × 3V) and then copied to the host (a third): at 1,000 frames ×
    /// 49k vertices, three passes over 588 MB per head.
    fn head_into(&self, head: &nn::Linear, half_copy: &std::sync::OnceLock<Vec<half::f16>>, h: &Tensor, scale: f32, offset: &Tensor, out: &mut [f32]) -> Result<()> {
        if h.size()[0] == 1 && self.device() == Device::Cpu {
            let half = self.half_precision_one_frame().then_some(half_copy);
            if one_frame_head_into(head, half, h, scale, offset, out)? {
                return Ok(());
            }
        }
        let bias = match &head.bs {
            Some(b) => b.f_mul_scalar(scale as f64)?.f_add(offset)?,
            None => offset.shallow_clone(),
        };
        let hs = h.f_mul_scalar(scale as f64)?;
        let wt = head.ws.f_tr()?;
        let (rows, cols) = (h.size()[0], head.ws.size()[0]);
        assert_eq!(out.len(), (rows * cols) as usize, "head_into: the caller checked the output size");
        // SAFETY: `view` borrows `out`'s rows × cols f32 buffer (contiguous, CPU) and is dropped
        // at the end of this function, while `out` is still borrowed.
        let mut view = unsafe { Tensor::f_from_blob(out.as_mut_ptr() as *const u8, &[rows, cols], &[cols, 1], Kind::Float, Device::Cpu)? };
        if self.device() == Device::Cpu {
            // mm into `out`, then the bias in place: addmm_out with a broadcast bias first copies
            // the bias into all of `out` and then runs the GEMM with beta = 1 (reading `out` back),
            // measured 1.2× slower than these two at 1,000 frames × 49k vertices.
            let _ = hs.f_mm_out(&view, &wt)?;
            let _ = view.f_add_(&bias)?;
        } else {
            view.f_copy_(&bias.f_addmm(&hs, &wt)?)?;
        }
        Ok(())
    }

    /// The one decode; every other decode of a model calls it. Frames of `expression` (given
    /// `identity`, from [`Self::identity_cache`]) through the trunk once, then each head whose
    /// buffer is given, straight into it: `vertices` the absolute positions R + geometry_scale ·
    /// D_geo(h), `albedo` linear RGB mean + albedo_scale · D_alb(h), frames × V × 3 each. Heads
    /// without a buffer are not evaluated (each is a (last width) × 3V matrix read in full, so
    /// the slider path asks for geometry alone). Returns the frame count; errors name the output
    /// and both sizes.
    pub fn decode_into(&self, identity: &IdentityCache, expression: Expression<'_>, vertices: Option<&mut [f32]>, albedo: Option<&mut [f32]>) -> Result<usize> {
        let z_exp = match expression {
            Expression::Blendweights(b) => ExpressionInput::Weights(self.blendweight_tensor(b)?),
            Expression::Code(z) => ExpressionInput::Code(self.z_exp_tensor(z)?),
        };
        let frames = z_exp.frames();
        let (v, n) = (self.vertex_count(), frames * self.vertex_count() * 3);
        let expected = || format!("expected {frames} frames × {v} vertices × 3 = {n} values");
        if vertices.is_none() && albedo.is_none() {
            return Err(Error::invalid("outputs", "none", "a decode needs a vertices or an albedo buffer"));
        }
        if let Some(out) = &vertices {
            if out.len() != n {
                return Err(Error::invalid("out vertices", format!("{} values", out.len()), expected()));
            }
        }
        if let Some(out) = &albedo {
            if !self.has_albedo() {
                return Err(Error::invalid("out albedo", "given", "this model was trained without albedo"));
            }
            if out.len() != n {
                return Err(Error::invalid("out albedo", format!("{} values", out.len()), expected()));
            }
        }
        tch::no_grad(|| {
            let z_exp = match z_exp {
                ExpressionInput::Weights(b) => self.net.expression.mean(&b),
                ExpressionInput::Code(z) => z,
            };
            let h = self.net.decoder.trunk(&identity.part, &z_exp);
            if let Some(out) = vertices {
                self.head_into(&self.net.decoder.geometry, &self.half_heads[0], &h, self.meta.normalisation.geometry_scale, &self.reference, out)?;
            }
            if let (Some(out), Some(head), Some(mean)) = (albedo, &self.net.decoder.albedo, &self.mean_albedo) {
                self.head_into(head, &self.half_heads[1], &h, self.meta.normalisation.albedo_scale, mean, out)?;
            }
            Ok(frames)
        })
    }

    /// A new frames × V × 3 buffer, zeroed by calloc: untouched pages cost nothing until the GEMM
    /// writes them (that first touch still costs about as much as the GEMM at 1,000 frames × 49k
    /// vertices: callers decoding many batches reuse a buffer through [`Self::decode_into`]).
    fn frame_buffer(&self, expression: Expression<'_>) -> Vec<f32> {
        let per_frame = match expression {
            Expression::Blendweights(_) => self.expression_count(),
            Expression::Code(_) => self.n_exp(),
        };
        vec![0.0f32; expression.values().len() / per_frame.max(1) * self.vertex_count() * 3]
    }

    /// [`Self::decode_into`] new buffers: the vertices, and the albedo when the model has it.
    pub fn decode(&self, identity: &IdentityCache, expression: Expression<'_>) -> Result<Decoded> {
        let mut vertices = self.frame_buffer(expression);
        let mut albedo = self.has_albedo().then(|| self.frame_buffer(expression));
        let frames = self.decode_into(identity, expression, Some(&mut vertices), albedo.as_deref_mut())?;
        Ok(Decoded { frames, vertices, albedo })
    }

    /// Geometry only, as offsets from `rest` (V × 3, a mesh's own rest positions): frames × V × 3
    /// decoded positions minus `rest`. The live mesh in Blender stores offsets from the shape it
    /// was built with; subtracting here, in the pass after the decode added the model's
    /// reference, spares the caller a copy of the absolute positions and a second pass.
    pub fn decode_offsets(&self, identity: &IdentityCache, blendweights: &[f32], rest: &[f32]) -> Result<Vec<f32>> {
        let per_frame = self.vertex_count() * 3;
        if rest.len() != per_frame {
            return Err(Error::invalid("rest", format!("{} values", rest.len()), format!("expected {} vertices × 3 = {per_frame}", self.vertex_count())));
        }
        let expression = Expression::Blendweights(blendweights);
        let mut out = self.frame_buffer(expression);
        self.decode_into(identity, expression, Some(&mut out), None)?;
        for frame in out.chunks_exact_mut(per_frame) {
            frame.iter_mut().zip(rest).for_each(|(o, r)| *o -= r);
        }
        Ok(out)
    }

    /// [`Self::decode`] from an identity code and blendweights (frames × E): the identity part
    /// is one n_id × (first width) product, so decoding from a code costs what a cached face does.
    pub fn decode_blendweights(&self, z_id: &[f32], blendweights: &[f32]) -> Result<Decoded> {
        self.decode(&self.identity_cache(z_id)?, Expression::Blendweights(blendweights))
    }

    /// A blendweight vector from (name, value) pairs; unnamed expressions are 0.
    pub fn blendweights_from_names(&self, pairs: &[(String, f32)]) -> Result<Vec<f32>> {
        let mut b = vec![0.0; self.expression_count()];
        for (name, value) in pairs {
            let k = self.meta.expressions.iter().position(|e| e == name).ok_or_else(|| {
                Error::invalid("expression", name, format!("not in this model; it has {}", self.meta.expressions.join(", ")))
            })?;
            if !value.is_finite() {
                return Err(Error::invalid(format!("weight of {name}"), value, "must be finite"));
            }
            b[k] = *value;
        }
        Ok(b)
    }

    /// One decoded frame as a mesh in the template's topology (albedo as vertex colours).
    pub fn mesh(&self, vertices: &[f32], albedo: Option<&[f32]>) -> crate::mesh::Mesh {
        let rows = |v: &[f32]| v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect::<Vec<[f32; 3]>>();
        crate::mesh::Mesh {
            positions: rows(vertices),
            triangles: self.template.triangles.clone(),
            uvs: self.template.uvs.clone(),
            triangle_uvs: self.template.triangle_uvs.clone(),
            colors: albedo.map(|a| rows(a).into_iter().map(|c| c.map(|x| x.clamp(0.0, 1.0))).collect()),
        }
    }

    /// Caches the identity part of the first decoder layer for `z_id`.
    pub fn identity_cache(&self, z_id: &[f32]) -> Result<IdentityCache> {
        let z = self.z_id_tensor(z_id)?;
        Ok(IdentityCache { z_id: z_id.to_vec(), part: tch::no_grad(|| self.net.decoder.identity_part(&z)) })
    }

    /// A face for `z_id`, ready for fast expression changes.
    pub fn face(&self, z_id: &[f32]) -> Result<FaceDecoder<'_>> {
        Ok(FaceDecoder { model: self, cache: self.identity_cache(z_id)? })
    }

}

impl std::fmt::Debug for FaceModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FaceModel").field("vertices", &self.meta.vertex_count).field("expressions", &self.meta.expressions.len()).field("device", &self.device()).finish()
    }
}

impl FaceDecoder<'_> {
    /// Geometry only (the slider path): frames × V × 3 absolute positions for blendweights.
    pub fn vertices(&self, blendweights: &[f32]) -> Result<Vec<f32>> {
        let expression = Expression::Blendweights(blendweights);
        let mut out = self.model.frame_buffer(expression);
        self.model.decode_into(&self.cache, expression, Some(&mut out), None)?;
        Ok(out)
    }
    /// Geometry only, as offsets from `rest`: [`FaceModel::decode_offsets`].
    pub fn offsets(&self, blendweights: &[f32], rest: &[f32]) -> Result<Vec<f32>> {
        self.model.decode_offsets(&self.cache, blendweights, rest)
    }
    /// Albedo only: frames × V × 3 linear RGB; an error for a geometry-only model.
    pub fn albedo(&self, blendweights: &[f32]) -> Result<Vec<f32>> {
        let expression = Expression::Blendweights(blendweights);
        let mut out = self.model.frame_buffer(expression);
        self.model.decode_into(&self.cache, expression, None, Some(&mut out))?;
        Ok(out)
    }
    /// Both heads (as the model has them) for blendweights or codes.
    pub fn decode(&self, expression: Expression<'_>) -> Result<Decoded> {
        self.model.decode(&self.cache, expression)
    }
}

/// [`FaceModel::head_into`] for one frame on the CPU, as one pass over the head's weights:
/// out[i] = scale · (W_i · h + b_i) + offset_i, each row of W (3V × w, row-major) a dot product
/// with the w floats of h, split over threads when libtorch uses more than one. One frame is a GEMV that reads
/// the whole (w × 3V) matrix and does 2 flops per float read, so it is bound by memory; libtorch's
/// mm of 1 × w by the transposed weights read it at about a third of this machine's bandwidth
/// (21 ms for the 75.7 MB head at 49k vertices, against a 2.8 ms floor). Returns false (nothing
/// written) when a tensor is not a contiguous f32 CPU tensor of the expected size; the caller
/// then takes the libtorch path. With `half`, the rows are read from that half-precision copy of
/// W (made on first use), widened in the dot: half the bytes.
fn one_frame_head_into(head: &nn::Linear, half: Option<&std::sync::OnceLock<Vec<half::f16>>>, h: &Tensor, scale: f32, offset: &Tensor, out: &mut [f32]) -> Result<bool> {
    let (cols, width) = (out.len(), h.numel());
    if !is_host_f32(&head.ws, cols * width) || !is_host_f32(offset, cols) || head.bs.as_ref().is_some_and(|b| !is_host_f32(b, cols)) {
        return Ok(false);
    }
    let h = to_host(h)?;
    // SAFETY: contiguous f32 CPU tensors of the sizes checked above, read only while `self` (and
    // so the model's weights and reference) is borrowed; a model's tensors change only in
    // training, which holds it mutably.
    let (weights, offset, bias) = unsafe {
        (
            std::slice::from_raw_parts(head.ws.data_ptr() as *const f32, cols * width),
            std::slice::from_raw_parts(offset.data_ptr() as *const f32, cols),
            head.bs.as_ref().map(|b| std::slice::from_raw_parts(b.data_ptr() as *const f32, cols)),
        )
    };
    let bias_of = |i: usize| bias.map_or(0.0, |b| b[i]);
    let half_weights = half.map(|copy| copy.get_or_init(|| weights.iter().map(|&w| half::f16::from_f32(w)).collect()).as_slice());
    let half_dot = crate::tensor_ops::half_dot_kernel();
    let rows_of = |out: &mut [f32], first: usize| match half_weights {
        Some(w) => {
            for (k, o) in out.iter_mut().enumerate() {
                let i = first + k;
                *o = scale * (half_dot(&w[i * width..(i + 1) * width], &h) + bias_of(i)) + offset[i];
            }
        }
        None => {
            for (k, o) in out.iter_mut().enumerate() {
                let i = first + k;
                *o = scale * (lane_dot(&weights[i * width..(i + 1) * width], &h) + bias_of(i)) + offset[i];
            }
        }
    };
    // With one libtorch thread (`set_threads(1)`) the decode stays on the caller's thread;
    // otherwise chunks of 4,096 rows (2 MB of weights at w = 128) go to rayon's pool, a thread per
    // core. One equal part per libtorch thread instead was 5–35 % slower at 49k vertices
    // (`sdfm model bench`, 3 alternated runs): the threads do not finish together.
    if tch::get_num_threads() <= 1 {
        rows_of(out, 0);
    } else {
        use rayon::prelude::*;
        const CHUNK: usize = 4096;
        out.par_chunks_mut(CHUNK).enumerate().for_each(|(c, rows)| rows_of(rows, c * CHUNK));
    }
    Ok(true)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::dataset::Dataset;

    /// A small config so tests stay fast.
    pub fn small_config() -> Config {
        // Tiny matrices: torch's intra-op threads only spin against the other tests (10× slower).
        tch::set_num_threads(1);
        // With the bilinear term (no longer a default) so the tests keep covering it.
        Config { architecture: crate::model::Architecture { n_id: 8, n_exp: 16, decoder_widths: vec![64, 64], bilinear_rank: 24, ..Default::default() }, training: crate::model::Training { batch_size: 8, device: crate::device::DeviceChoice::Cpu, ..Default::default() } }
    }

    pub fn tiny_model(dir: &std::path::Path, albedo: bool) -> (Dataset, FaceModel) {
        let path = dir.join("tiny.sdfmdata");
        crate::dataset::testing::write(&path, 6, 4, albedo);
        let d = Dataset::open(&path).unwrap();
        let m = FaceModel::new(&small_config(), d.meta().expressions.clone(), d.meta().unit, Template::from_dataset(&d), Normalisation { geometry_scale: 2.0, albedo_scale: 0.1 }, Device::Cpu).unwrap();
        (d, m)
    }

    #[test]
    fn trunk_noise_moves_only_the_trunks_copy_of_z_id() {
        use tch::nn::Module;
        let dir = tempfile::tempdir().unwrap();
        let (_, m) = tiny_model(dir.path(), true);
        let dec = &m.net.decoder;
        tch::manual_seed(5);
        let (z, ze, noise) = (Tensor::randn([3, 8], tch::kind::FLOAT_CPU), Tensor::randn([3, 16], tch::kind::FLOAT_CPU), Tensor::randn([3, 8], tch::kind::FLOAT_CPU));
        let max_diff = |a: &Tensor, b: &Tensor| (a - b).abs().max().double_value(&[]);
        let clean = dec.forward(&z, &ze).0;
        assert_eq!(max_diff(&clean, &dec.forward_with_trunk_noise(&z, &ze, Some(&z.zeros_like())).0), 0.0);
        let noisy = dec.forward_with_trunk_noise(&z, &ze, Some(&noise)).0;
        assert!(max_diff(&clean, &noisy) > 1e-4);
        assert!(dec.bilinear.is_some(), "the test config has the bilinear term");
        let part = Tensor::cat(&[dec.input_id.forward(&(&z + &noise)), dec.shortcut_id.as_ref().unwrap().forward(&z), dec.bilinear.as_ref().unwrap().identity_share(&z)], 1);
        assert!(max_diff(&noisy, &dec.geometry(&dec.trunk(&part, &ze))) < 1e-6, "the shortcut's and the bilinear term's copies of z_id must stay clean");
    }

    #[test]
    fn shapes_and_every_parameter_gets_a_gradient() {
        let dir = tempfile::tempdir().unwrap();
        let (d, m) = tiny_model(dir.path(), true);
        let v3 = (d.vertex_count() * 3) as i64;
        tch::manual_seed(3);
        let x = Tensor::randn([5, v3], tch::kind::FLOAT_CPU);
        let t = Tensor::randn([5, v3], tch::kind::FLOAT_CPU);
        let b = Tensor::rand([5, 4], tch::kind::FLOAT_CPU);
        let out = m.net.forward_train(&m.identity_input(&x, Some(&t)), &b, &Tensor::randn([5, 8], tch::kind::FLOAT_CPU), &Tensor::randn([5, 16], tch::kind::FLOAT_CPU), None);
        assert_eq!(out.geometry.size(), [5, v3]);
        assert_eq!(out.albedo.as_ref().unwrap().size(), [5, v3]);
        assert_eq!(out.q_id.mu.size(), [5, 8]);
        assert_eq!(out.q_exp.logvar.size(), [5, 16]);
        let loss = out.geometry.abs().mean(Kind::Float) + out.albedo.unwrap().abs().mean(Kind::Float) + out.q_id.kl() + out.q_exp.kl();
        loss.backward();
        for (name, p) in m.vs.variables() {
            let g = p.grad();
            assert!(g.defined(), "{name} has no gradient");
            assert!(g.abs().sum(Kind::Float).double_value(&[]) > 0.0, "{name} has a zero gradient");
        }
    }

    #[test]
    fn decode_shapes_cache_equals_full_decode_and_batches_match_single_frames() {
        let dir = tempfile::tempdir().unwrap();
        let (d, m) = tiny_model(dir.path(), true);
        let v = d.vertex_count();
        let z = m.encode_identity(bytemuck::cast_slice(&d.positions(d.neutral_of(0).unwrap())), None).unwrap();
        assert_eq!(z.len(), 8);
        let b: Vec<f32> = vec![0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.5, 0.0, 0.2, 0.3, 0.0, 1.0];
        let full = m.decode_blendweights(&z, &b).unwrap();
        assert_eq!((full.frames, full.vertices.len(), full.albedo.as_ref().unwrap().len()), (3, 3 * v * 3, 3 * v * 3));
        let face = m.face(&z).unwrap();
        assert_eq!(face.vertices(&b).unwrap(), full.vertices);
        assert_eq!(face.albedo(&b).unwrap(), *full.albedo.as_ref().unwrap());
        // One frame takes the host GEMV, three libtorch's mm: the same values.
        let second = m.decode_blendweights(&z, &b[4..8]).unwrap();
        for (a, c) in second.vertices.iter().zip(&full.vertices[v * 3..2 * v * 3]) {
            assert!((a - c).abs() < 1e-5, "batched frame differs from the single frame");
        }
        for (a, c) in second.albedo.as_ref().unwrap().iter().zip(&full.albedo.as_ref().unwrap()[v * 3..2 * v * 3]) {
            assert!((a - c).abs() < 1e-5, "batched albedo differs from the single frame's");
        }
        // Into caller buffers (reused, dirty from the last call): the same values.
        let (mut vo, mut ao) = (vec![f32::NAN; 3 * v * 3], vec![f32::NAN; 3 * v * 3]);
        let id = m.identity_cache(&z).unwrap();
        let weights = Expression::Blendweights(&b);
        for _ in 0..2 {
            assert_eq!(m.decode_into(&id, weights, Some(&mut vo), Some(&mut ao)).unwrap(), 3);
            assert_eq!(vo, full.vertices);
            assert_eq!(ao, *full.albedo.as_ref().unwrap());
        }
        // One head alone: the same values as both.
        vo.fill(0.0);
        assert_eq!(m.decode_into(&id, weights, Some(&mut vo), None).unwrap(), 3);
        assert_eq!(vo, full.vertices);
        let ze = m.encode_expression(&b).unwrap();
        assert_eq!(ze.len(), 3 * 16);
        assert_eq!(m.decode(&id, Expression::Code(&ze)).unwrap(), full);
        assert_eq!(face.decode(Expression::Code(&ze)).unwrap(), full);
        vo.fill(0.0);
        assert_eq!(m.decode_into(&id, Expression::Code(&ze), Some(&mut vo), Some(&mut ao)).unwrap(), 3);
        assert_eq!(vo, full.vertices);
        let err = m.decode_into(&id, weights, Some(&mut vo[..v * 3]), Some(&mut ao)).unwrap_err().to_string();
        assert!(err.contains("out vertices") && err.contains(&format!("{} values", v * 3)) && err.contains(&format!("3 frames × {v} vertices")), "{err}");
        let err = m.decode_into(&id, weights, Some(&mut vo), Some(&mut ao[1..])).unwrap_err().to_string();
        assert!(err.contains("out albedo") && err.contains(&format!("{} values", 9 * v - 1)), "{err}");
        let err = m.decode_into(&id, weights, None, None).unwrap_err().to_string();
        assert!(err.contains("outputs"), "{err}");
        let err = m.decode_into(&id, Expression::Blendweights(&b[..5]), Some(&mut vo), None).unwrap_err().to_string();
        assert!(err.contains("blendweights") && err.contains("5 values"), "{err}");
        // Neutral blendweights on a zero identity decode near R only after training; here just finite.
        assert!(full.vertices.iter().all(|x| x.is_finite()));
        let named = m.blendweights_from_names(&[("expr2".into(), 0.5)]).unwrap();
        assert_eq!(named, vec![0.0, 0.0, 0.5, 0.0]);
        assert!(m.blendweights_from_names(&[("nope".into(), 1.0)]).unwrap_err().to_string().contains("expr0, expr1"));
        let mesh = m.mesh(&full.vertices[..v * 3], full.albedo.as_deref().map(|a| &a[..v * 3]));
        assert_eq!((mesh.positions.len(), mesh.triangles.len()), (v, d.triangles().len()));
        let s = m.sample_identity(5);
        assert_eq!(s, m.sample_identity(5));
        assert_ne!(s, m.sample_identity(6));
    }

    #[test]
    fn one_frame_head_equals_libtorch_in_both_precisions_on_every_thread_count_and_refuses_other_layouts() {
        // 10,007 rows (not a multiple of the chunk) of width 21 (not a multiple of the 16 lanes).
        let (cols, width) = (10_007i64, 21i64);
        let vs = nn::VarStore::new(Device::Cpu);
        let head = nn::linear(vs.root(), width, cols, Default::default());
        let h = Tensor::randn([1, width], (Kind::Float, Device::Cpu));
        let offset = Tensor::randn([cols], (Kind::Float, Device::Cpu));
        let want = to_host(&((head.ws.matmul(&h.tr()).squeeze_dim(1) + head.bs.as_ref().unwrap()).g_mul_scalar(0.5) + &offset)).unwrap();
        // The half path against libtorch on the same weights rounded to half precision.
        let rounded = head.ws.to_kind(Kind::Half).to_kind(Kind::Float);
        let want_half = to_host(&((rounded.matmul(&h.tr()).squeeze_dim(1) + head.bs.as_ref().unwrap()).g_mul_scalar(0.5) + &offset)).unwrap();
        let threads = tch::get_num_threads();
        for t in [1, 3] {
            tch::set_num_threads(t);
            let copy = std::sync::OnceLock::new();
            for (half, want) in [(None, &want), (Some(&copy), &want_half), (Some(&copy), &want_half)] {
                let mut out = vec![f32::NAN; cols as usize];
                assert!(tch::no_grad(|| one_frame_head_into(&head, half, &h, 0.5, &offset, &mut out)).unwrap());
                let worst = out.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
                assert!(worst < 1e-5, "{t} threads, half {}: max |diff| {worst}", half.is_some());
            }
        }
        tch::set_num_threads(threads);
        // A transposed (non-contiguous) weight, or an offset of another size, is left to libtorch.
        let transposed = nn::Linear { ws: Tensor::randn([width, cols], (Kind::Float, Device::Cpu)).tr(), bs: None };
        let mut out = vec![0.0; cols as usize];
        assert!(!one_frame_head_into(&transposed, None, &h, 1.0, &offset, &mut out).unwrap());
        assert!(!one_frame_head_into(&head, None, &h, 1.0, &offset.narrow(0, 0, cols - 1), &mut out).unwrap());
        assert!(out.iter().all(|&x| x == 0.0), "a refused call writes nothing");
    }

    #[test]
    fn the_paper_architecture_without_shortcuts_has_no_shortcut_weights_and_caches_alike() {
        let dir = tempfile::tempdir().unwrap();
        let (d, with) = tiny_model(dir.path(), false);
        let names = |m: &FaceModel| m.vs.variables().into_keys().filter(|n| n.contains("shortcut")).collect::<Vec<_>>();
        assert_eq!(names(&with).len(), 4, "{:?}", names(&with));
        // The paper's D: fully connected on [z_id, z_exp], no shortcuts and no bilinear term.
        let cfg = { let mut c = small_config(); c.architecture.linear_shortcuts = false; c.architecture.bilinear_rank = 0; c };
        let m = FaceModel::new(&cfg, d.meta().expressions.clone(), d.meta().unit, Template::from_dataset(&d), Normalisation { geometry_scale: 2.0, albedo_scale: 0.1 }, Device::Cpu).unwrap();
        assert!(names(&m).is_empty());
        assert!(!m.vs.variables().keys().any(|n| n.contains("bilinear")));
        let z = m.sample_identity(1);
        let b = [0.2f32, 0.0, 1.0, 0.5];
        assert_eq!(m.face(&z).unwrap().vertices(&b).unwrap(), m.decode_blendweights(&z, &b).unwrap().vertices);
        let path = dir.path().join("paper.sdfm");
        m.save(&path).unwrap();
        let back = FaceModel::load(&path, Device::Cpu).unwrap();
        assert_eq!(back.decode_blendweights(&z, &b).unwrap(), m.decode_blendweights(&z, &b).unwrap());
    }

    #[test]
    fn bad_inputs_are_clear_errors() {
        let dir = tempfile::tempdir().unwrap();
        let (d, m) = tiny_model(dir.path(), false);
        let z = vec![0.0; 8];
        let err = m.decode_blendweights(&z, &[0.0; 5]).unwrap_err().to_string();
        assert!(err.contains("blendweights") && err.contains("4 expressions"), "{err}");
        let err = m.decode_blendweights(&z, &[0.0, f32::NAN, 0.0, 0.0]).unwrap_err().to_string();
        assert!(err.contains("not finite"), "{err}");
        let err = m.encode_identity(&vec![0.0; 30], None).unwrap_err().to_string();
        assert!(err.contains("10 vertices") && err.contains(&format!("{} vertices", d.vertex_count())), "{err}");
        let err = m.decode_blendweights(&[0.0; 3], &[0.0; 4]).unwrap_err().to_string();
        assert!(err.contains("n_id = 8"), "{err}");
        let (mut vo, mut ao) = (vec![0.0; d.vertex_count() * 3], vec![0.0; d.vertex_count() * 3]);
        let id = m.identity_cache(&z).unwrap();
        let err = m.decode_into(&id, Expression::Blendweights(&[0.0; 4]), Some(&mut vo), Some(&mut ao)).unwrap_err().to_string();
        assert!(err.contains("out albedo") && err.contains("without albedo"), "{err}");
        m.decode_into(&id, Expression::Blendweights(&[0.0; 4]), Some(&mut vo), None).unwrap();
        assert_eq!(vo, m.decode_blendweights(&z, &[0.0; 4]).unwrap().vertices);
        let err = m.face(&z).unwrap().albedo(&[0.0; 4]).unwrap_err().to_string();
        assert!(err.contains("without albedo"), "{err}");
        assert!(m.encode_expression(&[]).is_err());
    }
}
