//! The nonlinearity yardstick (`sdfm model probe`, and a section of `sdfm eval`): on held-out
//! subjects, how well a model's expression deltas Δ(b) = P(b) − P(0) match the truth's, and how
//! much of the truth's non-additive part R(b) = Δ(b) − Σₑ bₑ·Δ(eₑ) it reproduces.
//!
//! - Δ cancels the identity: a model that misses a neutral's fine detail loses nothing here.
//! - R is exactly zero for anything linear in b (PCA + deltas, a bilinear model, a subject's own
//!   rig), so the non-additive R² = 1 − Σ‖R_model − R_truth‖² / Σ‖R_truth‖² is 0 for them and 1
//!   for the truth. Its identity-specific part takes R minus its mean over the probed subjects
//!   (per probe and vertex): what no identity-independent correction holds.
//! - Probe families are reported apart (intermediate intensities, pairs, three or more,
//!   extrapolation below 0 and above 1, held-out dynamic frames), each figure with a paired
//!   bootstrap 95 % interval over subjects (the same resamples for every model, so differences
//!   between models are intervals too).
//!
//! Without a ground-truth rig (user scans, ICT-FaceKit) only the dynamic frames have a known
//! answer: the frame against the subject's true neutral and statics, at the fitted weights.

use super::baselines::{Bilinear, LinearRig, PcaBlendshapes};
use super::bootstrap::{self, Interval, BOOTSTRAP};
use super::compare::{GroundTruth, Network, OwnRig, ShapeModel};
use super::shapes::{flat_positions, StaticShapes};
use crate::dataset::{Dataset, Split};
use crate::model::FaceModel;
use crate::progress::{check, Progress};
use crate::synth::random::{derive, Rng};
use crate::synth::CONFLICTING_PAIRS;
use crate::{Error, Result};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use tch::{Kind, Tensor};

/// Vertices whose true delta exceeds this many mm (model units when the unit is unknown) count
/// as moving: the delta error over them is not diluted by the still half of the face.
pub const MOVING_MM: f32 = 0.5;
/// Identity components of the closed-form baselines when no model is probed (the quality bar's
/// PCA-32); with models, the first model's identity size.
pub const BASELINE_COMPONENTS: usize = 32;
/// Dynamic frames decoded at once.
const FRAME_CHUNK: usize = 128;

#[derive(Clone, Debug)]
pub struct ProbeOptions {
    pub bootstrap: usize,
    /// Seeds the random pairs and triples and the bootstrap.
    pub seed: u64,
    /// Only the shared families of these names ([`families`]); None: every one. The dynamic
    /// families follow the dataset's frames either way.
    pub families: Option<Vec<String>>,
    /// Figures over these vertices alone (a head's part, such as the face without the eyeballs,
    /// teeth and tongue); None: every vertex. Every shape is still decoded whole.
    pub region: Option<Region>,
}

impl Default for ProbeOptions {
    fn default() -> Self {
        ProbeOptions { bootstrap: BOOTSTRAP, seed: 0, families: None, region: None }
    }
}

/// Vertices `[start, end)` the figures are taken over, and the name the report gives them.
#[derive(Clone, Debug, Serialize)]
pub struct Region {
    pub name: String,
    pub vertices: [usize; 2],
}

impl Region {
    /// The part `name` of `model` (a model file's `parts`), or an error naming the parts it has.
    pub fn part(model: &FaceModel, model_path: &Path, name: &str) -> Result<Region> {
        let parts = model.parts();
        match parts.iter().find(|p| p.name == name) {
            Some(p) => Ok(Region { name: name.to_string(), vertices: p.vertices }),
            None => Err(Error::format(
                model_path,
                Some("parts".into()),
                format!("has no part '{name}' (it has: {})", parts.iter().map(|p| p.name.as_str()).collect::<Vec<_>>().join(", ")),
            )),
        }
    }

    /// Columns of flat rows (n, 3V) that hold the region's vertices.
    fn columns(&self, rows: Tensor) -> Result<Tensor> {
        let [start, end] = self.vertices;
        Ok(rows.f_narrow(1, 3 * start as i64, 3 * (end - start) as i64)?)
    }
}

/// A set of blendweight vectors every probed subject is evaluated at.
#[derive(Clone, Debug)]
pub struct Family {
    pub name: String,
    pub probes: Vec<Vec<f32>>,
}

const PAIRS: usize = 32;
/// Sets of three to five expressions. 24 were too few to stand for the family: redrawn with
/// `--seed` 1–3, the same two trained models scored R² 0.42–0.69 and identity-specific R²
/// 0.01–0.58 on them, the intervals (over subjects) of one draw disjoint from another's. With
/// 96 per count, on a separate draw, 3, 4 and 5 at once gave 0.70–0.72, 0.70 and 0.59–0.62.
const MANY: usize = 96;

/// The shared probe families for expressions `names`; the random ones drawn from `seed`.
pub fn families(names: &[String], seed: u64) -> Vec<Family> {
    let e = names.len();
    let at = |pairs: &[(usize, f32)]| {
        let mut b = vec![0.0; e];
        for &(k, w) in pairs {
            b[k] = w;
        }
        b
    };
    let singles = |weights: &[f32]| (0..e).flat_map(|k| weights.iter().map(move |&w| (k, w))).map(|(k, w)| at(&[(k, w)])).collect::<Vec<_>>();
    let mut out = vec![Family { name: "intermediate intensities".into(), probes: singles(&[0.25, 0.5, 0.75]) }];
    let mut rng = Rng::new(derive(seed, "probe families", 0));
    if e >= 2 {
        let index = |n: &str| names.iter().position(|x| x == n);
        // The pairs that pull against each other, at full weight, where the dataset names them.
        let mut pairs: Vec<Vec<f32>> = CONFLICTING_PAIRS.iter().filter_map(|(a, b)| Some(at(&[(index(a)?, 1.0), (index(b)?, 1.0)]))).collect();
        while pairs.len() < PAIRS {
            let i = rng.below(e);
            let j = (i + 1 + rng.below(e - 1)) % e;
            pairs.push(at(&[(i, rng.range(0.3, 1.0)), (j, rng.range(0.3, 1.0))]));
        }
        out.push(Family { name: "pairs".into(), probes: pairs });
    }
    if e >= 3 {
        let many = (0..MANY)
            .map(|_| {
                let count = (3 + rng.below(3)).min(e);
                let mut chosen: Vec<usize> = Vec::new();
                while chosen.len() < count {
                    let k = rng.below(e);
                    if !chosen.contains(&k) {
                        chosen.push(k);
                    }
                }
                at(&chosen.iter().map(|&k| (k, rng.range(0.3, 1.0))).collect::<Vec<_>>())
            })
            .collect();
        out.push(Family { name: "three or more".into(), probes: many });
    }
    out.push(Family { name: "extrapolation [-1, 0)".into(), probes: singles(&[-0.5, -1.0]) });
    out.push(Family { name: "extrapolation (1, 2]".into(), probes: singles(&[1.5, 2.0]) });
    out
}

#[derive(Clone, Debug, Serialize)]
pub struct ModelFigures {
    pub model: String,
    /// Mean per-vertex ‖Δ_model − Δ_truth‖ over all vertices, and over the moving ones.
    pub delta_error: Interval,
    pub delta_error_moving: Interval,
    pub non_additive_r2: Interval,
    /// None for dynamic frames (each subject has its own, so there is no mean over subjects).
    pub identity_r2: Option<Interval>,
    /// This model's delta error minus the first model's, on the same resamples.
    pub delta_error_minus_first: Option<Interval>,
    /// The same over the moving vertices (the truth's, so the same vertices for both).
    pub delta_error_moving_minus_first: Option<Interval>,
}

#[derive(Clone, Debug, Serialize)]
pub struct FamilyFigures {
    pub family: String,
    /// Probes per subject, or frames in all for the dynamic families.
    pub probes: usize,
    pub subjects: usize,
    /// RMS per vertex of the truth's non-additive part.
    pub truth_non_additive_rms: Interval,
    /// Share of its energy that is identity-specific.
    pub truth_identity_share: Option<Interval>,
    /// Share of its energy a fit leaves to learn: 1 − Σ‖B·(b_fit − b)‖² / Σ‖R‖², with b_fit the
    /// box-bounded least-squares weights of each true shape on the subject's statics (for the
    /// dynamic frames, their stored fit) and B those statics' deltas. The fit moves the rest
    /// into the weights, so a model trained on fitted weights (the studio protocol) learns about
    /// this much of R at the true weights at most (a little more where it generalises across
    /// frames); None where the weights are the fit, or lie outside the fit's bounds (below 0).
    pub truth_learnable_share: Option<Interval>,
    pub models: Vec<ModelFigures>,
}

