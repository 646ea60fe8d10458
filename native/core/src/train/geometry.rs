//! End-to-end training of E_id, E_exp and D (paper §3.5, geometry part) from a memory-mapped
//! dataset: L1 on geometry and albedo, KL on both latents with linear warm-up, Adam, static and
//! dynamic samples shuffled together each epoch, validation on the validation subjects
//! ([`validation_subjects`]) whose identity is encoded from their neutral, exact-resume checkpoints. [`train`] runs a [`Trainer`] to the
//! end (start or resume, epochs of steps, finish); callers that want the run between epochs (or
//! one step) drive the `Trainer` themselves.

use super::checkpoint::{self, Checkpoint, EpochStats};
use super::contact::{dataset_contact_pairs, ContactLoss};
use super::optimizer::Adam;
use super::rig_poses::RigPoses;
use crate::dataset::{Dataset, Split, Unit};
use crate::model::face_model::{FaceModel, Normalisation, Template, TrainOutput};
use crate::model::identity_prior::IdentityPrior;
use crate::random::SplitMix64;
use crate::model::{Config, Protocol, ReestimateFrom};
use crate::progress::{check, Progress};
use crate::settings::Validated;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;
use tch::{Device, Kind, Tensor};

#[derive(Clone, Debug, Default)]
pub struct TrainOptions {
    /// Validated where it entered: `Config::load_validated` (a file, flags, a dict) or
    /// [`TrainOptions::new`] (a config built in code); training does not check it again.
    pub config: Validated<Config>,
    /// Write checkpoints here every `config.checkpoint_every` epochs (and after the last).
    pub checkpoint_dir: Option<PathBuf>,
    /// Continue from this checkpoint; its architecture, seed and losses win over `config`,
    /// whose `epochs`, `device`, `validate_every` and `checkpoint_every` still apply.
    pub resume: Option<PathBuf>,
}

impl TrainOptions {
    /// Options for a config built in code: validated here, once; no checkpoints, no resume.
    pub fn new(config: Config) -> Result<Self> {
        Ok(TrainOptions { config: Validated::new(config)?, checkpoint_dir: None, resume: None })
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainReport {
    pub history: Vec<EpochStats>,
    pub final_loss: f64,
    pub validation_error: Option<f64>,
    /// "mm" when the dataset's unit is known, else "model units".
    pub unit: String,
    pub validation_subjects: Vec<u32>,
    pub seconds: f64,
    pub steps: u64,
    pub device: String,
    /// What the run trained on (also in the model file's provenance).
    pub protocol: Protocol,
}

/// Mean per-vertex Euclidean error (and how many frames it covers).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeldOutError {
    pub mean: f64,
    pub frames: usize,
}

/// The subjects the training curve and the quality bar measure on: the validation split, the
/// test split when there is no validation split. Not "held-out", which means both splits
/// (docs/CONVENTIONS.md, `eval::nonlinearity::split_subjects`).
pub fn validation_subjects(dataset: &Dataset) -> Vec<u32> {
    let s = &dataset.meta().splits;
    if s.validation.is_empty() { s.test.clone() } else { s.validation.clone() }
}

/// RMS of displacements (and albedo deltas) over `samples`: the model's normalisation.
pub fn normalisation(dataset: &Dataset, samples: &[usize]) -> Normalisation {
    fn rms<'a>(samples: &[usize], rows: impl Fn(usize) -> Option<&'a [f32]>) -> f32 {
        let (mut sum, mut n) = (0.0f64, 0usize);
        for &i in samples {
            if let Some(r) = rows(i) {
                sum += r.iter().map(|&x| (x as f64) * (x as f64)).sum::<f64>();
                n += r.len();
            }
        }
        let v = if n == 0 { 0.0 } else { (sum / n as f64).sqrt() as f32 };
        if v > 1e-12 && v.is_finite() { v } else { 1.0 }
    }
    Normalisation {
        geometry_scale: rms(samples, |i| Some(bytemuck::cast_slice(dataset.displacement(i)))),
        albedo_scale: rms(samples, |i| dataset.albedo_delta(i).map(bytemuck::cast_slice)),
    }
}

/// A batch assembled by copying only the batch's rows out of the mapping into one reusable
/// host tensor per input (pinned when training on CUDA).
struct BatchBuffers {
    device: Device,
    geometry: Tensor,
    albedo: Option<Tensor>,
    neutral_geometry: Tensor,
    neutral_albedo: Option<Tensor>,
    blendweights: Tensor,
}

fn host_buffer(rows: usize, cols: usize, device: Device) -> Tensor {
    let t = Tensor::zeros([rows as i64, cols as i64], (Kind::Float, Device::Cpu));
    if device.is_cuda() { t.pin_memory(device) } else { t }
}

/// Copies `src` into row `row` of the contiguous f32 CPU tensor `dst`.
fn write_row(dst: &Tensor, row: usize, src: &[f32]) {
    let cols = dst.size()[1] as usize;
    assert!(src.len() == cols && row < dst.size()[0] as usize && dst.is_contiguous() && dst.kind() == Kind::Float && dst.device() == Device::Cpu);
    // SAFETY: checked above that dst is a contiguous CPU f32 buffer with this row; nothing else
    // reads it while we write (the previous step finished before the next batch is built).
    unsafe { std::ptr::copy_nonoverlapping(src.as_ptr(), (dst.data_ptr() as *mut f32).add(row * cols), cols) }
}

impl BatchBuffers {
    fn new(batch: usize, v3: usize, e: usize, albedo: bool, device: Device) -> Self {
        BatchBuffers {
            device,
            geometry: host_buffer(batch, v3, device),
            albedo: albedo.then(|| host_buffer(batch, v3, device)),
            neutral_geometry: host_buffer(batch, v3, device),
            neutral_albedo: albedo.then(|| host_buffer(batch, v3, device)),
            blendweights: host_buffer(batch, e, device),
        }
    }

    /// Fills rows for `samples`; returns (target geometry, target albedo, neutral geometry,
    /// neutral albedo, blendweights) on the device, `samples.len()` rows each. The blendweights
    /// are rows of `weights` (sample-major, E per sample: see [`training_blendweights`]); sample
    /// numbers past the dataset's are `poses`' and carry their own.
    fn fill(&self, d: &Dataset, poses: Option<&RigPoses>, weights: &[f32], samples: &[usize], neutral: &[usize]) -> [Option<Tensor>; 5] {
        let e = d.expression_count();
        for (r, (&i, &n)) in samples.iter().zip(neutral).enumerate() {
            let (geometry, albedo, blendweights) = match poses.and_then(|p| p.get(i)) {
                Some(pose) => (pose.displacement, pose.albedo_delta, pose.blendweights),
                None => (bytemuck::cast_slice(d.displacement(i)), d.albedo_delta(i).map(bytemuck::cast_slice), &weights[i * e..(i + 1) * e]),
            };
            write_row(&self.geometry, r, geometry);
            write_row(&self.neutral_geometry, r, bytemuck::cast_slice(d.displacement(n)));
            write_row(&self.blendweights, r, blendweights);
            if let (Some(a), Some(na)) = (&self.albedo, &self.neutral_albedo) {
                write_row(a, r, albedo.expect("training samples have albedo"));
                write_row(na, r, bytemuck::cast_slice(d.albedo_delta(n).expect("dataset has albedo")));
            }
        }
        let b = samples.len() as i64;
        let take = |t: &Tensor| t.narrow(0, 0, b).to_device(self.device);
        [
            Some(take(&self.geometry)),
            self.albedo.as_ref().map(take),
            Some(take(&self.neutral_geometry)),
            self.neutral_albedo.as_ref().map(take),
            Some(take(&self.blendweights)),
        ]
    }
}

/// The blendweights training reads, sample-major (E per sample), and how many dynamic frames
/// carry their true weights: the dataset's own, with each dynamic frame's replaced by the weights
/// that made it when `use_true` and the dataset knows them ([`Dataset::true_blendweights`]: the
/// built-in database); frames without them (captures) keep their fitted weights, as in the paper.
pub fn training_blendweights(dataset: &Dataset, use_true: bool) -> (Vec<f32>, usize) {
    let e = dataset.expression_count();
    let mut weights = dataset.all_blendweights().to_vec();
    let mut replaced = 0;
    if use_true {
        for i in (0..dataset.sample_count()).filter(|&i| !dataset.is_static(i)) {
            if let Some(row) = dataset.true_blendweights(i) {
                weights[i * e..(i + 1) * e].copy_from_slice(row);
                replaced += 1;
            }
        }
    }
    (weights, replaced)
}

