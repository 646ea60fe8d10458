//! The applications' quality numbers on a dataset's held-out subjects: retargeting error against
//! the target identity's ground truth for the same blendweights, landmark-capture error (in
//! blendweights and vertices), and the dynamic-frame fit of each stage (linear → latent).

use super::capture::capture;
use super::fit::{fit_meshes, ActorShapes, FitConfig, FitResult};
use super::landmarks::{LandmarkModel, LandmarkTrack};
use super::performance::Performance;
use super::retarget::retarget;
use super::rig::{decode_blendweights, vertex_error, FaceRig, VertexError};
use crate::dataset::{Dataset, Split};
use crate::progress::{self, Progress};
use crate::{Error, Result};
use serde::Serialize;
use std::path::Path;

/// Ground truth for any blendweights: positions (3V) of dataset subject `subject`.
pub type GroundTruthFn<'a> = &'a dyn Fn(u32, &[f32]) -> Result<Vec<f32>>;

#[derive(Clone, Debug, Default, Serialize)]
pub struct ErrorSummary {
    pub frames: usize,
    /// Mean over frames of each frame's RMS / mean per-vertex error.
    pub rms: f32,
    pub mean: f32,
}

impl ErrorSummary {
    fn of(errors: &[VertexError]) -> Self {
        let n = errors.len().max(1) as f32;
        ErrorSummary { frames: errors.len(), rms: errors.iter().map(|e| e.rms).sum::<f32>() / n, mean: errors.iter().map(|e| e.mean).sum::<f32>() / n }
    }
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct AppsEvaluation {
    pub unit: String,
    pub subjects: Vec<u32>,
    /// A source performance's blendweights on each held-out target: vs the target's ground truth.
    pub retarget: ErrorSummary,
    /// What the retarget source was ("dynamic frames of subject k" or "static expressions").
    pub retarget_source: String,
    /// Landmarks → capture on the subject's own identity: vertices vs ground truth.
    pub capture_vertices: Option<ErrorSummary>,
    /// RMS over frames and expressions of (fitted − true) blendweights of the captured frames.
    pub capture_blendweight_rms: Option<f32>,
    /// Doing nothing (the neutral for every frame), to put the capture error in context.
    pub capture_neutral_baseline: Option<ErrorSummary>,
    /// What the fits' linear stage fitted onto.
    pub fit_onto: String,
    /// Fits to the held-out subjects' dynamic frames (or expressions when there are none).
    pub fit_frames: usize,
    pub fit_linear: f32,
    pub fit_network_at_linear: f32,
    pub fit_refined: f32,
    pub fit_latent: f32,
    /// Frames where the latent fit's RMS is below the linear fit's.
    pub latent_beats_linear: usize,
    /// Where the fitted frames have true blendweights (the built-in database's dynamic frames):
    /// how close each stage's weights come to them. None without such frames.
    pub fit_weights: Option<FitWeights>,
}

/// How close the fitted weights come to the true ones, over every subject (`all`, flattened into
/// the JSON) and per subject (a [`WeightRms`] each).
#[derive(Clone, Debug, Default, Serialize)]
pub struct FitWeights {
    #[serde(flatten)]
    pub all: WeightRms,
    pub per_subject: Vec<SubjectFitWeights>,
}

/// RMS over frames and expressions of (weights − true weights), per stage: the dataset's stored
/// least-squares fit (onto the subject's statics, how `sdfm synth` and `sdfm dataset build` label
/// frames), the fit's linear stage (onto the model's own blendshapes of that identity) and its
/// weights refined through the network, which the Apps (Mesh Sequence retarget, landmark
/// capture) key; beside them the constant floor, every weight 0 (the truth's own RMS: true weights
/// are sparse, so a fit that only shrinks them looks closer).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct WeightRms {
    pub frames: usize,
    pub dataset_fit: f32,
    pub linear: f32,
    pub refined: f32,
    pub zero: f32,
    /// The same weights retargeted onto the next subject of the evaluated split, where the ground truth can
    /// evaluate any weights (the built-in database).
    pub retargeted: Option<RetargetedRms>,
}

/// Mesh Sequence retarget as a user runs it: a subject's frames fitted, their weights decoded on
/// the next subject of the evaluated split, against that subject's ground truth at the frames' true weights
/// (mean per-frame vertex RMS, in the evaluation's unit). Stages as in [`WeightRms`]; `zero`
/// keys the target's neutral (the constant floor) and `true_weights` the truth's own weights (the
/// model's error alone: what a perfect weight fit would leave).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct RetargetedRms {
    pub dataset_fit: f32,
    pub linear: f32,
    pub refined: f32,
    pub zero: f32,
    pub true_weights: f32,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct SubjectFitWeights {
    pub subject: u32,
    #[serde(flatten)]
    pub rms: WeightRms,
}

