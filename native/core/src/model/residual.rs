//! Fully connected building blocks of the encoders and the decoder: Glorot-initialised linear
//! layers, the leaky ReLU, and the residual layer x + lrelu(W·x + b).

use tch::nn::{self, Init, Module};
use tch::Tensor;

/// Glorot (Xavier) uniform bound for a layer with these fan-in and fan-out (Glorot & Bengio 2010).
pub fn glorot_bound(fan_in: usize, fan_out: usize) -> f64 {
    (6.0 / (fan_in + fan_out) as f64).sqrt()
}

/// A linear layer `in_dim → out_dim` with Glorot-uniform weights (bound computed from
/// `fan_in`, which callers splitting one layer into parts set to the whole layer's fan-in) and
/// zero bias.
pub fn glorot_linear(vs: &nn::Path, in_dim: usize, out_dim: usize, fan_in: usize, bias: bool) -> nn::Linear {
    let a = glorot_bound(fan_in, out_dim);
    nn::linear(
        vs,
        in_dim as i64,
        out_dim as i64,
        nn::LinearConfig { ws_init: Init::Uniform { lo: -a, up: a }, bs_init: Some(Init::Const(0.0)), bias },
    )
}

/// max(x, slope·x): leaky ReLU with a chosen slope (tch's `leaky_relu` fixes it at 0.01).
pub fn leaky_relu(x: &Tensor, slope: f64) -> Tensor {
    x.maximum(&(x * slope))
}

/// One residual layer of constant width.
pub struct ResidualBlock {
    pub fc: nn::Linear,
    slope: f64,
}

impl ResidualBlock {
    pub fn new(vs: &nn::Path, width: usize, slope: f64) -> Self {
        ResidualBlock { fc: glorot_linear(&(vs / "fc"), width, width, width, true), slope }
    }

    pub fn forward(&self, x: &Tensor) -> Tensor {
        x + leaky_relu(&self.fc.forward(x), self.slope)
    }
}

/// A fully connected encoder: input layer to `width` (leaky ReLU), `layers` residual layers of
/// that width, then μ and log σ² heads of size `latent` (not activated, paper §3.3); optionally
/// a linear shortcut input → μ (`Config::linear_shortcuts`).
pub struct ResidualEncoder {
    pub input: nn::Linear,
    pub blocks: Vec<ResidualBlock>,
    pub mu: nn::Linear,
    pub logvar: nn::Linear,
    /// in_dim → latent, no bias, added to μ.
    pub shortcut: Option<nn::Linear>,
    slope: f64,
}

impl ResidualEncoder {
    pub fn new(vs: &nn::Path, in_dim: usize, width: usize, layers: usize, latent: usize, slope: f64, shortcut: bool) -> Self {
        let blocks = (0..layers).map(|i| ResidualBlock::new(&(vs / "blocks" / i), width, slope)).collect();
        ResidualEncoder {
            input: glorot_linear(&(vs / "input"), in_dim, width, in_dim, true),
            blocks,
            mu: glorot_linear(&(vs / "mu"), width, latent, width, true),
            logvar: glorot_linear(&(vs / "logvar"), width, latent, width, true),
            shortcut: shortcut.then(|| glorot_linear(&(vs / "shortcut"), in_dim, latent, in_dim, false)),
            slope,
        }
    }

    /// The last residual layer's activation.
    fn features(&self, x: &Tensor) -> Tensor {
        let mut h = leaky_relu(&self.input.forward(x), self.slope);
        for b in &self.blocks {
            h = b.forward(&h);
        }
        h
    }

    fn mu_of(&self, x: &Tensor, h: &Tensor) -> Tensor {
        match &self.shortcut {
            Some(s) => self.mu.forward(h) + s.forward(x),
            None => self.mu.forward(h),
        }
    }

    /// (μ, log σ²) of q(z | x) for a batch `x` (B × in_dim).
    pub fn forward(&self, x: &Tensor) -> super::gaussian::DiagonalGaussian {
        let h = self.features(x);
        // log σ² bounded: an unbounded head can reach exp overflow in the reparametrisation
        // within one epoch at the paper's learning rate (seen on the built-in database).
        super::gaussian::DiagonalGaussian { mu: self.mu_of(x, &h), logvar: self.logvar.forward(&h).clamp(-12.0, 6.0) }
    }

    /// μ only (inference: the heads for log σ² are skipped).
    pub fn mean(&self, x: &Tensor) -> Tensor {
        self.mu_of(x, &self.features(x))
    }
}
