//! D (paper eq. 5): the joint decoder on [z_id, z_exp] → per-vertex displacements w.r.t. R and
//! albedo deltas w.r.t. the mean albedo (both normalised).
//!
//! Split for interactive use: the first layer W·[z_id, z_exp] + b is stored as W_id·z_id + b
//! (`input_id`) plus W_exp·z_exp (`input_exp`), so a face's identity part is computed once and a
//! slider change runs only E_exp and the rest; the output layer is two heads (`geometry`,
//! `albedo`), so the slider path decodes geometry alone. With `Architecture::linear_shortcuts`,
//! W_sid·z_id + W_sexp·z_exp is added to the last hidden activation; the identity's share is
//! cached with the first layer's. With `Architecture::bilinear_rank` k, a bilinear term
//! W_bil·(z_id ⊗ P·z_exp) is added there as well, so how an expression moves a face can depend on
//! the identity smoothly; its identity share (W_bil contracted with z_id) is cached too, so a
//! frame only multiplies it by P·z_exp.

use super::config::Architecture;
use super::residual::{glorot_linear, leaky_relu};
use tch::nn::{self, Module};
use tch::Tensor;

pub struct Decoder {
    /// n_id → widths[0], with the first layer's bias.
    pub input_id: nn::Linear,
    /// n_exp → widths[0], no bias.
    pub input_exp: nn::Linear,
    /// widths[i-1] → widths[i].
    pub hidden: Vec<nn::Linear>,
    /// n_id → widths.last and n_exp → widths.last, no bias: the linear shortcuts.
    pub shortcut_id: Option<nn::Linear>,
    pub shortcut_exp: Option<nn::Linear>,
    /// The bilinear term, with `Architecture::bilinear_rank` k > 0.
    pub bilinear: Option<Bilinear>,
    /// widths.last → V·3 displacements.
    pub geometry: nn::Linear,
    /// widths.last → V·3 albedo deltas, when the model has albedo.
    pub albedo: Option<nn::Linear>,
    slope: f64,
}

impl Decoder {
    pub fn new(vs: &nn::Path, cfg: &Architecture, vertex_count: usize, has_albedo: bool) -> Self {
        let w = &cfg.decoder_widths;
        // Glorot over the whole first layer: its fan-in is n_id + n_exp.
        let fan_in = cfg.n_id + cfg.n_exp;
        let hidden = w.windows(2).enumerate().map(|(i, p)| glorot_linear(&(vs / "hidden" / i), p[0], p[1], p[0], true)).collect();
        let last = *w.last().expect("validated: at least one width");
        let out = vertex_count * 3;
        Decoder {
            input_id: glorot_linear(&(vs / "input_id"), cfg.n_id, w[0], fan_in, true),
            input_exp: glorot_linear(&(vs / "input_exp"), cfg.n_exp, w[0], fan_in, false),
            shortcut_id: cfg.linear_shortcuts.then(|| glorot_linear(&(vs / "shortcut_id"), cfg.n_id, last, fan_in, false)),
            shortcut_exp: cfg.linear_shortcuts.then(|| glorot_linear(&(vs / "shortcut_exp"), cfg.n_exp, last, fan_in, false)),
            bilinear: (cfg.bilinear_rank > 0).then(|| Bilinear::new(vs, cfg, last)),
            hidden,
            geometry: glorot_linear(&(vs / "geometry"), last, out, last, true),
            albedo: has_albedo.then(|| glorot_linear(&(vs / "albedo"), last, out, last, true)),
            slope: cfg.leaky_slope,
        }
    }

    /// The cacheable identity part (B or 1 rows): W_id·z_id + b of the first layer, followed by
    /// W_sid·z_id (widths.last columns) when the model has shortcuts, and by the bilinear term's
    /// identity share (widths.last · k columns) when it has one.
    pub fn identity_part(&self, z_id: &Tensor) -> Tensor {
        self.identity_part_of(z_id, z_id)
    }

    /// [`Self::identity_part`] with the trunk's first layer reading `trunk_z_id`, and the shortcut
    /// and the bilinear term reading `z_id` (they differ only under `Training::trunk_identity_noise`).
    fn identity_part_of(&self, trunk_z_id: &Tensor, z_id: &Tensor) -> Tensor {
        let mut parts = vec![self.input_id.forward(trunk_z_id)];
        if let Some(s) = &self.shortcut_id {
            parts.push(s.forward(z_id));
        }
        if let Some(b) = &self.bilinear {
            parts.push(b.identity_share(z_id));
        }
        Tensor::cat(&parts, 1)
    }

