//! Albedo super-resolution training (§3.5): G_Res against multi-scale patch critics with
//! WGAN-GP, generator loss = adversarial + L1 + VGG-19 perceptual (when weights are given).

use crate::model::patch_discriminator::{self, MultiScaleDiscriminator};
use crate::model::{super_resolution, vgg19};
use crate::train::linear_fit::fit_linear_filter;
use crate::progress::{check, Progress};
use crate::random::SplitMix64;
use crate::settings::{Key, Settings};
use crate::texture::pipeline::{bilinear_upsample_tensor, image_to_tensor, low_res_albedo};
use crate::texture::sr_file::{SrMeta, SuperResolver};
use crate::texture::pairs::AlbedoPairs;
use crate::texture::UvLayout;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;
use tch::nn::{self, OptimizerConfig};
use tch::{Device, Kind, Tensor};

/// How `train` runs: a [`Settings`] type, each key's meaning and reason in `KEYS`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    pub generator: super_resolution::Config,
    pub discriminator: patch_discriminator::Config,
    pub low_res: usize,
    pub target_size: usize,
    pub crop: usize,
    pub batch: usize,
    pub steps: usize,
    pub learning_rate: f64,
    pub warmup_learning_rate: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub adversarial_weight: f64,
    pub adversarial_warmup: f64,
    pub l1_weight: f64,
    pub vgg_weight: f64,
    pub gradient_penalty_weight: f64,
    pub drift_weight: f64,
    pub critic_steps: usize,
    pub linear_fit_pairs: usize,
    pub linear_fit_ridge: f64,
    pub seed: u64,
    pub log_every: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            generator: super_resolution::Config::default(),
            discriminator: patch_discriminator::Config::default(),
            low_res: 64,
            target_size: 0,
            crop: 128,
            batch: 2,
            steps: 2000,
            learning_rate: 1e-4,
            warmup_learning_rate: 1e-3,
            beta1: 0.5,
            beta2: 0.999,
            adversarial_weight: 0.01,
            adversarial_warmup: 0.75,
            l1_weight: 10.0,
            vgg_weight: 10.0,
            gradient_penalty_weight: 10.0,
            drift_weight: 1e-3,
            critic_steps: 1,
            linear_fit_pairs: 64,
            linear_fit_ridge: 1e-6,
            seed: 0,
            log_every: 50,
        }
    }
}