#[derive(Clone, Debug, Serialize)]
pub struct NonlinearityReport {
    pub dataset: String,
    pub split: String,
    pub subjects: Vec<String>,
    pub unit: String,
    /// What the truth is: the ground-truth rig, or only the dynamic frames.
    pub truth: String,
    pub moving_threshold: f32,
    /// The vertices the figures count; None: all of them.
    pub region: Option<Region>,
    pub bootstrap: usize,
    pub seed: u64,
    /// Each probed model file's training protocol (`rig`, `studio`, `mixed`: docs/model.md),
    /// in the order given; empty for the closed-form baselines alone.
    pub protocols: Vec<ModelProtocol>,
    pub families: Vec<FamilyFigures>,
    /// Per model, where the probed subjects' dynamic frames have true weights.
    pub weight_recovery: Vec<WeightRecovery>,
}

/// A probed model and what it was trained on.
#[derive(Clone, Debug, Serialize)]
pub struct ModelProtocol {
    pub model: String,
    pub protocol: crate::model::Protocol,
}

/// A face model under the yardstick: one shared by every subject, or each subject's own linear
/// rig from its static shapes (the oracle that knows the neutral and every expression).
pub enum Candidate<'a> {
    Model(&'a dyn ShapeModel),
    OwnRig,
}

impl Candidate<'_> {
    fn name(&self) -> String {
        match self {
            Candidate::Model(m) => m.name(),
            Candidate::OwnRig => "own linear rig (oracle: the subject's statics)".into(),
        }
    }
}

/// Per-subject sums behind every figure of one (family, model).
#[derive(Clone, Copy, Debug, Default)]
struct Sums {
    err: f64,
    count: f64,
    err_moving: f64,
    count_moving: f64,
    r_miss: f64,
    r_truth: f64,
    id_miss: f64,
    id_truth: f64,
    /// The truth's Σ‖B·(b_fit − b)‖² (`FamilyFigures::truth_learnable_share`).
    r_absorbed: f64,
}

impl std::ops::AddAssign for Sums {
    fn add_assign(&mut self, o: Sums) {
        self.err += o.err;
        self.count += o.count;
        self.err_moving += o.err_moving;
        self.count_moving += o.count_moving;
        self.r_miss += o.r_miss;
        self.r_truth += o.r_truth;
        self.id_miss += o.id_miss;
        self.id_truth += o.id_truth;
        self.r_absorbed += o.r_absorbed;
    }
}

fn f64_rows(values: &[f32], cols: usize) -> Result<Tensor> {
    Ok(Tensor::from_slice(values).f_view([(values.len() / cols.max(1)) as i64, cols as i64])?.f_to_kind(Kind::Double)?)
}

/// Δ (n, D) and R (n, D) of shapes `[P(0); P(e₁) … P(e_E); P(b₁) … P(b_n)]` for weights (n, E).
fn delta_and_residual(shapes: &Tensor, weights: &Tensor) -> Result<(Tensor, Tensor)> {
    let e = weights.size()[1];
    let n = weights.size()[0];
    let neutral = shapes.f_narrow(0, 0, 1)?;
    let basis = shapes.f_narrow(0, 1, e)?.f_sub(&neutral)?;
    let delta = shapes.f_narrow(0, 1 + e, n)?.f_sub(&neutral)?;
    let residual = delta.f_sub(&weights.f_matmul(&basis)?)?;
    Ok((delta, residual))
}

/// Per-vertex Euclidean norms (n, V) of flat rows (n, 3V).
fn vertex_norms(t: &Tensor) -> Result<Tensor> {
    Ok(t.f_view([t.size()[0], -1, 3])?.f_square()?.f_sum_dim_intlist([-1i64].as_slice(), false, Kind::Double)?.f_sqrt()?)
}

/// Row sums (n) of (n, …) as f64s.
fn row_sums(t: &Tensor) -> Result<Vec<f64>> {
    Ok(Vec::<f64>::try_from(t.f_flatten(1, -1)?.f_sum_dim_intlist([1i64].as_slice(), false, Kind::Double)?)?)
}

/// Weights (n × E, flat) of the shapes `[P(0); P(e₁) … P(e_E); P(b₁) … P(b_n)]` (flat rows of
/// `d` values, the whole mesh) past the first 1 + E, fitted onto those first rows the way the
/// built-in database labels its frames (`synth::performance::LinearModel`: box-bounded least
/// squares within `FIT_BOUNDS`).
fn fitted_weights(shapes: &[f32], d: usize, e: usize) -> Vec<f32> {
    let points = |row: usize| bytemuck::cast_slice::<f32, [f32; 3]>(&shapes[row * d..(row + 1) * d]);
    let statics: Vec<Vec<[f32; 3]>> = (1..=e).map(|k| points(k).to_vec()).collect();
    let fit = crate::synth::performance::LinearModel::new(points(0), &statics);
    (1 + e..shapes.len() / d).flat_map(|row| fit.fit(points(row)).0).collect()
}

/// ‖B·(b_fit − b)‖² per row (n): the part of each shape's delta a fit explains with other
/// weights than the true ones. `shapes` as [`delta_and_residual`] takes them.
fn absorbed_by_fit(shapes: &Tensor, weights: &Tensor, fitted: &[f32]) -> Result<Vec<f64>> {
    let e = weights.size()[1];
    let neutral = shapes.f_narrow(0, 0, 1)?;
    let basis = shapes.f_narrow(0, 1, e)?.f_sub(&neutral)?;
    row_sums(&f64_rows(fitted, e as usize)?.f_sub(weights)?.f_matmul(&basis)?.f_square()?)
}

/// The truth's side of the per-probe sums: Δ, R, which vertices move, R's energy.
struct TruthRows {
    delta: Tensor,
    residual: Tensor,
    moving: Tensor,
    count_moving: Vec<f64>,
    r_truth: Vec<f64>,
}

impl TruthRows {
    fn new(shapes: &Tensor, weights: &Tensor, moving: f64) -> Result<Self> {
        let (delta, residual) = delta_and_residual(shapes, weights)?;
        let mask = vertex_norms(&delta)?.f_gt(moving)?.f_to_kind(Kind::Double)?;
        Ok(TruthRows { count_moving: row_sums(&mask)?, r_truth: row_sums(&residual.f_square()?)?, delta, residual, moving: mask })
    }
}

/// One model's per-probe sums against the truth: delta error (all, moving), R's miss; and the
/// miss itself R_model − R_truth (n, D) for the identity part.
struct ModelRows {
    err: Vec<f64>,
    err_moving: Vec<f64>,
    r_miss: Vec<f64>,
    miss: Tensor,
}

impl ModelRows {
    fn new(truth: &TruthRows, shapes: &Tensor, weights: &Tensor) -> Result<Self> {
        let (delta, residual) = delta_and_residual(shapes, weights)?;
        let err = vertex_norms(&delta.f_sub(&truth.delta)?)?;
        let miss = residual.f_sub(&truth.residual)?;
        Ok(ModelRows { err: row_sums(&err)?, err_moving: row_sums(&err.f_mul(&truth.moving)?)?, r_miss: row_sums(&miss.f_square()?)?, miss })
    }

    /// The sums over probes `start .. start + len`, of `vertices` vertices each.
    fn sums(&self, truth: &TruthRows, start: usize, len: usize, vertices: usize) -> Sums {
        let total = |v: &[f64]| v[start..start + len].iter().sum::<f64>();
        Sums {
            err: total(&self.err),
            count: (len * vertices) as f64,
            err_moving: total(&self.err_moving),
            count_moving: total(&truth.count_moving),
            r_miss: total(&self.r_miss),
            r_truth: total(&truth.r_truth),
            ..Sums::default()
        }
    }
}

/// Shapes of one candidate for one subject whose own rig is `own`.
fn candidate_shapes(c: &Candidate, own: &OwnRig, neutral: &[f32], weights: &[f32]) -> Result<Vec<f32>> {
    match c {
        Candidate::Model(m) => m.shapes(neutral, weights),
        Candidate::OwnRig => own.shapes(neutral, weights),
    }
}

/// Per-subject sums of (model, subject).
type PerSubject<'a> = &'a dyn Fn(usize, usize) -> Sums;

/// A figure of one model's sums as [`interval`] reads it.
fn one_model<'a>(f: &'a dyn Fn(&Sums) -> f64) -> impl Fn(&dyn Fn(usize) -> Sums) -> f64 + 'a {
    move |get| f(&get(0))
}