    /// The last hidden activation from a (cached) identity part and z_exp (B × n_exp); an identity
    /// part with one row broadcasts over the batch.
    pub fn trunk(&self, identity_part: &Tensor, z_exp: &Tensor) -> Tensor {
        let first_width = self.input_exp.ws.size()[0];
        let first = identity_part.narrow(1, 0, first_width);
        let mut h = leaky_relu(&(self.input_exp.forward(z_exp) + first), self.slope);
        for layer in &self.hidden {
            h = leaky_relu(&layer.forward(&h), self.slope);
        }
        let last_width = h.size()[1];
        if let Some(s) = &self.shortcut_exp {
            h = h + s.forward(z_exp) + identity_part.narrow(1, first_width, last_width);
        }
        if let Some(b) = &self.bilinear {
            let width = last_width * b.rank();
            h = h + b.apply(&identity_part.narrow(1, identity_part.size()[1] - width, width), z_exp);
        }
        h
    }

    /// Normalised displacements, B × V·3.
    pub fn geometry(&self, h: &Tensor) -> Tensor {
        self.geometry.forward(h)
    }

    /// Normalised albedo deltas, B × V·3 (`None` without albedo).
    pub fn albedo(&self, h: &Tensor) -> Option<Tensor> {
        self.albedo.as_ref().map(|a| a.forward(h))
    }

    pub fn forward(&self, z_id: &Tensor, z_exp: &Tensor) -> (Tensor, Option<Tensor>) {
        self.forward_with_trunk_noise(z_id, z_exp, None)
    }

    /// [`Self::forward`] with `trunk_noise` (B × n_id) added to the trunk's copy of z_id only
    /// (`Training::trunk_identity_noise`); the shortcut's copy stays clean.
    pub fn forward_with_trunk_noise(&self, z_id: &Tensor, z_exp: &Tensor, trunk_noise: Option<&Tensor>) -> (Tensor, Option<Tensor>) {
        let part = match trunk_noise {
            Some(noise) => self.identity_part_of(&(z_id + noise), z_id),
            None => self.identity_part(z_id),
        };
        let h = self.trunk(&part, z_exp);
        (self.geometry(&h), self.albedo(&h))
    }
}

/// W_bil·(z_id ⊗ P·z_exp), added to the decoder's last hidden layer (`Architecture::bilinear_rank`).
pub struct Bilinear {
    /// P, n_exp → k, no bias: each expression's mixing weights.
    pub exp: nn::Linear,
    /// W_bil, n_id·k → widths.last, no bias; column a·k + j pairs z_id[a] with (P·z_exp)[j].
    pub out: nn::Linear,
}

impl Bilinear {
    fn new(vs: &nn::Path, cfg: &Architecture, last: usize) -> Self {
        let (k, n) = (cfg.bilinear_rank, cfg.n_id * cfg.bilinear_rank);
        Bilinear { exp: glorot_linear(&(vs / "bilinear_exp"), cfg.n_exp, k, cfg.n_exp, false), out: glorot_linear(&(vs / "bilinear"), n, last, n, false) }
    }

    /// k.
    pub fn rank(&self) -> i64 {
        self.exp.ws.size()[0]
    }

    /// W_bil contracted with z_id (B × n_id): B × (widths.last · k), row-major per unit.
    pub fn identity_share(&self, z_id: &Tensor) -> Tensor {
        let (last, k) = (self.out.ws.size()[0], self.rank());
        let w = self.out.ws.view([last, -1, k]).permute([1, 0, 2]).reshape([-1, last * k]);
        z_id.matmul(&w)
    }

    /// Σ_j (P·z_exp)_j · share_j, B × widths.last; a one-row share broadcasts over the batch.
    fn apply(&self, share: &Tensor, z_exp: &Tensor) -> Tensor {
        let share = share.reshape([share.size()[0], -1, self.rank()]);
        share.matmul(&self.exp.forward(z_exp).unsqueeze(2)).squeeze_dim(2)
    }
}