/// The reparametrisation noise of one step, from (seed, step) alone: a resumed run draws the same.
fn step_noise(seed: u64, step: u64, rows: usize, cols: usize, device: Device) -> Tensor {
    let mut rng = SplitMix64(seed ^ step.wrapping_add(1).wrapping_mul(0xd6e8_feb8_6659_fd93));
    Tensor::from_slice(&rng.normals(rows * cols)).view([rows as i64, cols as i64]).to_device(device)
}

/// The training samples of an epoch, in that epoch's order (derived from (seed, epoch)).
fn epoch_order(train: &[usize], seed: u64, epoch: usize) -> Vec<usize> {
    let mut order = train.to_vec();
    SplitMix64(seed.wrapping_add(0x5851_f42d_4c95_7f2d).wrapping_mul(epoch as u64 + 1)).shuffle(&mut order);
    order
}

/// Mean vertex error of `model` on `subjects`, identity encoded from each subject's neutral (μ),
/// expressions from their blendweights (μ: the true ones where the model trained on them, see
/// [`training_blendweights`]), over every non-neutral sample; in model units.
pub fn held_out_error(model: &FaceModel, dataset: &Dataset, subjects: &[u32]) -> Result<Option<HeldOutError>> {
    let (weights, _) = training_blendweights(dataset, model.meta.training.true_weights);
    held_out_error_with(model, dataset, subjects, &weights)
}

fn held_out_error_with(model: &FaceModel, dataset: &Dataset, subjects: &[u32], weights: &[f32]) -> Result<Option<HeldOutError>> {
    let e = dataset.expression_count();
    let (mut sum, mut frames) = (0.0f64, 0usize);
    let v = dataset.vertex_count();
    let chunk = model.meta.training.batch_size.max(1);
    for &s in subjects {
        let Some(n) = dataset.neutral_of(s) else { continue };
        let z = sample_identity_code(model, dataset, n)?;
        let samples: Vec<usize> = dataset.samples_of(s).into_iter().filter(|&i| i != n).collect();
        for part in samples.chunks(chunk) {
            let b: Vec<f32> = part.iter().flat_map(|&i| weights[i * e..(i + 1) * e].iter().copied()).collect();
            let out = model.decode_blendweights(&z, &b)?;
            for (k, &i) in part.iter().enumerate() {
                let pred = &out.vertices[k * v * 3..(k + 1) * v * 3];
                sum += vertex_error_sum(pred, dataset.reference(), dataset.displacement(i));
                frames += 1;
            }
        }
    }
    Ok((frames > 0).then(|| HeldOutError { mean: sum / (frames * v) as f64, frames }))
}

/// Σ over vertices of |pred − (R + d)|.
pub fn vertex_error_sum(pred: &[f32], reference: &[[f32; 3]], d: &[[f32; 3]]) -> f64 {
    pred.chunks_exact(3)
        .zip(reference.iter().zip(d))
        .map(|(p, (r, d))| {
            let e: f64 = (0..3).map(|c| (p[c] as f64 - (r[c] + d[c]) as f64).powi(2)).sum();
            e.sqrt()
        })
        .sum()
}

pub fn flat(rows: &[[f32; 3]]) -> Vec<f32> {
    bytemuck::cast_slice(rows).to_vec()
}

/// The terms of one step's loss (scalar tensors; `albedo_l1` only with albedo).
pub struct Loss {
    /// geometry_weight·L1(geometry) + contact_weight·contact + albedo_weight·L1(albedo) +
    /// ramp·(kl_id_weight·KL_id + kl_exp_weight·KL_exp): what the step minimises.
    pub total: Tensor,
    /// Per-element L1 on the normalised displacements.
    pub geometry_l1: Tensor,
    pub albedo_l1: Option<Tensor>,
    /// KL of each posterior to N(0, I), per sample, unweighted.
    pub kl_id: Tensor,
    pub kl_exp: Tensor,
}

impl Loss {
    /// [total, geometry L1, albedo L1 (0 without), KL id, KL exp] as numbers.
    pub fn values(&self) -> [f64; 5] {
        let v = |t: &Tensor| t.double_value(&[]);
        [v(&self.total), v(&self.geometry_l1), self.albedo_l1.as_ref().map_or(0.0, v), v(&self.kl_id), v(&self.kl_exp)]
    }
}

/// The training loss of one forward pass (paper §3.5): L1 of the decoded geometry (and albedo)
/// against the targets `geometry` and `albedo` (raw displacements and albedo deltas, B × V·3,
/// normalised here by `norm`), the contact pairs kept from crossing where `contact` has them,
/// plus both KL terms weighted by `cfg` and the warm-up `ramp`.
pub fn loss(cfg: &Config, out: &TrainOutput, geometry: &Tensor, albedo: Option<&Tensor>, contact: Option<&ContactLoss>, norm: Normalisation, ramp: f64) -> Loss {
    let target = geometry / norm.geometry_scale as f64;
    let geometry_l1 = (&out.geometry - &target).abs().mean(Kind::Float);
    let albedo_l1 = match (&out.albedo, albedo) {
        (Some(p), Some(t)) => Some((p - t / norm.albedo_scale as f64).abs().mean(Kind::Float)),
        _ => None,
    };
    let (kl_id, kl_exp) = (out.q_id.kl(), out.q_exp.kl());
    let mut total = &geometry_l1 * cfg.training.geometry_weight + &kl_id * (cfg.training.kl_id_weight * ramp) + &kl_exp * (cfg.training.kl_exp_weight * ramp);
    if let Some(a) = &albedo_l1 {
        total = total + a * cfg.training.albedo_weight;
    }
    if let Some(c) = contact {
        total = total + c.penalty(&out.geometry, &target) * cfg.training.contact_weight;
    }
    Loss { total, geometry_l1, albedo_l1, kl_id, kl_exp }
}

/// Trains a model on `dataset`; returns it (not yet saved) and the report.
pub fn train(dataset: &Dataset, options: &TrainOptions, progress: &dyn Progress) -> Result<(FaceModel, TrainReport)> {
    let mut trainer = Trainer::start(dataset, options, progress)?;
    while trainer.epochs_left() > 0 {
        trainer.epoch(progress)?;
    }
    trainer.finish()
}

/// One training run, driven an epoch or a step at a time ([`train`] runs it to the end). Its
/// noise comes from (seed, step) and its sample order from (seed, epoch), so a run driven by
/// hand, or resumed from a checkpoint, follows the same curve as one `train` call.
pub struct Trainer<'a> {
    dataset: &'a Dataset,
    model: FaceModel,
    adam: Adam,
    /// The checkpoint's config on resume, but for what [`TrainOptions::resume`] says still applies.
    cfg: Config,
    buffers: BatchBuffers,
    /// The contact pairs, where `contact_weight` > 0 and the training data has any.
    contact: Option<ContactLoss>,
    /// The blendweights the dataset's samples train on ([`training_blendweights`]).
    weights: Vec<f32>,
    /// Poses drawn from the database's rig (`rig_poses`), where the dataset has one.
    poses: Option<RigPoses>,
    /// What the run trains on, from the poses and weights it actually reads.
    protocol: Protocol,
    /// The training split's dynamic frames on stored (not true) weights: what `reestimate_turns`
    /// re-estimates.
    estimated: Vec<usize>,
    /// What an epoch trains on: the training split's samples, then the rig poses' numbers.
    train_samples: Vec<usize>,
    validation: Vec<u32>,
    history: Vec<EpochStats>,
    checkpoint_dir: Option<PathBuf>,
    started: Instant,
    /// Training time before this run's start (from the checkpoint), for the report.
    seconds_before: f64,
    epochs_done: usize,
    /// Steps into the current epoch: the KL warm-up reads the position within the epoch.
    batch_in_epoch: usize,
}

/// The training subjects; an error unless there are some and each has a neutral.
fn training_subjects(dataset: &Dataset) -> Result<Vec<u32>> {
    let train_subjects = dataset.meta().splits.train.clone();
    if train_subjects.is_empty() {
        return Err(Error::format(dataset.path(), Some("metadata 'splits.train'".into()), "no training subjects"));
    }
    for &s in &train_subjects {
        if dataset.neutral_of(s).is_none() {
            return Err(Error::format(
                dataset.path(),
                None,
                format!("training subject {s} ('{}') has no neutral (a static sample with all-zero blendweights); the identity encoder needs it", dataset.meta().subjects[s as usize]),
            ));
        }
    }
    Ok(train_subjects)
}

