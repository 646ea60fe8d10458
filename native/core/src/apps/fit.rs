//! Blendweights (and optionally expression codes) of meshes in correspondence for one identity
//! (§4.2.2, Fig. 5c): a linear fit against the model's own one-hot blendshapes of that identity,
//! refined by gradient descent through the frozen network, and optionally z_exp optimised directly
//! through the frozen decoder with a prior; per-frame residuals at each stage.

use super::performance::{interpolate_rows, HARD_RANGE};
use super::rig::{decode_blendweights, repeat_identity, rows_tensor, vertex_error, FaceRig, VertexError};
use crate::dataset::blendweight_fit::BlendshapeBasis;
use crate::io::mesh_file::read_mesh;
use crate::model::{ModelMeta, Protocol};
use crate::model::weight_fit::{fit_weights, WeightSearch};
use crate::progress::{self, Progress};
use crate::settings::{Key, Settings};
use crate::tensor_ops::to_host_f32;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use tch::nn::OptimizerConfig;
use tch::{Kind, Tensor};

/// What the latent optimisation is pulled toward.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LatentPrior {
    /// ‖z_exp‖²: the expression VAE's prior mean.
    Zero,
    /// ‖z_exp − E_exp(b)‖² for the refined blendweights b: stay near the semantic fit.
    #[default]
    Blendweights,
}

/// How `fit_meshes` fits: a [`Settings`] type, each key's meaning and reason in `KEYS`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FitConfig {
    pub refine_steps: usize,
    pub refine_learning_rate: f64,
    pub optimize_latent: bool,
    pub latent_steps: usize,
    pub latent_learning_rate: f64,
    pub prior: LatentPrior,
    pub prior_weight: f64,
    pub batch_size: usize,
    pub non_negative: bool,
    pub sparsity: f64,
}

/// The weights' range with [`FitConfig::non_negative`]: no muscle pulls below rest.
pub const NON_NEGATIVE_RANGE: (f32, f32) = (0.0, HARD_RANGE.1);

impl FitConfig {
    /// The range the fitted weights are kept in.
    pub fn weight_range(&self) -> (f32, f32) {
        if self.non_negative { NON_NEGATIVE_RANGE } else { HARD_RANGE }
    }

    /// The refinement through the network (the search `train::reestimate` also runs).
    pub fn refine_search(&self) -> WeightSearch {
        WeightSearch { steps: self.refine_steps, learning_rate: self.refine_learning_rate, bounds: self.weight_range(), sparsity: self.sparsity }
    }
}

impl Default for FitConfig {
    fn default() -> Self {
        FitConfig {
            refine_steps: 150,
            refine_learning_rate: 0.02,
            optimize_latent: false,
            latent_steps: 200,
            latent_learning_rate: 0.01,
            prior: LatentPrior::Blendweights,
            prior_weight: 1e-3,
            batch_size: 64,
            non_negative: true,
            sparsity: 1e-3,
        }
    }
}