impl Settings for TrainConfig {
    const TITLE: &'static str = "Albedo super-resolution training";
    const USED_BY: &'static str = "`sdfm train-albedo --config FILE` (`.toml`, or `.json`; `--steps` and \
        `--seed` override), `sdfm.texture.train_albedo(config={…})` in Python; kept in the SR file's \
        metadata under `training`. The design choices and their measurements: docs/super-resolution.md.";
    /// Each key's meaning and the measured reason for its default (docs/config.md is rendered from it).
    const KEYS: &'static [Key] = &[
        Key {
            name: "generator",
            meaning: "G_Res's sizes: the `[generator]` table below.",
            why: "",
        },
        Key {
            name: "discriminator",
            meaning: "The multi-scale patch critics: the `[discriminator]` table below.",
            why: "",
        },
        Key {
            name: "low_res",
            meaning: "Side of the low-resolution UV raster of the per-vertex albedo.",
            why: "",
        },
        Key {
            name: "target_size",
            meaning: "Side of the output texture; 0: the ground-truth textures' size.",
            why: "",
        },
        Key {
            name: "crop",
            meaning: "Training crops of A_up / A_GT (G_Res and D_p are fully convolutional), side in texels.",
            why: "",
        },
        Key {
            name: "batch",
            meaning: "Crops per step.",
            why: "",
        },
        Key {
            name: "steps",
            meaning: "Generator steps of the run.",
            why: "",
        },
        Key {
            name: "learning_rate",
            meaning: "Adam's rate for G and the critics in the adversarial phase (the paper's 1e-4).",
            why: "",
        },
        Key {
            name: "warmup_learning_rate",
            meaning: "G's rate during the warm-up: L1 alone has no adversarial game to destabilise, and at 1e-4 a \
                     zero-initialised G_Res moves too little in the few hundred steps a CPU affords.",
            why: "",
        },
        Key {
            name: "beta1",
            meaning: "Adam's β₁ for G and the critics (the paper's WGAN-GP setting).",
            why: "",
        },
        Key {
            name: "beta2",
            meaning: "Adam's β₂.",
            why: "",
        },
        Key {
            name: "adversarial_weight",
            meaning: "Weight of the adversarial term. WGAN-GP holds each critic's gradient near norm 1 per image while \
                     L1's (a mean over texels) has norm l1_weight/√(3·crop²): at crop 128, l1_weight 10 gives ≈0.045, \
                     so 0.01 here keeps the adversarial pull at about half of L1's.",
            why: "",
        },
        Key {
            name: "adversarial_warmup",
            meaning: "Fraction of `steps` trained on the ground-truth terms alone (L1, L_VGG) before the critics are \
                     trained and the adversarial term is switched on: G first learns what the low-resolution input \
                     determines, the critics then judge detail on top of that.",
            why: "",
        },
        Key {
            name: "l1_weight",
            meaning: "Weight of the L1 term against the ground truth.",
            why: "",
        },
        Key {
            name: "vgg_weight",
            meaning: "Weight of the VGG-19 perceptual term (on only when `--vgg` weights are given).",
            why: "",
        },
        Key {
            name: "gradient_penalty_weight",
            meaning: "λ of WGAN-GP.",
            why: "",
        },
        Key {
            name: "drift_weight",
            meaning: "ε·D(real)² keeping the critics' scores near zero (Karras et al.'s drift term).",
            why: "",
        },
        Key {
            name: "critic_steps",
            meaning: "Critic updates per generator update.",
            why: "",
        },
        Key {
            name: "linear_fit_pairs",
            meaning: "Training pairs (evenly spaced) the linear branch (`generator.linear_kernel`) is fitted on by \
                     least squares before the gradient steps; it then stays fixed, as the gradient terms would only \
                     move it away from the mean-squared optimum (L1 pulls towards the median). 0: no fit, the branch \
                     trains with the rest of G_Res.",
            why: "",
        },
        Key {
            name: "linear_fit_ridge",
            meaning: "Ridge of that fit, relative to the normal equations' mean diagonal.",
            why: "",
        },
        Key {
            name: "seed",
            meaning: "Seeds initialisation, crops and the generator's training noise.",
            why: "",
        },
        Key {
            name: "log_every",
            meaning: "Loss lines to the progress log every this many steps.",
            why: "",
        },
    ];

    /// The checks that need no data (the crop against the textures' size is checked by [`train`]).
    fn validate(&self) -> Result<()> {
        self.generator.validate()?;
        self.discriminator.validate()?;
        for (field, rate) in [("learning_rate", self.learning_rate), ("warmup_learning_rate", self.warmup_learning_rate)] {
            if !(rate.is_finite() && rate > 0.0) {
                return Err(Error::invalid(field, rate, "must be positive"));
            }
        }
        if !(0.0..=1.0).contains(&self.adversarial_warmup) {
            return Err(Error::invalid("adversarial_warmup", self.adversarial_warmup, "a fraction of steps in [0, 1]"));
        }
        if self.batch == 0 || self.critic_steps == 0 {
            return Err(Error::invalid("batch / critic_steps", format!("{} / {}", self.batch, self.critic_steps), "must be positive"));
        }
        Ok(())
    }
}

/// Losses of one step (the last critic step's D terms).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StepLosses {
    pub step: usize,
    /// D(fake) − D(real) + λ·GP + drift, summed over scales (0 during the warm-up).
    pub critic: f64,
    pub gradient_penalty: f64,
    /// −D(fake) summed over scales (0 during the warm-up).
    pub adversarial: f64,
    pub l1: f64,
    /// 0 when the perceptual term is off.
    pub vgg: f64,
}

pub struct TrainOutcome {
    pub resolver: SuperResolver,
    /// The critics' weights (not saved: inference needs G_Res only).
    pub critics: nn::VarStore,
    pub losses: Vec<StepLosses>,
}

/// Re-initialises every variable of `vs` from `rng` (weights uniform in ±1/√fan_in as torch's
/// default layers, biases zero), so a run depends on its seed only, not on what else used
/// torch's global generator (other threads, earlier calls).
fn init_seeded(vs: &nn::VarStore, rng: &mut SplitMix64) {
    let mut vars: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    tch::no_grad(|| {
        for (_, var) in vars {
            let size = var.size();
            let values: Vec<f32> = if size.len() >= 2 {
                let fan_in = (var.numel() / size[0] as usize).max(1) as f32;
                let bound = 1.0 / fan_in.sqrt();
                (0..var.numel()).map(|_| (rng.uniform() * 2.0 - 1.0) * bound).collect()
            } else {
                vec![0.0; var.numel()]
            };
            let src = Tensor::from_slice(&values).view(size.as_slice()).to_device(var.device());
            var.shallow_clone().copy_(&src);
        }
    });
}

/// The first step with critics and the adversarial term.
pub fn warmup_steps(cfg: &TrainConfig) -> usize {
    ((cfg.steps as f64 * cfg.adversarial_warmup).round() as usize).min(cfg.steps)
}

/// Per-sample interpolation weights ε for the gradient penalty, from `rng`.
fn draw_eps(rng: &mut SplitMix64, n: i64, device: Device) -> Tensor {
    let v: Vec<f32> = (0..n).map(|_| rng.uniform()).collect();
    Tensor::from_slice(&v).view([n, 1, 1, 1]).to_device(device)
}

