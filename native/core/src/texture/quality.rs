//! The quality bar: on held-out pairs, PSNR against the ground truth and high-frequency energy
//! of the super-resolved texture versus plain bilinear upsampling, with side-by-side crops.

use super::pairs::AlbedoPairs;
use super::pipeline::{bilinear_upsample, low_res_albedo};
use super::{rasterize, SuperResolver, UvLayout};
use crate::io::image::{write_png, Rgb32Image};
use crate::progress::{check, Progress};
use crate::{Error, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Peak signal-to-noise ratio (peak 1, linear values) of `a` against `b` over texels with
/// `mask` (all when `None`); infinite for identical images.
pub fn psnr(a: &Rgb32Image, b: &Rgb32Image, mask: Option<&[bool]>) -> Result<f64> {
    if (a.width, a.height) != (b.width, b.height) {
        return Err(Error::invalid("PSNR sizes", format!("{}×{} vs {}×{}", a.width, a.height, b.width, b.height), "images must match"));
    }
    let (mut se, mut n) = (0.0f64, 0usize);
    for i in 0..a.width * a.height {
        if mask.is_none_or(|m| m[i]) {
            for c in 0..3 {
                let d = (a.data[i * 3 + c] - b.data[i * 3 + c]) as f64;
                se += d * d;
            }
            n += 3;
        }
    }
    if n == 0 {
        return Err(Error::invalid("PSNR mask", "empty", "no texel to compare"));
    }
    Ok(10.0 * (1.0 / (se / n as f64)).log10())
}

/// Mean squared 4-neighbour Laplacian over texels whose neighbourhood lies in `mask`: the
/// energy of the finest detail, which bilinear upsampling loses.
pub fn high_frequency_energy(image: &Rgb32Image, mask: Option<&[bool]>) -> f64 {
    let (w, h) = (image.width, image.height);
    let inside = |x: usize, y: usize| mask.is_none_or(|m| m[y * w + x]);
    let (mut sum, mut n) = (0.0f64, 0usize);
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            if !(inside(x, y) && inside(x - 1, y) && inside(x + 1, y) && inside(x, y - 1) && inside(x, y + 1)) {
                continue;
            }
            for c in 0..3 {
                let v = |xx: usize, yy: usize| image.data[(yy * w + xx) * 3 + c] as f64;
                let lap = v(x - 1, y) + v(x + 1, y) + v(x, y - 1) + v(x, y + 1) - 4.0 * v(x, y);
                sum += lap * lap;
                n += 1;
            }
        }
    }
    if n == 0 {
        0.0
    } else {
        sum / n as f64
    }
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct SampleQuality {
    pub pair: usize,
    pub psnr_sr: f64,
    pub psnr_bilinear: f64,
    pub hf_sr: f64,
    pub hf_bilinear: f64,
    pub hf_truth: f64,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct QualityReport {
    /// Means over the evaluated pairs (PSNR in dB, over texels the UV layout covers).
    pub psnr_sr: f64,
    pub psnr_bilinear: f64,
    pub hf_sr: f64,
    pub hf_bilinear: f64,
    pub hf_truth: f64,
    pub samples: Vec<SampleQuality>,
    /// Side-by-side crops written: bilinear | super-resolved | ground truth.
    pub crops: Vec<PathBuf>,
}

/// The quality bar's margins: a texture must beat bilinear upsampling by more than noise in the
/// mean PSNR, and restore a real share of the detail bilinear loses, not a rounding error of it.
pub const PSNR_MARGIN_DB: f64 = 0.1;
/// Super-resolved high-frequency energy must be at least this multiple of bilinear's.
pub const HF_MIN_RATIO: f64 = 2.0;

impl QualityReport {
    /// Mean PSNR gain over bilinear, in dB.
    pub fn psnr_gain(&self) -> f64 {
        self.psnr_sr - self.psnr_bilinear
    }

    /// Super-resolved high-frequency energy as a multiple of bilinear's (infinite when bilinear
    /// has none and super-resolution some; 1 when neither has any).
    pub fn hf_ratio(&self) -> f64 {
        if self.hf_bilinear > 0.0 {
            self.hf_sr / self.hf_bilinear
        } else if self.hf_sr > 0.0 {
            f64::INFINITY
        } else {
            1.0
        }
    }

    /// Whether super-resolution beats bilinear in PSNR by more than [`PSNR_MARGIN_DB`] and has at
    /// least [`HF_MIN_RATIO`] × bilinear's high-frequency energy.
    pub fn passes(&self) -> bool {
        self.psnr_passes() && self.hf_passes()
    }

    fn psnr_passes(&self) -> bool {
        self.psnr_gain() > PSNR_MARGIN_DB
    }

    fn hf_passes(&self) -> bool {
        self.hf_ratio() >= HF_MIN_RATIO
    }

    pub fn summary(&self) -> String {
        let verdict = |ok: bool| if ok { "met" } else { "NOT met" };
        format!(
            "{} held-out pairs: PSNR super-resolved {:.2} dB vs bilinear {:.2} dB ({:+.2} dB; bar: > +{PSNR_MARGIN_DB} dB, {}); high-frequency energy super-resolved {:.3e} = {:.2}× bilinear's {:.3e} (bar: ≥ {HF_MIN_RATIO}×, {}), {:.1}% of the ground truth's {:.3e}; {}",
            self.samples.len(),
            self.psnr_sr,
            self.psnr_bilinear,
            self.psnr_gain(),
            verdict(self.psnr_passes()),
            self.hf_sr,
            self.hf_ratio(),
            self.hf_bilinear,
            verdict(self.hf_passes()),
            100.0 * self.hf_sr / self.hf_truth,
            self.hf_truth,
            if self.passes() { "passes the quality bar" } else { "does NOT pass the quality bar" }
        )
    }
}

/// Evaluates `sr` on `pairs[indices]`; with `crops_dir`, writes `crop_<pair>.png` there
/// (`crop` texels square, centred on the covered texels' centroid).
pub fn evaluate(
    sr: &SuperResolver,
    pairs: &dyn AlbedoPairs,
    indices: &[usize],
    layout: &UvLayout,
    crops_dir: Option<&Path>,
    crop: usize,
    progress: &dyn Progress,
) -> Result<QualityReport> {
    if indices.is_empty() {
        return Err(Error::invalid("held-out pairs", 0, "need at least one pair to evaluate"));
    }
    let t = sr.meta.target_size;
    let zeros = vec![0.0f32; layout.triangles.iter().flatten().map(|&i| i as usize + 1).max().unwrap_or(0) * 3];
    let mask = rasterize(layout, &zeros, t, t)?.coverage;
    let mut report = QualityReport::default();
    progress.start("albedo-report", indices.len() as u64);
    for &i in indices {
        check(progress)?;
        let truth = pairs.texture(i)?;
        let low = low_res_albedo(layout, &pairs.albedo(i)?, sr.meta.low_res)?;
        let bilinear = bilinear_upsample(&low, t)?;
        let out = sr.upscale(&low)?;
        let q = SampleQuality {
            pair: i,
            psnr_sr: psnr(&out, &truth, Some(&mask))?,
            psnr_bilinear: psnr(&bilinear, &truth, Some(&mask))?,
            hf_sr: high_frequency_energy(&out, Some(&mask)),
            hf_bilinear: high_frequency_energy(&bilinear, Some(&mask)),
            hf_truth: high_frequency_energy(&truth, Some(&mask)),
        };
        if let Some(dir) = crops_dir {
            let c = crop.min(t);
            let (x0, y0) = crop_origin(&mask, t, c);
            let strip = Rgb32Image::hstack(&[&bilinear.crop(x0, y0, c, c)?, &out.crop(x0, y0, c, c)?, &truth.crop(x0, y0, c, c)?])?;
            let path = dir.join(format!("crop_{i:04}.png"));
            write_png(&path, &strip)?;
            report.crops.push(path);
        }
        progress.message(&format!("pair {i}: PSNR {:.2} dB (bilinear {:.2} dB)", q.psnr_sr, q.psnr_bilinear));
        report.samples.push(q);
        progress.advance(1);
    }
    let mean = |f: fn(&SampleQuality) -> f64| report.samples.iter().map(f).sum::<f64>() / report.samples.len() as f64;
    report.psnr_sr = mean(|q| q.psnr_sr);
    report.psnr_bilinear = mean(|q| q.psnr_bilinear);
    report.hf_sr = mean(|q| q.hf_sr);
    report.hf_bilinear = mean(|q| q.hf_bilinear);
    report.hf_truth = mean(|q| q.hf_truth);
    Ok(report)
}

/// Top-left corner of a `c`-square window centred on the covered texels, inside the image.
fn crop_origin(mask: &[bool], t: usize, c: usize) -> (usize, usize) {
    let (mut sx, mut sy, mut n) = (0usize, 0usize, 0usize);
    for (i, _) in mask.iter().enumerate().filter(|(_, &m)| m) {
        sx += i % t;
        sy += i / t;
        n += 1;
    }
    let (cx, cy) = if n == 0 { (t / 2, t / 2) } else { (sx / n, sy / n) };
    let clampo = |v: usize| v.saturating_sub(c / 2).min(t - c);
    (clampo(cx), clampo(cy))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn psnr_and_high_frequency_energy_known_values() {
        let a = Rgb32Image::from_data(4, 4, vec![0.5; 48]).unwrap();
        let b = Rgb32Image::from_data(4, 4, vec![0.6; 48]).unwrap();
        assert!(psnr(&a, &a, None).unwrap().is_infinite());
        assert!((psnr(&a, &b, None).unwrap() - 20.0).abs() < 1e-4, "MSE 0.01 → 20 dB");
        assert_eq!(high_frequency_energy(&a, None), 0.0);
        // A ±0.1 checkerboard: Laplacian ∓0.8 at every interior texel → energy 0.64.
        let mut checker = a.clone();
        for y in 0..4 {
            for x in 0..4 {
                let s = if (x + y) % 2 == 0 { 0.1 } else { -0.1 };
                checker.set_pixel(x, y, [0.5 + s; 3]);
            }
        }
        assert!((high_frequency_energy(&checker, None) - 0.64).abs() < 1e-6);
        let mask: Vec<bool> = (0..16).map(|i| i < 8).collect();
        assert!(psnr(&a, &b, Some(&mask)).is_ok());
        assert!(psnr(&a, &b, Some(&[false; 16])).is_err());
    }

    fn report(psnr_sr: f64, psnr_bilinear: f64, hf_sr: f64, hf_bilinear: f64) -> QualityReport {
        QualityReport { psnr_sr, psnr_bilinear, hf_sr, hf_bilinear, hf_truth: 1e-3, ..Default::default() }
    }

    #[test]
    fn passes_needs_both_margins() {
        assert!(report(41.0, 40.0, 3e-6, 1e-6).passes());
        // Above bilinear, but within the PSNR margin.
        assert!(!report(40.0 + PSNR_MARGIN_DB * 0.5, 40.0, 3e-6, 1e-6).passes());
        assert!(!report(39.0, 40.0, 3e-6, 1e-6).passes());
        // More energy than bilinear, but less than the stated multiple (the old `>` passed this).
        assert!(!report(41.0, 40.0, 1.0001e-6, 1e-6).passes());
        assert!(report(41.0, 40.0, HF_MIN_RATIO * 1e-6, 1e-6).passes());
        assert!(report(41.0, 40.0, 1e-6, 0.0).passes() && !report(41.0, 40.0, 0.0, 0.0).passes());
        let s = report(40.05, 40.0, 5e-6, 1e-6).summary();
        assert!(s.contains("+0.05 dB") && s.contains("5.00×") && s.contains("0.5% of the ground truth") && s.contains("does NOT pass"), "{s}");
        let s = report(41.0, 40.0, 5e-6, 1e-6).summary();
        assert!(s.contains("passes the quality bar") && !s.contains("NOT"), "{s}");
    }
}
