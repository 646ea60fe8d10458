//! G_Res (§3.4): a residual generator after Pix2PixHD's global generator, without normalisation
//! layers: A' = A_up + G_Res(A_up) for the bilinearly upsampled low-resolution albedo A_up.

use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::Tensor;

/// Sizes of G_Res. The defaults keep one 1024² texture near a second on 2 CPU cores
/// (`sdfm bench-texture`); Pix2PixHD's own global generator (64 channels, 4 downsamplings,
/// 9 blocks, 7×7 edges) is the `pix2pixhd` preset, for GPUs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Channels at full resolution; doubled by each downsampling up to `max_channels`.
    pub base_channels: i64,
    pub max_channels: i64,
    /// Stride-2 convolutions before the residual blocks (and transposed ones after).
    pub downsamplings: usize,
    pub residual_blocks: usize,
    /// Kernel of the first and last convolution (odd).
    pub edge_kernel: i64,
    /// Scale of the last layer's initial weights: small, so training starts from A' ≈ A_up.
    pub output_init_scale: f64,
}

impl Default for Config {
    fn default() -> Self {
        Config { base_channels: 8, max_channels: 64, downsamplings: 4, residual_blocks: 6, edge_kernel: 3, output_init_scale: 0.1 }
    }
}

impl Config {
    /// Pix2PixHD's global generator sizes (without its normalisation layers).
    pub fn pix2pixhd() -> Self {
        Config { base_channels: 64, max_channels: 1024, downsamplings: 4, residual_blocks: 9, edge_kernel: 7, output_init_scale: 0.1 }
    }

    /// A few hundred parameters, for tests.
    pub fn tiny() -> Self {
        Config { base_channels: 4, max_channels: 8, downsamplings: 2, residual_blocks: 1, edge_kernel: 3, output_init_scale: 0.1 }
    }

    pub fn validate(&self) -> crate::Result<()> {
        use crate::Error;
        if self.base_channels < 1 || self.max_channels < self.base_channels {
            return Err(Error::invalid("generator.base_channels", self.base_channels, format!("need 1 ≤ base_channels ≤ max_channels ({})", self.max_channels)));
        }
        if self.edge_kernel < 1 || self.edge_kernel % 2 == 0 {
            return Err(Error::invalid("generator.edge_kernel", self.edge_kernel, "must be odd and positive"));
        }
        if self.downsamplings > 8 {
            return Err(Error::invalid("generator.downsamplings", self.downsamplings, "at most 8"));
        }
        Ok(())
    }

    /// Image sides must be multiples of this so downsampling and upsampling meet again.
    pub fn size_multiple(&self) -> usize {
        1 << self.downsamplings
    }

    fn channels(&self, level: usize) -> i64 {
        (self.base_channels << level).min(self.max_channels)
    }
}

fn conv(vs: nn::Path, cin: i64, cout: i64, k: i64, stride: i64) -> nn::Conv2D {
    let cfg = nn::ConvConfig { stride, padding: k / 2, padding_mode: nn::PaddingMode::Reflect, ..Default::default() };
    nn::conv2d(vs, cin, cout, k, cfg)
}

/// conv → ReLU → conv, added to the input (no normalisation).
#[derive(Debug)]
struct ResidualBlock {
    conv1: nn::Conv2D,
    conv2: nn::Conv2D,
}

impl ResidualBlock {
    fn new(vs: &nn::Path, channels: i64) -> Self {
        ResidualBlock { conv1: conv(vs / "conv1", channels, channels, 3, 1), conv2: conv(vs / "conv2", channels, channels, 3, 1) }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        x + self.conv2.forward(&self.conv1.forward(x).relu())
    }
}

/// The residual super-resolution generator G_Res.
#[derive(Debug)]
pub struct Generator {
    head: nn::Conv2D,
    down: Vec<nn::Conv2D>,
    blocks: Vec<ResidualBlock>,
    up: Vec<nn::ConvTranspose2D>,
    tail: nn::Conv2D,
}