/// WGAN-GP's penalty E[(‖∇ D(x̂)‖₂ − 1)²] at x̂ = ε·real + (1 − ε)·fake, with ε (N×1×1×1) given;
/// `critic` maps N×C×H×W to per-sample scores (any shape with N first; summed per sample).
pub fn gradient_penalty_at(critic: &dyn Fn(&Tensor) -> Tensor, real: &Tensor, fake: &Tensor, eps: &Tensor) -> Tensor {
    let keep: Tensor = eps.ones_like() - eps;
    let mixed: Tensor = eps * real.detach() + keep * fake.detach();
    let interp = mixed.detach().set_requires_grad(true);
    let score = critic(&interp);
    let n = score.size()[0];
    let per_sample = score.view([n, -1]).mean_dim(1, false, Kind::Float);
    let grads = Tensor::run_backward(&[per_sample.sum(Kind::Float)], &[&interp], true, true);
    let norm = grads[0].view([n, -1]).norm_scalaropt_dim(2.0, [1], false);
    (norm - 1.0).square().mean(Kind::Float)
}

/// [`gradient_penalty_at`] with ε drawn uniformly per sample (torch's seeded generator).
pub fn gradient_penalty(critic: &dyn Fn(&Tensor) -> Tensor, real: &Tensor, fake: &Tensor) -> Tensor {
    let eps = Tensor::rand([real.size()[0], 1, 1, 1], (Kind::Float, real.device()));
    gradient_penalty_at(critic, real, fake, &eps)
}

/// Draws a batch: A_up crops (bilinear from the low-resolution raster) and the same crops of
/// the ground truth, both N×3×crop×crop.
fn batch(pairs: &dyn AlbedoPairs, indices: &[usize], layout: &UvLayout, cfg: &TrainConfig, target: usize, rng: &mut SplitMix64, device: Device) -> Result<(Tensor, Tensor)> {
    let (mut ups, mut gts) = (Vec::new(), Vec::new());
    for _ in 0..cfg.batch {
        let i = indices[rng.below(indices.len())];
        let gt = pairs.texture(i)?;
        if gt.width != target || gt.height != target {
            return Err(Error::invalid(format!("texture of pair {i}"), format!("{}×{}", gt.width, gt.height), format!("expected {target}×{target}")));
        }
        let low = low_res_albedo(layout, &pairs.albedo(i)?, cfg.low_res)?;
        let (x0, y0) = (rng.below(target - cfg.crop + 1) as i64, rng.below(target - cfg.crop + 1) as i64);
        let c = cfg.crop as i64;
        let up = bilinear_upsample_tensor(&image_to_tensor(&low, device), target);
        ups.push(up.narrow(2, y0, c).narrow(3, x0, c));
        gts.push(image_to_tensor(&gt, device).narrow(2, y0, c).narrow(3, x0, c));
    }
    Ok((Tensor::cat(&ups, 0), Tensor::cat(&gts, 0)))
}

