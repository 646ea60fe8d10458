//! Blendweights of a captured frame (§3.2): the least-squares weights of a subject's own static
//! expression shapes (deltas from its neutral) that best explain the frame, optionally bounded
//! (captures: [0, 1] like the sliders; the built-in database: [0, 2], its trajectories' range);
//! the RMS residual says how far the linear fit is from the capture (which stays the training
//! target). The one linear blendshape fit: `sdfm dataset build`, `sdfm fit`, `sdfm eval` and the
//! built-in database's frame labels all call it.

use crate::{Error, Result};
use rayon::prelude::*;

/// The bounds of a bounded fit of captured frames: non-negative and at most 1, like an animator's
/// sliders (unbounded least squares buys its residual with weights far outside what the network
/// ever saw).
pub const SLIDER_BOUNDS: (f32, f32) = (0.0, 1.0);

/// A subject's blendshape basis with its Gram matrix factored once, for fitting many frames.
pub struct BlendshapeBasis {
    neutral: Vec<[f32; 3]>,
    /// E deltas, each V×3 flattened.
    deltas: Vec<Vec<f32>>,
    gram: Vec<f64>,
    /// Lower Cholesky factor of the (slightly regularised) Gram matrix.
    chol: Vec<f64>,
}

impl BlendshapeBasis {
    /// `deltas[k]` = expression k − neutral. An all-zero delta (an expression the subject lacks)
    /// gets weight 0.
    pub fn new(neutral: &[[f32; 3]], deltas: &[&[[f32; 3]]]) -> Result<Self> {
        let v = neutral.len();
        if let Some((k, d)) = deltas.iter().enumerate().find(|(_, d)| d.len() != v) {
            return Err(Error::invalid("expression_deltas", format!("delta {k} with {} vertices", d.len()), format!("the neutral has {v}")));
        }
        let flat: Vec<Vec<f32>> = deltas.iter().map(|d| bytemuck::cast_slice::<[f32; 3], f32>(d).to_vec()).collect();
        let e = flat.len();
        let gram_rows: Vec<Vec<f64>> = (0..e).into_par_iter().map(|i| (0..e).map(|j| if j < i { 0.0 } else { dot(&flat[i], &flat[j]) }).collect()).collect();
        let mut gram = vec![0.0; e * e];
        for i in 0..e {
            for j in i..e {
                gram[i * e + j] = gram_rows[i][j];
                gram[j * e + i] = gram_rows[i][j];
            }
        }
        let trace: f64 = (0..e).map(|i| gram[i * e + i]).sum();
        // A small ridge keeps rank-deficient bases (duplicate, missing or collinear shapes)
        // solvable: the Gram entries carry f32 rounding (~1e-6 relative), and a ridge below that
        // let dependent shapes blow the weights up to ±inf.
        let ridge = 1e-6 * (trace / e.max(1) as f64).max(1e-30);
        let chol = cholesky(&gram, e, ridge);
        Ok(BlendshapeBasis { neutral: neutral.to_vec(), deltas: flat, gram, chol })
    }

    pub fn expression_count(&self) -> usize {
        self.deltas.len()
    }

    /// Weights for `frame` and the RMS per-vertex distance between the frame and the fit;
    /// `bounded`: within [`SLIDER_BOUNDS`].
    pub fn fit(&self, frame: &[[f32; 3]], bounded: bool) -> Result<(Vec<f32>, f32)> {
        self.fit_within(frame, bounded.then_some(SLIDER_BOUNDS))
    }

    /// [`Self::fit`] with the weights in `bounds` = (lo, hi) (lo ≤ hi), or unbounded.
    pub fn fit_within(&self, frame: &[[f32; 3]], bounds: Option<(f32, f32)>) -> Result<(Vec<f32>, f32)> {
        let v = self.neutral.len();
        if frame.len() != v {
            return Err(Error::invalid("frame", format!("{} vertices", frame.len()), format!("the neutral has {v}")));
        }
        let e = self.deltas.len();
        let target: Vec<f32> = frame.iter().zip(&self.neutral).flat_map(|(f, n)| [f[0] - n[0], f[1] - n[1], f[2] - n[2]]).collect();
        let c: Vec<f64> = self.deltas.par_iter().map(|d| dot(d, &target)).collect();
        let mut w = solve_cholesky(&self.chol, e, &c);
        if let Some((lo, hi)) = bounds {
            box_qp(&self.gram, &c, &mut w, e, (lo as f64, hi as f64));
        }
        let weights: Vec<f32> = w.iter().map(|&x| x as f32).collect();
        Ok((weights.clone(), self.residual_of(&target, &weights)))
    }

    /// RMS per-vertex distance of `frame` from `neutral + Σ w_k delta_k`.
    pub fn residual(&self, frame: &[[f32; 3]], weights: &[f32]) -> f32 {
        let target: Vec<f32> = frame.iter().zip(&self.neutral).flat_map(|(f, n)| [f[0] - n[0], f[1] - n[1], f[2] - n[2]]).collect();
        self.residual_of(&target, weights)
    }