impl FitWeights {
    /// Subjects whose refined weights are closer to the truth than the dataset's fit.
    pub fn refined_closer(&self) -> usize {
        self.per_subject.iter().filter(|s| s.rms.refined < s.rms.dataset_fit).count()
    }
}

/// Σ of squared (weights − true weights) per stage ([dataset fit, linear, refined, zero]) over
/// `frames` frames of `values` weights in all.
#[derive(Clone, Copy, Default)]
struct WeightSquares {
    frames: usize,
    values: usize,
    sums: [f64; 4],
    /// Σ over frames of each retargeted stage's vertex RMS (see [`retargeted_errors`]).
    retargeted: Option<[f64; 5]>,
}

impl WeightSquares {
    fn add(&mut self, other: &WeightSquares) {
        self.frames += other.frames;
        self.values += other.values;
        (0..4).for_each(|k| self.sums[k] += other.sums[k]);
        if let Some(o) = other.retargeted {
            let mine = self.retargeted.get_or_insert([0.0; 5]);
            (0..5).for_each(|k| mine[k] += o[k]);
        }
    }

    fn rms(&self) -> WeightRms {
        let rms = |k: usize| (self.sums[k] / self.values.max(1) as f64).sqrt() as f32;
        let retargeted = self.retargeted.map(|r| {
            let mean = |k: usize| (r[k] / self.frames.max(1) as f64) as f32;
            RetargetedRms { dataset_fit: mean(0), linear: mean(1), refined: mean(2), zero: mean(3), true_weights: mean(4) }
        });
        WeightRms { frames: self.frames, dataset_fit: rms(0), linear: rms(1), refined: rms(2), zero: rms(3), retargeted }
    }
}

/// The fit `r` of frames `targets` against the true weights of those that have them (None when
/// none has), and retargeted onto subject `onto` when the ground truth can evaluate it.
fn fitted_weight_squares(rig: &dyn FaceRig, dataset: &Dataset, truth: Option<GroundTruthFn>, onto: Option<u32>, targets: &[usize], r: &FitResult) -> Result<Option<WeightSquares>> {
    // Each stage's weights of the frames with true ones: [dataset fit, linear, refined, zero, true].
    let zero = vec![0.0f32; rig.expressions().len()];
    let known: Vec<[&[f32]; 5]> = targets
        .iter()
        .enumerate()
        .filter_map(|(k, &i)| dataset.true_blendweights(i).map(|t| [dataset.blendweights(i), &r.linear_weights[k][..], &r.weights[k][..], &zero[..], t]))
        .collect();
    if known.is_empty() {
        return Ok(None);
    }
    let mut sq = WeightSquares::default();
    for stages in &known {
        for (stage, weights) in stages[..4].iter().enumerate() {
            sq.sums[stage] += weights.iter().zip(stages[4]).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>();
        }
        (sq.frames, sq.values) = (sq.frames + 1, sq.values + stages[4].len());
    }
    if let (Some(t), Some(onto)) = (truth, onto) {
        sq.retargeted = Some(retargeted_errors(rig, dataset, t, onto, &known)?);
    }
    Ok(Some(sq))
}

/// Whom a subject's fitted performance is retargeted onto: the next subject of the evaluated split.
fn retarget_target(subjects: &[u32], s: u32) -> Option<u32> {
    let k = subjects.iter().position(|&x| x == s)?;
    let onto = subjects[(k + 1) % subjects.len()];
    (onto != s).then_some(onto)
}