/// The figures of `candidates` on `subjects` of `dataset` (the split named `split`): the shared
/// families where `truth` is known, the subjects' dynamic frames in any case.
pub fn measure(
    dataset: &Dataset,
    split: &str,
    subjects: &[u32],
    candidates: &[Candidate],
    truth: Option<&dyn GroundTruth>,
    options: &ProbeOptions,
    progress: &dyn Progress,
) -> Result<NonlinearityReport> {
    let unit = dataset.meta().unit;
    let scale = unit.to_mm().unwrap_or(1.0) as f64;
    let has_frames = subjects.iter().any(|&s| !dynamic_frames(dataset, s).is_empty());
    if subjects.is_empty() {
        return Err(Error::format(dataset.path(), Some("metadata 'splits'".into()), format!("split '{split}' has no subjects to probe")));
    }
    if truth.is_none() && !has_frames {
        return Err(Error::format(
            dataset.path(),
            None,
            format!("has no ground-truth rig (metadata 'source' names no generator) and no dynamic frames on the {} subjects of split '{split}': the nonlinearity figures need one of them", subjects.len()),
        ));
    }
    let mut shared = if truth.is_some() { families(&dataset.meta().expressions, options.seed) } else { Vec::new() };
    if let Some(wanted) = &options.families {
        let known: Vec<String> = families(&dataset.meta().expressions, options.seed).into_iter().map(|f| f.name).collect();
        if let Some(unknown) = wanted.iter().find(|w| !known.contains(w)) {
            return Err(Error::invalid("families", unknown, &format!("expected some of: {}", known.join(", "))));
        }
        shared.retain(|f| wanted.contains(&f.name));
    }
    let vertex_count = dataset.vertex_count();
    if let Some(Region { name, vertices: [start, end] }) = &options.region {
        if start >= end || *end > vertex_count {
            return Err(Error::format(dataset.path(), None, format!("has {vertex_count} vertices: region '{name}' ({start}..{end}) does not lie in them")));
        }
    }
    // The stored frames are the truth either way; at their true weights where the dataset has them.
    let true_weights = has_frames && subjects.iter().flat_map(|&s| dynamic_frames(dataset, s)).all(|i| dataset.true_blendweights(i).is_some());
    let mut dynamic_names = Vec::new();
    if has_frames {
        if true_weights {
            dynamic_names.push("dynamic frames, true weights");
        }
        dynamic_names.push("dynamic frames, fitted weights");
    }
    let probes = ProbeRows::new(dataset.expression_count(), &shared)?;
    let mut sums = Accumulator::new(shared.len() + dynamic_names.len(), candidates.len(), subjects.len(), dynamic_names.len());
    let prober = Prober { dataset, candidates, moving: MOVING_MM as f64 / scale, vertices: options.region.as_ref().map_or(vertex_count, |r| r.vertices[1] - r.vertices[0]), region: options.region.as_ref() };
    let passes = if shared.is_empty() { 1 } else { 2 };
    progress.start("probing subjects", (subjects.len() * passes) as u64);
    for pass in 0..passes {
        for (si, &s) in subjects.iter().enumerate() {
            check(progress)?;
            let subject = prober.subject(s)?;
            if let Some(t) = truth {
                prober.shared_families(&subject, t, &probes, pass, si, &mut sums)?;
            }
            if pass == 0 {
                prober.dynamic_families(&subject, &probes, &dynamic_names, shared.len(), si, &mut sums)?;
            }
            progress.advance(1);
        }
    }
    let names: Vec<(String, usize)> = shared.iter().map(|f| (f.name.clone(), f.probes.len())).chain(dynamic_names.iter().zip(&sums.frame_counts).map(|(n, &c)| (n.to_string(), c))).collect();
    let with_frames = subjects.iter().filter(|&&s| !dynamic_frames(dataset, s).is_empty()).count();
    // A fit's weights stay in its bounds: below 0 the share would count the weights it cannot reach.
    let (lo, hi) = crate::synth::performance::FIT_BOUNDS;
    let fit_reaches: Vec<bool> = shared.iter().map(|f| f.probes.iter().flatten().all(|w| (lo..=hi).contains(w))).chain(dynamic_names.iter().map(|n| n.contains("true weights"))).collect();
    let families = family_figures(&sums, &names, &fit_reaches, shared.len(), candidates, subjects.len(), with_frames, scale, options);
    Ok(NonlinearityReport {
        dataset: dataset.path().display().to_string(),
        split: split.to_string(),
        subjects: subjects.iter().map(|&s| dataset.meta().subjects[s as usize].clone()).collect(),
        unit: unit.report_name().to_string(),
        truth: if truth.is_some() { "the ground-truth rig".into() } else { "the dynamic frames against their subject's true neutral and statics, at the fitted weights".into() },
        moving_threshold: MOVING_MM,
        region: options.region.clone(),
        bootstrap: options.bootstrap,
        seed: options.seed,
        protocols: Vec::new(),
        families,
        weight_recovery: Vec::new(),
    })
}

/// The dynamic (non-static) samples of subject `s`.
fn dynamic_frames(dataset: &Dataset, s: u32) -> Vec<usize> {
    dataset.samples_of(s).into_iter().filter(|&i| !dataset.is_static(i)).collect()
}

/// The blendweight rows every subject is evaluated at: [0; one-hots; every shared family's
/// probes], with each family's (first row after the one-hots, count).
struct ProbeRows {
    e: usize,
    rows: Vec<f32>,
    ranges: Vec<(i64, i64)>,
    /// The shared families' rows (n, E) as f64s.
    weights: Tensor,
}

impl ProbeRows {
    fn new(e: usize, shared: &[Family]) -> Result<Self> {
        let mut rows: Vec<f32> = vec![0.0; e];
        for k in 0..e {
            rows.extend((0..e).map(|j| if j == k { 1.0 } else { 0.0 }));
        }
        let mut ranges = Vec::new();
        for f in shared {
            ranges.push(((rows.len() / e - 1 - e) as i64, f.probes.len() as i64));
            rows.extend(f.probes.iter().flatten());
        }
        let weights = f64_rows(&rows[(1 + e) * e..], e)?;
        Ok(ProbeRows { e, rows, ranges, weights })
    }

    /// The neutral and one-hot rows alone: the basis every delta and residual is taken against.
    fn basis(&self) -> &[f32] {
        &self.rows[..(1 + self.e) * self.e]
    }
}

/// The per-subject sums of every (family, model) and of the truth, and the means over subjects
/// that the identity part subtracts (taken in the first pass, used in the second).
struct Accumulator {
    model_sums: Vec<Vec<Vec<Sums>>>,
    truth_sums: Vec<Vec<Sums>>,
    frame_counts: Vec<usize>,
    subjects: usize,
    /// Means over subjects of R_truth and of each model's R_model − R_truth.
    mean_truth: Option<Tensor>,
    mean_miss: Vec<Option<Tensor>>,
}

impl Accumulator {
    fn new(families: usize, candidates: usize, subjects: usize, dynamic: usize) -> Self {
        Accumulator {
            model_sums: vec![vec![vec![Sums::default(); subjects]; candidates]; families],
            truth_sums: vec![vec![Sums::default(); subjects]; families],
            frame_counts: vec![0usize; dynamic],
            subjects,
            mean_truth: None,
            mean_miss: (0..candidates).map(|_| None).collect(),
        }
    }

    /// Adds a (family, model, subject)'s sums; the first model's also count for the truth's side,
    /// as `truth_side` keeps them (without the fields that are the model's own).
    fn add(&mut self, fi: usize, ci: usize, si: usize, add: Sums, truth_side: impl Fn(Sums) -> Sums) {
        self.model_sums[fi][ci][si] += add;
        if ci == 0 {
            self.truth_sums[fi][si] += truth_side(add);
        }
    }
}

/// One probed subject: its static shapes (the own rig's basis), own linear rig and neutral.
struct ProbedSubject {
    s: u32,
    statics: Tensor,
    own: OwnRig,
    neutral: Vec<f32>,
}

/// Evaluates the candidates against the truth, subject by subject.
struct Prober<'a, 'c> {
    dataset: &'a Dataset,
    candidates: &'a [Candidate<'c>],
    /// Vertices whose true delta exceeds this (model units) count as moving.
    moving: f64,
    /// Vertices the figures count (the region's, or all).
    vertices: usize,
    region: Option<&'a Region>,
}

impl Prober<'_, '_> {
    /// Flat shapes (n × 3V values) as f64 rows of the region's columns.
    fn rows(&self, values: &[f32], d: usize) -> Result<Tensor> {
        let rows = f64_rows(values, d)?;
        match self.region {
            Some(r) => r.columns(rows),
            None => Ok(rows),
        }
    }

