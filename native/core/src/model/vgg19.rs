//! VGG-19 features for the perceptual loss L_VGG (§3.5), with torchvision's layer names, loaded
//! from a safetensors file the user converts (docs/vgg19.md); nothing is downloaded.

use crate::io::tensor_file::TensorFile;
use crate::io::weights::load_varstore;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;
use tch::nn::{self, Module};
use tch::{Device, Tensor};

/// VGG-19's convolutions (torchvision `features` index, output channels) up to conv5_1, and the
/// stages ending at relu1_1, relu2_1, relu3_1, relu4_1 and relu5_1 whose activations L_VGG
/// compares (Pix2PixHD's choice, weighted 1/32 … 1).
const CONVS: [(usize, i64); 13] =
    [(0, 64), (2, 64), (5, 128), (7, 128), (10, 256), (12, 256), (14, 256), (16, 256), (19, 512), (21, 512), (23, 512), (25, 512), (28, 512)];
/// After which conv (position in CONVS) a 2×2 max pool follows.
const POOL_AFTER: [usize; 4] = [1, 3, 7, 11];
/// The positions in CONVS whose ReLU output is a compared feature.
const TAPS: [usize; 5] = [0, 2, 4, 8, 12];
const TAP_WEIGHTS: [f64; 5] = [1.0 / 32.0, 1.0 / 16.0, 1.0 / 8.0, 1.0 / 4.0, 1.0];

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Channel counts are VGG-19's divided by this: 1 for the real network; larger only in tests.
    pub width_divisor: i64,
}

impl Default for Config {
    fn default() -> Self {
        Config { width_divisor: 1 }
    }
}

#[derive(Debug)]
pub struct Vgg19 {
    convs: Vec<nn::Conv2D>,
}

impl Vgg19 {
    /// Parameters are named `features.<i>.weight` / `.bias` as in torchvision's `vgg19()`.
    pub fn new(vs: &nn::Path, cfg: &Config) -> Self {
        let features = vs / "features";
        let mut cin = 3;
        let convs = CONVS
            .iter()
            .map(|&(idx, cout)| {
                let cout = (cout / cfg.width_divisor).max(1);
                let c = nn::conv2d(&features / idx, cin, cout, 3, nn::ConvConfig { padding: 1, ..Default::default() });
                cin = cout;
                c
            })
            .collect();
        Vgg19 { convs }
    }

    /// The five compared activations of linear-RGB `x` (N×3×H×W in [0, 1]), after converting it
    /// to the gamma-encoded, ImageNet-normalised input VGG was trained on.
    pub fn forward(&self, x: &Tensor) -> Vec<Tensor> {
        let dev = x.device();
        let mean = Tensor::from_slice(&[0.485f32, 0.456, 0.406]).view([1, 3, 1, 1]).to_device(dev);
        let std = Tensor::from_slice(&[0.229f32, 0.224, 0.225]).view([1, 3, 1, 1]).to_device(dev);
        let mut h = (x.clamp(1e-6, 1.0).pow_tensor_scalar(1.0 / 2.2) - mean) / std;
        let mut taps = Vec::with_capacity(TAPS.len());
        for (i, c) in self.convs.iter().enumerate() {
            h = c.forward(&h).relu();
            if TAPS.contains(&i) {
                taps.push(h.shallow_clone());
            }
            if POOL_AFTER.contains(&i) {
                h = h.max_pool2d([2, 2], [2, 2], [0, 0], [1, 1], false);
            }
        }
        taps
    }

    /// L_VGG: weighted L1 distances between the features of `a` and of `b` (b treated as a constant).
    pub fn perceptual_loss(&self, a: &Tensor, b: &Tensor) -> Tensor {
        let fa = self.forward(a);
        let fb = tch::no_grad(|| self.forward(b));
        fa.iter().zip(&fb).zip(TAP_WEIGHTS).map(|((x, y), w)| (x - y).abs().mean(None) * w).fold(Tensor::from(0.0f32).to_device(a.device()), |s, t| s + t)
    }
}

