//! Least-squares fit of G_Res's linear branch: the k×k convolution of A_up that best predicts
//! A_GT − A_up in the mean-squared sense (the Wiener deblurring filter of the training pairs).

use crate::texture::pairs::AlbedoPairs;
use crate::progress::{check, Progress};
use crate::texture::pipeline::{bilinear_upsample_tensor, image_to_tensor, low_res_albedo};
use crate::texture::{rasterize, UvLayout};
use crate::{Error, Result};
use tch::{Device, Kind, Tensor};

/// Rows of features built at once (bounds memory for paper-size textures: 2^17 rows of 3k²+1
/// doubles is 155 MB at k = 7).
const ROWS_PER_CHUNK: i64 = 1 << 17;

/// The fitted convolution: weight 3×3×k×k (out, in, y, x), bias 3.
pub struct LinearFilter {
    pub weight: Tensor,
    pub bias: Tensor,
    /// Texels the fit used.
    pub rows: usize,
}

/// Features of rows `y0..y0 + rows` of 1×3×H×W `a_up`, reflect-padded by k/2 like the branch's
/// convolution: one row per texel, columns (dy·k + dx)·3 + channel, then 1 for the bias.
fn features(padded: &Tensor, k: i64, y0: i64, rows: i64, width: i64) -> Tensor {
    let mut shifted = Vec::with_capacity((k * k) as usize);
    for dy in 0..k {
        for dx in 0..k {
            shifted.push(padded.narrow(2, y0 + dy, rows).narrow(3, dx, width));
        }
    }
    let f = Tensor::cat(&shifted, 1).view([3 * k * k, rows * width]).transpose(0, 1).to_kind(Kind::Double);
    Tensor::cat(&[f, Tensor::ones([rows * width, 1], (Kind::Double, padded.device()))], 1)
}