/// A new model for `dataset` (its template, the training samples' normalisation), with the
/// linear start where the config asks for it; and the line the log says about that start.
fn fresh_model(dataset: &Dataset, requested: &Config, train_samples: &[usize], device: tch::Device) -> Result<(FaceModel, Option<String>)> {
    let norm = normalisation(dataset, train_samples);
    let mut template = Template::from_dataset(dataset);
    if !requested.architecture.albedo {
        template.mean_albedo = None;
    }
    let unit: Unit = dataset.meta().unit;
    let mut m = FaceModel::new(requested, dataset.meta().expressions.clone(), unit, template, norm, device)?;
    let mut linear_started = false;
    let mut start_note = None;
    if requested.training.linear_start && requested.architecture.linear_shortcuts {
        let start = super::linear_start::apply(&mut m, dataset, train_samples)?;
        linear_started = start.is_some();
        start_note = Some(match start {
            Some(s) => format!(
                "linear start: {} identity components ({:.1} % of the training neutrals' geometry variance), {} blendshapes{}",
                s.identity_components,
                100.0 * s.identity_variance_kept,
                s.expressions,
                if requested.training.fixed_linear_identity { "; the geometry's linear identity part stays fixed" } else { "" }
            ),
            None => "linear start skipped: fewer than two training neutrals, or the last decoder width cannot hold n_id + expression units".to_string(),
        });
    }
    // The stored config says what training did: without the start there is nothing to fix.
    m.meta.training.fixed_linear_identity &= linear_started;
    Ok((m, start_note))
}

/// The protocol of a run that trains on rig poses (`rig_poses`) and on the true weights of
/// `true_frames` of the dataset's dynamic frames (the rest on their stored weights).
fn run_protocol(dataset: &Dataset, rig_poses: bool, true_frames: usize) -> Protocol {
    let dynamic = (0..dataset.sample_count()).filter(|&i| !dataset.is_static(i)).count();
    Protocol::of(rig_poses, true_frames == dynamic, true_frames == 0)
}

/// The rig poses `cfg.training.rig_poses` asks for, drawn for the epoch training resumes at;
/// None when it asks for none or the dataset has no rig (the log says why).
fn rig_poses(dataset: &Dataset, train_subjects: &[u32], cfg: &Config, epochs_before: usize, albedo: bool, progress: &dyn Progress) -> Result<Option<RigPoses>> {
    let asked = cfg.training.rig_poses;
    if asked == 0 {
        return Ok(None);
    }
    match RigPoses::new(dataset, train_subjects, asked, cfg.training.seed, albedo) {
        Ok(mut p) => {
            p.draw(epochs_before);
            progress.message(&format!("rig poses: {} an epoch, {asked} per training subject, drawn afresh each epoch from the database's rig and evaluated as training reaches them", p.len()));
            Ok(Some(p))
        }
        Err(why) => {
            progress.message(&format!("rig poses skipped: {why}; training on the dataset's samples alone"));
            Ok(None)
        }
    }
}

impl<'a> Trainer<'a> {
    /// Checks the splits (every training subject needs a neutral; the config was validated where
    /// it entered, see [`TrainOptions::config`]), then builds a
    /// fresh model (with the linear start where the config asks for it) or, with
    /// `options.resume`, the checkpoint's model, history and Adam state; starts `progress`'s
    /// "train" stage with the batches still to do.
    pub fn start(dataset: &'a Dataset, options: &TrainOptions, progress: &dyn Progress) -> Result<Self> {
        let started = Instant::now();
        let requested: &Config = &options.config;
        let device = requested.training.device.resolve()?;
        let train_subjects = training_subjects(dataset)?;
        let train_samples = dataset.samples_in(Split::Train);
        let validation = validation_subjects(dataset);

        let resumed = options.resume.as_deref().map(Checkpoint::open).transpose()?;
        let mut start_note = None;
        let (mut model, history, epochs_before, seconds_before, adam_step) = match &resumed {
            Some(ck) => {
                let m = ck.model(device)?;
                check_compatible(&m, dataset, ck.file.path())?;
                progress.message(&format!("resuming from {} after epoch {}", ck.file.path().display(), ck.meta.epochs_done));
                (m, ck.meta.history.clone(), ck.meta.epochs_done, ck.meta.seconds, ck.meta.adam_step)
            }
            None => {
                let (m, note) = fresh_model(dataset, requested, &train_samples, device)?;
                start_note = note;
                (m, Vec::new(), 0, 0.0, 0)
            }
        };
        // The checkpoint's architecture, seed and loss settings win; these may change on resume.
        let (run, asked) = (&mut model.meta.training, &requested.training);
        (run.epochs, run.device, run.validate_every, run.checkpoint_every) = (asked.epochs, asked.device, asked.validate_every, asked.checkpoint_every);
        let cfg = model.meta.config();

        let fixed = if cfg.training.fixed_linear_identity { super::linear_start::fixed_identity(&model) } else { None };
        let mut adam = Adam::with_masks(&model.vs, cfg.training.learning_rate, fixed.as_deref().unwrap_or_default());
        if let Some(ck) = &resumed {
            adam.load_state(&ck.file, adam_step)?;
        }
        let v3 = dataset.vertex_count() * 3;
        let albedo = model.has_albedo();
        let buffers = BatchBuffers::new(cfg.training.batch_size, v3, dataset.expression_count(), albedo, device);
        let (weights, true_frames) = training_blendweights(dataset, cfg.training.true_weights);
        if true_frames > 0 {
            progress.message(&format!("{true_frames} dynamic frames train on their true blendweights"));
        }
        let poses = rig_poses(dataset, &train_subjects, &cfg, epochs_before, albedo, progress)?;
        let protocol = run_protocol(dataset, poses.is_some(), true_frames);
        let estimated: Vec<usize> = train_samples.iter().copied().filter(|&i| !dataset.is_static(i) && !(cfg.training.true_weights && dataset.true_blendweights(i).is_some())).collect();
        model.meta.provenance.protocol = Some(protocol);
        progress.message(&format!("protocol: {protocol}"));
        // The head's parts (the renderers' materials) come from the dataset, checked before training.
        model.meta.take_parts_from(dataset)?;
        let contact = if cfg.training.contact_weight > 0.0 {
            let pairs = dataset_contact_pairs(dataset, &train_samples);
            progress.message(&format!("contact loss: {} vertex pairs touch in the training shapes", pairs.len()));
            ContactLoss::new(&pairs, device)
        } else {
            None
        };
        // The contact pairs, the start and the normalisation read the dataset's samples only.
        let train_samples: Vec<usize> = train_samples.into_iter().chain(poses.iter().flat_map(RigPoses::samples)).collect();
        let batches_per_epoch = train_samples.len().div_ceil(cfg.training.batch_size);
        let remaining = cfg.training.epochs.saturating_sub(epochs_before);
        progress.start("train", (remaining * batches_per_epoch) as u64);
        if let Some(note) = &start_note {
            progress.message(note);
        }
        let mut trainer = Trainer {
            dataset,
            model,
            adam,
            cfg,
            buffers,
            contact,
            weights,
            poses,
            protocol,
            estimated,
            train_samples,
            validation,
            history,
            checkpoint_dir: options.checkpoint_dir.clone(),
            started,
            seconds_before,
            epochs_done: epochs_before,
            batch_in_epoch: 0,
        };
        if trainer.cfg.training.reestimate_from == ReestimateFrom::Statics {
            progress.message(&match trainer.turn_epochs().first() {
                Some(first) => format!(
                    "statics first: epochs 1–{first} train on the samples of known weights alone (not the {} dynamic frames on stored fits), whose weights are then fitted through that network",
                    trainer.estimated.len()
                ),
                None => "statics first: no training frame is on stored fits (or reestimate_turns leaves no turn); every epoch trains on every sample".to_string(),
            });
        }
        // A run resumed past a turn trains on weights re-estimated by the checkpoint's model.
        if let Some(turn) = trainer.turn_epochs().iter().rposition(|&t| t <= epochs_before) {
            trainer.reestimate_weights(turn + 1, progress)?;
        }
        Ok(trainer)
    }

    /// The epochs before which the weights are re-estimated (`reestimate_turns`: the epochs cut
    /// into turns + 1 equal parts), none where no frame trains on stored weights.
    fn turn_epochs(&self) -> Vec<usize> {
        let (turns, epochs) = (self.cfg.training.reestimate_turns, self.cfg.training.epochs);
        if self.estimated.is_empty() {
            return Vec::new();
        }
        let mut at: Vec<usize> = (1..=turns).map(|t| t * epochs / (turns + 1)).filter(|&e| e > 0 && e < epochs).collect();
        at.dedup();
        at
    }

