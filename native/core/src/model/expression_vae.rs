//! E_exp (paper eq. 3–4): the expression encoder on the blendweight vector b (any length E) to
//! q(z_exp) with n_exp dimensions.

use super::config::Architecture;
use super::gaussian::DiagonalGaussian;
use super::residual::ResidualEncoder;
use tch::{nn, Tensor};

pub struct ExpressionEncoder {
    pub encoder: ResidualEncoder,
    pub expression_count: usize,
}

impl ExpressionEncoder {
    pub fn new(vs: &nn::Path, cfg: &Architecture, expression_count: usize) -> Self {
        ExpressionEncoder {
            encoder: ResidualEncoder::new(vs, expression_count, cfg.n_exp, cfg.encoder_residual_layers, cfg.n_exp, cfg.leaky_slope, cfg.linear_shortcuts),
            expression_count,
        }
    }

    /// `b`: B × E blendweights.
    pub fn forward(&self, b: &Tensor) -> DiagonalGaussian {
        self.encoder.forward(b)
    }

    pub fn mean(&self, b: &Tensor) -> Tensor {
        self.encoder.mean(b)
    }
}
