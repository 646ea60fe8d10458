//! D_p (§3.4): multi-scale Markovian patch critics after Pix2PixHD, without normalisation (as
//! WGAN-GP wants), each scoring overlapping patches of (condition, image) at one scale.

use crate::settings::{Key, Settings};
use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::Tensor;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub scales: usize,
    pub layers: usize,
    pub base_channels: i64,
    pub max_channels: i64,
    pub condition_channels: i64,
}

impl Settings for Config {
    const TITLE: &'static str = "Albedo super-resolution: `[discriminator]`";
    const USED_BY: &'static str = "The `discriminator` table of an albedo training file: the multi-scale patch critics of §3.5 (not saved: inference needs G_Res only).";
    /// Each key's meaning and the measured reason for its default (docs/config.md is rendered from it).
    const KEYS: &'static [Key] = &[
        Key {
            name: "scales",
            meaning: "How many critics; critic p sees the input average-pooled p times by 2 (at least 2).",
            why: "",
        },
        Key {
            name: "layers",
            meaning: "Stride-2 4×4 convolutions per critic (its receptive field grows with them).",
            why: "",
        },
        Key {
            name: "base_channels",
            meaning: "Channels of each critic's first convolution; doubled per layer.",
            why: "",
        },
        Key {
            name: "max_channels",
            meaning: "Channel cap of each critic.",
            why: "",
        },
        Key {
            name: "condition_channels",
            meaning: "Channels of the conditioning image concatenated to the judged image (A_up: 3; 0: none).",
            why: "",
        },
    ];

    fn validate(&self) -> crate::Result<()> {
        Config::validate(self)
    }
}

impl Default for Config {
    fn default() -> Self {
        Config { scales: 2, layers: 3, base_channels: 32, max_channels: 256, condition_channels: 3 }
    }
}

impl Config {
    pub fn tiny() -> Self {
        Config { scales: 2, layers: 2, base_channels: 4, max_channels: 8, condition_channels: 3 }
    }

    pub fn validate(&self) -> crate::Result<()> {
        if self.scales < 2 {
            return Err(crate::Error::invalid("discriminator.scales", self.scales, "the paper uses several scales: at least 2"));
        }
        if self.layers < 1 || self.base_channels < 1 {
            return Err(crate::Error::invalid("discriminator.layers", self.layers, "need at least one layer and channel"));
        }
        Ok(())
    }
}

/// One Markovian critic: 4×4 convolutions with LeakyReLU(0.2), a one-channel patch score map.
#[derive(Debug)]
pub struct PatchCritic {
    convs: Vec<nn::Conv2D>,
}

impl PatchCritic {
    pub fn new(vs: &nn::Path, cfg: &Config) -> Self {
        let conv = |i: usize, cin: i64, cout: i64, stride: i64| {
            nn::conv2d(vs / "convs" / i, cin, cout, 4, nn::ConvConfig { stride, padding: 2, ..Default::default() })
        };
        let ch = |l: usize| (cfg.base_channels << l).min(cfg.max_channels);
        let mut convs = vec![conv(0, 3 + cfg.condition_channels, ch(0), 2)];
        for l in 1..cfg.layers {
            convs.push(conv(l, ch(l - 1), ch(l), 2));
        }
        convs.push(conv(cfg.layers, ch(cfg.layers - 1), ch(cfg.layers), 1));
        convs.push(conv(cfg.layers + 1, ch(cfg.layers), 1, 1));
        PatchCritic { convs }
    }

    pub fn forward(&self, x: &Tensor) -> Tensor {
        let last = self.convs.len() - 1;
        self.convs.iter().enumerate().fold(x.shallow_clone(), |h, (i, c)| {
            let h = c.forward(&h);
            if i < last {
                h.leaky_relu_ext(0.2)
            } else {
                h
            }
        })
    }
}

trait LeakyExt {
    fn leaky_relu_ext(&self, slope: f64) -> Tensor;
}
impl LeakyExt for Tensor {
    fn leaky_relu_ext(&self, slope: f64) -> Tensor {
        self.maximum(&(self * slope))
    }
}

/// The critics D_p, p = 0 … scales-1.
#[derive(Debug)]
pub struct MultiScaleDiscriminator {
    critics: Vec<PatchCritic>,
}

/// Halves `x` as Pix2PixHD does between its critics (3×3 average, stride 2, padding ignored).
pub fn downsample(x: &Tensor) -> Tensor {
    x.avg_pool2d([3, 3], [2, 2], [1, 1], false, false, None::<i64>)
}

impl MultiScaleDiscriminator {
    pub fn new(vs: &nn::Path, cfg: &Config) -> Self {
        MultiScaleDiscriminator { critics: (0..cfg.scales).map(|p| PatchCritic::new(&(vs / "scale" / p), cfg)).collect() }
    }

    pub fn scales(&self) -> usize {
        self.critics.len()
    }

    /// Critic `p`'s patch scores of `image` given `condition` (both N×3×H×W, full resolution).
    pub fn forward_scale(&self, p: usize, condition: Option<&Tensor>, image: &Tensor) -> Tensor {
        let mut x = match condition {
            Some(c) => Tensor::cat(&[c, image], 1),
            None => image.shallow_clone(),
        };
        for _ in 0..p {
            x = downsample(&x);
        }
        self.critics[p].forward(&x)
    }

    /// Every critic's patch scores, finest first.
    pub fn forward(&self, condition: Option<&Tensor>, image: &Tensor) -> Vec<Tensor> {
        (0..self.scales()).map(|p| self.forward_scale(p, condition, image)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn every_scale_gives_a_patch_map() {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let cfg = Config::tiny();
        let d = MultiScaleDiscriminator::new(&vs.root(), &cfg);
        let x = Tensor::rand([2, 3, 64, 64], (Kind::Float, Device::Cpu));
        let outs = d.forward(Some(&x), &x);
        assert_eq!(outs.len(), 2);
        let (a, b) = (outs[0].size(), outs[1].size());
        assert_eq!((a[0], a[1], b[0], b[1]), (2, 1, 2, 1));
        assert!(a[2] > b[2] && b[2] > 1, "coarser scale, smaller patch map: {a:?} vs {b:?}");
        assert!(Config { scales: 1, ..cfg }.validate().is_err());
    }
}