/// A frozen VGG-19 with weights from `path` (a safetensors file holding at least torchvision's
/// `features.{0,2,…,28}.weight/bias` as F32; further tensors such as `classifier.*` are ignored).
pub fn load(path: &Path, cfg: &Config, device: Device) -> Result<Vgg19> {
    let file = TensorFile::open_foreign(path)?;
    let mut vs = nn::VarStore::new(device);
    let net = Vgg19::new(&vs.root(), cfg);
    load_varstore(&file, &mut vs, "", false).map_err(|e| match e {
        Error::Format { path, location, message } => Error::Format {
            path,
            location,
            message: format!("{message} (expected torchvision's vgg19 features, converted as in docs/vgg19.md)"),
        },
        other => other,
    })?;
    vs.freeze();
    Ok(net)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::collections::BTreeMap;

    /// A VGG-shaped safetensors file (names as torchvision's, channels / `divisor`) with random
    /// weights, plus an unused `classifier` tensor as a converted full state dict has.
    pub fn write_random_vgg(path: &Path, divisor: i64) -> Vec<(String, Tensor)> {
        tch::manual_seed(7);
        let vs = nn::VarStore::new(Device::Cpu);
        let _ = Vgg19::new(&vs.root(), &Config { width_divisor: divisor });
        tch::no_grad(|| {
            for (name, mut t) in vs.variables() {
                if name.ends_with("weight") {
                    // He initialisation keeps activations finite through all 13 layers.
                    let fan_in = (t.size()[1] * 9) as f64;
                    let _ = t.normal_(0.0, (2.0 / fan_in).sqrt());
                }
            }
        });
        let _ = vs.root().sub("classifier").sub("0").zeros("bias", &[8]);
        crate::io::weights::write_varstore(path, &vs, "", &BTreeMap::new()).unwrap();
        vs.variables().into_iter().collect()
    }

    #[test]
    fn names_and_shapes_are_torchvision_s() {
        let vs = nn::VarStore::new(Device::Cpu);
        let _ = Vgg19::new(&vs.root(), &Config::default());
        let v = vs.variables();
        assert_eq!(v.len(), 26);
        assert_eq!(v["features.0.weight"].size(), vec![64, 3, 3, 3]);
        assert_eq!(v["features.10.weight"].size(), vec![256, 128, 3, 3]);
        assert_eq!(v["features.28.weight"].size(), vec![512, 512, 3, 3]);
        assert_eq!(v["features.28.bias"].size(), vec![512]);
    }

    #[test]
    fn loads_a_written_file_and_rejects_wrong_shapes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("vgg.safetensors");
        let named = write_random_vgg(&path, 16);
        let cfg = Config { width_divisor: 16 };
        let net = load(&path, &cfg, Device::Cpu).unwrap();
        let want = &named.iter().find(|(n, _)| n == "features.0.weight").unwrap().1;
        assert!(net.convs[0].ws.allclose(want, 0.0, 0.0, false), "weights are the file's");
        let x = Tensor::rand([1, 3, 32, 32], (tch::Kind::Float, Device::Cpu));
        let f = net.forward(&x);
        assert_eq!(f.len(), 5);
        assert_eq!(f[4].size()[2], 2, "relu5_1 is at 1/16 resolution");
        assert_eq!(net.perceptual_loss(&x, &x).double_value(&[]), 0.0);
        let y = Tensor::rand([1, 3, 32, 32], (tch::Kind::Float, Device::Cpu));
        assert!(net.perceptual_loss(&x, &y).double_value(&[]) > 0.0);
        // The file holds 1/16-width shapes: loading it as the real VGG-19 names the tensor.
        let e = load(&path, &Config::default(), Device::Cpu).unwrap_err().to_string();
        assert!(e.contains("features.") && e.contains("expected"), "{e}");
        let vs = nn::VarStore::new(Device::Cpu);
        let _ = vs.root().sub("features").sub("0").zeros("weight", &[4, 3, 3, 3]);
        crate::io::weights::write_varstore(&path, &vs, "", &BTreeMap::new()).unwrap();
        assert!(load(&path, &cfg, Device::Cpu).unwrap_err().to_string().contains("missing"));
    }
}