/// Σ over frames of the per-frame vertex RMS of subject `onto` decoded at each stage's weights
/// (`known`: [dataset fit, linear, refined, zero, true] per frame) against its ground truth at
/// the frame's true weights.
fn retargeted_errors(rig: &dyn FaceRig, dataset: &Dataset, truth: GroundTruthFn, onto: u32, known: &[[&[f32]; 5]]) -> Result<[f64; 5]> {
    let Some(n) = dataset.neutral_of(onto) else { return Err(Error::invalid("subject", onto, "has no neutral to retarget onto")) };
    let z_id = tch::no_grad(|| rig.identity_code(&flat(dataset, n)))?;
    let v3 = rig.vertex_count() * 3;
    let gt: Vec<Vec<f32>> = known.iter().map(|stages| truth(onto, stages[4])).collect::<Result<_>>()?;
    let mut sums = [0.0f64; 5];
    for (stage, sum) in sums.iter_mut().enumerate() {
        let weights: Vec<f32> = known.iter().flat_map(|stages| stages[stage].iter().copied()).collect();
        let decoded = decode_blendweights(rig, &z_id, &weights)?;
        *sum = decoded.chunks(v3).zip(&gt).map(|(a, b)| vertex_error(a, b, rig.unit()).rms as f64).sum();
    }
    Ok(sums)
}

fn flat(d: &Dataset, i: usize) -> Vec<f32> {
    d.positions(i).into_iter().flatten().collect()
}

/// [`FitWeights`] from each subject's squares; None when no frame had true weights.
fn fit_weights(per_subject: &[(u32, WeightSquares)]) -> Option<FitWeights> {
    let mut all = WeightSquares::default();
    per_subject.iter().for_each(|(_, sq)| all.add(sq));
    (all.frames > 0).then(|| FitWeights { all: all.rms(), per_subject: per_subject.iter().map(|(subject, sq)| SubjectFitWeights { subject: *subject, rms: sq.rms() }).collect() })
}