    fn residual_of(&self, target: &[f32], weights: &[f32]) -> f32 {
        let v = self.neutral.len();
        if v == 0 {
            return 0.0;
        }
        let sum: f64 = target
            .par_chunks(3 * 1024)
            .enumerate()
            .map(|(chunk, t)| {
                let base = chunk * 3 * 1024;
                t.iter()
                    .enumerate()
                    .map(|(j, &x)| {
                        let fit: f64 = self.deltas.iter().zip(weights).map(|(d, &w)| w as f64 * d[base + j] as f64).sum();
                        (x as f64 - fit).powi(2)
                    })
                    .sum::<f64>()
            })
            .sum();
        (sum / v as f64).sqrt() as f32
    }
}

/// One-off fit: weights of `expression_deltas` (each expression − `neutral`) explaining `frame`,
/// bounded to [0, 1] when asked; returns (weights, RMS residual in the data's units).
pub fn fit_blendweights(neutral: &[[f32; 3]], expression_deltas: &[&[[f32; 3]]], frame: &[[f32; 3]], bounded: bool) -> Result<(Vec<f32>, f32)> {
    BlendshapeBasis::new(neutral, expression_deltas)?.fit(frame, bounded)
}

fn dot(a: &[f32], b: &[f32]) -> f64 {
    // f32 products summed in chunks then in f64: accurate enough and vectorises.
    a.chunks(256).zip(b.chunks(256)).map(|(x, y)| x.iter().zip(y).map(|(p, q)| p * q).sum::<f32>() as f64).sum()
}

fn cholesky(a: &[f64], n: usize, ridge: f64) -> Vec<f64> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = a[i * n + j] + if i == j { ridge } else { 0.0 };
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            l[i * n + j] = if i == j { s.max(ridge).sqrt() } else { s / l[j * n + j] };
        }
    }
    l
}

fn solve_cholesky(l: &[f64], n: usize, b: &[f64]) -> Vec<f64> {
    let mut y = b.to_vec();
    for i in 0..n {
        for k in 0..i {
            y[i] -= l[i * n + k] * y[k];
        }
        y[i] /= l[i * n + i];
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            y[i] -= l[k * n + i] * y[k];
        }
        y[i] /= l[i * n + i];
    }
    y
}

