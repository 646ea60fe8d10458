//! G_Res (§3.4): a residual generator after Pix2PixHD's global generator, without normalisation
//! layers: A' = A_up + G_Res(A_up) for the bilinearly upsampled low-resolution albedo A_up.

use crate::settings::{Key, Settings};
use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::Tensor;

/// Sizes of G_Res. The defaults keep one 1024² texture near a second on 2 CPU cores
/// (`sdfm bench-texture`); Pix2PixHD's own global generator (64 channels, 4 downsamplings,
/// 9 blocks, 7×7 edges) is the `pix2pixhd` preset, for GPUs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub base_channels: i64,
    pub max_channels: i64,
    pub downsamplings: usize,
    pub residual_blocks: usize,
    pub edge_kernel: i64,
    pub output_init_scale: f64,
    pub upsampling: Upsampling,
    pub skips: bool,
    pub noise: bool,
    pub noise_seed: u64,
    pub linear_kernel: i64,
}

/// The decoder's ×2 step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Upsampling {
    /// 3×3 convolution at the coarse level, then bilinear ×2: no checkerboard (every output
    /// texel mixes its neighbours with smooth weights), the same multiply-adds as `transposed`.
    ConvBilinear,
    /// Nearest ×2, then a 3×3 convolution at the fine level (Odena et al.'s resize-convolution):
    /// no checkerboard, about 4× the decoder's multiply-adds.
    NearestConv,
    /// Stride-2 3×3 transposed convolution (Pix2PixHD's; uneven kernel overlap draws a
    /// checkerboard). Files of format version 1 use it.
    Transposed,
}

impl Settings for Config {
    const TITLE: &'static str = "Albedo super-resolution: `[generator]`";
    const USED_BY: &'static str = "The `generator` table of an albedo training file (`sdfm bench-texture --config` reads it too); kept in the SR file's metadata. `pix2pixhd` is Pix2PixHD's own global generator for GPUs (`Config::pix2pixhd`); why each default: docs/super-resolution.md.";
    /// Each key's meaning and the measured reason for its default (docs/config.md is rendered from it).
    const KEYS: &'static [Key] = &[
        Key {
            name: "base_channels",
            meaning: "Channels at full resolution; doubled by each downsampling up to `max_channels`.",
            why: "",
        },
        Key {
            name: "max_channels",
            meaning: "Channel cap of the downsampling path.",
            why: "",
        },
        Key {
            name: "downsamplings",
            meaning: "Stride-2 convolutions before the residual blocks (and as many ×2 upsamplings after).",
            why: "",
        },
        Key {
            name: "residual_blocks",
            meaning: "Residual blocks at the coarsest resolution.",
            why: "",
        },
        Key {
            name: "edge_kernel",
            meaning: "Kernel of the first and last convolution (odd).",
            why: "",
        },
        Key {
            name: "output_init_scale",
            meaning: "Scale of the last layer's initial weights. 0 (the default): G_Res starts at A_res = 0, so the \
                     untrained network gives exactly A_up and training can only add to it.",
            why: "",
        },
        Key {
            name: "upsampling",
            meaning: "How the decoder doubles the resolution.",
            why: "",
        },
        Key {
            name: "skips",
            meaning: "Add the encoder's features to the decoder's at each resolution (before the ReLU), as Pix2PixHD's \
                     local enhancer adds its full-resolution front end to the global generator's output: without, \
                     every texel of A_res comes through the 1/2^downsamplings bottleneck and edges cannot be placed \
                     finer than that. No parameters, a few additions.",
            why: "",
        },
        Key {
            name: "noise",
            meaning: "Add per-texel Gaussian noise, scaled by a learned per-channel weight (zero at the start), to the \
                     full-resolution decoder features (StyleGAN's noise inputs): the fine detail of a texture (pores, \
                     freckles) is not a function of the low-resolution albedo, and a deterministic G_Res fed a smooth \
                     A_up can only draw it as a fixed periodic pattern.",
            why: "",
        },
        Key {
            name: "noise_seed",
            meaning: "Seed of the noise map at inference, so a texture is reproducible (training draws fresh noise \
                     every step from its own seed).",
            why: "",
        },
        Key {
            name: "linear_kernel",
            meaning: "Side of a linear k×k convolution of A_up added to A_res (0: none). Zero at the start; training \
                     fits it by least squares before the gradient steps (`TrainConfig::linear_fit`): the sharpening \
                     A_up determines is a linear deblurring that L1 with Adam on batches of two learns too slowly for \
                     a CPU run (docs/super-resolution.md). 3·3·k² multiply-adds a texel.",
            why: "",
        },
    ];

    fn validate(&self) -> crate::Result<()> {
        Config::validate(self)
    }
}