/// Trains G_Res on `pairs[indices]` in `layout`. `vgg_weights`: a VGG-19 safetensors file for
/// L_VGG (docs/vgg19.md); without one the perceptual term is off, which the log and the
/// resulting metadata say. `provenance` is recorded in the metadata.
#[allow(clippy::too_many_arguments)]
pub fn train(
    pairs: &dyn AlbedoPairs,
    indices: &[usize],
    layout: &UvLayout,
    cfg: &TrainConfig,
    vgg_weights: Option<&Path>,
    provenance: &str,
    device: Device,
    progress: &dyn Progress,
) -> Result<TrainOutcome> {
    let target = checked_target_size(pairs, indices, cfg)?;
    let mut rng = SplitMix64(cfg.seed);
    let vgg = perceptual_network(vgg_weights, device, progress)?;
    let mut meta = SrMeta::untrained(cfg.generator.clone(), cfg.low_res, target);
    meta.perceptual_loss = vgg.is_some();
    meta.vgg_weights = vgg_weights.map(|p| p.display().to_string());
    meta.seed = cfg.seed;
    meta.steps = cfg.steps;
    meta.provenance = format!("{provenance} ({} training pairs)", indices.len());
    meta.training = serde_json::to_value(cfg).expect("TrainConfig serialises");
    let resolver = SuperResolver::new(meta, device)?;
    let g = &resolver.generator;
    init_seeded(resolver.var_store(), &mut rng);
    g.shrink_output(cfg.generator.output_init_scale);
    let d_vs = nn::VarStore::new(device);
    let d = MultiScaleDiscriminator::new(&d_vs.root(), &cfg.discriminator);
    init_seeded(&d_vs, &mut rng);
    fix_linear_branch(&resolver, pairs, indices, layout, cfg, target, device, progress)?;
    let adam = nn::Adam { beta1: cfg.beta1, beta2: cfg.beta2, ..Default::default() };
    let mut opt_g = adam.build(resolver.var_store(), cfg.warmup_learning_rate)?;
    let mut opt_d = adam.build(&d_vs, cfg.learning_rate)?;

    let adversarial_from = warmup_steps(cfg);
    progress.message(&format!(
        "ground-truth terms only for steps 0..{adversarial_from} (learning rate {}), then adversarial weight {} (learning rate {})",
        cfg.warmup_learning_rate, cfg.adversarial_weight, cfg.learning_rate
    ));
    progress.start("train-albedo", cfg.steps as u64);
    let mut losses = Vec::with_capacity(cfg.steps);
    let data = Batches { pairs, indices, layout, cfg, target, device };
    for step in 0..cfg.steps {
        check(progress)?;
        let mut l = StepLosses { step, ..Default::default() };
        let adversarial = step >= adversarial_from;
        if step == adversarial_from {
            opt_g.set_lr(cfg.learning_rate);
        }
        for _ in 0..if adversarial { cfg.critic_steps } else { 0 } {
            (l.critic, l.gradient_penalty) = critic_step(&data, g, &d, &mut opt_d, &mut rng)?;
        }
        (l.l1, l.adversarial, l.vgg) = generator_step(&data, g, &d, vgg.as_ref(), adversarial, &mut opt_g, &mut rng)?;
        for (name, v) in [("critic", l.critic), ("adversarial", l.adversarial), ("L1", l.l1), ("VGG", l.vgg)] {
            if !v.is_finite() {
                return Err(Error::invalid(format!("{name} loss at step {step}"), v, "training diverged; lower learning_rate or adversarial_weight"));
            }
        }
        if cfg.log_every > 0 && (step % cfg.log_every == 0 || step + 1 == cfg.steps) {
            progress.message(&format!(
                "step {step}: critic {:.4} (GP {:.4}), adversarial {:.4}, L1 {:.5}, VGG {:.4}",
                l.critic, l.gradient_penalty, l.adversarial, l.l1, l.vgg
            ));
        }
        losses.push(l);
        progress.advance(1);
    }
    Ok(TrainOutcome { resolver, critics: d_vs, losses })
}

/// The texture side training works at (the config's, else the first pair's), after checking
/// the pairs asked for and every setting [`train`] depends on.
fn checked_target_size(pairs: &dyn AlbedoPairs, indices: &[usize], cfg: &TrainConfig) -> Result<usize> {
    if indices.is_empty() {
        return Err(Error::invalid("training pairs", 0, "need at least one (albedo, texture) pair"));
    }
    cfg.validate()?;
    for &i in indices {
        if i >= pairs.len() {
            return Err(Error::invalid("training pair index", i, format!("only {} pairs", pairs.len())));
        }
    }
    let target = if cfg.target_size == 0 { pairs.texture(indices[0])?.width } else { cfg.target_size };
    if cfg.crop == 0 || cfg.crop > target || cfg.crop % cfg.generator.size_multiple() != 0 {
        return Err(Error::invalid("crop", cfg.crop, format!("must be a multiple of {} no larger than the {target}² texture", cfg.generator.size_multiple())));
    }
    Ok(target)
}

/// VGG-19 for L_VGG when weights are given; the log says which way it went.
fn perceptual_network(vgg_weights: Option<&Path>, device: Device, progress: &dyn Progress) -> Result<Option<vgg19::Vgg19>> {
    match vgg_weights {
        Some(p) => {
            progress.message(&format!("perceptual loss L_VGG on, VGG-19 weights from {}", p.display()));
            Ok(Some(vgg19::load(p, &vgg19::Config::default(), device)?))
        }
        None => {
            progress.message("warning: no VGG-19 weights given: training without the perceptual loss L_VGG (see docs/vgg19.md)");
            Ok(None)
        }
    }
}

/// With a linear branch and `linear_fit_pairs` > 0: the branch's filter fitted by least squares
/// on evenly spread training pairs, then frozen.
#[allow(clippy::too_many_arguments)]
fn fix_linear_branch(resolver: &SuperResolver, pairs: &dyn AlbedoPairs, indices: &[usize], layout: &UvLayout, cfg: &TrainConfig, target: usize, device: Device, progress: &dyn Progress) -> Result<()> {
    let (Some((weight, bias)), true) = (resolver.generator.linear_branch(), cfg.linear_fit_pairs > 0) else {
        return Ok(());
    };
    let n = cfg.linear_fit_pairs.min(indices.len());
    let chosen: Vec<usize> = (0..n).map(|j| indices[j * indices.len() / n]).collect();
    let f = fit_linear_filter(pairs, &chosen, layout, cfg.low_res, target, cfg.generator.linear_kernel, cfg.linear_fit_ridge, progress)?;
    tch::no_grad(|| {
        weight.shallow_clone().copy_(&f.weight.to_device(device));
        bias.shallow_clone().copy_(&f.bias.to_device(device));
    });
    let _ = weight.shallow_clone().set_requires_grad(false);
    let _ = bias.shallow_clone().set_requires_grad(false);
    progress.message(&format!("linear branch ({0}×{0}) fitted by least squares on {n} pairs ({1} texels), then fixed", cfg.generator.linear_kernel, f.rows));
    Ok(())
}