    /// Whether `epoch` lies in the first part of a `reestimate_from = "statics"` run, which trains
    /// on the samples of known weights alone (none of the frames on stored fits).
    fn trains_known_weights_only(&self, epoch: usize) -> bool {
        self.cfg.training.reestimate_from == ReestimateFrom::Statics && self.turn_epochs().first().is_some_and(|&first| epoch < first)
    }

    /// An epoch of the statics-first part: the training samples but the frames on stored fits,
    /// shuffled by (seed, epoch) and cycled to a full epoch's length, so the run keeps its steps,
    /// its schedule and its progress count.
    fn known_weights_order(&self, epoch: usize) -> Vec<usize> {
        let fitted: std::collections::HashSet<usize> = self.estimated.iter().copied().collect();
        let known: Vec<usize> = self.train_samples.iter().copied().filter(|i| !fitted.contains(i)).collect();
        let mut order = Vec::with_capacity(self.train_samples.len());
        for round in 0u64.. {
            if order.len() >= self.train_samples.len() || known.is_empty() {
                break;
            }
            order.extend(epoch_order(&known, self.cfg.training.seed.wrapping_add(round), epoch));
        }
        order.truncate(self.train_samples.len());
        order
    }

    /// Turn `turn`: the weights of the frames on stored weights re-estimated through the model as
    /// trained so far, from their current ones (`train::reestimate`).
    fn reestimate_weights(&mut self, turn: usize, progress: &dyn Progress) -> Result<()> {
        let (before, after) = super::reestimate::reestimate(&self.model, self.dataset, &self.estimated, &mut self.weights, progress)?;
        let (mm, unit) = (self.dataset.meta().unit.to_mm().unwrap_or(1.0) as f64, self.dataset.meta().unit.report_name());
        let through = if turn == 1 && self.cfg.training.reestimate_from == ReestimateFrom::Statics { "the network trained on the statics" } else { "the network" };
        progress.message(&format!(
            "turn {turn}/{}: the weights of {} dynamic training frames re-estimated through {through} (mean vertex error at them {:.4} → {:.4} {unit})",
            self.turn_epochs().len(),
            self.estimated.len(),
            before * mm,
            after * mm
        ));
        Ok(())
    }

    fn batches_per_epoch(&self) -> usize {
        self.train_samples.len().div_ceil(self.cfg.training.batch_size)
    }

    /// Without the identity shortcut the trunk's copy of z_id is its only one: no noise.
    fn trunk_noise(&self) -> bool {
        self.cfg.training.trunk_identity_noise > 0.0 && self.cfg.architecture.linear_shortcuts
    }

    /// Epochs still to run before `config.epochs` (none when a checkpoint is already past them).
    pub fn epochs_left(&self) -> usize {
        self.cfg.training.epochs.saturating_sub(self.epochs_done)
    }

    /// The model as trained so far.
    pub fn model(&self) -> &FaceModel {
        &self.model
    }

    /// The stats of every epoch done, resumed ones included.
    pub fn history(&self) -> &[EpochStats] {
        &self.history
    }

    /// One Adam step on `batch` (1 to `batch_size` sample indices, each of a subject with a
    /// neutral, which the identity encoder reads); the loss terms of the forward pass before the
    /// step, as [`Loss::values`].
    pub fn step(&mut self, batch: &[usize]) -> Result<[f64; 5]> {
        self.step_ahead(batch, &[])
    }

    /// [`Self::step`], where `ahead` are the samples the next steps train on (the epoch's order
    /// from `batch` on): rig poses are evaluated for them together ([`RigPoses::hold`]).
    fn step_ahead(&mut self, batch: &[usize], ahead: &[usize]) -> Result<[f64; 5]> {
        let (d, cfg) = (self.dataset, &self.cfg);
        if batch.is_empty() || batch.len() > cfg.training.batch_size {
            return Err(Error::invalid("batch", batch.len(), format!("a step takes 1 to batch_size = {} samples", cfg.training.batch_size)));
        }
        let mut neutral = Vec::with_capacity(batch.len());
        for &i in batch {
            let subject = if i < d.sample_count() { Some(d.subject(i)) } else { self.poses.as_ref().and_then(|p| p.subject_of(i)) };
            let n = subject.and_then(|s| d.neutral_of(s));
            neutral.push(n.ok_or_else(|| Error::invalid("batch", i, "is not a sample of a subject with a neutral"))?);
        }
        if let Some(poses) = &mut self.poses {
            poses.hold(batch, ahead)?;
        }
        let [geo, alb, ngeo, nalb, bw] = self.buffers.fill(d, self.poses.as_ref(), &self.weights, batch, &neutral);
        let (geo, ngeo, bw) = (geo.unwrap(), ngeo.unwrap(), bw.unwrap());
        let step = self.adam.step;
        let (trunk_noise, batches_per_epoch) = (self.trunk_noise(), self.batches_per_epoch());
        // The schedule spans the whole run, resumed epochs included.
        let total_steps = (cfg.training.epochs * batches_per_epoch) as u64;
        let noise = step_noise(cfg.training.seed, step, batch.len(), cfg.architecture.n_id + cfg.architecture.n_exp + if trunk_noise { cfg.architecture.n_id } else { 0 }, self.model.device());
        let (eps_id, eps_exp) = (noise.narrow(1, 0, cfg.architecture.n_id as i64), noise.narrow(1, cfg.architecture.n_id as i64, cfg.architecture.n_exp as i64));
        let trunk_eps = trunk_noise.then(|| noise.narrow(1, (cfg.architecture.n_id + cfg.architecture.n_exp) as i64, cfg.architecture.n_id as i64) * cfg.training.trunk_identity_noise);
        let out = self.model.net.forward_train(&self.model.identity_input(&ngeo, nalb.as_ref()), &bw, &eps_id, &eps_exp, trunk_eps.as_ref());
        let ramp = cfg.training.kl_ramp(self.epochs_done as f64 + self.batch_in_epoch as f64 / batches_per_epoch as f64);
        let terms = loss(cfg, &out, &geo, alb.as_ref(), self.contact.as_ref(), self.model.meta.normalisation, ramp);
        self.adam.zero_grad();
        terms.total.backward();
        self.adam.learning_rate = cfg.training.learning_rate_at(step, total_steps);
        self.adam.step();
        self.batch_in_epoch += 1;
        Ok(terms.values())
    }

    /// The next epoch: its training samples in (seed, epoch) order, a step per batch, the
    /// held-out error every `validate_every` epochs and after the last, a checkpoint every
    /// `checkpoint_every` and after the last; its stats, also logged to `progress` and kept.
    pub fn epoch(&mut self, progress: &dyn Progress) -> Result<EpochStats> {
        let epoch = self.epochs_done;
        if epoch >= self.cfg.training.epochs {
            return Err(Error::invalid("epochs", self.cfg.training.epochs, format!("all epochs are done ({epoch} trained)")));
        }
        if let Some(turn) = self.turn_epochs().iter().position(|&t| t == epoch) {
            self.reestimate_weights(turn + 1, progress)?;
        }
        if let Some(poses) = &mut self.poses {
            poses.draw(epoch);
        }
        let order = if self.trains_known_weights_only(epoch) {
            self.known_weights_order(epoch)
        } else {
            epoch_order(&self.train_samples, self.cfg.training.seed, epoch)
        };
        let mut sums = [0.0f64; 5];
        self.batch_in_epoch = 0;
        let batch_size = self.cfg.training.batch_size;
        for (b, batch) in order.chunks(batch_size).enumerate() {
            check(progress)?;
            let terms = self.step_ahead(batch, &order[b * batch_size..])?;
            let n = batch.len() as f64;
            for (s, t) in sums.iter_mut().zip(terms) {
                *s += t * n;
            }
            progress.advance(1);
        }
        self.batch_in_epoch = 0;
        let n = self.train_samples.len() as f64;
        if !sums[0].is_finite() {
            return Err(Error::invalid("loss", sums[0] / n, format!("training diverged in epoch {}; lower learning_rate", epoch + 1)));
        }
        let last = epoch + 1 == self.cfg.training.epochs;
        let validation_error = if !self.validation.is_empty() && ((epoch + 1) % self.cfg.training.validate_every == 0 || last) {
            held_out_error_with(&self.model, self.dataset, &self.validation, &self.weights)?.map(|e| e.mean * self.dataset.meta().unit.to_mm().unwrap_or(1.0) as f64)
        } else {
            None
        };
        let stats = EpochStats {
            epoch: epoch + 1,
            loss: sums[0] / n,
            geometry_l1: sums[1] / n,
            albedo_l1: sums[2] / n,
            kl_id: sums[3] / n,
            kl_exp: sums[4] / n,
            validation_error,
        };
        progress.message(&epoch_line(&stats, self.cfg.training.epochs, self.dataset.meta().unit));
        self.history.push(stats.clone());
        self.epochs_done = epoch + 1;
        if let Some(dir) = &self.checkpoint_dir {
            if (epoch + 1) % self.cfg.training.checkpoint_every == 0 || last {
                let seconds = self.seconds_before + self.started.elapsed().as_secs_f64();
                checkpoint::save(&checkpoint::path_for(dir, epoch + 1), &self.model, &self.adam, epoch + 1, seconds, &self.history)?;
            }
        }
        Ok(stats)
    }