impl Default for Config {
    fn default() -> Self {
        Config { base_channels: 8, max_channels: 64, downsamplings: 4, residual_blocks: 6, edge_kernel: 3, output_init_scale: 0.0, upsampling: Upsampling::ConvBilinear, skips: true, noise: true, noise_seed: 0, linear_kernel: 7 }
    }
}

impl Config {
    /// Pix2PixHD's global generator sizes (without its normalisation layers).
    pub fn pix2pixhd() -> Self {
        Config { base_channels: 64, max_channels: 1024, downsamplings: 4, residual_blocks: 9, edge_kernel: 7, upsampling: Upsampling::NearestConv, ..Config::default() }
    }

    /// A few hundred parameters, for tests.
    pub fn tiny() -> Self {
        Config { base_channels: 4, max_channels: 8, downsamplings: 2, residual_blocks: 1, edge_kernel: 3, ..Config::default() }
    }

    pub fn validate(&self) -> crate::Result<()> {
        use crate::Error;
        if self.base_channels < 1 || self.max_channels < self.base_channels {
            return Err(Error::invalid("generator.base_channels", self.base_channels, format!("need 1 ≤ base_channels ≤ max_channels ({})", self.max_channels)));
        }
        if self.edge_kernel < 1 || self.edge_kernel % 2 == 0 {
            return Err(Error::invalid("generator.edge_kernel", self.edge_kernel, "must be odd and positive"));
        }
        if !(self.output_init_scale.is_finite() && self.output_init_scale >= 0.0) {
            return Err(Error::invalid("generator.output_init_scale", self.output_init_scale, "must be finite and ≥ 0"));
        }
        if self.linear_kernel < 0 || (self.linear_kernel > 0 && self.linear_kernel % 2 == 0) {
            return Err(Error::invalid("generator.linear_kernel", self.linear_kernel, "must be 0 (none) or odd and positive"));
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

    pub(crate) fn channels(&self, level: usize) -> i64 {
        // Saturating: a hostile base_channels must not overflow before the file is checked.
        self.base_channels.saturating_mul(1 << level).min(self.max_channels)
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

/// One ×2 step of the decoder, followed by ReLU in [`Generator::residual`].
#[derive(Debug)]
enum UpLayer {
    ConvBilinear(nn::Conv2D),
    NearestConv(nn::Conv2D),
    Transposed(nn::ConvTranspose2D),
}

impl UpLayer {
    fn new(vs: nn::Path, kind: Upsampling, cin: i64, cout: i64) -> Self {
        match kind {
            Upsampling::ConvBilinear => UpLayer::ConvBilinear(conv(vs, cin, cout, 3, 1)),
            Upsampling::NearestConv => UpLayer::NearestConv(conv(vs, cin, cout, 3, 1)),
            Upsampling::Transposed => {
                let c = nn::ConvTransposeConfig { stride: 2, padding: 1, output_padding: 1, ..Default::default() };
                UpLayer::Transposed(nn::conv_transpose2d(vs, cin, cout, 3, c))
            }
        }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let doubled = |t: &Tensor| {
            let s = t.size();
            [s[2] * 2, s[3] * 2]
        };
        match self {
            UpLayer::ConvBilinear(c) => {
                let y = c.forward(x);
                let size = doubled(&y);
                y.upsample_bilinear2d(size, false, None, None)
            }
            UpLayer::NearestConv(c) => c.forward(&x.upsample_nearest2d(doubled(x), None, None)),
            UpLayer::Transposed(t) => t.forward(x),
        }
    }
}

/// The residual super-resolution generator G_Res.
#[derive(Debug)]
pub struct Generator {
    head: nn::Conv2D,
    down: Vec<nn::Conv2D>,
    blocks: Vec<ResidualBlock>,
    up: Vec<UpLayer>,
    tail: nn::Conv2D,
    skips: bool,
    /// Per-channel scale of the noise at full resolution (when `Config::noise`).
    noise_weight: Option<Tensor>,
    noise_seed: u64,
    /// The linear k×k branch on A_up (when `Config::linear_kernel` > 0).
    linear: Option<nn::Conv2D>,
}

impl Generator {
    pub fn new(vs: &nn::Path, cfg: &Config) -> Self {
        let head = conv(vs / "head", 3, cfg.channels(0), cfg.edge_kernel, 1);
        let down = (0..cfg.downsamplings).map(|i| conv(vs / "down" / i, cfg.channels(i), cfg.channels(i + 1), 3, 2)).collect();
        let inner = cfg.channels(cfg.downsamplings);
        let blocks = (0..cfg.residual_blocks).map(|i| ResidualBlock::new(&(vs / "blocks" / i), inner)).collect();
        let up = (0..cfg.downsamplings).rev().map(|i| UpLayer::new(vs / "up" / i, cfg.upsampling, cfg.channels(i + 1), cfg.channels(i))).collect();
        let tail = conv(vs / "tail", cfg.channels(0), 3, cfg.edge_kernel, 1);
        let noise_weight = cfg.noise.then(|| vs.zeros("noise_weight", &[1, cfg.channels(0), 1, 1]));
        let linear = (cfg.linear_kernel > 0).then(|| conv(vs / "linear", 3, 3, cfg.linear_kernel, 1));
        let g = Generator { head, down, blocks, up, tail, skips: cfg.skips, noise_weight, noise_seed: cfg.noise_seed, linear };
        g.shrink_output(cfg.output_init_scale);
        g
    }

    /// Scales the last layer's weights by `scale` and zeroes its bias and the linear branch, so
    /// that A' starts at (scale 0) or near A_up (called at construction and after any
    /// re-initialisation).
    pub fn shrink_output(&self, scale: f64) {
        tch::no_grad(|| {
            let _ = self.tail.ws.shallow_clone().f_mul_(&Tensor::from(scale));
            for b in self.tail.bs.iter().chain(self.linear.iter().flat_map(|l| std::iter::once(&l.ws).chain(l.bs.iter()))) {
                let _ = b.shallow_clone().f_zero_();
            }
        });
    }

    /// The linear branch's weight (3×3×k×k) and bias (3), if any.
    pub fn linear_branch(&self) -> Option<(&Tensor, &Tensor)> {
        self.linear.as_ref().map(|l| (&l.ws, l.bs.as_ref().expect("conv has a bias")))
    }

    /// The residual A_res for `a_up` (N×3×H×W, linear RGB; H and W multiples of
    /// [`Config::size_multiple`]).
    pub fn residual(&self, a_up: &Tensor) -> Tensor {
        self.residual_with_noise(a_up, self.noise_seed)
    }

    /// [`residual`](Self::residual) with the noise map drawn from `noise_seed`.
    pub fn residual_with_noise(&self, a_up: &Tensor, noise_seed: u64) -> Tensor {
        // Centre the input: linear albedo in [0, 1] → [-1, 1].
        let mut x = self.head.forward(&(a_up * 2.0 - 1.0)).relu();
        // Encoder features per resolution, finest first (kept only when the decoder adds them).
        let mut encoded = Vec::new();
        for d in &self.down {
            if self.skips {
                encoded.push(x.shallow_clone());
            }
            x = d.forward(&x).relu();
        }
        for b in &self.blocks {
            x = b.forward(&x);
        }
        // Noise enters the full-resolution features before their ReLU, so its effect can
        // depend on the content (where skin has pores, how strong).
        let add_noise = |x: Tensor| match &self.noise_weight {
            Some(w) => {
                let size = x.size();
                let n = gaussian_noise(noise_seed, [size[0], 1, size[2], size[3]], x.device());
                x + w * n
            }
            None => x,
        };
        if self.up.is_empty() {
            x = add_noise(x);
        }
        for (k, u) in self.up.iter().enumerate() {
            x = u.forward(&x);
            if let Some(skip) = encoded.pop() {
                x = x + skip;
            }
            if k + 1 == self.up.len() {
                x = add_noise(x);
            }
            x = x.relu();
        }
        let out = self.tail.forward(&x);
        match &self.linear {
            Some(l) => out + l.forward(a_up),
            None => out,
        }
    }

    /// A' = A_up + A_res, same size as the input.
    pub fn forward(&self, a_up: &Tensor) -> Tensor {
        a_up + self.residual(a_up)
    }

    /// [`forward`](Self::forward) with the noise map drawn from `noise_seed` (training).
    pub fn forward_with_noise(&self, a_up: &Tensor, noise_seed: u64) -> Tensor {
        a_up + self.residual_with_noise(a_up, noise_seed)
    }
}

/// Standard normal values of `shape` from `seed` (splitmix64 and Box–Muller), independent of
/// torch's global generator.
pub fn gaussian_noise(seed: u64, shape: [i64; 4], device: tch::Device) -> Tensor {
    let n: i64 = shape.iter().product();
    let mut state = seed;
    let mut unit = || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        // In (0, 1]: ln stays finite.
        ((z ^ (z >> 31)) >> 40) as f64 / (1u64 << 24) as f64 + 0.5 / (1u64 << 24) as f64
    };
    let mut values = Vec::with_capacity(n as usize + 1);
    while (values.len() as i64) < n {
        let (u1, u2) = (unit(), unit());
        let r = (-2.0 * u1.ln()).sqrt();
        let a = std::f64::consts::TAU * u2;
        values.push((r * a.cos()) as f32);
        values.push((r * a.sin()) as f32);
    }
    values.truncate(n as usize);
    Tensor::from_slice(&values).view(shape).to_device(device)
}

/// Number of scalar parameters held by `vs`.
pub fn parameter_count(vs: &nn::VarStore) -> i64 {
    vs.trainable_variables().iter().map(|t| t.numel() as i64).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    const ALL: [Upsampling; 3] = [Upsampling::ConvBilinear, Upsampling::NearestConv, Upsampling::Transposed];

    #[test]
    fn keeps_input_size_with_every_upsampling() {
        for (upsampling, skips) in ALL.into_iter().flat_map(|u| [(u, true), (u, false)]) {
            tch::manual_seed(1);
            let vs = nn::VarStore::new(Device::Cpu);
            let g = Generator::new(&vs.root(), &Config { output_init_scale: 1.0, upsampling, skips, ..Config::tiny() });
            let x = Tensor::rand([2, 3, 32, 48], (Kind::Float, Device::Cpu));
            assert_eq!(g.forward(&x).size(), vec![2, 3, 32, 48], "{upsampling:?}, skips {skips}");
            assert!(g.residual(&x).abs().max().double_value(&[]) > 0.0, "{upsampling:?}: residual is identically zero");
        }
        let (tiny, default) = (nn::VarStore::new(Device::Cpu), nn::VarStore::new(Device::Cpu));
        let _ = Generator::new(&tiny.root(), &Config::tiny());
        let _ = Generator::new(&default.root(), &Config::default());
        assert!(parameter_count(&default) > parameter_count(&tiny));
    }

    #[test]
    fn untrained_default_generator_gives_exactly_the_bilinear_input() {
        tch::manual_seed(2);
        let vs = nn::VarStore::new(Device::Cpu);
        let g = Generator::new(&vs.root(), &Config::default());
        let a_up = Tensor::rand([1, 3, 64, 64], (Kind::Float, Device::Cpu));
        assert_eq!(g.residual(&a_up).abs().max().double_value(&[]), 0.0);
        assert_eq!(g.residual_with_noise(&a_up, 5).abs().max().double_value(&[]), 0.0);
        assert!(g.forward(&a_up).equal(&a_up), "A' must equal A_up before training");
    }

    /// Every weight 0.01, biases 0, a constant input: a decoder whose ×2 step treats all output
    /// texels alike gives a constant residual; the transposed convolution's uneven kernel
    /// overlap gives its checkerboard. (Without the linear branch, whose constant would hide it.)
    fn residual_spread_on_a_flat_image(upsampling: Upsampling) -> f64 {
        let vs = nn::VarStore::new(Device::Cpu);
        let g = Generator::new(&vs.root(), &Config { upsampling, noise: false, linear_kernel: 0, ..Config::tiny() });
        tch::no_grad(|| {
            for (name, t) in vs.variables() {
                let _ = t.shallow_clone().fill_(if name.ends_with("bias") { 0.0 } else { 0.01 });
            }
        });
        let r = g.residual(&Tensor::full([1, 3, 32, 32], 0.8, (Kind::Float, Device::Cpu)));
        assert!(r.abs().min().double_value(&[]) > 0.0);
        let inner = r.narrow(2, 4, 24).narrow(3, 4, 24);
        (inner.max() - inner.min()).double_value(&[]) / inner.abs().mean(Kind::Float).double_value(&[])
    }

    #[test]
    fn resize_decoders_draw_no_checkerboard_where_transposed_does() {
        for upsampling in [Upsampling::ConvBilinear, Upsampling::NearestConv] {
            let spread = residual_spread_on_a_flat_image(upsampling);
            assert!(spread < 1e-4, "{upsampling:?}: relative spread {spread}");
        }
        let spread = residual_spread_on_a_flat_image(Upsampling::Transposed);
        assert!(spread > 0.01, "transposed: relative spread {spread}");
    }

    #[test]
    fn linear_branch_adds_its_convolution_of_the_input() {
        tch::manual_seed(4);
        let vs = nn::VarStore::new(Device::Cpu);
        let g = Generator::new(&vs.root(), &Config { linear_kernel: 3, ..Config::tiny() });
        let (w, b) = g.linear_branch().unwrap();
        assert_eq!((w.size(), b.size()), (vec![3, 3, 3, 3], vec![3]));
        let a_up = Tensor::rand([1, 3, 16, 16], (Kind::Float, Device::Cpu));
        assert_eq!(g.residual(&a_up).abs().max().double_value(&[]), 0.0, "the branch starts at zero");
        tch::no_grad(|| {
            w.shallow_clone().copy_(&Tensor::rand([3, 3, 3, 3], (Kind::Float, Device::Cpu)));
            let _ = b.shallow_clone().fill_(0.5);
        });
        let expected = a_up.reflection_pad2d([1, 1, 1, 1]).conv2d(w, Some(b), [1, 1], [0, 0], [1, 1], 1);
        let got = tch::no_grad(|| g.residual(&a_up));
        assert!(got.allclose(&expected, 1e-5, 1e-5, false));
        assert!(Generator::new(&(vs.root() / "none"), &Config { linear_kernel: 0, ..Config::tiny() }).linear_branch().is_none());
        assert!(Config { linear_kernel: 4, ..Config::tiny() }.validate().is_err());
    }

    #[test]
    fn config_defaults_fill_missing_fields_and_unknown_fields_fail() {
        let c: Config = serde_json::from_str(r#"{"base_channels": 12}"#).unwrap();
        assert_eq!(c.base_channels, 12);
        assert_eq!(c.residual_blocks, Config::default().residual_blocks);
        assert!(serde_json::from_str::<Config>(r#"{"channels": 12}"#).is_err());
        assert!(Config { edge_kernel: 4, ..Config::default() }.validate().is_err());
        assert!(Config { output_init_scale: -1.0, ..Config::default() }.validate().is_err());
        let n = gaussian_noise(7, [1, 1, 64, 64], Device::Cpu);
        assert!(n.equal(&gaussian_noise(7, [1, 1, 64, 64], Device::Cpu)) && !n.equal(&gaussian_noise(8, [1, 1, 64, 64], Device::Cpu)));
        assert!(n.mean(Kind::Float).double_value(&[]).abs() < 0.1 && (n.std(true).double_value(&[]) - 1.0).abs() < 0.1);
        let c: Config = serde_json::from_str(r#"{"upsampling": "nearest_conv"}"#).unwrap();
        assert_eq!(c.upsampling, Upsampling::NearestConv);
    }
}