/// min ½wᵀGw − cᵀw subject to lo ≤ w ≤ hi, by projected coordinate descent (exact per
/// coordinate, converges for a positive semi-definite G), starting from the clamped unbounded
/// solution. A coordinate without a shape (zero diagonal) gets 0, or the bound nearest it.
fn box_qp(g: &[f64], c: &[f64], w: &mut [f64], n: usize, (lo, hi): (f64, f64)) {
    for x in w.iter_mut() {
        *x = x.clamp(lo, hi);
    }
    let scale = (0..n).map(|i| g[i * n + i]).fold(0.0f64, f64::max).max(1e-300);
    for _ in 0..20_000 {
        let mut change = 0.0f64;
        for k in 0..n {
            let gkk = g[k * n + k];
            if gkk <= 1e-14 * scale {
                let none = 0.0f64.clamp(lo, hi);
                change = change.max((w[k] - none).abs());
                w[k] = none;
                continue;
            }
            let grad: f64 = (0..n).map(|j| g[k * n + j] * w[j]).sum::<f64>() - c[k];
            let next = (w[k] - grad / gkk).clamp(lo, hi);
            change = change.max((next - w[k]).abs());
            w[k] = next;
        }
        if change < 1e-10 {
            break;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn basis(v: usize, e: usize) -> (Vec<[f32; 3]>, Vec<Vec<[f32; 3]>>) {
        let neutral: Vec<[f32; 3]> = (0..v).map(|i| [i as f32 * 0.1, (i as f32 * 0.37).sin(), 1.0]).collect();
        let deltas = (0..e).map(|k| (0..v).map(|i| {
            let t = i as f32 * 0.05 + k as f32;
            [(t * 1.3).sin(), (t * 0.7 + k as f32).cos(), (t * 2.1).sin() * 0.5]
        }).collect()).collect();
        (neutral, deltas)
    }

    fn combine(neutral: &[[f32; 3]], deltas: &[Vec<[f32; 3]>], w: &[f32]) -> Vec<[f32; 3]> {
        neutral.iter().enumerate().map(|(i, n)| {
            let mut p = *n;
            for (d, &wk) in deltas.iter().zip(w) {
                for c in 0..3 {
                    p[c] += wk * d[i][c];
                }
            }
            p
        }).collect()
    }

    #[test]
    fn recovers_known_weights_of_a_linear_combination() {
        let (neutral, deltas) = basis(300, 6);
        let truth = [0.2, 0.0, 0.9, 0.45, 1.0, 0.05];
        let frame = combine(&neutral, &deltas, &truth);
        let refs: Vec<&[[f32; 3]]> = deltas.iter().map(Vec::as_slice).collect();
        for bounded in [false, true] {
            let (w, r) = fit_blendweights(&neutral, &refs, &frame, bounded).unwrap();
            for (a, b) in w.iter().zip(truth) {
                assert!((a - b).abs() < 1e-3, "{w:?} vs {truth:?}");
            }
            assert!(r < 1e-3, "residual {r}");
        }
    }

    #[test]
    fn nonlinear_frames_have_a_positive_residual() {
        let (neutral, deltas) = basis(300, 4);
        let refs: Vec<&[[f32; 3]]> = deltas.iter().map(Vec::as_slice).collect();
        let mut frame = combine(&neutral, &deltas, &[0.5, 0.5, 0.0, 0.0]);
        for (i, p) in frame.iter_mut().enumerate() {
            p[2] += 0.3 * (i as f32 * 0.21).cos().powi(3);
        }
        let basis = BlendshapeBasis::new(&neutral, &refs).unwrap();
        let (w, r) = basis.fit(&frame, false).unwrap();
        assert!(r > 0.01, "residual {r}");
        assert!((basis.residual(&frame, &w) - r).abs() < 1e-6);
        // It is the least-squares optimum: nudging any weight makes it worse.
        for k in 0..4 {
            let mut moved = w.clone();
            moved[k] += 0.01;
            assert!(basis.residual(&frame, &moved) > r);
        }
    }

    #[test]
    fn bounded_fit_stays_in_the_unit_box_and_is_optimal_there() {
        let (neutral, deltas) = basis(200, 5);
        let frame = combine(&neutral, &deltas, &[1.6, -0.7, 0.3, 2.0, -0.2]);
        let refs: Vec<&[[f32; 3]]> = deltas.iter().map(Vec::as_slice).collect();
        let b = BlendshapeBasis::new(&neutral, &refs).unwrap();
        let (free, _) = b.fit(&frame, false).unwrap();
        assert!(free.iter().any(|w| !(0.0..=1.0).contains(w)));
        let (w, r) = b.fit(&frame, true).unwrap();
        assert!(w.iter().all(|x| (0.0..=1.0).contains(x)), "{w:?}");
        // Optimal in the box: no feasible coordinate step lowers the residual.
        for k in 0..5 {
            for step in [-0.01f32, 0.01] {
                let mut m = w.clone();
                m[k] = (m[k] + step).clamp(0.0, 1.0);
                assert!(b.residual(&frame, &m) >= r - 1e-6, "{k} {step}");
            }
        }
        let mut clamped = free.clone();
        clamped.iter_mut().for_each(|x| *x = x.clamp(0.0, 1.0));
        assert!(b.residual(&frame, &clamped) >= r);
    }

    #[test]
    fn linearly_dependent_shapes_give_finite_weights_that_fit() {
        // Regression: a duplicate and a multiple of one shape gave ±inf weights.
        let (neutral, deltas) = basis(400, 2);
        let dependent = vec![deltas[0].clone(), deltas[0].clone(), deltas[0].iter().map(|d| d.map(|x| 2.0 * x)).collect(), deltas[1].clone()];
        let refs: Vec<&[[f32; 3]]> = dependent.iter().map(Vec::as_slice).collect();
        let frame = combine(&neutral, &deltas, &[0.5, 0.25]);
        let (w, r) = fit_blendweights(&neutral, &refs, &frame, false).unwrap();
        assert!(w.iter().all(|x| x.is_finite() && x.abs() < 2.0), "{w:?}");
        assert!(r < 1e-3, "residual {r}");
        assert!((w[0] + w[1] + 2.0 * w[2] - 0.5).abs() < 1e-3 && (w[3] - 0.25).abs() < 1e-3, "{w:?}");
    }

    #[test]
    fn missing_shapes_get_zero_weight_and_sizes_are_checked() {
        let (neutral, mut deltas) = basis(100, 3);
        deltas[1] = vec![[0.0; 3]; 100];
        let frame = combine(&neutral, &deltas, &[0.3, 0.0, 0.6]);
        let refs: Vec<&[[f32; 3]]> = deltas.iter().map(Vec::as_slice).collect();
        let (w, _) = fit_blendweights(&neutral, &refs, &frame, false).unwrap();
        assert!(w[1].abs() < 1e-6 && (w[0] - 0.3).abs() < 1e-3 && (w[2] - 0.6).abs() < 1e-3, "{w:?}");
        assert!(fit_blendweights(&neutral, &refs, &frame[..50], false).is_err());
        assert!(fit_blendweights(&neutral[..50], &refs, &frame[..50], false).is_err());
    }
}
