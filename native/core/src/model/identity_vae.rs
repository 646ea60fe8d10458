//! E_id (paper eq. 1–2): the identity encoder on a subject's NEUTRAL only — mean-subtracted
//! neutral displacements and, when the model has albedo, neutral albedo deltas, both normalised —
//! to q(z_id) with n_id dimensions.

use super::config::Architecture;
use super::gaussian::DiagonalGaussian;
use super::residual::ResidualEncoder;
use tch::{nn, Tensor};

pub struct IdentityEncoder {
    pub encoder: ResidualEncoder,
    /// V·3 (geometry) + V·3 (albedo, when present).
    pub input_dim: usize,
}

impl IdentityEncoder {
    pub fn new(vs: &nn::Path, cfg: &Architecture, vertex_count: usize, has_albedo: bool) -> Self {
        let input_dim = vertex_count * 3 * if has_albedo { 2 } else { 1 };
        IdentityEncoder {
            encoder: ResidualEncoder::new(vs, input_dim, cfg.n_id, cfg.encoder_residual_layers, cfg.n_id, cfg.leaky_slope, cfg.linear_shortcuts),
            input_dim,
        }
    }

    /// `x`: B × input_dim, the normalised neutral displacements (then albedo deltas).
    pub fn forward(&self, x: &Tensor) -> DiagonalGaussian {
        self.encoder.forward(x)
    }

    pub fn mean(&self, x: &Tensor) -> Tensor {
        self.encoder.mean(x)
    }
}