/// Where [`batch`] draws from.
struct Batches<'a> {
    pairs: &'a dyn AlbedoPairs,
    indices: &'a [usize],
    layout: &'a UvLayout,
    cfg: &'a TrainConfig,
    target: usize,
    device: Device,
}

impl Batches<'_> {
    fn draw(&self, rng: &mut SplitMix64) -> Result<(Tensor, Tensor)> {
        batch(self.pairs, self.indices, self.layout, self.cfg, self.target, rng, self.device)
    }
}

/// One critic update (WGAN-GP with drift, every scale): its loss and gradient penalty.
fn critic_step(data: &Batches, g: &super_resolution::Generator, d: &MultiScaleDiscriminator, opt_d: &mut nn::Optimizer, rng: &mut SplitMix64) -> Result<(f64, f64)> {
    let (cfg, device) = (data.cfg, data.device);
    let (a_up, gt) = data.draw(rng)?;
    let noise_seed = rng.next_u64();
    let fake = tch::no_grad(|| g.forward_with_noise(&a_up, noise_seed));
    let mut loss_d = Tensor::zeros([], (Kind::Float, device));
    let mut gp_sum = Tensor::zeros([], (Kind::Float, device));
    for p in 0..d.scales() {
        let real_score = d.forward_scale(p, Some(&a_up), &gt);
        let fake_score = d.forward_scale(p, Some(&a_up), &fake);
        let critic = |x: &Tensor| d.forward_scale(p, Some(&a_up), x);
        let gp = gradient_penalty_at(&critic, &gt, &fake, &draw_eps(rng, cfg.batch as i64, device));
        loss_d = loss_d + fake_score.mean(Kind::Float) - real_score.mean(Kind::Float)
            + &gp * cfg.gradient_penalty_weight
            + real_score.square().mean(Kind::Float) * cfg.drift_weight;
        gp_sum = gp_sum + gp.detach();
    }
    opt_d.backward_step(&loss_d);
    Ok((loss_d.double_value(&[]), gp_sum.double_value(&[])))
}