    /// The model, with the dataset's landmarks, its training subjects' identity codes (what
    /// [`FaceModel::sample_identity`] blends) and the run's provenance, and the report.
    pub fn finish(self) -> Result<(FaceModel, TrainReport)> {
        let Trainer { dataset, mut model, adam, cfg, validation, history, started, seconds_before, protocol, .. } = self;
        let device = model.device();
        let seconds = seconds_before + started.elapsed().as_secs_f64();
        let validation_error = history.iter().rev().find_map(|h| h.validation_error);
        let report = TrainReport {
            final_loss: history.last().map_or(f64::NAN, |h| h.loss),
            validation_error,
            unit: dataset.meta().unit.report_name().into(),
            validation_subjects: validation.clone(),
            seconds,
            steps: adam.step,
            device: crate::device::device_name(device),
            history,
            protocol,
        };
        model.meta.take_landmarks_from(dataset);
        model.meta.identity_prior = identity_prior(&model, dataset, &dataset.meta().splits.train)?;
        let p = &mut model.meta.provenance;
        p.dataset = Some(dataset.path().display().to_string());
        p.dataset_seed = dataset.meta().seed;
        p.dataset_samples = dataset.sample_count();
        p.train_subjects = dataset.meta().splits.train.clone();
        p.validation_subjects = validation;
        p.seed = cfg.training.seed;
        p.epochs = cfg.training.epochs;
        p.steps = adam.step;
        p.final_loss = Some(report.final_loss);
        p.validation_error = report.validation_error;
        p.validation_unit = Some(report.unit.clone());
        p.seconds = seconds;
        p.device = Some(report.device.clone());
        Ok((model, report))
    }
}

/// μ_id of each of `subjects`' neutrals (those with one); `None` when none has a neutral.
pub fn identity_prior(model: &FaceModel, dataset: &Dataset, subjects: &[u32]) -> Result<Option<IdentityPrior>> {
    let codes = subjects
        .iter()
        .filter_map(|&s| dataset.neutral_of(s))
        .map(|n| sample_identity_code(model, dataset, n))
        .collect::<Result<Vec<_>>>()?;
    Ok((!codes.is_empty()).then_some(IdentityPrior { codes }))
}

/// μ_id of dataset sample `neutral`: its positions and, where the dataset has it, its albedo.
fn sample_identity_code(model: &FaceModel, dataset: &Dataset, neutral: usize) -> Result<Vec<f32>> {
    model.encode_identity(&flat(&dataset.positions(neutral)), dataset.albedo(neutral).as_deref().map(flat).as_deref())
}

fn epoch_line(s: &EpochStats, epochs: usize, unit: Unit) -> String {
    let mut line = format!("epoch {}/{} loss {:.5} (L1 geometry {:.5}", s.epoch, epochs, s.loss, s.geometry_l1);
    if s.albedo_l1 > 0.0 {
        line += &format!(", albedo {:.5}", s.albedo_l1);
    }
    line += &format!(", KL id {:.3}, exp {:.3})", s.kl_id, s.kl_exp);
    if let Some(v) = s.validation_error {
        line += &format!(" validation {v:.4} {}", unit.report_name());
    }
    line
}