    fn subject(&self, s: u32) -> Result<ProbedSubject> {
        let dataset = self.dataset;
        let name = &dataset.meta().subjects[s as usize];
        let statics = StaticShapes::from_dataset(dataset, &[s])?.data.f_get(0)?;
        let own = OwnRig { rig: LinearRig::from_static_shapes(&statics)? };
        let neutral = flat_positions(dataset, dataset.neutral_of(s).ok_or_else(|| Error::format(dataset.path(), Some(format!("subject '{name}'")), "has no neutral sample"))?);
        Ok(ProbedSubject { s, statics, own, neutral })
    }

    /// The shared families on one subject: pass 0 adds the per-probe sums and the subject's share
    /// of the means over subjects; pass 1 the identity-specific sums against those means.
    fn shared_families(&self, subject: &ProbedSubject, truth: &dyn GroundTruth, probes: &ProbeRows, pass: usize, si: usize, sums: &mut Accumulator) -> Result<()> {
        let d = subject.neutral.len();
        let raw = truth.shapes(subject.s, &probes.rows)?;
        let shapes = self.rows(&raw, d)?;
        let tr = TruthRows::new(&shapes, &probes.weights, self.moving)?;
        if pass == 0 {
            let absorbed = absorbed_by_fit(&shapes, &probes.weights, &fitted_weights(&raw, d, probes.e))?;
            for (fi, &(start, len)) in probes.ranges.iter().enumerate() {
                sums.truth_sums[fi][si].r_absorbed += absorbed[start as usize..(start + len) as usize].iter().sum::<f64>();
            }
        }
        let id_truth = match (pass, &sums.mean_truth) {
            (0, _) => {
                sums.mean_truth = Some(sums.mean_truth.take().map_or(tr.residual.copy(), |m| m + &tr.residual));
                None
            }
            (_, Some(mean)) => Some(row_sums(&tr.residual.f_sub(mean)?.f_square()?)?),
            _ => None,
        };
        for (ci, c) in self.candidates.iter().enumerate() {
            let mr = ModelRows::new(&tr, &self.rows(&candidate_shapes(c, &subject.own, &subject.neutral, &probes.rows)?, d)?, &probes.weights)?;
            let id_miss = match (pass, &sums.mean_miss[ci]) {
                (0, _) => {
                    sums.mean_miss[ci] = Some(sums.mean_miss[ci].take().map_or(mr.miss.copy(), |m| m + &mr.miss));
                    None
                }
                (_, Some(mean)) => Some(row_sums(&mr.miss.f_sub(mean)?.f_square()?)?),
                _ => None,
            };
            for (fi, &(start, len)) in probes.ranges.iter().enumerate() {
                let (start, len) = (start as usize, len as usize);
                let add = match (&id_miss, &id_truth) {
                    (Some(m), Some(t)) => Sums { id_miss: m[start..start + len].iter().sum(), id_truth: t[start..start + len].iter().sum(), ..Sums::default() },
                    _ => mr.sums(&tr, start, len, self.vertices),
                };
                sums.add(fi, ci, si, add, |add| Sums { id_miss: 0.0, err: 0.0, err_moving: 0.0, r_miss: 0.0, ..add });
            }
        }
        let ns = sums.subjects;
        if pass == 0 && si + 1 == ns {
            let n = ns as f64;
            sums.mean_truth = sums.mean_truth.take().map(|m| m / n);
            for m in &mut sums.mean_miss {
                *m = m.take().map(|m| m / n);
            }
        }
        Ok(())
    }

    /// The dynamic families on one subject: the stored frame is the truth, its basis the
    /// subject's statics; at the true weights (where named) and at the fitted ones.
    #[allow(clippy::too_many_arguments)]
    fn dynamic_families(&self, subject: &ProbedSubject, probes: &ProbeRows, dynamic_names: &[&str], first_family: usize, si: usize, sums: &mut Accumulator) -> Result<()> {
        let (dataset, d, e) = (self.dataset, subject.neutral.len(), probes.e);
        let frames = dynamic_frames(dataset, subject.s);
        for chunk in frames.chunks(FRAME_CHUNK) {
            let statics = match self.region {
                Some(r) => r.columns(subject.statics.shallow_clone())?,
                None => subject.statics.shallow_clone(),
            };
            let truth_shapes = Tensor::f_cat(&[statics, self.rows(&chunk.iter().flat_map(|&i| flat_positions(dataset, i)).collect::<Vec<f32>>(), d)?], 0)?;
            for (di, kind) in dynamic_names.iter().enumerate() {
                let weights: Vec<f32> = if kind.contains("true") {
                    chunk.iter().flat_map(|&i| dataset.true_blendweights(i).expect("named only with true weights").iter().copied()).collect()
                } else {
                    chunk.iter().flat_map(|&i| dataset.blendweights(i).iter().copied()).collect()
                };
                let w = f64_rows(&weights, e)?;
                let tr = TruthRows::new(&truth_shapes, &w, self.moving)?;
                let model_rows: Vec<f32> = probes.basis().iter().copied().chain(weights.iter().copied()).collect();
                let fi = first_family + di;
                if kind.contains("true") {
                    let stored: Vec<f32> = chunk.iter().flat_map(|&i| dataset.blendweights(i).iter().copied()).collect();
                    sums.truth_sums[fi][si].r_absorbed += absorbed_by_fit(&truth_shapes, &w, &stored)?.iter().sum::<f64>();
                }
                sums.frame_counts[di] += chunk.len();
                for (ci, c) in self.candidates.iter().enumerate() {
                    let mr = ModelRows::new(&tr, &self.rows(&candidate_shapes(c, &subject.own, &subject.neutral, &model_rows)?, d)?, &w)?;
                    let add = mr.sums(&tr, 0, chunk.len(), self.vertices);
                    sums.add(fi, ci, si, add, |add| Sums { r_miss: 0.0, err: 0.0, err_moving: 0.0, ..add });
                }
            }
        }
        Ok(())
    }
}

/// Every family's figures from the sums, by a paired bootstrap: the same subject resamples for
/// every family and model. `names`: each family's name and probe (or frame) count; the first
/// `shared` are the shared families, on all subjects; the dynamic ones on `with_frames`. `fit_reaches`:
/// per family, whether a fit can reach its weights (`FamilyFigures::truth_learnable_share`).
#[allow(clippy::too_many_arguments)]
fn family_figures(sums: &Accumulator, names: &[(String, usize)], fit_reaches: &[bool], shared: usize, candidates: &[Candidate], ns: usize, with_frames: usize, scale: f64, options: &ProbeOptions) -> Vec<FamilyFigures> {
    let resamples = bootstrap::resamples(ns, options.bootstrap, options.seed);
    let err = move |s: &Sums| s.err / s.count * scale;
    let err_moving = move |s: &Sums| s.err_moving / s.count_moving * scale;
    let r2 = |s: &Sums| 1.0 - s.r_miss / s.r_truth;
    let id_r2 = |s: &Sums| 1.0 - s.id_miss / s.id_truth;
    let mut out = Vec::new();
    for (fi, (name, probes)) in names.iter().enumerate() {
        let is_shared = fi < shared;
        let (ms, ts) = (&sums.model_sums, &sums.truth_sums);
        let of_model = |ci: usize| move |_: usize, s: usize| ms[fi][ci][s];
        let of_truth = |_: usize, s: usize| ts[fi][s];
        let interval = |figure: &dyn Fn(&dyn Fn(usize) -> Sums) -> f64, per: PerSubject| bootstrap::interval(&resamples, ns, figure, per);
        let models = (0..candidates.len())
            .map(|ci| {
                let per = of_model(ci);
                let both = |m: usize, s: usize| ms[fi][if m == 0 { ci } else { 0 }][s];
                let minus_first = (ci > 0).then(|| interval(&|get| err(&get(0)) - err(&get(1)), &both));
                let moving_minus_first = (ci > 0).then(|| interval(&|get| err_moving(&get(0)) - err_moving(&get(1)), &both));
                ModelFigures {
                    model: candidates[ci].name(),
                    delta_error: interval(&one_model(&err), &per),
                    delta_error_moving: interval(&one_model(&err_moving), &per),
                    non_additive_r2: interval(&one_model(&r2), &per),
                    identity_r2: is_shared.then(|| interval(&one_model(&id_r2), &per)),
                    delta_error_minus_first: minus_first,
                    delta_error_moving_minus_first: moving_minus_first,
                }
            })
            .collect();
        out.push(FamilyFigures {
            family: name.clone(),
            probes: *probes,
            subjects: if is_shared { ns } else { with_frames },
            truth_non_additive_rms: interval(&one_model(&|s: &Sums| (s.r_truth / s.count).sqrt() * scale), &of_truth),
            truth_identity_share: is_shared.then(|| interval(&one_model(&|s: &Sums| s.id_truth / s.r_truth), &of_truth)),
            truth_learnable_share: fit_reaches[fi].then(|| interval(&one_model(&|s: &Sums| 1.0 - s.r_absorbed / s.r_truth), &of_truth)),
            models,
        });
    }
    out
}