/// One generator update: L1, then (past the warm-up) the adversarial term and, with VGG
/// weights, the perceptual one; returns (L1, adversarial, VGG), 0 for terms that are off.
#[allow(clippy::too_many_arguments)]
fn generator_step(data: &Batches, g: &super_resolution::Generator, d: &MultiScaleDiscriminator, vgg: Option<&vgg19::Vgg19>, adversarial: bool, opt_g: &mut nn::Optimizer, rng: &mut SplitMix64) -> Result<(f64, f64, f64)> {
    let (cfg, device) = (data.cfg, data.device);
    let (a_up, gt) = data.draw(rng)?;
    let fake = g.forward_with_noise(&a_up, rng.next_u64());
    let l1 = (&fake - &gt).abs().mean(Kind::Float);
    let mut loss_g = &l1 * cfg.l1_weight;
    let (mut adversarial_loss, mut vgg_loss) = (0.0, 0.0);
    if adversarial {
        let adv = d.forward(Some(&a_up), &fake).iter().map(|s| -s.mean(Kind::Float)).fold(Tensor::zeros([], (Kind::Float, device)), |a, b| a + b);
        adversarial_loss = adv.double_value(&[]);
        loss_g = loss_g + adv * cfg.adversarial_weight;
    }
    if let Some(v) = vgg {
        let lv = v.perceptual_loss(&fake, &gt);
        vgg_loss = lv.double_value(&[]);
        loss_g = loss_g + lv * cfg.vgg_weight;
    }
    opt_g.backward_step(&loss_g);
    Ok((l1.double_value(&[]), adversarial_loss, vgg_loss))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::io::image::Rgb32Image;
    use crate::texture::pairs::InMemoryPairs;
    use crate::progress::Silent;
    use crate::texture::uv_raster::tests::grid_layout;

    /// `n` procedural pairs on a grid layout: smooth colour fields with sharp-edged spots the
    /// low-resolution raster blurs, textures `size`².
    pub fn procedural_pairs(n: usize, size: usize, seed: u64) -> (UvLayout, InMemoryPairs) {
        let layout = grid_layout(24, 0.02, 0.98);
        let mut rng = SplitMix64(seed);
        let mut pairs = Vec::new();
        for _ in 0..n {
            let base = [0.3 + 0.4 * (rng.below(100) as f32 / 100.0), 0.25, 0.2 + 0.2 * (rng.below(100) as f32 / 100.0)];
            let spots: Vec<(f32, f32, f32)> = (0..12).map(|_| (rng.below(1000) as f32 / 1000.0, rng.below(1000) as f32 / 1000.0, 0.04 + rng.below(60) as f32 / 1000.0)).collect();
            let field = |u: f32, v: f32| -> [f32; 3] {
                let dark = spots.iter().any(|&(cu, cv, r)| (u - cu).powi(2) + (v - cv).powi(2) < r * r);
                let k = if dark { 0.4 } else { 1.0 };
                [base[0] * k * (0.8 + 0.2 * u), base[1] * k * (0.8 + 0.2 * v), base[2] * k]
            };
            let mut tex = Rgb32Image::new(size, size);
            for y in 0..size {
                for x in 0..size {
                    let (u, v) = ((x as f32 + 0.5) / size as f32, 1.0 - (y as f32 + 0.5) / size as f32);
                    tex.set_pixel(x, y, field(u, v));
                }
            }
            let albedo = layout.uvs.iter().flat_map(|uv| field(uv[0], uv[1])).collect();
            pairs.push((albedo, tex));
        }
        (layout, InMemoryPairs { pairs })
    }

    pub fn tiny_config(steps: usize) -> TrainConfig {
        TrainConfig {
            generator: super_resolution::Config::tiny(),
            discriminator: patch_discriminator::Config::tiny(),
            low_res: 16,
            crop: 32,
            batch: 2,
            steps,
            log_every: 0,
            ..Default::default()
        }
    }

    #[test]
    fn penalty_of_a_linear_critic_is_its_gradient_norm_minus_one_squared() {
        // D(x) = Σ w·x has ∇D = w everywhere: penalty (‖w‖ − 1)², here ‖w‖ = 3.
        let w = Tensor::full([1, 3, 2, 2], 3.0 / 12f64.sqrt(), (Kind::Float, Device::Cpu));
        let critic = |x: &Tensor| (x * &w).sum_dim_intlist(&[1i64, 2, 3][..], false, Kind::Float);
        let real = Tensor::rand([4, 3, 2, 2], (Kind::Float, Device::Cpu));
        let fake = Tensor::rand([4, 3, 2, 2], (Kind::Float, Device::Cpu));
        let norm = w.square().sum(Kind::Float).sqrt().double_value(&[]);
        assert!((norm - 3.0).abs() < 1e-5);
        let gp = gradient_penalty(&critic, &real, &fake).double_value(&[]);
        assert!((gp - 4.0).abs() < 1e-4, "{gp}");
    }

    #[test]
    fn penalty_is_taken_at_the_interpolates() {
        // D(x) = ½‖x‖² has ∇D(x̂) = x̂: the penalty reveals where it was evaluated.
        let critic = |x: &Tensor| (x.square() * 0.5).sum_dim_intlist(&[1i64, 2, 3][..], false, Kind::Float);
        let real = Tensor::full([2, 1, 1, 4], 1.0, (Kind::Float, Device::Cpu));
        let fake = Tensor::full([2, 1, 1, 4], 3.0, (Kind::Float, Device::Cpu));
        let eps = Tensor::from_slice(&[0.25f32, 1.0]).view([2, 1, 1, 1]);
        // x̂ = 0.25·1 + 0.75·3 = 2.5 → ‖x̂‖ = 5; x̂ = 1 → ‖x̂‖ = 2. Mean of (5−1)², (2−1)².
        let gp = gradient_penalty_at(&critic, &real, &fake, &eps).double_value(&[]);
        assert!((gp - (16.0 + 1.0) / 2.0).abs() < 1e-4, "{gp}");
    }

    #[test]
    fn short_adversarial_run_updates_both_networks_and_stays_finite() {
        let (layout, pairs) = procedural_pairs(3, 64, 5);
        // Step 0 is the L1 warm-up (no critic, no adversarial term), steps 1 and 2 adversarial.
        let cfg = TrainConfig { adversarial_warmup: 1.0 / 3.0, ..tiny_config(3) };
        assert_eq!(warmup_steps(&cfg), 1);
        // The initial weights, drawn as `train` draws them.
        let mut rng = SplitMix64(cfg.seed);
        let vs_before = SuperResolver::new(SrMeta::untrained(cfg.generator.clone(), cfg.low_res, 64), Device::Cpu).unwrap();
        init_seeded(vs_before.var_store(), &mut rng);
        vs_before.generator.shrink_output(cfg.generator.output_init_scale);
        let d_before = nn::VarStore::new(Device::Cpu);
        let _ = MultiScaleDiscriminator::new(&d_before.root(), &cfg.discriminator);
        init_seeded(&d_before, &mut rng);
        let out = train(&pairs, &[0, 1, 2], &layout, &cfg, None, "procedural test", Device::Cpu, &Silent).unwrap();
        assert_eq!(out.losses.len(), 3);
        for l in &out.losses {
            assert!([l.critic, l.gradient_penalty, l.adversarial, l.l1].iter().all(|v| v.is_finite()), "{l:?}");
        }
        assert!(out.losses[0].critic == 0.0 && out.losses[0].adversarial == 0.0, "{:?}", out.losses[0]);
        assert!(out.losses[1..].iter().all(|l| l.critic != 0.0 && l.adversarial != 0.0 && l.gradient_penalty > 0.0), "{:?}", out.losses);
        // G changed from its seeded initialisation.
        let before = vs_before.var_store().variables();
        let moved = out.resolver.var_store().variables().iter().any(|(n, t)| !t.allclose(&before[n], 0.0, 0.0, false));
        assert!(moved, "generator parameters did not change");
        let before = d_before.variables();
        let after = out.critics.variables();
        assert_eq!(before.len(), after.len());
        let changed = after.iter().filter(|(n, t)| !t.allclose(&before[*n], 0.0, 0.0, false)).count();
        assert!(changed * 2 >= after.len(), "only {changed} of {} critic tensors changed", after.len());
        assert!(!out.resolver.meta.perceptual_loss && out.resolver.meta.vgg_weights.is_none());
        assert_eq!(out.resolver.meta.seed, cfg.seed);
    }

    #[test]
    fn critic_parameters_change_under_its_own_step() {
        // The D update of `train`, isolated: one Adam step on the WGAN-GP critic loss.
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let d = MultiScaleDiscriminator::new(&vs.root(), &patch_discriminator::Config::tiny());
        let before: Vec<Tensor> = vs.trainable_variables().iter().map(|t| t.copy()).collect();
        let mut opt = nn::Adam::default().build(&vs, 1e-4).unwrap();
        let (c, real, fake) = (Tensor::rand([2, 3, 32, 32], (Kind::Float, Device::Cpu)), Tensor::rand([2, 3, 32, 32], (Kind::Float, Device::Cpu)), Tensor::rand([2, 3, 32, 32], (Kind::Float, Device::Cpu)));
        let critic = |x: &Tensor| d.forward_scale(1, Some(&c), x);
        let loss = d.forward_scale(0, Some(&c), &fake).mean(Kind::Float) - d.forward_scale(0, Some(&c), &real).mean(Kind::Float) + gradient_penalty(&critic, &real, &fake) * 10.0;
        opt.backward_step(&loss);
        let after = vs.trainable_variables();
        let changed = before.iter().zip(&after).filter(|(a, b)| !a.allclose(b, 0.0, 0.0, false)).count();
        assert!(changed >= after.len() / 2, "{changed} of {} critic tensors changed", after.len());
    }

    #[test]
    fn perceptual_term_is_used_and_recorded() {
        let dir = tempfile::tempdir().unwrap();
        let vgg = dir.path().join("vgg.safetensors");
        crate::model::vgg19::tests::write_random_vgg(&vgg, 1);
        let (layout, pairs) = procedural_pairs(1, 32, 9);
        let cfg = TrainConfig { vgg_weight: 1.0, batch: 1, ..tiny_config(1) };
        let a = train(&pairs, &[0], &layout, &cfg, Some(&vgg), "test", Device::Cpu, &Silent).unwrap();
        assert!(a.resolver.meta.perceptual_loss);
        assert_eq!(a.resolver.meta.vgg_weights.as_deref(), Some(vgg.to_str().unwrap()));
        assert!(a.losses.iter().all(|l| l.vgg.is_finite() && l.vgg > 0.0));
    }

    #[test]
    fn same_seed_same_weights() {
        let (layout, pairs) = procedural_pairs(2, 64, 9);
        let cfg = tiny_config(2);
        let a = train(&pairs, &[0, 1], &layout, &cfg, None, "test", Device::Cpu, &Silent).unwrap();
        let b = train(&pairs, &[0, 1], &layout, &cfg, None, "test", Device::Cpu, &Silent).unwrap();
        let c = train(&pairs, &[0, 1], &layout, &TrainConfig { seed: 1, ..cfg }, None, "test", Device::Cpu, &Silent).unwrap();
        assert_ne!(a.losses, c.losses, "another seed, another run");
        let bv = b.resolver.var_store().variables();
        for (n, t) in a.resolver.var_store().variables() {
            assert!(t.allclose(&bv[&n], 0.0, 0.0, false), "{n} differs between runs with one seed");
        }
        assert_eq!(a.losses, b.losses);
    }
}

