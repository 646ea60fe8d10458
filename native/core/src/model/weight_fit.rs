//! Blendweights fitted through a decoder: the one search that training's re-estimation turns
//! (`train::reestimate`) and the Apps' refinement (`apps::fit`) both run. Only the weights are
//! differentiated (the network gets no gradient); each step is Adam's, projected onto the
//! search's bounds.

use crate::Result;
use tch::{Kind, Tensor};

/// How a weight search runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WeightSearch {
    /// Adam steps.
    pub steps: usize,
    /// Adam's rate, in weight units.
    pub learning_rate: f64,
    /// Every step ends inside these (lowest, highest) weights.
    pub bounds: (f32, f32),
    /// Weight of Σₑ bₑ beside each frame's error term: a pull toward the fewest muscles that
    /// explain the frame (an L1 norm where the bounds keep weights non-negative).
    pub sparsity: f64,
}

/// Weights (rows × E) under which `decode` (weights → geometry, rows × K, differentiable) comes
/// closest to `target` (rows × K), from `start`: per frame the mean squared coordinate error over
/// `scale2` plus `sparsity`·Σb, minimised by `search.steps` projected Adam steps. Frames are
/// independent (the loss is their sum). `each_step` runs after every step (progress, cancelling).
pub fn fit_weights(decode: &dyn Fn(&Tensor) -> Result<Tensor>, target: &Tensor, start: &Tensor, scale2: f64, search: &WeightSearch, each_step: &mut dyn FnMut() -> Result<()>) -> Result<Tensor> {
    let (lo, hi) = (search.bounds.0 as f64, search.bounds.1 as f64);
    let mut b = start.f_detach()?.f_clamp(lo, hi)?;
    let (mut m, mut s) = (b.f_zeros_like()?, b.f_zeros_like()?);
    let (beta1, beta2) = (0.9f64, 0.999f64);
    for step in 1..=search.steps {
        let x = b.f_detach()?.f_set_requires_grad(true)?;
        let error = decode(&x)?.f_sub(target)?.f_square()?.f_mean_dim([1i64].as_slice(), false, Kind::Float)?.f_div_scalar(scale2)?;
        let loss = error.f_add(&x.f_sum_dim_intlist([1i64].as_slice(), false, Kind::Float)?.f_mul_scalar(search.sparsity)?)?.f_sum(Kind::Float)?;
        let grad = Tensor::f_run_backward(&[&loss], &[&x], false, false)?.remove(0);
        tch::no_grad(|| -> Result<()> {
            m = m.f_mul_scalar(beta1)?.f_add(&grad.f_mul_scalar(1.0 - beta1)?)?;
            s = s.f_mul_scalar(beta2)?.f_add(&grad.f_square()?.f_mul_scalar(1.0 - beta2)?)?;
            let (c1, c2) = (1.0 - beta1.powi(step as i32), 1.0 - beta2.powi(step as i32));
            let update = m.f_div_scalar(c1)?.f_div(&s.f_div_scalar(c2)?.f_sqrt()?.f_add_scalar(1e-8)?)?.f_mul_scalar(search.learning_rate)?;
            b = b.f_sub(&update)?.f_clamp(lo, hi)?;
            Ok(())
        })?;
        each_step()?;
    }
    Ok(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fixed nonlinear map of two weights: the search finds the weights that made a target,
    /// stays in its bounds, and the sparsity pull lowers a weight the target does not need.
    #[test]
    fn the_search_recovers_weights_through_a_nonlinear_map_within_its_bounds() {
        let decode = |b: &Tensor| -> Result<Tensor> { Ok(Tensor::cat(&[b.shallow_clone(), b.square(), b.sin()], 1)) };
        let truth = Tensor::from_slice(&[0.3f32, 0.8, 1.2, 0.0]).view([2, 2]);
        let target = decode(&truth).unwrap();
        let start = Tensor::from_slice(&[1.5f32, 0.1, 0.2, 1.9]).view([2, 2]);
        let mut steps = 0;
        let search = WeightSearch { steps: 400, learning_rate: 0.02, bounds: (0.0, 2.0), sparsity: 0.0 };
        let b = fit_weights(&decode, &target, &start, 1.0, &search, &mut || Ok(steps += 1)).unwrap();
        assert_eq!(steps, 400);
        let err = (&b - &truth).abs().max().double_value(&[]);
        assert!(err < 0.02, "{b:?}");
        let bounded = fit_weights(&decode, &target, &start, 1.0, &WeightSearch { bounds: (0.5, 2.0), ..search }, &mut || Ok(())).unwrap();
        assert!(bounded.min().double_value(&[]) >= 0.5 - 1e-6 && bounded.max().double_value(&[]) <= 2.0 + 1e-6);
        let sparse = fit_weights(&decode, &target, &start, 1.0, &WeightSearch { sparsity: 0.5, ..search }, &mut || Ok(())).unwrap();
        assert!(sparse.sum(Kind::Double).double_value(&[]) < b.sum(Kind::Double).double_value(&[]) - 0.05, "{sparse:?} vs {b:?}");
    }
}