/// Fits the k×k filter on `pairs[indices]` at `target`² from `low_res`² rasters, over the texels
/// the UV layout covers (the gutters hold no ground truth). `ridge` is relative to the mean
/// diagonal of the normal equations.
#[allow(clippy::too_many_arguments)]
pub fn fit_linear_filter(
    pairs: &dyn AlbedoPairs,
    indices: &[usize],
    layout: &UvLayout,
    low_res: usize,
    target: usize,
    k: i64,
    ridge: f64,
    progress: &dyn Progress,
) -> Result<LinearFilter> {
    if k < 1 || k % 2 == 0 {
        return Err(Error::invalid("generator.linear_kernel", k, "must be odd and positive"));
    }
    if indices.is_empty() {
        return Err(Error::invalid("linear fit pairs", 0, "need at least one pair"));
    }
    let device = Device::Cpu;
    let zeros = vec![0.0f32; layout.triangles.iter().flatten().map(|&i| i as usize + 1).max().unwrap_or(0) * 3];
    let coverage = rasterize(layout, &zeros, target, target)?.coverage;
    let mask = Tensor::from_slice(&coverage.iter().map(|&c| c as u8 as f64).collect::<Vec<_>>()).view([-1, 1]);
    let nf = 3 * k * k + 1;
    let (mut xtx, mut xty) = (Tensor::zeros([nf, nf], (Kind::Double, device)), Tensor::zeros([nf, 3], (Kind::Double, device)));
    let t = target as i64;
    let chunk = (ROWS_PER_CHUNK / t).max(1);
    progress.start("linear fit", indices.len() as u64);
    for &i in indices {
        check(progress)?;
        let truth = pairs.texture(i)?;
        if truth.width != target || truth.height != target {
            return Err(Error::invalid(format!("texture of pair {i}"), format!("{}×{}", truth.width, truth.height), format!("expected {target}×{target}")));
        }
        let a_up = bilinear_upsample_tensor(&image_to_tensor(&low_res_albedo(layout, &pairs.albedo(i)?, low_res)?, device), target);
        let residual = (image_to_tensor(&truth, device) - &a_up).view([3, t * t]).transpose(0, 1).to_kind(Kind::Double);
        let r = k / 2;
        let padded = a_up.reflection_pad2d([r, r, r, r]);
        let mut y0 = 0;
        while y0 < t {
            let rows = chunk.min(t - y0);
            let span = (y0 * t, rows * t);
            let m = mask.narrow(0, span.0, span.1);
            let x = features(&padded, k, y0, rows, t) * &m;
            let y = residual.narrow(0, span.0, span.1) * &m;
            xtx += x.transpose(0, 1).matmul(&x);
            xty += x.transpose(0, 1).matmul(&y);
            y0 += rows;
        }
        progress.advance(1);
    }
    let lambda = ridge * xtx.diagonal(0, 0, 1).mean(Kind::Double).double_value(&[]);
    let solution = Tensor::f_linalg_solve(&(xtx + Tensor::eye(nf, (Kind::Double, device)) * lambda), &xty, true)?;
    if !bool::try_from(solution.isfinite().all())? {
        return Err(Error::invalid("linear fit", format!("{} pairs", indices.len()), "least squares gave non-finite weights (no covered texel?)"));
    }
    // Rows (dy·k + dx)·3 + c → weight[o, c, dy, dx].
    let weight = solution.narrow(0, 0, nf - 1).view([k, k, 3, 3]).permute([3, 2, 0, 1]).contiguous().to_kind(Kind::Float);
    let bias = solution.get(nf - 1).to_kind(Kind::Float);
    Ok(LinearFilter { weight, bias, rows: indices.len() * coverage.iter().filter(|&&c| c).count() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::image::Rgb32Image;
    use crate::progress::Silent;
    use crate::texture::pipeline::tensor_to_image;
    use crate::train::albedo::tests::procedural_pairs;
    use crate::texture::pairs::InMemoryPairs;
    use tch::nn::{self, Module};

    /// Ground truth made from A_up by a known 3×3 filter with channel mixing and a bias: the
    /// fitted 5×5 filter must reproduce it on held-out pairs (the weights themselves are not
    /// unique: A_up is smooth, so many kernels give the same image).
    #[test]
    fn reproduces_a_known_filter_on_held_out_pairs() {
        let (layout, src) = procedural_pairs(4, 32, 2);
        let vs = nn::VarStore::new(Device::Cpu);
        let conv = |k: i64| nn::conv2d(vs.root(), 3, 3, k, nn::ConvConfig { padding: k / 2, padding_mode: nn::PaddingMode::Reflect, ..Default::default() });
        let known = conv(3);
        tch::no_grad(|| {
            let w: Vec<f32> = (0..81).map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.02).collect();
            known.ws.shallow_clone().copy_(&Tensor::from_slice(&w).view([3, 3, 3, 3]));
            known.bs.as_ref().unwrap().shallow_clone().copy_(&Tensor::from_slice(&[0.01f32, -0.02, 0.03]));
        });
        let a_ups: Vec<Tensor> = src.pairs.iter().map(|(albedo, _)| bilinear_upsample_tensor(&image_to_tensor(&low_res_albedo(&layout, albedo, 16).unwrap(), Device::Cpu), 32)).collect();
        let truths: Vec<Tensor> = a_ups.iter().map(|a| tch::no_grad(|| a + known.forward(a))).collect();
        let pairs = InMemoryPairs { pairs: src.pairs.iter().zip(&truths).map(|((albedo, _), t)| (albedo.clone(), tensor_to_image(t, 0).unwrap())).collect::<Vec<(Vec<f32>, Rgb32Image)>>() };
        let f = fit_linear_filter(&pairs, &[0, 1, 2], &layout, 16, 32, 5, 1e-12, &Silent).unwrap();
        assert_eq!((f.weight.size(), f.bias.size()), (vec![3, 3, 5, 5], vec![3]));
        let fitted = conv(5);
        tch::no_grad(|| {
            fitted.ws.shallow_clone().copy_(&f.weight);
            fitted.bs.as_ref().unwrap().shallow_clone().copy_(&f.bias);
        });
        let coverage = rasterize(&layout, &vec![0.0; layout.uvs.len() * 3], 32, 32).unwrap().coverage;
        let mask = Tensor::from_slice(&coverage.iter().map(|&c| c as u8 as f32).collect::<Vec<_>>()).view([1, 1, 32, 32]);
        let max_err = |pred: &Tensor| ((pred - &truths[3]) * &mask).abs().max().double_value(&[]);
        let untouched = max_err(&a_ups[3]);
        let err = max_err(&tch::no_grad(|| &a_ups[3] + fitted.forward(&a_ups[3])));
        assert!(untouched > 0.01 && err < 1e-3 * untouched, "held-out error {err} (A_up alone {untouched})");
        assert!(fit_linear_filter(&pairs, &[0], &layout, 16, 32, 4, 1e-9, &Silent).is_err());
        assert!(fit_linear_filter(&pairs, &[], &layout, 16, 32, 3, 1e-9, &Silent).is_err());
    }

    /// The diagnosis behind the linear branch (docs/super-resolution.md): on a dataset's test
    /// pairs, PSNR and high-frequency energy of A_up + the least-squares k×k filter fitted on its
    /// training pairs, then with white multiplicative noise of standard deviation σ on top (what
    /// detail the input does not determine costs in PSNR). Run with
    /// `SDFM_SR_DATASET=dataset.sdfmdata cargo test --release -p sdfm -- --ignored linear_fit --nocapture`
    /// (`SDFM_SR_KERNELS=3,5,7`, `SDFM_SR_LOW_RES=64`).
    #[test]
    #[ignore = "needs a textured dataset (SDFM_SR_DATASET); a measurement, a minute per kernel"]
    fn least_squares_filter_and_noise_trade_off_on_a_dataset() {
        use crate::dataset::{Dataset, Split};
        use crate::model::super_resolution::gaussian_noise;
        use crate::texture::quality::{high_frequency_energy, psnr};
        use crate::texture::pairs::DatasetPairs;
        let Ok(path) = std::env::var("SDFM_SR_DATASET") else { return eprintln!("SDFM_SR_DATASET not set") };
        let env = |name: &str, default: &str| std::env::var(name).unwrap_or_else(|_| default.into());
        let low_res: usize = env("SDFM_SR_LOW_RES", "64").parse().unwrap();
        let ds = Dataset::open(std::path::Path::new(&path)).unwrap();
        let (train, test) = (DatasetPairs::new(&ds, Split::Train).unwrap(), DatasetPairs::new(&ds, Split::Test).unwrap());
        let layout = train.layout().unwrap();
        let t = train.texture(0).unwrap().width;
        let coverage = rasterize(&layout, &vec![0.0; ds.vertex_count() * 3], t, t).unwrap().coverage;
        let n = train.len().min(64);
        let chosen: Vec<usize> = (0..n).map(|j| j * train.len() / n).collect();
        for k in env("SDFM_SR_KERNELS", "3,5,7").split(',').map(|k| k.parse::<i64>().unwrap()) {
            let f = fit_linear_filter(&train, &chosen, &layout, low_res, t, k, 1e-6, &Silent).unwrap();
            for sigma in [0.0, 0.002, 0.004, 0.008] {
                let mut sums = [0.0f64; 5];
                for i in 0..test.len() {
                    let a_up = bilinear_upsample_tensor(&image_to_tensor(&low_res_albedo(&layout, &test.albedo(i).unwrap(), low_res).unwrap(), Device::Cpu), t);
                    let sharp = &a_up + a_up.reflection_pad2d([k / 2; 4]).conv2d(&f.weight, Some(&f.bias), [1, 1], [0, 0], [1, 1], 1);
                    let noise = gaussian_noise(i as u64, [1, 1, t as i64, t as i64], Device::Cpu) * sigma + 1.0;
                    let (out, bilinear, truth) = (tensor_to_image(&(sharp * noise).clamp(0.0, 1.0), 0).unwrap(), tensor_to_image(&a_up, 0).unwrap(), test.texture(i).unwrap());
                    let m = Some(coverage.as_slice());
                    for (s, v) in sums.iter_mut().zip([psnr(&out, &truth, m).unwrap(), psnr(&bilinear, &truth, m).unwrap(), high_frequency_energy(&out, m), high_frequency_energy(&bilinear, m), high_frequency_energy(&truth, m)]) {
                        *s += v / test.len() as f64;
                    }
                }
                let [p, pb, h, hb, ht] = sums;
                eprintln!("k {k}, σ {sigma}: PSNR {p:.2} dB vs bilinear {pb:.2} dB ({:+.2} dB); HF {h:.3e} = {:.2}× bilinear's {hb:.3e}, {:.1}% of the ground truth's {ht:.3e}", p - pb, h / hb, 100.0 * h / ht);
            }
        }
    }
}