#[cfg(test)]
mod quality_tests {
    use super::tests::procedural_pairs;
    use super::*;
    use crate::progress::Silent;
    use crate::texture::quality::evaluate;

    /// The quality bar on procedural faces-like textures (sharp spots the 16² raster blurs):
    /// after a short training, held-out pairs beat bilinear in PSNR and regain high frequencies.
    /// Minutes on 2 shared cores: run with `cargo test --release -p sdfm -- --ignored quality_tests --nocapture`
    /// (`SDFM_QUALITY_STEPS`, `SDFM_QUALITY_CROPS=<dir>` to keep the crops).
    #[test]
    #[ignore = "trains for minutes on 2 cores; the quality-bar measurement"]
    fn super_resolution_beats_bilinear_on_held_out_procedural_textures() {
        let (layout, pairs) = procedural_pairs(8, 64, 21);
        let cfg = TrainConfig {
            generator: super_resolution::Config { base_channels: 8, max_channels: 32, downsamplings: 2, residual_blocks: 2, ..Default::default() },
            discriminator: patch_discriminator::Config { base_channels: 8, max_channels: 32, layers: 2, ..Default::default() },
            low_res: 16,
            crop: 64,
            batch: 2,
            steps: std::env::var("SDFM_QUALITY_STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(120),
            learning_rate: 1e-3,
            adversarial_weight: 0.01,
            log_every: 0,
            ..Default::default()
        };
        let out = train(&pairs, &[0, 1, 2, 3, 4, 5], &layout, &cfg, None, "procedural quality test", Device::Cpu, &Silent).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let crops = std::env::var("SDFM_QUALITY_CROPS").map(std::path::PathBuf::from).unwrap_or_else(|_| dir.path().to_path_buf());
        let r = evaluate(&out.resolver, &pairs, &[6, 7], &layout, Some(&crops), 48, &Silent).unwrap();
        eprintln!("{}", r.summary());
        assert_eq!(r.crops.len(), 2);
        assert!(crate::io::image::read_png(&r.crops[0]).unwrap().width == 48 * 3);
        assert!(r.passes(), "{}", r.summary());
    }
}

#[cfg(test)]
mod dataset_tests {
    use super::tests::{procedural_pairs, tiny_config};
    use super::*;
    use crate::dataset::{Dataset, Split};
    use crate::texture::pairs::{dataset_layout, DatasetPairs};
    use crate::dataset::{DatasetHeader, DatasetMeta, DatasetWriter, Sample, Splits, Unit};
    use crate::io::image::to_srgb8;
    use crate::progress::Silent;