/// `actor_statics`: the fits' linear stage onto each subject's own static expressions in the
/// dataset (what a studio has that scanned its actor), else onto the model's blendshapes.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_apps(rig: &dyn FaceRig, dataset: &Dataset, split: Split, landmarks: Option<&LandmarkModel>, truth: Option<GroundTruthFn>, fit: &FitConfig, actor_statics: bool, progress: &dyn Progress) -> Result<AppsEvaluation> {
    let subjects = dataset.meta().splits.subjects(split).to_vec();
    if subjects.is_empty() {
        return Err(Error::format(dataset.path(), Some("metadata 'splits'".into()), format!("no subjects in the {split:?} split")));
    }
    if dataset.meta().expressions != rig.expressions() || dataset.vertex_count() != rig.vertex_count() {
        return Err(Error::invalid("dataset", dataset.path().display(), "its expressions or vertex count differ from the model's"));
    }
    let unit = rig.unit();
    let fit_onto = if actor_statics { "each subject's static expressions" } else { "the model's blendshapes of each subject" };
    let mut out = AppsEvaluation { unit: unit.report_name().into(), subjects: subjects.clone(), fit_onto: fit_onto.into(), ..Default::default() };

    // Source performance: another subject's dynamic frames when the ground truth can evaluate
    // any weights, else every static expression (each target has those shapes itself).
    let dynamic_source = truth.and_then(|_| (0..dataset.sample_count()).find(|&i| !dataset.is_static(i) && !subjects.contains(&dataset.subject(i))).map(|i| dataset.subject(i)));
    let (mut retarget_errors, mut capture_errors, mut neutral_errors) = (Vec::new(), Vec::new(), Vec::new());
    let (mut weight_sq, mut weight_n) = (0.0f64, 0usize);
    let (mut fit_sum, mut fit_frames, mut beats) = ([0.0f64; 4], 0usize, 0usize);
    let mut weight_squares: Vec<(u32, WeightSquares)> = Vec::new();
    progress.start("evaluate apps", subjects.len() as u64);
    for &s in &subjects {
        progress::check(progress)?;
        let Some(n) = dataset.neutral_of(s) else { continue };
        let neutral = flat(dataset, n);
        let z_id = tch::no_grad(|| rig.identity_code(&neutral))?;
        let own = dataset.samples_of(s);

        // Retargeting.
        let (weights, gt): (Vec<f32>, Vec<f32>) = match (dynamic_source, truth) {
            (Some(src), Some(t)) => {
                out.retarget_source = format!("dynamic frames of subject '{}'", dataset.meta().subjects[src as usize]);
                let frames: Vec<usize> = dataset.samples_of(src).into_iter().filter(|&i| !dataset.is_static(i)).collect();
                let w: Vec<f32> = frames.iter().flat_map(|&i| dataset.blendweights(i).to_vec()).collect();
                let g = frames.iter().map(|&i| t(s, dataset.blendweights(i))).collect::<Result<Vec<_>>>()?.concat();
                (w, g)
            }
            _ => {
                out.retarget_source = "static expressions (the target's own shapes as ground truth)".into();
                let statics: Vec<usize> = own.iter().copied().filter(|&i| dataset.is_static(i) && i != n).collect();
                (statics.iter().flat_map(|&i| dataset.blendweights(i).to_vec()).collect(), statics.iter().flat_map(|&i| flat(dataset, i)).collect())
            }
        };
        if !weights.is_empty() {
            let perf = Performance::from_flat(rig.expressions().to_vec(), &weights, 24.0)?;
            let r = retarget(rig, &neutral, &perf, Path::new("<evaluation>"), &progress::Silent)?;
            let v3 = rig.vertex_count() * 3;
            retarget_errors.extend(r.positions.chunks(v3).zip(gt.chunks(v3)).map(|(a, b)| vertex_error(a, b, unit)));
        }

        // Landmark capture on the subject's own identity: its samples as one take.
        if let Some(net) = landmarks {
            let with: Vec<usize> = own.iter().copied().filter(|&i| dataset.landmarks(i).is_some()).collect();
            if !with.is_empty() {
                let points: Vec<f32> = with.iter().flat_map(|&i| dataset.landmarks(i).unwrap().iter().flatten().copied().collect::<Vec<_>>()).collect();
                let track = LandmarkTrack::from_flat(&points, None)?;
                let c = capture(rig, net, &track, "evaluation", &z_id, Some(fit), &progress::Silent)?;
                let v3 = rig.vertex_count() * 3;
                for (k, &i) in with.iter().enumerate() {
                    let gt = flat(dataset, i);
                    capture_errors.push(vertex_error(&c.positions[k * v3..(k + 1) * v3], &gt, unit));
                    neutral_errors.push(vertex_error(&neutral, &gt, unit));
                    if let Some(f) = &c.fit {
                        for (a, b) in f.weights[k].iter().zip(dataset.blendweights(i)) {
                            weight_sq += ((a - b) as f64).powi(2);
                            weight_n += 1;
                        }
                    }
                }
            }
        }

        // Fitting each stage to dynamic frames (or to the static expressions without any).
        let dynamic: Vec<usize> = own.iter().copied().filter(|&i| !dataset.is_static(i)).collect();
        let targets: Vec<usize> = if dynamic.is_empty() { own.iter().copied().filter(|&i| i != n).collect() } else { dynamic };
        if !targets.is_empty() {
            let meshes: Vec<Vec<f32>> = targets.iter().map(|&i| flat(dataset, i)).collect();
            let numbers: Vec<i64> = targets.iter().map(|&i| i as i64).collect();
            let actor = actor_statics.then(|| ActorShapes { neutral: neutral.clone(), expressions: (0..rig.expressions().len()).map(|k| dataset.one_hot_sample(s, k).map(|i| flat(dataset, i))).collect() });
            let r = fit_meshes(rig, &z_id, actor.as_ref(), &meshes, &numbers, &FitConfig { optimize_latent: true, ..fit.clone() }, &progress::Silent)?;
            if let Some(sq) = fitted_weight_squares(rig, dataset, truth, retarget_target(&subjects, s), &targets, &r)? {
                weight_squares.push((s, sq));
            }
            for res in r.residuals.iter().flatten() {
                let latent = res.latent.map_or(f32::NAN, |l| l.rms);
                fit_sum[0] += res.linear.rms as f64;
                fit_sum[1] += res.network_at_linear.rms as f64;
                fit_sum[2] += res.refined.rms as f64;
                fit_sum[3] += latent as f64;
                fit_frames += 1;
                beats += usize::from(latent < res.linear.rms);
            }
        }
        progress.advance(1);
    }
    out.retarget = ErrorSummary::of(&retarget_errors);
    if landmarks.is_some() && !capture_errors.is_empty() {
        out.capture_vertices = Some(ErrorSummary::of(&capture_errors));
        out.capture_neutral_baseline = Some(ErrorSummary::of(&neutral_errors));
        out.capture_blendweight_rms = (weight_n > 0).then(|| (weight_sq / weight_n as f64).sqrt() as f32);
    }
    let f = fit_frames.max(1) as f64;
    out.fit_frames = fit_frames;
    out.fit_linear = (fit_sum[0] / f) as f32;
    out.fit_network_at_linear = (fit_sum[1] / f) as f32;
    out.fit_refined = (fit_sum[2] / f) as f32;
    out.fit_latent = (fit_sum[3] / f) as f32;
    out.latent_beats_linear = beats;
    out.fit_weights = fit_weights(&weight_squares);
    Ok(out)
}