/// How close the weights of held-out dynamic frames come to the weights that made them: the
/// stored least-squares fit's and the re-estimate's through a model, RMS over frames and
/// expressions, with paired bootstrap intervals over subjects.
#[derive(Clone, Debug, Serialize)]
pub struct WeightRecovery {
    pub model: String,
    pub subjects: usize,
    pub frames: usize,
    pub fitted_rms: Interval,
    pub reestimated_rms: Interval,
    /// Re-estimated minus fitted, on the same resamples (below 0: closer to the truth).
    pub difference: Interval,
}

/// [`WeightRecovery`] of `model` (named `label`) on the dynamic frames of `subjects` that have
/// true weights; None when none has.
pub fn weight_recovery(model: &FaceModel, label: &str, dataset: &Dataset, subjects: &[u32], bootstrap_count: usize, seed: u64, progress: &dyn Progress) -> Result<Option<WeightRecovery>> {
    let e = dataset.expression_count();
    let mut weights = dataset.all_blendweights().to_vec();
    // Per subject: (Σ fitted², Σ re-estimated², values) of the differences to the truth.
    let mut per: Vec<[f64; 3]> = Vec::new();
    let mut frames = 0;
    for &s in subjects {
        let known: Vec<usize> = dataset.samples_of(s).into_iter().filter(|&i| !dataset.is_static(i) && dataset.true_blendweights(i).is_some()).collect();
        if known.is_empty() {
            continue;
        }
        crate::train::reestimate::reestimate(model, dataset, &known, &mut weights, progress)?;
        let mut sums = [0.0, 0.0, (known.len() * e) as f64];
        for &i in &known {
            let truth = dataset.true_blendweights(i).expect("filtered on it");
            for ((t, f), r) in truth.iter().zip(dataset.blendweights(i)).zip(&weights[i * e..(i + 1) * e]) {
                sums[0] += ((f - t) as f64).powi(2);
                sums[1] += ((r - t) as f64).powi(2);
            }
        }
        frames += known.len();
        per.push(sums);
    }
    if per.is_empty() {
        return Ok(None);
    }
    #[derive(Clone, Copy, Default)]
    struct WeightSums([f64; 3]);
    impl std::ops::AddAssign for WeightSums {
        fn add_assign(&mut self, o: WeightSums) {
            (0..3).for_each(|k| self.0[k] += o.0[k]);
        }
    }
    let resamples = bootstrap::resamples(per.len(), bootstrap_count, seed);
    let get = |_: usize, s: usize| WeightSums(per[s]);
    let rms = |k: usize| move |sum: &dyn Fn(usize) -> WeightSums| (sum(0).0[k] / sum(0).0[2]).sqrt();
    Ok(Some(WeightRecovery {
        model: label.to_string(),
        subjects: per.len(),
        frames,
        fitted_rms: bootstrap::interval(&resamples, per.len(), &rms(0), &get),
        reestimated_rms: bootstrap::interval(&resamples, per.len(), &rms(1), &get),
        difference: bootstrap::interval(&resamples, per.len(), &|sum| rms(1)(sum) - rms(0)(sum), &get),
    }))
}

/// The subjects of split `name`: `test`, `validation` or `held-out` — both, every subject training
/// never fits: what "held-out" means throughout sdfm (docs/CONVENTIONS.md).
pub fn split_subjects(dataset: &Dataset, name: &str) -> Result<Vec<u32>> {
    let s = &dataset.meta().splits;
    let mut v: Vec<u32> = match name {
        "test" => s.subjects(Split::Test).to_vec(),
        "validation" => s.subjects(Split::Validation).to_vec(),
        "held-out" => s.test.iter().chain(&s.validation).copied().collect(),
        other => return Err(Error::invalid("split", other, "expected test, validation or held-out")),
    };
    v.sort_unstable();
    v.dedup();
    Ok(v)
}

/// A fresh model with `model`'s configuration whose shortcuts the linear start set from
/// `dataset`'s training subjects: the closed form `model` began training from. None when its
/// configuration has no linear start (or the data cannot hold one).
pub fn closed_form_start(model: &FaceModel, dataset: &Dataset) -> Result<Option<FaceModel>> {
    let cfg = &model.meta.config();
    if !(cfg.training.linear_start && cfg.architecture.linear_shortcuts) {
        return Ok(None);
    }
    let mut start = FaceModel::new(cfg, model.expressions().to_vec(), model.meta.unit, model.template.clone(), model.meta.normalisation, model.device())?;
    Ok(crate::train::linear_start::apply(&mut start, dataset, &dataset.samples_in(Split::Train))?.map(|_| start))
}

/// The closed-form starts of models (label, start), each start once with the labels of every
/// model it is the start of: models of one configuration trained on one database share it, and a
/// probe of several of them (two seeds, two protocols) need not probe it again for each.
fn distinct_starts(starts: Vec<(String, Option<FaceModel>)>) -> Vec<(Vec<String>, FaceModel)> {
    let mut out: Vec<(Vec<String>, FaceModel)> = Vec::new();
    for (label, start) in starts {
        let Some(start) = start else { continue };
        match out.iter_mut().find(|(_, seen)| same_network(seen, &start)) {
            Some((labels, _)) => labels.push(label),
            None => out.push((vec![label], start)),
        }
    }
    out
}

/// Whether two models decode alike: the same architecture, expressions and every weight equal.
fn same_network(a: &FaceModel, b: &FaceModel) -> bool {
    if a.meta.architecture != b.meta.architecture || a.expressions() != b.expressions() || a.template.reference != b.template.reference {
        return false;
    }
    let (va, vb) = (a.vs.variables(), b.vs.variables());
    va.len() == vb.len() && va.iter().all(|(name, t)| vb.get(name).is_some_and(|u| t.size() == u.size() && t.equal(u)))
}

/// The yardstick for the model files `models` (each beside its closed-form start) and the
/// baselines at the first model's identity size ([`BASELINE_COMPONENTS`] without a model): PCA +
/// mean deltas, the closed-form bilinear model, and each subject's own linear rig.
pub fn probe_models(dataset: &Dataset, models: &[(PathBuf, FaceModel)], split: &str, truth: Option<&dyn GroundTruth>, options: &ProbeOptions, progress: &dyn Progress) -> Result<NonlinearityReport> {
    // Without a model, the closed-form baselines alone, at the quality bar's identity size.
    let n_id = models.first().map_or(BASELINE_COMPONENTS, |(_, m)| m.n_id());
    for (path, m) in models {
        super::check_model_matches(m, path, dataset)?;
    }
    let subjects = split_subjects(dataset, split)?;
    let train = StaticShapes::from_dataset(dataset, &dataset.meta().splits.train)?;
    let pca = PcaBlendshapes::fit(&train.data, n_id)?;
    let bilinear = Bilinear::fit(&train.data, n_id)?;
    let label = |p: &Path| p.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned());
    let starts = distinct_starts(models.iter().map(|(p, m)| Ok((label(p), closed_form_start(m, dataset)?))).collect::<Result<Vec<_>>>()?);
    let networks: Vec<Network> = models.iter().map(|(p, m)| Network { model: m, label: label(p) }).collect();
    let start_networks: Vec<Network> = starts.iter().map(|(labels, s)| Network { model: s, label: format!("closed-form start of {}", labels.join(", ")) }).collect();
    let mut candidates: Vec<Candidate> = networks.iter().map(|n| Candidate::Model(n)).collect();
    candidates.extend(start_networks.iter().map(|n| Candidate::Model(n)));
    candidates.push(Candidate::Model(&pca));
    candidates.push(Candidate::Model(&bilinear));
    candidates.push(Candidate::OwnRig);
    let mut report = measure(dataset, split, &subjects, &candidates, truth, options, progress)?;
    report.protocols = models.iter().map(|(p, m)| ModelProtocol { model: label(p), protocol: m.meta.protocol() }).collect();
    for (p, m) in models {
        report.weight_recovery.extend(weight_recovery(m, &label(p), dataset, &subjects, options.bootstrap, options.seed, progress)?);
    }
    Ok(report)
}