    #[test]
    fn trains_and_reports_from_a_dataset_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.sdfmdata");
        let (layout, pairs) = procedural_pairs(3, 32, 4);
        let v = layout.uvs.len();
        let reference: Vec<[f32; 3]> = layout.uvs.iter().map(|uv| [uv[0], uv[1], 0.0]).collect();
        let mean = vec![[0.3f32; 3]; v];
        let meta = DatasetMeta::new(Unit::Mm, vec!["smile".into()], vec!["a".into(), "b".into(), "c".into()], Splits { train: vec![0, 1], validation: vec![], test: vec![2] });
        let header = DatasetHeader {
            meta,
            reference: reference.clone(),
            mean_albedo: Some(mean),
            triangles: layout.triangles.clone(),
            uvs: layout.uvs.clone(),
            triangle_uvs: layout.triangle_uvs.clone(),
            landmark_vertices: None,
            sample_count: 3,
            texture_count: 3,
            texture_size: 32,
        };
        let mut w = DatasetWriter::create(&path, header).unwrap();
        for (s, (albedo, tex)) in pairs.pairs.iter().enumerate() {
            let a: Vec<[f32; 3]> = albedo.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
            let t = to_srgb8(tex);
            w.push(&Sample {
                subject: s as u32,
                sequence: -1,
                frame: -1,
                blendweights: &[0.0],
                positions: &reference,
                albedo: Some(&a),
                linear_fit_residual: 0.0,
                landmarks: None,
                camera: None,
                texture: Some(&t),
            })
            .unwrap();
        }
        w.finish().unwrap();

        let ds = Dataset::open(&path).unwrap();
        let train_pairs = DatasetPairs::new(&ds, Split::Train).unwrap();
        assert_eq!(train_pairs.samples, vec![0, 1]);
        // Per-vertex albedo comes back as mean + delta, textures decoded from sRGB to linear.
        let a0 = train_pairs.albedo(0).unwrap();
        assert!(a0.iter().zip(&pairs.pairs[0].0).all(|(x, y)| (x - y).abs() < 1e-5));
        let t0 = train_pairs.texture(0).unwrap();
        assert!(crate::texture::quality::psnr(&t0, &pairs.pairs[0].1, None).unwrap() > 45.0);
        let out = train(&train_pairs, &[0, 1], &train_pairs.layout().unwrap(), &tiny_config(2), None, "dataset test", Device::Cpu, &Silent).unwrap();
        assert_eq!(out.resolver.meta.target_size, 32);
        let test = DatasetPairs::new(&ds, Split::Test).unwrap();
        let r = crate::texture::quality::evaluate(&out.resolver, &test, &[0], &dataset_layout(&ds).unwrap(), Some(dir.path()), 16, &Silent).unwrap();
        assert_eq!(r.samples.len(), 1);
        assert!(r.psnr_sr.is_finite() && r.psnr_bilinear.is_finite());
        assert!(dir.path().join("crop_0000.png").exists());
    }
}