fn check_compatible(model: &FaceModel, dataset: &Dataset, checkpoint: &Path) -> Result<()> {
    // A geometry-only model (`Config::albedo` false) trains from a dataset with albedo too.
    if model.vertex_count() != dataset.vertex_count() || model.expressions() != dataset.meta().expressions.as_slice() || (model.has_albedo() && !dataset.has_albedo()) {
        return Err(Error::format(
            checkpoint,
            None,
            format!(
                "was trained on {} vertices, expressions {:?}, albedo {}; the dataset {} has {} vertices, {:?}, albedo {}",
                model.vertex_count(),
                model.expressions(),
                model.has_albedo(),
                dataset.path().display(),
                dataset.vertex_count(),
                dataset.meta().expressions,
                dataset.has_albedo()
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::face_model::tests::small_config;

    fn dataset(dir: &Path, albedo: bool) -> Dataset {
        let path = dir.join("tiny.sdfmdata");
        crate::dataset::testing::write(&path, 8, 6, albedo);
        Dataset::open(&path).unwrap()
    }

    /// A small built-in database (with its rig) in `dir`.
    fn synth_dataset(dir: &Path, cfg: crate::synth::SynthConfig) -> Dataset {
        let path = dir.join("synth.sdfmdata");
        crate::synth::generate(&cfg, &path, &crate::progress::Silent).unwrap();
        Dataset::open(&path).unwrap()
    }

    /// Validated once, where the config enters: flags or a file (`Config::load_validated`, what
    /// `sdfm train` and `sdfm.model.train` use) and a config built in code (`TrainOptions::new`)
    /// refuse a bad value with the same message; training takes the result without checking again
    /// (tests/test_model.py checks the CLI's and Python's text).
    #[test]
    fn a_bad_value_is_refused_where_the_config_enters_with_one_message() {
        use crate::settings::Settings;
        let message = "invalid batch_size = 0: must be at least 1";
        let mut bad = small_config();
        bad.training.batch_size = 0;
        assert_eq!(TrainOptions::new(bad).unwrap_err().to_string(), message);
        assert_eq!(Config::load_validated(None, &serde_json::json!({"batch_size": 0})).unwrap_err().to_string(), message);
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("bad.toml");
        std::fs::write(&file, "batch_size = 0\n").unwrap();
        assert_eq!(Config::load_validated(Some(&file), &serde_json::json!({})).unwrap_err().to_string(), message);
        let good = options(1);
        assert_eq!(good.config.changed(|c| c.training.batch_size = 0).unwrap_err().to_string(), message);
    }

    fn options(epochs: usize) -> TrainOptions {
        TrainOptions::new({ let mut c = small_config(); c.training.epochs = epochs; c.training.validate_every = 2; c.training.checkpoint_every = 3; c.training.kl_warmup_epochs = 4; c }).unwrap()
    }

    #[test]
    fn short_run_cuts_the_loss_and_reports_validation_in_mm() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path(), true);
        let mut o = options(60);
        // From a Glorot start: the linear start begins near the baseline already (its own tests).
        o.config = o.config.changed(|c| (c.training.learning_rate, c.training.linear_start) = (2e-3, false)).unwrap();
        let (model, report) = train(&d, &o, &crate::progress::Silent).unwrap();
        let first = report.history[0].geometry_l1;
        let last = report.history.last().unwrap().geometry_l1;
        eprintln!("geometry L1 {first:.4} → {last:.4}; validation {:?} {}", report.validation_error, report.unit);
        assert!(last < first / 4.0, "geometry L1 only went from {first} to {last}");
        assert_eq!(report.unit, "mm");
        assert_eq!(report.validation_subjects, vec![6]);
        assert!(report.validation_error.unwrap() > 0.0);
        assert_eq!(model.meta.provenance.epochs, 60);
        assert_eq!(report.steps, 60 * d.samples_in(Split::Train).len().div_ceil(8) as u64);
    }

    /// A dataset whose source records head parts gives its model those parts (the renderers'
    /// materials); parts that do not fit its mesh stop the run before it trains, naming them.
    #[test]
    fn the_model_takes_the_datasets_head_parts() {
        use crate::dataset::testing::{write_spec_with_source, Spec};
        let dir = tempfile::tempdir().unwrap();
        let spec = || Spec { subjects: 5, expressions: 3, side: 12, albedo: false, validation: 1, dynamic_subjects: 0, frames: 0 };
        let parts = serde_json::json!([
            {"name": "face", "vertices": [0, 120], "polygons": [0, 200], "triangles": [0, 200]},
            {"name": "teeth", "vertices": [120, 144], "polygons": [200, 242], "triangles": [200, 242]},
        ]);
        let path = dir.path().join("parts.sdfmdata");
        write_spec_with_source(&path, spec(), serde_json::json!({"head": {"parts": parts}}));
        let (model, _) = train(&Dataset::open(&path).unwrap(), &options(1), &crate::progress::Silent).unwrap();
        let names: Vec<(&str, [usize; 2])> = model.meta.parts.iter().map(|p| (p.name.as_str(), p.triangles)).collect();
        assert_eq!(names, [("face", [0, 200]), ("teeth", [200, 242])]);

        let bad = dir.path().join("bad.sdfmdata");
        write_spec_with_source(&bad, spec(), serde_json::json!({"head": {"parts": [{"name": "teeth", "vertices": [0, 999], "polygons": [0, 1], "triangles": [0, 1]}]}}));
        let e = train(&Dataset::open(&bad).unwrap(), &options(1), &crate::progress::Silent).unwrap_err().to_string();
        assert!(e.contains("bad.sdfmdata") && e.contains("source.head.parts") && e.contains("teeth") && e.contains("999"), "{e}");
    }

    #[test]
    fn loss_is_the_weighted_sum_of_l1_and_ramped_kl() {
        use crate::model::gaussian::DiagonalGaussian;
        let t = |v: &[f32], cols: i64| Tensor::from_slice(v).view([-1, cols]);
        // Two samples, two outputs; posteriors with known KL: μ = 1, log σ² = 0 → ½ per dimension.
        let out = TrainOutput {
            geometry: t(&[1.0, 2.0, 3.0, 4.0], 2),
            albedo: Some(t(&[0.0, 0.0, 0.0, 0.0], 2)),
            q_id: DiagonalGaussian { mu: Tensor::ones([2, 3], (Kind::Float, Device::Cpu)), logvar: Tensor::zeros([2, 3], (Kind::Float, Device::Cpu)) },
            q_exp: DiagonalGaussian { mu: Tensor::zeros([2, 4], (Kind::Float, Device::Cpu)), logvar: Tensor::zeros([2, 4], (Kind::Float, Device::Cpu)) },
        };
        // Targets in raw units: geometry × 2 and albedo × 4 are the normalised predictions ± 1.
        let norm = Normalisation { geometry_scale: 2.0, albedo_scale: 4.0 };
        let geometry = t(&[4.0, 2.0, 6.0, 10.0], 2); // normalised 2, 1, 3, 5: |Δ| = 1, 1, 0, 1
        let albedo = t(&[4.0, -4.0, 4.0, -4.0], 2); // normalised ±1: |Δ| = 1
        let cfg = Config { architecture: Default::default(), training: crate::model::Training { geometry_weight: 1.0, albedo_weight: 0.5, kl_id_weight: 0.1, kl_exp_weight: 1.0, ..Default::default() } };
        let l = loss(&cfg, &out, &geometry, Some(&albedo), None, norm, 0.5);
        let [total, g, a, kid, kexp] = l.values();
        assert!((g - 0.75).abs() < 1e-6 && (a - 1.0).abs() < 1e-6, "{g} {a}");
        assert!((kid - 1.5).abs() < 1e-6 && kexp.abs() < 1e-6, "{kid} {kexp}");
        assert!((total - (0.75 + 0.5 * 1.0 + 0.5 * 0.1 * 1.5)).abs() < 1e-6, "{total}");
        // Without albedo targets, only geometry and KL.
        let l = loss(&cfg, &out, &geometry, None, None, norm, 1.0);
        assert!(l.albedo_l1.is_none() && (l.values()[0] - (0.75 + 0.15)).abs() < 1e-6);
    }

    #[test]
    fn dynamic_frames_train_on_their_true_weights_where_the_dataset_has_them() {
        let dir = tempfile::tempdir().unwrap();
        let d = synth_dataset(dir.path(), crate::synth::SynthConfig { subjects: 4, vertices: 500, texture_size: 0, dynamic_subjects: 1, frames_per_subject: 6, ..Default::default() });
        let e = d.expression_count();
        let (fitted, none) = training_blendweights(&d, false);
        assert_eq!((fitted.as_slice(), none), (d.all_blendweights(), 0));
        let (truth, replaced) = training_blendweights(&d, true);
        let dynamic: Vec<usize> = (0..d.sample_count()).filter(|&i| !d.is_static(i)).collect();
        assert_eq!(replaced, dynamic.len());
        let first = dynamic[2];
        assert_eq!(&truth[first * e..(first + 1) * e], d.true_blendweights(first).unwrap());
        assert_ne!(&truth[first * e..(first + 1) * e], d.blendweights(first));
        // Statics keep their own weights.
        let s = d.neutral_of(0).unwrap() + 1;
        assert_eq!(&truth[s * e..(s + 1) * e], d.blendweights(s));
    }

    #[test]
    fn contact_pairs_of_the_built_in_database_are_its_closed_lips_and_the_loss_adds_their_term() {
        let dir = tempfile::tempdir().unwrap();
        let d = synth_dataset(dir.path(), crate::synth::SynthConfig { subjects: 4, vertices: 800, texture_size: 0, dynamic_subjects: 0, ..Default::default() });
        let pairs = super::super::contact::dataset_contact_pairs(&d, &d.samples_in(Split::Train));
        assert!(pairs.len() >= 4, "{pairs:?}");
        // The lips meet on the mouth line: every pair is near it, below the nose.
        let r = d.reference();
        let ys: Vec<f32> = pairs.first.iter().map(|&i| r[i as usize][1]).collect();
        let (lo, hi) = ys.iter().fold((f32::MAX, f32::MIN), |(a, b), &y| (a.min(y), b.max(y)));
        eprintln!("{} pairs, y in [{lo:.1}, {hi:.1}] mm", pairs.len());
        let o = TrainOptions::new({ let mut c = small_config(); c.training.epochs = 2; c.training.contact_weight = 1.0; c.training.validate_every = 2; c.architecture.albedo = false; c }).unwrap();
        let messages = Log::default();
        let mut trainer = Trainer::start(&d, &o, &messages).unwrap();
        assert!(messages.0.lock().unwrap().iter().any(|m| m.starts_with(&format!("contact loss: {} vertex pairs", pairs.len()))));
        let batch: Vec<usize> = d.samples_in(Split::Train).into_iter().take(4).collect();
        let [total, g, ..] = trainer.step(&batch).unwrap();
        assert!(total.is_finite() && total >= g, "{total} {g}");
    }

    #[test]
    fn rig_poses_train_beside_the_samples_as_the_rigs_shapes_redrawn_each_epoch_and_are_skipped_without_a_rig() {
        let dir = tempfile::tempdir().unwrap();
        let d = synth_dataset(dir.path(), crate::synth::SynthConfig { subjects: 4, vertices: 500, texture_size: 0, dynamic_subjects: 1, frames_per_subject: 6, ..Default::default() });
        assert!(d.has_albedo());
        let mut o = options(2);
        o.config = o.config.changed(|c| c.training.rig_poses = 5).unwrap();
        let log = Log::default();
        let mut t = Trainer::start(&d, &o, &log).unwrap();
        let subjects = d.meta().splits.train.len();
        let i = t.poses.as_ref().expect("the built-in database has a rig").samples().start + 7;
        t.poses.as_mut().unwrap().hold(&[i], &[]).unwrap();
        let poses = t.poses.as_ref().unwrap();
        assert_eq!((poses.len(), t.train_samples.len()), (5 * subjects, d.samples_in(Split::Train).len() + 5 * subjects));
        assert!(log.0.lock().unwrap().iter().any(|m| m.starts_with(&format!("rig poses: {} an epoch, 5 per training subject", 5 * subjects))));
        // A pose's targets are its subject's rig at its weights, against the dataset's reference and mean albedo.
        let db = crate::synth::SynthDatabase::from_dataset(&d).unwrap();
        let pose = poses.get(i).unwrap();
        assert_eq!(pose.subject, d.meta().splits.train[1]);
        let (p, a) = db.shapes_of(pose.subject as usize, pose.blendweights, true).unwrap();
        let reference: &[f32] = bytemuck::cast_slice(d.reference());
        let mean: &[f32] = bytemuck::cast_slice(d.mean_albedo().unwrap());
        let off = |x: &[f32], base: &[f32], got: &[f32]| x.iter().zip(base).zip(got).map(|((x, b), g)| (x - b - g).abs()).fold(0.0f32, f32::max);
        assert!(off(&p, reference, pose.displacement) < 1e-5 && off(&a.unwrap(), mean, pose.albedo_delta.unwrap()) < 1e-6);
        let drawn_first = pose.blendweights.to_vec();
        assert!(poses.get(poses.samples().end).is_none());
        // A step on poses and samples together; the next epoch draws other poses, from (seed, epoch) alone.
        let [total, ..] = t.step(&[0, i, i + 1]).unwrap();
        assert!(total.is_finite());
        let weights_of = |poses: &mut RigPoses, i: usize| {
            poses.hold(&[i], &[]).unwrap();
            poses.get(i).unwrap().blendweights.to_vec()
        };
        t.epoch(&log).unwrap();
        assert_eq!(weights_of(t.poses.as_mut().unwrap(), i), drawn_first, "epoch 1 trains on the poses drawn at the start");
        t.epoch(&log).unwrap();
        let redrawn = weights_of(t.poses.as_mut().unwrap(), i);
        assert_ne!(redrawn, drawn_first);
        let mut again = RigPoses::new(&d, &d.meta().splits.train, 5, o.config.training.seed, true).unwrap();
        again.draw(1);
        assert_eq!(weights_of(&mut again, i), redrawn);
        // A dataset without a rig trains on its own samples, and says so.
        let plain = dataset(dir.path(), true);
        let log = Log::default();
        let t = Trainer::start(&plain, &o, &log).unwrap();
        assert!(t.poses.is_none() && t.train_samples == plain.samples_in(Split::Train));
        assert!(log.0.lock().unwrap().iter().any(|m| m.starts_with("rig poses skipped: no ground-truth rig")), "{:?}", log.0.lock().unwrap());
    }

    #[test]
    fn the_protocol_names_what_training_read_and_the_model_file_keeps_it() {
        let dir = tempfile::tempdir().unwrap();
        let d = synth_dataset(dir.path(), crate::synth::SynthConfig { subjects: 4, vertices: 500, texture_size: 0, dynamic_subjects: 1, frames_per_subject: 6, ..Default::default() });
        let run = |d: &Dataset, rig_poses: usize, true_weights: bool| {
            let mut o = options(1);
            o.config = o.config.changed(|c| (c.training.rig_poses, c.training.true_weights) = (rig_poses, true_weights)).unwrap();
            let log = Log::default();
            let (m, report) = train(d, &o, &log).unwrap();
            assert!(log.0.lock().unwrap().iter().any(|l| *l == format!("protocol: {}", report.protocol)), "{:?}", log.0.lock().unwrap());
            assert_eq!(m.meta.provenance.protocol, Some(report.protocol));
            (m, report.protocol)
        };
        assert_eq!(run(&d, 3, true).1, Protocol::Rig);
        assert_eq!(run(&d, 0, true).1, Protocol::Mixed);
        assert_eq!(run(&d, 3, false).1, Protocol::Mixed);
        let (studio, protocol) = run(&d, 0, false);
        assert_eq!(protocol, Protocol::Studio);
        let path = dir.path().join("studio.sdfm");
        studio.save(&path).unwrap();
        assert_eq!(FaceModel::read_meta(&path).unwrap().protocol(), Protocol::Studio);
        // A dataset without a rig or true weights is a studio's whatever the settings ask for.
        let plain = dataset(dir.path(), false);
        assert_eq!(run(&plain, 3, true).1, Protocol::Studio);
    }

    #[test]
    fn a_trained_model_keeps_its_training_subjects_identity_codes_and_samples_within_them() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path(), true);
        let (m, _) = train(&d, &options(1), &crate::progress::Silent).unwrap();
        let train_subjects = &d.meta().splits.train;
        let prior = m.meta.identity_prior.as_ref().expect("a trained model records its prior");
        assert_eq!(prior.codes.len(), train_subjects.len());
        for (&s, code) in train_subjects.iter().zip(&prior.codes) {
            let n = d.neutral_of(s).unwrap();
            assert_eq!(code, &sample_identity_code(&m, &d, n).unwrap(), "subject {s}");
        }
        // Within the codes' box on every dimension (a convex blend of them).
        let z = m.sample_identity(11);
        for (j, &x) in z.iter().enumerate() {
            let (lo, hi) = prior.codes.iter().fold((f32::MAX, f32::MIN), |(lo, hi), c| (lo.min(c[j]), hi.max(c[j])));
            assert!(lo - 1e-5 <= x && x <= hi + 1e-5, "z[{j}] = {x} outside [{lo}, {hi}]");
        }
        let path = dir.path().join("m.sdfm");
        m.save(&path).unwrap();
        assert_eq!(FaceModel::load(&path, Device::Cpu).unwrap().sample_identity(11), z);
    }

    #[test]
    fn reestimate_turns_refit_the_stored_weights_of_a_dataset_without_a_rig_through_the_network() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path(), false);
        let mut o = options(3);
        o.config = o.config.changed(|c| c.training.reestimate_turns = 2).unwrap();
        let log = Log::default();
        let mut t = Trainer::start(&d, &o, &log).unwrap();
        let dynamic: Vec<usize> = d.samples_in(Split::Train).into_iter().filter(|&i| !d.is_static(i)).collect();
        assert!(!dynamic.is_empty() && t.estimated == dynamic && t.turn_epochs() == [1, 2], "{:?} {:?}", t.estimated, t.turn_epochs());
        while t.epochs_left() > 0 {
            t.epoch(&log).unwrap();
        }
        let lines = log.0.lock().unwrap().clone();
        for turn in ["turn 1/2: the weights of 3 dynamic training frames", "turn 2/2: the weights of 3 dynamic training frames"] {
            assert!(lines.iter().any(|l| l.starts_with(turn)), "{turn}: {lines:?}");
        }
        let e = d.expression_count();
        let (lo, hi) = super::super::reestimate::BOUNDS;
        for i in 0..d.sample_count() {
            let row = &t.weights[i * e..(i + 1) * e];
            if dynamic.contains(&i) {
                assert!(row != d.blendweights(i) && row.iter().all(|w| (lo..=hi).contains(w)), "frame {i}: {row:?}");
            } else {
                assert_eq!(row, d.blendweights(i), "sample {i} is not re-estimated");
            }
        }
        assert_eq!(t.finish().unwrap().1.protocol, Protocol::Studio);
    }

    #[test]
    fn statics_first_trains_its_first_part_on_known_weights_alone_from_a_dataset_without_a_rig_and_the_model_file_keeps_it() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path(), false);
        let mut o = options(3);
        o.config = o.config.changed(|c| (c.training.reestimate_turns, c.training.reestimate_from) = (1, ReestimateFrom::Statics)).unwrap();
        let log = Log::default();
        let mut t = Trainer::start(&d, &o, &log).unwrap();
        let dynamic: Vec<usize> = d.samples_in(Split::Train).into_iter().filter(|&i| !d.is_static(i)).collect();
        assert!(!dynamic.is_empty() && t.estimated == dynamic && t.turn_epochs() == [1], "{:?} {:?}", t.estimated, t.turn_epochs());
        // The first part: as many samples as a full epoch, none of them a frame on stored fits.
        assert!(t.trains_known_weights_only(0) && !t.trains_known_weights_only(1));
        let first = t.known_weights_order(0);
        assert_eq!(first.len(), t.train_samples.len());
        assert!(first.iter().all(|i| !dynamic.contains(i)), "{first:?}");
        let statics: std::collections::BTreeSet<usize> = t.train_samples.iter().copied().filter(|i| !dynamic.contains(i)).collect();
        assert_eq!(first.iter().copied().collect::<std::collections::BTreeSet<_>>(), statics);
        let stored: Vec<f32> = t.weights.clone();
        t.epoch(&log).unwrap();
        assert_eq!(t.weights, stored, "the first part trains on the stored weights of the statics, the fits untouched");
        while t.epochs_left() > 0 {
            t.epoch(&log).unwrap();
        }
        let lines = log.0.lock().unwrap().clone();
        for line in ["statics first: epochs 1–1 train on the samples of known weights alone", "turn 1/1: the weights of 3 dynamic training frames re-estimated through the network trained on the statics"] {
            assert!(lines.iter().any(|l| l.starts_with(line)), "{line}: {lines:?}");
        }
        let e = d.expression_count();
        let (lo, hi) = super::super::reestimate::BOUNDS;
        for &i in &dynamic {
            let row = &t.weights[i * e..(i + 1) * e];
            assert!(row != d.blendweights(i) && row.iter().all(|w| (lo..=hi).contains(w)), "frame {i}: {row:?}");
        }
        let (m, report) = t.finish().unwrap();
        assert_eq!(report.protocol, Protocol::Studio);
        let path = dir.path().join("statics-first.sdfm");
        m.save(&path).unwrap();
        let meta = FaceModel::read_meta(&path).unwrap();
        assert_eq!((meta.training.reestimate_from, meta.training.reestimate_turns, meta.protocol()), (ReestimateFrom::Statics, 1, Protocol::Studio));
        // Without a turn there is nothing to fit through the statics' network: refused where the config enters.
        let refused = o.config.changed(|c| c.training.reestimate_turns = 0).unwrap_err().to_string();
        assert!(refused.starts_with("invalid reestimate_from = \"statics\": needs reestimate_turns ≥ 1"), "{refused}");
    }

    #[test]
    fn large_identity_inputs_do_not_diverge() {
        // 2.5k vertices: before the identity input was scaled to unit norm, Adam's first steps on
        // E_id's 15k-input layer sent log σ² past 80 and the loss to 1e30 in the first epoch.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("wide.sdfmdata");
        crate::dataset::testing::write_spec(&path, crate::dataset::testing::Spec { subjects: 6, expressions: 4, side: 50, albedo: true, validation: 1, dynamic_subjects: 0, frames: 0 });
        let d = Dataset::open(&path).unwrap();
        let (_, report) = train(&d, &options(2), &crate::progress::Silent).unwrap();
        for h in &report.history {
            assert!(h.loss < 10.0 && h.kl_id < 1e4, "diverged: {h:?}");
        }
    }

    #[test]
    fn same_seed_same_curve_other_seed_other_curve() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path(), false);
        let (a, ra) = train(&d, &options(3), &crate::progress::Silent).unwrap();
        let (b, rb) = train(&d, &options(3), &crate::progress::Silent).unwrap();
        assert_eq!(ra.history, rb.history);
        let z = a.sample_identity(0);
        assert_eq!(a.decode_blendweights(&z, &[0.5; 6]).unwrap(), b.decode_blendweights(&z, &[0.5; 6]).unwrap());
        let mut other = options(3);
        other.config = other.config.changed(|c| c.training.seed = 1).unwrap();
        let (_, rc) = train(&d, &other, &crate::progress::Silent).unwrap();
        assert_ne!(ra.history[0].loss, rc.history[0].loss);
    }

    #[test]
    fn resume_continues_the_same_curve() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path(), true);
        // An interrupted run: the full run writes a checkpoint after epoch 3 (checkpoint_every 3);
        // resuming from it must replay epochs 4–6 exactly, the learning-rate schedule included.
        let ck = dir.path().join("ck");
        let (full, rf) = train(&d, &TrainOptions { checkpoint_dir: Some(ck.clone()), ..options(6) }, &crate::progress::Silent).unwrap();
        let path = checkpoint::path_for(&ck, 3);
        assert!(path.exists());
        let resumed = TrainOptions { resume: Some(path), ..options(6) };
        let (r, rr) = train(&d, &resumed, &crate::progress::Silent).unwrap();
        assert_eq!(rr.history.len(), 6);
        for (a, b) in rf.history.iter().zip(&rr.history) {
            assert!((a.loss - b.loss).abs() <= 1e-6 * a.loss.abs().max(1.0), "epoch {}: {} vs {}", a.epoch, a.loss, b.loss);
        }
        let z = full.sample_identity(2);
        let (x, y) = (full.decode_blendweights(&z, &[1.0; 6]).unwrap(), r.decode_blendweights(&z, &[1.0; 6]).unwrap());
        let diff = x.vertices.iter().zip(&y.vertices).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(diff < 1e-5, "resumed model differs by {diff}");
        assert_eq!(rr.steps, rf.steps);
    }

    #[test]
    fn geometry_only_model_from_a_dataset_with_albedo() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path(), true);
        let ck = dir.path().join("ck");
        let mut o = TrainOptions { checkpoint_dir: Some(ck.clone()), ..options(3) };
        o.config = o.config.changed(|c| c.architecture.albedo = false).unwrap();
        let (m, report) = train(&d, &o, &crate::progress::Silent).unwrap();
        assert!(!m.has_albedo() && !m.meta.architecture.albedo);
        assert!(m.net.decoder.albedo.is_none() && m.vs.variables().keys().all(|n| !n.contains("albedo")));
        assert!(report.history.iter().all(|h| h.albedo_l1 == 0.0) && report.validation_error.unwrap() > 0.0);
        assert!(m.decode_blendweights(&m.sample_identity(0), &[0.5; 6]).unwrap().albedo.is_none());
        // Its checkpoint resumes on the same dataset (which has albedo the model ignores).
        let resumed = TrainOptions { resume: Some(checkpoint::path_for(&ck, 3)), ..options(4) };
        assert!(!train(&d, &resumed, &crate::progress::Silent).unwrap().0.has_albedo());
        // A model with albedo cannot train on a dataset without it.
        let full = TrainOptions { checkpoint_dir: Some(ck.clone()), ..options(3) };
        train(&d, &full, &crate::progress::Silent).unwrap();
        let plain_dir = dir.path().join("plain");
        std::fs::create_dir(&plain_dir).unwrap();
        let plain = dataset(&plain_dir, false);
        let err = train(&plain, &TrainOptions { resume: Some(checkpoint::path_for(&ck, 3)), ..options(4) }, &crate::progress::Silent).unwrap_err().to_string();
        assert!(err.contains("albedo true"), "{err}");
    }

    /// Keeps every progress message, to compare two runs' logs.
    #[derive(Default)]
    struct Log(std::sync::Mutex<Vec<String>>);
    impl Progress for Log {
        fn message(&self, text: &str) {
            self.0.lock().unwrap().push(text.to_string());
        }
    }

    #[test]
    fn trainer_driven_by_hand_follows_train() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path(), true);
        let (log_a, log_b) = (Log::default(), Log::default());
        let (a, ra) = train(&d, &options(2), &log_a).unwrap();
        let mut t = Trainer::start(&d, &options(2), &log_b).unwrap();
        assert_eq!(t.epochs_left(), 2);
        let first = t.epoch(&log_b).unwrap();
        let second = t.epoch(&log_b).unwrap();
        assert_eq!(t.history(), &[first, second][..]);
        assert_eq!(t.epochs_left(), 0);
        let err = t.epoch(&log_b).unwrap_err().to_string();
        assert!(err.contains("all epochs are done"), "{err}");
        let (b, rb) = t.finish().unwrap();
        assert_eq!(ra.history, rb.history);
        assert_eq!((ra.steps, &ra.validation_subjects), (rb.steps, &rb.validation_subjects));
        assert_eq!((a.meta.provenance.steps, a.meta.provenance.epochs), (b.meta.provenance.steps, b.meta.provenance.epochs));
        assert_eq!(*log_a.0.lock().unwrap(), *log_b.0.lock().unwrap());
        let z = a.sample_identity(0);
        assert_eq!(a.decode_blendweights(&z, &[0.5; 6]).unwrap(), b.decode_blendweights(&z, &[0.5; 6]).unwrap());
    }

    #[test]
    fn repeated_steps_on_one_batch_lower_its_loss() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path(), false);
        // Many epochs: the cosine schedule keeps the learning rate near its start for these steps.
        let mut o = options(50);
        o.config = o.config.changed(|c| (c.training.learning_rate, c.training.linear_start) = (2e-3, false)).unwrap();
        let mut t = Trainer::start(&d, &o, &crate::progress::Silent).unwrap();
        let batch: Vec<usize> = d.samples_in(Split::Train).into_iter().take(o.config.training.batch_size).collect();
        let first = t.step(&batch).unwrap();
        let mut last = first;
        for _ in 0..20 {
            last = t.step(&batch).unwrap();
        }
        assert!(last[1] < 0.8 * first[1], "geometry L1 only went from {} to {}", first[1], last[1]);
        assert!(last.iter().all(|v| v.is_finite()));
        // Batches the buffers cannot hold, or samples that are not there, are refused.
        assert!(t.step(&[]).is_err());
        assert!(t.step(&vec![batch[0]; o.config.training.batch_size + 1]).is_err());
        assert!(t.step(&[d.sample_count()]).is_err());
    }

    #[test]
    fn subjects_without_a_neutral_and_other_checkpoints_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path(), false);
        let bad = TrainOptions { resume: Some(d.path().to_path_buf()), ..options(1) };
        let err = train(&d, &bad, &crate::progress::Silent).unwrap_err().to_string();
        assert!(err.contains("tiny.sdfmdata") && err.contains("checkpoint"), "{err}");
    }
}