/// The report as Markdown tables, one per family (the section `sdfm eval` writes, and what
/// `sdfm model probe` prints).
pub fn markdown(report: &NonlinearityReport) -> String {
    let mut md = String::new();
    let u = &report.unit;
    let _ = writeln!(
        md,
        "{} subjects of split `{}`; truth: {}. Δ error: mean per-vertex distance between the model's and the truth's expression delta Δ(b) = P(b) − P(0) ({u}), over all vertices and over those the truth moves by more than {} mm. Non-additive R²: how much of the truth's R(b) = Δ(b) − Σₑ bₑΔ(eₑ) the model reproduces (0 for any linear or bilinear blendshape model, 1 for the truth); identity-specific: the same for R minus its mean over these subjects. Every figure: value [paired bootstrap 95 % interval over subjects, {} resamples, seed {}]. How to read them: docs/yardstick.md.\n",
        report.subjects.len(),
        report.split,
        report.truth,
        report.moving_threshold,
        report.bootstrap,
        report.seed
    );
    if let Some(Region { name, vertices: [start, end] }) = &report.region {
        let _ = writeln!(md, "Region: the figures count the {} vertices of part `{name}` ({start}..{end}) alone (\"all vertices\" below means all of them); every shape is decoded whole.\n", end - start);
    }
    for p in &report.protocols {
        let _ = writeln!(md, "Training protocol of {}: {}.\n", p.model, p.protocol);
    }
    for f in &report.families {
        let mut share = f.truth_identity_share.as_ref().map_or(String::new(), |s| format!(", identity-specific share {:.1} %", 100.0 * s.value));
        if let Some(l) = &f.truth_learnable_share {
            let _ = write!(share, "; share left to learn after a least-squares fit of the weights {}", l.cell(3));
        }
        let count = if f.family.starts_with("dynamic") { format!("{} frames of {} subjects", f.probes, f.subjects) } else { format!("{} probes per subject", f.probes) };
        let _ = writeln!(md, "#### {} ({count}; the truth's non-additive part {} {u} RMS{share})\n", f.family, f.truth_non_additive_rms.cell(3));
        let _ = writeln!(md, "| model | Δ error, all ({u}) | Δ error, moving ({u}) | non-additive R² | identity-specific R² | Δ error − first model's: all, moving |\n|---|---|---|---|---|---|");
        for m in &f.models {
            let id = m.identity_r2.as_ref().map_or("–".to_string(), |i| i.cell(3));
            let minus = match (&m.delta_error_minus_first, &m.delta_error_moving_minus_first) {
                (Some(all), Some(moving)) => format!("{}; {}", all.cell(4), moving.cell(4)),
                _ => "–".to_string(),
            };
            let _ = writeln!(md, "| {} | {} | {} | {} | {id} | {minus} |", m.model, m.delta_error.cell(4), m.delta_error_moving.cell(4), m.non_additive_r2.cell(3));
        }
        let _ = writeln!(md);
    }
    if !report.weight_recovery.is_empty() {
        let _ = writeln!(md, "#### Blendweights of the dynamic frames against the weights that made them (RMS over frames and expressions)\n");
        let _ = writeln!(md, "| model | frames (subjects) | least-squares fit | re-estimated through the model | re-estimated − fit |\n|---|---|---|---|---|");
        for w in &report.weight_recovery {
            let _ = writeln!(md, "| {} | {} ({}) | {} | {} | {} |", w.model, w.frames, w.subjects, w.fitted_rms.cell(4), w.reestimated_rms.cell(4), w.difference.cell(4));
        }
        let _ = writeln!(md);
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Unit;
    use crate::eval::testing::KnownFace;
    use crate::progress::Silent;

    const FACE: KnownFace = KnownFace { vertices: 24, subjects: 12 };

    struct Truth;
    impl GroundTruth for Truth {
        fn shapes(&self, subject: u32, blendweights: &[f32]) -> Result<Vec<f32>> {
            Ok(blendweights.chunks_exact(KnownFace::EXPRESSIONS).flat_map(|b| FACE.shape(subject as usize, b, false)).collect())
        }
    }

    /// The truth itself (`half`: its nonlinear part on half the vertices), identity looked up
    /// from the neutral it is given.
    struct Known {
        half: bool,
    }
    impl ShapeModel for Known {
        fn name(&self) -> String {
            format!("known{}", if self.half { " (half)" } else { "" })
        }
        fn shapes(&self, neutral: &[f32], blendweights: &[f32]) -> Result<Vec<f32>> {
            let distance = |s: usize| FACE.shape(s, &[0.0; 3], false).iter().zip(neutral).map(|(a, b)| (a - b).powi(2)).sum::<f32>();
            let s = (0..FACE.subjects).min_by(|&a, &b| distance(a).total_cmp(&distance(b))).unwrap();
            Ok(blendweights.chunks_exact(KnownFace::EXPRESSIONS).flat_map(|b| FACE.shape(s, b, self.half)).collect())
        }
    }

    fn dataset(dir: &Path, names: &[&str], frames: usize) -> Dataset {
        let path = dir.join(format!("known{frames}.sdfmdata"));
        FACE.write(&path, names, frames).unwrap();
        Dataset::open(&path).unwrap()
    }

    fn figures<'a>(r: &'a NonlinearityReport, family: &str, model: &str) -> &'a ModelFigures {
        let f = r.families.iter().find(|f| f.family == family).unwrap_or_else(|| panic!("no family {family}"));
        f.models.iter().find(|m| m.model.starts_with(model)).unwrap_or_else(|| panic!("no model {model}"))
    }

    #[test]
    fn a_region_counts_its_vertices_alone_and_families_filter_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path(), &["a", "b", "c"], 0);
        let half = Known { half: true };
        let candidates = [Candidate::Model(&half)];
        let subjects = split_subjects(&d, "test").unwrap();
        let v = FACE.vertices;
        let on = |vertices: [usize; 2]| {
            let options = ProbeOptions { bootstrap: 20, families: Some(vec!["pairs".into()]), region: Some(Region { name: "part".into(), vertices }), ..ProbeOptions::default() };
            measure(&d, "test", &subjects, &candidates, Some(&Truth), &options, &Silent).unwrap()
        };
        // The half model carries the nonlinear part on the first half of the vertices only.
        let first = on([0, v / 2]);
        assert_eq!(first.families.iter().map(|f| f.family.as_str()).collect::<Vec<_>>(), ["pairs"]);
        assert!((figures(&first, "pairs", "known").non_additive_r2.value - 1.0).abs() < 1e-6);
        assert!(markdown(&first).contains("part `part` (0..12)"), "{}", markdown(&first));
        let second = on([v / 2, v]);
        assert!(figures(&second, "pairs", "known").non_additive_r2.value.abs() < 1e-6);
        let options = ProbeOptions { families: Some(vec!["paris".into()]), ..ProbeOptions::default() };
        let e = measure(&d, "test", &subjects, &candidates, Some(&Truth), &options, &Silent).unwrap_err().to_string();
        assert!(e.contains("paris") && e.contains("three or more"), "{e}");
        let options = ProbeOptions { region: Some(Region { name: "big".into(), vertices: [0, v + 1] }), ..ProbeOptions::default() };
        let e = measure(&d, "test", &subjects, &candidates, Some(&Truth), &options, &Silent).unwrap_err().to_string();
        assert!(e.contains("big") && e.contains("24 vertices"), "{e}");
    }

    /// A truth built on the known face's linear part: `along` bends each expression's intensity
    /// (f(w) = w + 0.3·w·(1 − w)) along its own shape, which a fit reads as another weight; the
    /// other adds Σᵢ<ⱼ bᵢbⱼ·u with u orthogonal to every expression's delta, which no weight explains.
    struct Bent {
        along: bool,
    }
    impl GroundTruth for Bent {
        fn shapes(&self, subject: u32, blendweights: &[f32]) -> Result<Vec<f32>> {
            let s = subject as usize;
            let e = KnownFace::EXPRESSIONS;
            let neutral = FACE.shape(s, &[0.0; 3], false);
            let deltas: Vec<Vec<f32>> = (0..e).map(|k| FACE.shape(s, &std::array::from_fn::<f32, 3, _>(|j| (j == k) as u8 as f32), false).iter().zip(&neutral).map(|(p, n)| p - n).collect()).collect();
            // Gram–Schmidt of a fixed field against the deltas.
            let mut u: Vec<f32> = (0..neutral.len()).map(|x| ((x * 7919) % 13) as f32 - 6.0).collect();
            let mut basis: Vec<Vec<f32>> = Vec::new();
            for d in &deltas {
                let mut q = d.clone();
                for b in &basis {
                    let c: f32 = q.iter().zip(b).map(|(x, y)| x * y).sum();
                    q.iter_mut().zip(b).for_each(|(x, y)| *x -= c * y);
                }
                let norm = q.iter().map(|x| x * x).sum::<f32>().sqrt();
                basis.push(q.iter().map(|x| x / norm).collect());
            }
            for b in &basis {
                let c: f32 = u.iter().zip(b).map(|(x, y)| x * y).sum();
                u.iter_mut().zip(b).for_each(|(x, y)| *x -= c * y);
            }
            let mut out = Vec::new();
            for b in blendweights.chunks_exact(e) {
                let pairs: f32 = (0..e).flat_map(|i| (i + 1..e).map(move |j| (i, j))).map(|(i, j)| b[i] * b[j]).sum();
                let weight = |w: f32| if self.along { w + 0.3 * w * (1.0 - w) } else { w };
                out.extend((0..neutral.len()).map(|x| neutral[x] + (0..e).map(|k| weight(b[k]) * deltas[k][x]).sum::<f32>() + if self.along { 0.0 } else { pairs * u[x] }));
            }
            Ok(out)
        }
    }

    #[test]
    fn a_fit_absorbs_what_lies_along_the_expressions_and_leaves_what_lies_across_them() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path(), &["a", "b", "c"], 0);
        let subjects = split_subjects(&d, "test").unwrap();
        let candidates = [Candidate::OwnRig];
        let options = ProbeOptions { bootstrap: 20, families: Some(vec!["intermediate intensities".into(), "pairs".into(), "three or more".into()]), ..ProbeOptions::default() };
        let share = |truth: &Bent, family: &str| {
            let r = measure(&d, "test", &subjects, &candidates, Some(truth), &options, &Silent).unwrap();
            let f = r.families.iter().find(|f| f.family == family).unwrap();
            assert!(markdown(&r).contains("left to learn after a least-squares fit"), "{}", markdown(&r));
            f.truth_learnable_share.as_ref().unwrap().value
        };
        for family in ["intermediate intensities", "pairs", "three or more"] {
            let along = share(&Bent { along: true }, family);
            assert!(along.abs() < 1e-3, "{family}: a bent intensity is another weight to a fit, {along}");
        }
        for family in ["pairs", "three or more"] {
            let across = share(&Bent { along: false }, family);
            assert!((across - 1.0).abs() < 1e-3, "{family}: a part across the expressions stays in the residual, {across}");
        }
    }

    #[test]
    fn linear_scores_zero_the_truth_one_and_half_of_it_one_half() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path(), &["a", "b", "c"], 0);
        let train = StaticShapes::from_dataset(&d, &d.meta().splits.train).unwrap();
        let pca = PcaBlendshapes::fit(&train.data, 2).unwrap();
        let (truth, half) = (Known { half: false }, Known { half: true });
        let candidates = [Candidate::Model(&truth), Candidate::Model(&half), Candidate::OwnRig, Candidate::Model(&pca)];
        let subjects = split_subjects(&d, "test").unwrap();
        let r = measure(&d, "test", &subjects, &candidates, Some(&Truth), &ProbeOptions::default(), &Silent).unwrap();
        assert_eq!(r.families.len(), 5, "{:?}", r.families.iter().map(|f| &f.family).collect::<Vec<_>>());
        for f in &r.families {
            let name = &f.family;
            let t = figures(&r, name, "known");
            assert_eq!((t.non_additive_r2.value, t.identity_r2.unwrap().value, t.delta_error.value), (1.0, 1.0, 0.0), "{name}: the truth");
            let h = figures(&r, name, "known (half)");
            assert!((h.non_additive_r2.value - 0.5).abs() < 1e-5, "{name}: half-way {:?}", h.non_additive_r2);
            assert!((h.identity_r2.unwrap().value - 0.5).abs() < 1e-5, "{name}: half-way identity part {:?}", h.identity_r2);
            for linear in ["own linear rig", "PCA-2"] {
                let l = figures(&r, name, linear);
                assert!(l.non_additive_r2.value.abs() < 1e-5 && l.identity_r2.unwrap().value.abs() < 1e-5, "{name}: {linear} {l:?}");
            }
            assert!(f.truth_non_additive_rms.value > 0.1 && f.truth_identity_share.unwrap().value > 0.05, "{f:?}");
            assert_eq!(f.truth_learnable_share.is_none(), name.starts_with("extrapolation [-1"), "{name}: a fit reaches no weight below 0");
            let i = h.non_additive_r2;
            assert!(i.low <= i.value && i.value <= i.high);
        }
        // Paired differences: the half-way model's delta error minus the truth's is its own.
        let h = figures(&r, "pairs", "known (half)");
        assert!((h.delta_error_minus_first.unwrap().value - h.delta_error.value).abs() < 1e-9);
        assert!((h.delta_error_moving_minus_first.unwrap().value - h.delta_error_moving.value).abs() < 1e-9);
    }

    #[test]
    fn the_bootstrap_is_seeded_and_reproducible() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path(), &["a", "b", "c"], 0);
        let half = Known { half: true };
        let candidates = [Candidate::Model(&half), Candidate::OwnRig];
        let subjects = split_subjects(&d, "test").unwrap();
        let run = |seed| serde_json::to_string(&measure(&d, "test", &subjects, &candidates, Some(&Truth), &ProbeOptions { bootstrap: 200, seed, ..ProbeOptions::default() }, &Silent).unwrap()).unwrap();
        assert_eq!(run(4), run(4));
        assert_ne!(run(4), run(5));
    }

    #[test]
    fn without_a_rig_the_dynamic_frames_are_the_truth() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path(), &["a", "b", "c"], 20);
        let truth = Known { half: false };
        let candidates = [Candidate::Model(&truth), Candidate::OwnRig];
        let subjects = split_subjects(&d, "test").unwrap();
        let r = measure(&d, "test", &subjects, &candidates, None, &ProbeOptions::default(), &Silent).unwrap();
        assert_eq!(r.families.len(), 1);
        assert_eq!((r.families[0].family.as_str(), r.families[0].probes, r.families[0].subjects), ("dynamic frames, fitted weights", 20, 1));
        let (t, l) = (&r.families[0].models[0], &r.families[0].models[1]);
        assert!(t.non_additive_r2.value > 1.0 - 1e-5 && l.non_additive_r2.value.abs() < 1e-5, "{t:?} {l:?}");
        assert!(t.identity_r2.is_none());
        assert!(markdown(&r).contains("| own linear rig"));
    }

    #[test]
    fn a_dataset_without_rig_or_frames_and_a_mismatched_model_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path(), &["a", "b", "c"], 0);
        let subjects = split_subjects(&d, "test").unwrap();
        let e = measure(&d, "test", &subjects, &[Candidate::OwnRig], None, &ProbeOptions::default(), &Silent).unwrap_err().to_string();
        assert!(e.contains("known0.sdfmdata") && e.contains("no dynamic frames") && e.contains("no ground-truth rig"), "{e}");
        assert!(split_subjects(&d, "tset").unwrap_err().to_string().contains("tset"));
        let other = dataset(dir.path(), &["x", "y", "z"], 3);
        let cfg = crate::model::Config { architecture: crate::model::Architecture { n_id: 2, n_exp: 4, decoder_widths: vec![8], ..Default::default() }, training: crate::model::Training { device: crate::device::DeviceChoice::Cpu, ..Default::default() } };
        let template = crate::model::face_model::Template::from_dataset(&other);
        let model = FaceModel::new(&cfg, other.meta().expressions.clone(), Unit::Mm, template, crate::model::Normalisation { geometry_scale: 1.0, albedo_scale: 1.0 }, tch::Device::Cpu).unwrap();
        let e = probe_models(&d, &[(dir.path().join("other.sdfm"), model)], "test", None, &ProbeOptions::default(), &Silent).unwrap_err().to_string();
        assert!(e.contains("other.sdfm") && e.contains("known0.sdfmdata") && e.contains("\"x\""), "{e}");
    }

    /// RMS per vertex (mm) of the PCA-`k` reconstruction of the test subjects' neutrals, the PCA
    /// fitted to the training subjects' neutrals: the identity floor of any model with a
    /// `k`-dimensional linear identity code.
    fn pca_neutral_floor(config: &crate::synth::SynthConfig, k: usize) -> f64 {
        let db = crate::synth::SynthDatabase::new(config).unwrap();
        let splits = config.splits();
        let neutrals = |subjects: &[u32]| {
            let rows: Vec<f32> = subjects.iter().flat_map(|&s| db.positions_of(s as usize, &[0.0; 23]).unwrap()).collect();
            Tensor::from_slice(&rows).view([subjects.len() as i64, -1])
        };
        let pca = crate::eval::baselines::Pca::fit(&neutrals(&splits.train), k).unwrap();
        let test = neutrals(&splits.test).to_kind(Kind::Double);
        let err = pca.reconstruct(&pca.project(&test).unwrap()).unwrap() - &test;
        let per_vertex = err.view([-1, 3]).square().sum_dim_intlist(-1, false, Kind::Double);
        per_vertex.mean(Kind::Double).sqrt().double_value(&[])
    }

    /// The truth's non-additive part on the test subjects of a built-in database of `config`,
    /// pooled over intermediate intensities, pairs and three or more: (RMS per vertex in mm, its
    /// identity-specific share of the energy).
    fn truth_non_additive(config: &crate::synth::SynthConfig) -> (f64, f64) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("db.sdfmdata");
        crate::synth::generate(config, &path, &Silent).unwrap();
        let d = Dataset::open(&path).unwrap();
        let truth = crate::eval::ground_truth_for(&d).unwrap().unwrap();
        let subjects = split_subjects(&d, "test").unwrap();
        let r = measure(&d, "test", &subjects, &[Candidate::OwnRig], Some(truth.as_ref()), &ProbeOptions { bootstrap: 0, ..ProbeOptions::default() }, &Silent).unwrap();
        let (mut energy, mut count, mut identity) = (0.0, 0.0, 0.0);
        for f in &r.families {
            println!("{}: non-additive {:.3} mm RMS, identity-specific {:.1} %", f.family, f.truth_non_additive_rms.value, 100.0 * f.truth_identity_share.map_or(f64::NAN, |s| s.value));
        }
        for f in r.families.iter().filter(|f| ["intermediate intensities", "pairs", "three or more"].contains(&f.family.as_str())) {
            let e = f.truth_non_additive_rms.value.powi(2) * f.probes as f64;
            energy += e;
            count += f.probes as f64;
            identity += e * f.truth_identity_share.unwrap().value;
        }
        ((energy / count).sqrt(), identity / energy)
    }

    fn bar(subjects: usize, vertices: usize) -> crate::synth::SynthConfig {
        crate::synth::SynthConfig { subjects, vertices, texture_size: 0, dynamic_subjects: 0, ..crate::synth::SynthConfig::default() }
    }

    #[test]
    fn the_built_in_database_has_identity_specific_non_additive_expressions_on_held_out_subjects() {
        // 16 test subjects: the identity part is measured against their mean, which fewer
        // subjects would pull toward each face.
        let (rms, share) = truth_non_additive(&crate::synth::SynthConfig { test_fraction: 0.45, validation_fraction: 0.0, ..bar(36, 600) });
        assert!(rms >= 0.5, "the truth's non-additive part is {rms:.3} mm RMS");
        assert!(share >= 0.2, "its identity-specific share is {:.1} % ({rms:.3} mm RMS)", 100.0 * share);
    }

    #[test]
    fn pca_32_holds_held_out_neutrals_to_a_tenth_of_a_millimetre_at_the_default_detail() {
        // The bar's 300 subjects (270 to fit the PCA, 30 held out) at a coarse template: the
        // floor is set by the identity's shape and detail, not by the vertex count.
        let floor = pca_neutral_floor(&bar(300, 600), 32);
        assert!(floor <= 0.1, "PCA-32 neutral floor {floor:.3} mm");
        // Version 1's 0.6 mm detail: no 32-D code holds it.
        let old = pca_neutral_floor(&crate::synth::SynthConfig { detail_rms: 0.6, ..bar(300, 600) }, 32);
        assert!(old > 2.0 * floor, "{old:.3} vs {floor:.3} mm");
    }

    /// The figures behind the defaults (docs/synth.md): `SDFM_YARDSTICK_SUBJECTS`,
    /// `SDFM_YARDSTICK_VERTICES` and `SDFM_YARDSTICK_SEED` pick the database.
    #[test]
    #[ignore = "a measurement: cargo test --release -p sdfm --lib yardstick_figures -- --ignored --nocapture"]
    fn yardstick_figures() {
        let env = |name: &str, default: u64| std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default);
        let (n, v, seed) = (env("SDFM_YARDSTICK_SUBJECTS", 300) as usize, env("SDFM_YARDSTICK_VERTICES", 600) as usize, env("SDFM_YARDSTICK_SEED", 0));
        for rms in [0.0, 0.03, 0.05, 0.1, 0.2, 0.6] {
            let floor = pca_neutral_floor(&crate::synth::SynthConfig { detail_rms: rms, seed, ..bar(n, v) }, 32);
            println!("{n} subjects × {v} vertices, seed {seed}, detail {rms} mm: PCA-32 held-out neutral floor {floor:.4} mm");
        }
        let (rms, share) = truth_non_additive(&crate::synth::SynthConfig { test_fraction: 0.45, validation_fraction: 0.0, seed, ..bar(100, v) });
        println!("100 subjects (45 test): non-additive part {rms:.3} mm RMS, identity-specific share {:.1} %", 100.0 * share);
    }

    #[test]
    fn probes_a_trained_model_on_a_tiny_built_in_database() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("db.sdfmdata");
        let synth = crate::synth::SynthConfig { subjects: 10, vertices: 600, texture_size: 0, dynamic_subjects: 10, frames_per_subject: 12, ..crate::synth::SynthConfig::default() };
        crate::synth::generate(&synth, &path, &Silent).unwrap();
        let d = Dataset::open(&path).unwrap();
        let config = crate::model::Config { architecture: crate::model::Architecture { n_id: 4, n_exp: 32, decoder_widths: vec![48], ..Default::default() }, training: crate::model::Training { epochs: 1, batch_size: 16, device: crate::device::DeviceChoice::Cpu, ..Default::default() } };
        let opts = crate::train::geometry::TrainOptions::new(config).unwrap();
        let (model, _) = crate::train::geometry::train(&d, &opts, &Silent).unwrap();
        let truth = crate::eval::ground_truth_for(&d).unwrap().unwrap();
        let saved = dir.path().join("tiny.sdfm");
        model.save(&saved).unwrap();
        let r = probe_models(&d, &[(saved.clone(), model)], "held-out", Some(truth.as_ref()), &ProbeOptions { bootstrap: 50, ..ProbeOptions::default() }, &Silent).unwrap();
        let names: Vec<&str> = r.families.iter().map(|f| f.family.as_str()).collect();
        assert_eq!(names.len(), 7, "{names:?}");
        assert!(names.contains(&"dynamic frames, true weights") && names.contains(&"dynamic frames, fitted weights"), "{names:?}");
        for f in &r.families {
            // The fitted weights absorb what a linear blend can: little is left on 4-frame sequences.
            assert!(f.truth_non_additive_rms.value > if f.family.contains("fitted") { 0.0 } else { 0.05 }, "{f:?}");
            for m in &f.models[1..] {
                assert!(m.non_additive_r2.value.abs() < 1e-4, "{}: {} is linear in b: {:?}", f.family, m.model, m.non_additive_r2);
            }
        }
        let models: Vec<&str> = r.families[0].models.iter().map(|m| m.model.as_str()).collect();
        assert_eq!(models.len(), 5, "{models:?}");
        assert!(models[1].starts_with("closed-form start of tiny.sdfm") && models[2].starts_with("PCA-4") && models[3].starts_with("bilinear") && models[4].starts_with("own linear rig"), "{models:?}");
        // Two models of one configuration on one database share their start: probed once.
        let twice = [(saved.clone(), FaceModel::load(&saved, tch::Device::Cpu).unwrap()), (dir.path().join("again.sdfm"), FaceModel::load(&saved, tch::Device::Cpu).unwrap())];
        let options = ProbeOptions { bootstrap: 10, families: Some(vec!["pairs".into()]), ..ProbeOptions::default() };
        let r2 = probe_models(&d, &twice, "held-out", Some(truth.as_ref()), &options, &Silent).unwrap();
        let both: Vec<&str> = r2.families[0].models.iter().map(|m| m.model.as_str()).collect();
        assert_eq!(both.iter().copied().filter(|m| m.starts_with("closed-form start of")).collect::<Vec<_>>(), ["closed-form start of tiny.sdfm, again.sdfm"], "{both:?}");
        assert!(serde_json::to_string(&r).unwrap().contains("non_additive_r2"));
        // The header says what the model trained on: the defaults read the database's rig.
        assert_eq!(r.protocols.iter().map(|p| (p.model.as_str(), p.protocol)).collect::<Vec<_>>(), [("tiny.sdfm", crate::model::Protocol::Rig)]);
        assert!(markdown(&r).contains("Training protocol of tiny.sdfm: rig ("), "{}", markdown(&r));
        // Without a model: the closed-form baselines alone, at PCA-32 (clipped to the 7 training subjects).
        let r = probe_models(&d, &[], "held-out", Some(truth.as_ref()), &ProbeOptions { bootstrap: 20, ..ProbeOptions::default() }, &Silent).unwrap();
        let models: Vec<&str> = r.families[0].models.iter().map(|m| m.model.as_str()).collect();
        assert!(models.len() == 3 && models[0].starts_with("PCA-") && models[2].starts_with("own linear rig"), "{models:?}");
    }
}