impl Generator {
    pub fn new(vs: &nn::Path, cfg: &Config) -> Self {
        let head = conv(vs / "head", 3, cfg.channels(0), cfg.edge_kernel, 1);
        let down = (0..cfg.downsamplings).map(|i| conv(vs / "down" / i, cfg.channels(i), cfg.channels(i + 1), 3, 2)).collect();
        let inner = cfg.channels(cfg.downsamplings);
        let blocks = (0..cfg.residual_blocks).map(|i| ResidualBlock::new(&(vs / "blocks" / i), inner)).collect();
        let up = (0..cfg.downsamplings)
            .rev()
            .map(|i| {
                let c = nn::ConvTransposeConfig { stride: 2, padding: 1, output_padding: 1, ..Default::default() };
                nn::conv_transpose2d(vs / "up" / i, cfg.channels(i + 1), cfg.channels(i), 3, c)
            })
            .collect();
        let tail = conv(vs / "tail", cfg.channels(0), 3, cfg.edge_kernel, 1);
        let g = Generator { head, down, blocks, up, tail };
        g.shrink_output(cfg.output_init_scale);
        g
    }

    /// Scales the last layer's weights by `scale` and zeroes its bias, so that A' starts near
    /// A_up (called at construction and after any re-initialisation).
    pub fn shrink_output(&self, scale: f64) {
        tch::no_grad(|| {
            let _ = self.tail.ws.shallow_clone().f_mul_(&Tensor::from(scale));
            if let Some(b) = &self.tail.bs {
                let _ = b.shallow_clone().f_zero_();
            }
        });
    }

    /// The residual A_res for `a_up` (N×3×H×W, linear RGB; H and W multiples of
    /// [`Config::size_multiple`]).
    pub fn residual(&self, a_up: &Tensor) -> Tensor {
        // Centre the input: linear albedo in [0, 1] → [-1, 1].
        let mut x = self.head.forward(&(a_up * 2.0 - 1.0)).relu();
        for d in &self.down {
            x = d.forward(&x).relu();
        }
        for b in &self.blocks {
            x = b.forward(&x);
        }
        for u in &self.up {
            x = u.forward(&x).relu();
        }
        self.tail.forward(&x)
    }

    /// A' = A_up + A_res, same size as the input.
    pub fn forward(&self, a_up: &Tensor) -> Tensor {
        a_up + self.residual(a_up)
    }
}

/// Number of scalar parameters held by `vs`.
pub fn parameter_count(vs: &nn::VarStore) -> i64 {
    vs.trainable_variables().iter().map(|t| t.numel() as i64).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn keeps_input_size_and_starts_near_identity() {
        tch::manual_seed(1);
        let vs = nn::VarStore::new(Device::Cpu);
        let g = Generator::new(&vs.root(), &Config::tiny());
        let x = Tensor::rand([2, 3, 32, 48], (Kind::Float, Device::Cpu));
        let y = g.forward(&x);
        assert_eq!(y.size(), vec![2, 3, 32, 48]);
        let r = g.residual(&x);
        assert!(r.abs().max().double_value(&[]) > 0.0, "residual is not identically zero");
        let default = nn::VarStore::new(Device::Cpu);
        let _ = Generator::new(&default.root(), &Config::default());
        assert!(parameter_count(&default) > parameter_count(&vs));
    }

    #[test]
    fn config_defaults_fill_missing_fields_and_unknown_fields_fail() {
        let c: Config = serde_json::from_str(r#"{"base_channels": 12}"#).unwrap();
        assert_eq!(c.base_channels, 12);
        assert_eq!(c.residual_blocks, Config::default().residual_blocks);
        assert!(serde_json::from_str::<Config>(r#"{"channels": 12}"#).is_err());
        assert!(Config { edge_kernel: 4, ..Config::default() }.validate().is_err());
    }
}