impl Settings for FitConfig {
    const TITLE: &'static str = "Fitting meshes";
    const USED_BY: &'static str = "`sdfm fit` and `sdfm retarget --source-meshes` (flags `--refine-steps`, \
        `--optimize-latent`, `--latent-steps`, `--prior`, `--prior-weight`; `--fit-config FILE` for the \
        rest), `sdfm.apps.fit(…)` in Python; `sdfm capture` fits its frames with the defaults.";
    /// Each key's meaning and the measured reason for its default (docs/config.md is rendered from it).
    const KEYS: &'static [Key] = &[
        Key {
            name: "refine_steps",
            meaning: "Gradient steps refining the blendweights through E_exp and D (0: linear fit only).",
            why: "",
        },
        Key {
            name: "refine_learning_rate",
            meaning: "Adam's rate of the blendweight refinement.",
            why: "",
        },
        Key {
            name: "optimize_latent",
            meaning: "Also optimise z_exp directly.",
            why: "",
        },
        Key {
            name: "latent_steps",
            meaning: "Gradient steps of the z_exp optimisation (with `optimize_latent`).",
            why: "",
        },
        Key {
            name: "latent_learning_rate",
            meaning: "Adam's rate of the z_exp optimisation.",
            why: "",
        },
        Key {
            name: "prior",
            meaning: "What the latent optimisation is pulled toward: `blendweights` (‖z_exp − E_exp(b)‖² for the refined blendweights b: stay near the semantic fit) or `zero` (‖z_exp‖², the expression VAE's prior mean).",
            why: "",
        },
        Key {
            name: "prior_weight",
            meaning: "Weight of the prior against the geometry term (both unit-free, see `fit_meshes`).",
            why: "",
        },
        Key {
            name: "batch_size",
            meaning: "Frames optimised together.",
            why: "",
        },
        Key {
            name: "non_negative",
            meaning: "Keep the fitted weights in [0, 2] (a box-bounded least-squares fit, then the refinement projected onto it); false: the sliders' hard range [-1, 2], the least-squares fit clamped to it.",
            why: "On with `sparsity` (below, whose reason carries the figures): alone it helped the studio-protocol models' weights (RMS to the truth 0.335 against 0.363) and cost the rig-protocol model's (0.282 against 0.269); with the sparsity pull it helps every model measured.",
        },
        Key {
            name: "sparsity",
            meaning: "Weight of Σb (the weights' sum) beside each frame's unit-free geometry term in the refinement: a pull toward the fewest expressions that explain the frame. Needs `non_negative` (Σb pulls toward the lowest weight, which is −1 without it).",
            why: "1e-3: the fitted weights retarget better onto a new face, on every model measured. On the 480 held-out dynamic frames (8 test subjects) of `sdfm synth --subjects 80 --vertices 1000 --texture-size 0 --seed 4242 --dynamic-subjects 80 --frames 60`, fitted and keyed on the next test subject against its ground truth at the true weights (`sdfm evaluate-apps DB --model M --fit-config F`, `retargeted.refined`), the change from `non_negative = false, sparsity = 0` was −0.013, −0.015 mm (rig protocol, seeds 0, 1), −0.017, −0.019 (studio protocol), −0.030, −0.051 (statics first), 5–7 of 8 subjects better in each, of 0.48–0.56 mm; the price: the fit reproduces its own frames 0–9 % less closely (0.224 against 0.204 mm at worst, rig protocol seed 1). 3e-3 gave about the same retargets at 7–14 % of fit; 1e-2 put the weights nearest the truth (RMS 0.105 where every weight 0 is 0.162) but retargets no better than 1e-3 and fits 27–38 % worse.",
        },
    ];

    fn validate(&self) -> Result<()> {
        if self.batch_size == 0 {
            return Err(Error::invalid("batch_size", self.batch_size, "must be at least 1"));
        }
        for (field, rate) in [("refine_learning_rate", self.refine_learning_rate), ("latent_learning_rate", self.latent_learning_rate)] {
            if !(rate.is_finite() && rate > 0.0) {
                return Err(Error::invalid(field, rate, "must be positive"));
            }
        }
        for (field, weight) in [("prior_weight", self.prior_weight), ("sparsity", self.sparsity)] {
            if !(weight.is_finite() && weight >= 0.0) {
                return Err(Error::invalid(field, weight, "must be a finite weight ≥ 0"));
            }
        }
        if self.sparsity > 0.0 && !self.non_negative {
            return Err(Error::invalid("sparsity", self.sparsity, "needs non_negative = true: Σb pulls the weights toward their lowest value, which is −1 with non_negative = false"));
        }
        Ok(())
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FrameResidual {
    /// The linear blendshape fit (the model's one-hot shapes of this identity, combined linearly).
    pub linear: VertexError,
    /// The network evaluated at the linear weights (Fig. 5c's "fitted linear blendweights as input").
    pub network_at_linear: VertexError,
    /// The network at the refined blendweights.
    pub refined: VertexError,
    /// The network at the optimised z_exp.
    pub latent: Option<VertexError>,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct FitResult {
    /// Refined blendweights, frames × E (interpolated across skipped frames).
    pub weights: Vec<Vec<f32>>,
    /// Linear-fit blendweights, frames × E.
    pub linear_weights: Vec<Vec<f32>>,
    /// Optimised z_exp, frames × n_exp, when asked.
    pub z_exp: Option<Vec<Vec<f32>>>,
    /// `None` for skipped frames.
    pub residuals: Vec<Option<FrameResidual>>,
    /// The unit residuals are in ("mm" or "model units").
    pub unit: String,
    pub warnings: Vec<String>,
}

impl FitResult {
    /// Mean over fitted frames of each stage's RMS error: (linear, network at linear, refined, latent).
    pub fn mean_rms(&self) -> (f32, f32, f32, Option<f32>) {
        let ok: Vec<&FrameResidual> = self.residuals.iter().flatten().collect();
        let n = ok.len().max(1) as f32;
        let mean = |f: &dyn Fn(&FrameResidual) -> f32| ok.iter().map(|r| f(r)).sum::<f32>() / n;
        let latent = ok.first().and_then(|r| r.latent).map(|_| mean(&|r| r.latent.map_or(0.0, |l| l.rms)));
        (mean(&|r| r.linear.rms), mean(&|r| r.network_at_linear.rms), mean(&|r| r.refined.rms), latent)
    }
}

/// The identity's linear rig in the model: D(z_id, E_exp(0)) and D(z_id, E_exp(one-hot e)).
pub fn model_blendshapes(rig: &dyn FaceRig, z_id: &Tensor) -> Result<(Vec<f32>, Vec<Vec<f32>>)> {
    let e = rig.expressions().len();
    let mut b = vec![0.0f32; (e + 1) * e];
    for k in 0..e {
        b[(k + 1) * e + k] = 1.0;
    }
    let shapes = decode_blendweights(rig, z_id, &b)?;
    let v3 = rig.vertex_count() * 3;
    let neutral = shapes[..v3].to_vec();
    let deltas = (0..e).map(|k| shapes[(k + 1) * v3..(k + 2) * v3].iter().zip(&neutral).map(|(s, n)| s - n).collect()).collect();
    Ok((neutral, deltas))
}

/// The actor's own scanned expressions, where a studio scanned the actor it captured: absolute
/// positions (3V, the model's space and unit) of the neutral and of each model expression at
/// weight 1 (`None` where there is no scan: the model's own shape of that identity stands in).
/// With them the linear stage fits onto the actor's scans, not the model's shapes.
#[derive(Clone, Debug, Default)]
pub struct ActorShapes {
    pub neutral: Vec<f32>,
    pub expressions: Vec<Option<Vec<f32>>>,
}

impl ActorShapes {
    /// The scans in folder `dir`: `<expression>.obj` or `.ply` for any of `expressions` (the
    /// model's names) and `neutral.obj`/`.ply`, else `neutral` (the actor's identity neutral)
    /// for the neutral. A mesh named after no expression, a second file for one name or a wrong
    /// vertex count (`v`) is refused naming the file; other files are ignored.
    pub fn read(dir: &Path, expressions: &[String], v: usize, neutral: Option<&[f32]>) -> Result<ActorShapes> {
        let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
        let mut found: BTreeMap<String, PathBuf> = BTreeMap::new();
        for entry in entries {
            let path = entry.map_err(|e| Error::io(dir, e))?.path();
            let is_mesh = path.extension().and_then(|x| x.to_str()).is_some_and(|x| x.eq_ignore_ascii_case("obj") || x.eq_ignore_ascii_case("ply"));
            let Some(stem) = path.file_stem().and_then(|x| x.to_str()).filter(|_| is_mesh && path.is_file()) else { continue };
            if stem != "neutral" && !expressions.iter().any(|e| e == stem) {
                return Err(Error::format(&path, None, format!("'{stem}' is not one of the model's expressions ({}) nor 'neutral'", expressions.join(", "))));
            }
            if let Some(first) = found.insert(stem.to_string(), path.clone()) {
                return Err(Error::format(&path, None, format!("a second scan of '{stem}' beside {}", first.display())));
            }
        }
        let read = |path: &Path| -> Result<Vec<f32>> {
            let mesh = read_mesh(path)?;
            if mesh.positions.len() != v {
                return Err(Error::format(path, None, format!("{} vertices, the model has {v}", mesh.positions.len())));
            }
            Ok(bytemuck::cast_slice(&mesh.positions).to_vec())
        };
        let neutral = match (found.get("neutral"), neutral) {
            (Some(p), _) => read(p)?,
            (None, Some(n)) => n.to_vec(),
            (None, None) => return Err(Error::format(dir, None, "needs the actor's neutral: a neutral.obj in the folder, or the identity neutral")),
        };
        let expressions = expressions.iter().map(|e| found.get(e.as_str()).map(|p| read(p)).transpose()).collect::<Result<_>>()?;
        Ok(ActorShapes { neutral, expressions })
    }

    /// How many of the model's expressions have a scan.
    pub fn scanned(&self) -> usize {
        self.expressions.iter().flatten().count()
    }

    /// The note a fit onto these scans prints.
    pub fn note(&self) -> String {
        format!("note: the linear fit is onto the actor's {} scanned expressions of {} (the model's own shapes for the rest)", self.scanned(), self.expressions.len())
    }
}

/// Whether a retarget should key the linear stage's weights onto the actor's scans rather than
/// refine them: for a model trained on a studio's least-squares weights (protocol studio, no
/// re-estimation turns), which has learnt to read such weights. Measured on the 60-frame
/// database's held-out subjects (docs/model.md, "What the Apps key"): retargeted 0.418 and 0.423
/// mm from those weights against 0.510 and 0.525 refined (two seeds); models trained on the rig's
/// weights or on re-estimated ones retarget better refined (0.47 against 0.54–0.55; 0.50–0.51
/// against 0.53–0.55).
pub fn retarget_keys_least_squares(meta: &ModelMeta) -> bool {
    meta.protocol() == Protocol::Studio && meta.training.reestimate_turns == 0
}

/// The fit a retarget from meshes runs with `config`: unrefined where the actor's scans are given
/// (`actor`) and [`retarget_keys_least_squares`], with the note that says so.
pub fn retarget_fit_config(meta: &ModelMeta, actor: bool, config: &FitConfig) -> (FitConfig, Option<String>) {
    if actor && retarget_keys_least_squares(meta) {
        let note = "note: this model was trained on least-squares weights (protocol studio): it retargets best from the least-squares fit onto the actor's scans, so that fit is keyed unrefined (docs/model.md, \"What the Apps key\")";
        (FitConfig { refine_steps: 0, ..config.clone() }, Some(note.into()))
    } else {
        (config.clone(), None)
    }
}

/// Fits every mesh (3V flat positions, in the model's space and unit) of identity `z_id`, its
/// linear stage onto `actor`'s scans when given, else onto the model's own blendshapes. Meshes
/// with the wrong vertex count or non-finite positions are skipped with a warning naming the frame
/// (`frames[i]`); their weights are interpolated from the neighbouring frames.
pub fn fit_meshes(rig: &dyn FaceRig, z_id: &Tensor, actor: Option<&ActorShapes>, meshes: &[Vec<f32>], frames: &[i64], config: &FitConfig, progress: &dyn Progress) -> Result<FitResult> {
    let e = rig.expressions().len();
    let (good, warnings) = usable_frames(meshes, frames, rig.vertex_count());
    let fitted: Vec<usize> = (0..meshes.len()).filter(|&i| good[i]).collect();
    if fitted.is_empty() {
        return Err(Error::invalid("meshes", format!("{} frames", meshes.len()), "no frame with the model's vertex count to fit"));
    }
    // 1. Linear fit against the identity's own decoded blendshapes.
    let linear = linear_fit(rig, z_id, actor, meshes, &fitted, config, progress)?;
    // 2. Refine b through E_exp and D; 3. optionally z_exp directly.
    let batch = config.batch_size.max(1);
    let chunks: Vec<&[usize]> = fitted.chunks(batch).collect();
    let total = chunks.len() as u64 * (config.refine_steps + if config.optimize_latent { config.latent_steps } else { 0 }) as u64;
    progress.start("refine", total.max(1));
    let mut refined = RefinedFit::default();
    for (c, chunk) in chunks.iter().enumerate() {
        let lin: Vec<f32> = linear.weights[c * batch..c * batch + chunk.len()].concat();
        refine_chunk(rig, z_id, meshes, chunk, &lin, linear.scale2, config, progress, &mut refined)?;
    }

    // Back to every frame, interpolating the skipped ones.
    let scatter = |rows: Vec<Vec<f32>>, width: usize| -> Vec<Vec<f32>> {
        let mut all = vec![vec![0.0; width]; meshes.len()];
        for (&i, r) in fitted.iter().zip(rows) {
            all[i] = r;
        }
        interpolate_rows(&mut all, &good);
        all
    };
    let mut residuals = vec![None; meshes.len()];
    for (k, &i) in fitted.iter().enumerate() {
        residuals[i] = Some(FrameResidual {
            linear: linear.errors[k],
            network_at_linear: refined.at_linear_err[k],
            refined: refined.refined_err[k],
            latent: config.optimize_latent.then(|| refined.latent_err[k]),
        });
    }
    for w in &warnings {
        progress.message(w);
    }
    Ok(FitResult {
        weights: scatter(refined.weights, e),
        linear_weights: scatter(linear.weights, e),
        z_exp: config.optimize_latent.then(|| scatter(refined.z_exp, rig.expression_dim() as usize)),
        residuals,
        unit: rig.unit().report_name().into(),
        warnings,
    })
}

/// Which meshes can be fitted (the model's vertex count, finite positions), and a warning
/// naming each frame that cannot.
fn usable_frames(meshes: &[Vec<f32>], frames: &[i64], v: usize) -> (Vec<bool>, Vec<String>) {
    let mut warnings = Vec::new();
    let good = meshes
        .iter()
        .enumerate()
        .map(|(i, m)| {
            if m.len() != 3 * v {
                warnings.push(format!("warning: frame {}: {} vertices, the model has {v}; skipped, weights interpolated", frames[i], m.len() / 3));
                false
            } else if m.iter().any(|x| !x.is_finite()) {
                warnings.push(format!("warning: frame {}: positions not finite; skipped, weights interpolated", frames[i]));
                false
            } else {
                true
            }
        })
        .collect();
    (good, warnings)
}

/// Step 1's result: each fitted frame's linear weights and error, and the scale that makes the
/// later objectives unit-free.
struct LinearFit {
    weights: Vec<Vec<f32>>,
    errors: Vec<VertexError>,
    /// The typical squared expression displacement per vertex.
    scale2: f64,
}

/// The `fitted` meshes against the actor's scans or else the identity's own decoded blendshapes,
/// weights within the config's range.
fn linear_fit(rig: &dyn FaceRig, z_id: &Tensor, actor: Option<&ActorShapes>, meshes: &[Vec<f32>], fitted: &[usize], config: &FitConfig, progress: &dyn Progress) -> Result<LinearFit> {
    let range = config.weight_range();
    let (v, e, unit) = (rig.vertex_count(), rig.expressions().len(), rig.unit());
    let (neutral, deltas) = match actor {
        None => model_blendshapes(rig, z_id)?,
        Some(a) => actor_blendshapes(rig, z_id, a)?,
    };
    let delta_refs: Vec<&[[f32; 3]]> = deltas.iter().map(|d| bytemuck::cast_slice::<f32, [f32; 3]>(d)).collect();
    let basis = BlendshapeBasis::new(bytemuck::cast_slice(&neutral), &delta_refs)?;
    progress.start("linear fit", fitted.len() as u64);
    let mut weights: Vec<Vec<f32>> = Vec::with_capacity(fitted.len());
    let mut errors = Vec::with_capacity(fitted.len());
    for &i in fitted {
        progress::check(progress)?;
        // Non-negative: an exact box-constrained fit; else the free fit clamped to the sliders' range.
        let (w, _) = basis.fit_within(bytemuck::cast_slice(&meshes[i]), config.non_negative.then_some(range))?;
        let w: Vec<f32> = w.into_iter().map(|x| x.clamp(range.0, range.1)).collect();
        let mut shape = neutral.clone();
        for (d, &wk) in deltas.iter().zip(&w) {
            shape.iter_mut().zip(d).for_each(|(s, x)| *s += wk * x);
        }
        errors.push(vertex_error(&shape, &meshes[i], unit));
        weights.push(w);
        progress.advance(1);
    }
    // Unit-free objectives: squared error over the typical expression displacement.
    let scale2 = (deltas.iter().flatten().map(|x| (x * x) as f64).sum::<f64>() / (e.max(1) * v) as f64).max(1e-12);
    Ok(LinearFit { weights, errors, scale2 })
}

/// The actor's neutral and its scans' deltas from it, the model's own delta where a scan is missing.
fn actor_blendshapes(rig: &dyn FaceRig, z_id: &Tensor, actor: &ActorShapes) -> Result<(Vec<f32>, Vec<Vec<f32>>)> {
    let (v3, e) = (rig.vertex_count() * 3, rig.expressions().len());
    if actor.neutral.len() != v3 {
        return Err(Error::invalid("actor neutral", format!("{} vertices", actor.neutral.len() / 3), format!("the model has {}", v3 / 3)));
    }
    if actor.expressions.len() != e {
        return Err(Error::invalid("actor expressions", actor.expressions.len(), format!("the model has {e} expressions")));
    }
    let (_, mut deltas) = model_blendshapes(rig, z_id)?;
    for (k, scan) in actor.expressions.iter().enumerate() {
        let Some(scan) = scan else { continue };
        if scan.len() != v3 {
            return Err(Error::invalid(format!("actor expression '{}'", rig.expressions()[k]), format!("{} vertices", scan.len() / 3), format!("the model has {}", v3 / 3)));
        }
        deltas[k] = scan.iter().zip(&actor.neutral).map(|(s, n)| s - n).collect();
    }
    Ok((actor.neutral.clone(), deltas))
}

/// Steps 2 and 3 over every chunk, in frame order.
#[derive(Default)]
struct RefinedFit {
    weights: Vec<Vec<f32>>,
    z_exp: Vec<Vec<f32>>,
    at_linear_err: Vec<VertexError>,
    refined_err: Vec<VertexError>,
    latent_err: Vec<VertexError>,
}

/// Refines one chunk of frames from their linear weights `lin` (b through E_exp and D, then,
/// when asked, z_exp directly with the prior), appending to `out`.
#[allow(clippy::too_many_arguments)]
fn refine_chunk(rig: &dyn FaceRig, z_id: &Tensor, meshes: &[Vec<f32>], chunk: &[usize], lin: &[f32], scale2: f64, config: &FitConfig, progress: &dyn Progress, out: &mut RefinedFit) -> Result<()> {
    let (v, e, unit, device) = (rig.vertex_count(), rig.expressions().len(), rig.unit(), rig.device());
    let target_flat: Vec<f32> = chunk.iter().flat_map(|&i| meshes[i].iter().copied()).collect();
    let target = rows_tensor(&target_flat, 3 * v, device)?;
    let n = chunk.len() as i64;
    let zid = repeat_identity(z_id, n)?;
    let geometry = |positions: &Tensor| -> Result<Tensor> {
        // per frame mean squared per-vertex distance, summed over frames (frames independent)
        Ok(positions.f_sub(&target)?.f_square()?.f_view([n, -1, 3])?.f_sum_dim_intlist([2i64].as_slice(), false, Kind::Float)?.f_mean_dim([1i64].as_slice(), false, Kind::Float)?.f_div_scalar(scale2)?.f_sum(Kind::Float)?)
    };
    let start = rows_tensor(lin, e, device)?;
    let decode = |b: &Tensor| rig.decode(&zid, &rig.expression_code(b)?);
    out.at_linear_err.extend(per_frame_errors(&tch::no_grad(|| decode(&start))?, &target_flat, v, unit)?);
    // The geometry term per frame is its mean squared coordinate error over scale2 / 3 (the
    // typical squared displacement per vertex over three coordinates): as `geometry` below.
    let b = fit_weights(&decode, &target, &start, scale2 / 3.0, &config.refine_search(), &mut || {
        progress.advance(1);
        progress::check(progress)
    })?;
    let z0 = tch::no_grad(|| rig.expression_code(&b))?.f_detach()?;
    out.refined_err.extend(per_frame_errors(&tch::no_grad(|| rig.decode(&zid, &z0))?, &target_flat, v, unit)?);
    out.weights.extend(to_host_f32(&b)?.chunks(e).map(<[f32]>::to_vec));
    if !config.optimize_latent {
        return Ok(());
    }
    let anchor = match config.prior {
        LatentPrior::Zero => z0.f_zeros_like()?,
        LatentPrior::Blendweights => z0.shallow_clone(),
    };
    let z = z0.f_detach_copy()?.f_set_requires_grad(true)?;
    let opt = adam_for(&z, config.latent_learning_rate)?;
    for _ in 0..config.latent_steps {
        progress::check(progress)?;
        let prior = z.f_sub(&anchor)?.f_square()?.f_sum(Kind::Float)?.f_mul_scalar(config.prior_weight)?;
        let loss = geometry(&rig.decode(&zid, &z)?)?.f_add(&prior)?;
        opt.zero_grad()?;
        loss.f_backward()?;
        opt.step()?;
        progress.advance(1);
    }
    let z = z.f_detach()?;
    out.latent_err.extend(per_frame_errors(&tch::no_grad(|| rig.decode(&zid, &z))?, &target_flat, v, unit)?);
    out.z_exp.extend(to_host_f32(&z)?.chunks(rig.expression_dim() as usize).map(<[f32]>::to_vec));
    Ok(())
}

/// Adam over one free tensor (the codes being fitted; the network is not in it).
fn adam_for(t: &Tensor, learning_rate: f64) -> Result<tch::COptimizer> {
    let mut opt = tch::nn::Adam::default().build_copt(learning_rate)?;
    opt.add_parameters(t, 0)?;
    Ok(opt)
}

fn per_frame_errors(positions: &Tensor, target: &[f32], v: usize, unit: crate::dataset::Unit) -> Result<Vec<VertexError>> {
    let p = to_host_f32(positions)?;
    Ok(p.chunks(3 * v).zip(target.chunks(3 * v)).map(|(a, b)| vertex_error(a, b, unit)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::apps::testing::{subject_code, TestRig};
    use crate::progress::Silent;

    #[test]
    fn refinement_and_latent_beat_the_linear_fit_and_bad_frames_warn() {
        let rig = TestRig::new(5);
        let z_id = Tensor::from_slice(&subject_code(3));
        let truth: Vec<f32> = vec![0.8, 0.0, 0.3, 0.0, 0.0, 0.2, 0.6, 0.0, 0.9, 0.1, 0.0, 0.0, 1.0, 0.0, 0.5];
        let shapes = decode_blendweights(&rig, &z_id, &truth).unwrap();
        let v3 = rig.v * 3;
        let mut meshes: Vec<Vec<f32>> = shapes.chunks(v3).map(<[f32]>::to_vec).collect();
        meshes.insert(1, vec![0.0; v3 - 3]); // a mesh with the wrong vertex count
        let frames = [0, 1, 2, 3];
        let config = FitConfig { refine_steps: 300, refine_learning_rate: 0.02, optimize_latent: true, latent_steps: 100, ..FitConfig::default() };
        let r = fit_meshes(&rig, &z_id, None, &meshes, &frames, &config, &Silent).unwrap();
        assert_eq!(r.weights.len(), 4);
        assert!(r.residuals[1].is_none());
        assert!(r.warnings.iter().any(|w| w.contains("frame 1") && w.contains("vertices")), "{:?}", r.warnings);
        let (linear, _, refined, latent) = r.mean_rms();
        assert!(refined < 0.2 * linear, "refined {refined} vs linear {linear}");
        assert!(latent.unwrap() <= refined * 1.05 + 1e-3, "latent {latent:?} vs refined {refined}");
        for (k, &i) in [0usize, 2, 3].iter().enumerate() {
            let err = r.weights[i].iter().zip(&truth[k * 5..k * 5 + 5]).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(err < 0.05, "frame {i}: weights {:?} vs {:?}", r.weights[i], &truth[k * 5..k * 5 + 5]);
        }
        // the skipped frame is interpolated between its neighbours
        let mid: Vec<f32> = r.weights[0].iter().zip(&r.weights[2]).map(|(a, b)| 0.5 * (a + b)).collect();
        assert!(r.weights[1].iter().zip(&mid).all(|(a, b)| (a - b).abs() < 1e-5));
    }

    #[test]
    fn actor_scans_are_read_by_expression_name_and_bad_folders_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let names: Vec<String> = ["smile", "jaw_open"].map(String::from).to_vec();
        let mesh = |x: f32| crate::mesh::Mesh { positions: vec![[x, 0.0, 0.0], [0.0, x, 0.0], [0.0, 0.0, x]], triangles: vec![[0, 1, 2]], ..Default::default() };
        crate::io::obj::write_obj(&dir.path().join("neutral.obj"), &mesh(1.0)).unwrap();
        crate::io::obj::write_obj(&dir.path().join("smile.obj"), &mesh(2.0)).unwrap();
        std::fs::write(dir.path().join("notes.txt"), "not a mesh").unwrap();
        let a = ActorShapes::read(dir.path(), &names, 3, None).unwrap();
        assert_eq!((a.neutral[0], a.scanned(), a.expressions[0].as_ref().unwrap()[0]), (1.0, 1, 2.0));
        assert!(a.expressions[1].is_none());
        // Without neutral.obj the identity neutral stands in; without either, the folder is named.
        std::fs::remove_file(dir.path().join("neutral.obj")).unwrap();
        assert_eq!(ActorShapes::read(dir.path(), &names, 3, Some(&[5.0; 9])).unwrap().neutral[0], 5.0);
        let e = ActorShapes::read(dir.path(), &names, 3, None).unwrap_err().to_string();
        assert!(e.contains("neutral"), "{e}");
        let e = ActorShapes::read(dir.path(), &names, 4, Some(&[0.0; 12])).unwrap_err().to_string();
        assert!(e.contains("smile.obj") && e.contains("3 vertices"), "{e}");
        crate::io::obj::write_obj(&dir.path().join("grin.obj"), &mesh(2.0)).unwrap();
        let e = ActorShapes::read(dir.path(), &names, 3, Some(&[0.0; 9])).unwrap_err().to_string();
        assert!(e.contains("grin.obj") && e.contains("not one of the model's expressions"), "{e}");
    }

    #[test]
    fn the_linear_stage_fits_onto_the_actors_scans_when_given() {
        let rig = TestRig::new(5);
        let z_id = Tensor::from_slice(&subject_code(3));
        // The actor's scans: the rig's own one-hot shapes, the second one moved away.
        let (neutral, deltas) = model_blendshapes(&rig, &z_id).unwrap();
        let mut expressions: Vec<Option<Vec<f32>>> = deltas.iter().map(|d| Some(neutral.iter().zip(d).map(|(n, x)| n + x).collect())).collect();
        expressions[1] = Some(neutral.iter().zip(&deltas[1]).map(|(n, x)| n + 1.5 * x).collect());
        let actor = ActorShapes { neutral: neutral.clone(), expressions };
        // A frame made of the moved scan at weight 0.4: the scans explain it at 0.4, the model at 0.6.
        let frame: Vec<f32> = neutral.iter().zip(&deltas[1]).map(|(n, x)| n + 0.6 * x).collect();
        let config = FitConfig { refine_steps: 0, ..FitConfig::default() };
        let onto_scans = fit_meshes(&rig, &z_id, Some(&actor), &[frame.clone()], &[0], &config, &Silent).unwrap();
        let onto_model = fit_meshes(&rig, &z_id, None, &[frame], &[0], &config, &Silent).unwrap();
        assert!((onto_scans.linear_weights[0][1] - 0.4).abs() < 1e-3 && (onto_model.linear_weights[0][1] - 0.6).abs() < 1e-3, "{:?} {:?}", onto_scans.linear_weights, onto_model.linear_weights);
        let short = ActorShapes { neutral: neutral.clone(), expressions: vec![None; 2] };
        assert!(fit_meshes(&rig, &z_id, Some(&short), &[neutral], &[0], &config, &Silent).unwrap_err().to_string().contains("actor expressions"));
    }

    #[test]
    fn only_a_model_trained_on_least_squares_weights_retargets_them_unrefined() {
        let dir = tempfile::tempdir().unwrap();
        let (_, m) = crate::model::face_model::tests::tiny_model(dir.path(), false);
        let mut meta = m.meta.clone();
        (meta.training.rig_poses, meta.training.true_weights, meta.provenance.protocol) = (0, false, None);
        assert!(retarget_keys_least_squares(&meta));
        meta.training.reestimate_turns = 1;
        assert!(!retarget_keys_least_squares(&meta), "re-estimated weights are the network's own");
        meta.training.reestimate_turns = 0;
        meta.provenance.protocol = Some(Protocol::Rig);
        assert!(!retarget_keys_least_squares(&meta));
    }

    #[test]
    fn non_negative_fits_keep_every_stage_in_zero_to_two() {
        let rig = TestRig::new(5);
        let z_id = Tensor::from_slice(&subject_code(3));
        // Frames made partly below rest: the free fit reaches for negative weights.
        let truth: Vec<f32> = vec![-0.6, 0.4, 0.0, 0.9, -0.3, 0.2, -0.8, 0.5, 0.0, 0.1];
        let meshes: Vec<Vec<f32>> = decode_blendweights(&rig, &z_id, &truth).unwrap().chunks(rig.v * 3).map(<[f32]>::to_vec).collect();
        // (The sparsity pull needs the non-negative range: validation refuses it without.)
        let fit = |non_negative: bool| fit_meshes(&rig, &z_id, None, &meshes, &[0, 1], &FitConfig { refine_steps: 50, non_negative, sparsity: if non_negative { 1e-3 } else { 0.0 }, ..FitConfig::default() }, &Silent).unwrap();
        let free = fit(false);
        assert!(free.weights.iter().chain(&free.linear_weights).flatten().any(|&w| w < -0.1), "{:?}", free.weights);
        let bounded = fit(true);
        for w in bounded.weights.iter().chain(&bounded.linear_weights).flatten() {
            assert!((NON_NEGATIVE_RANGE.0..=NON_NEGATIVE_RANGE.1).contains(w), "{w} outside [0, 2]");
        }
    }
}
