//! Paired bootstrap intervals over subjects: every model's figure is recomputed on the same
//! resamples of the subjects, so a difference between two models gets an interval too.

use crate::synth::random::{derive, Rng};
use serde::Serialize;
use std::ops::AddAssign;

/// Bootstrap resamples of the subjects behind each interval.
pub const BOOTSTRAP: usize = 1000;

/// A figure and its bootstrap 95 % interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Interval {
    pub value: f64,
    pub low: f64,
    pub high: f64,
}

impl Interval {
    /// `value [low, high]` with `digits` decimals.
    pub fn cell(&self, digits: usize) -> String {
        format!("{:.d$} [{:.d$}, {:.d$}]", self.value, self.low, self.high, d = digits)
    }
}

/// `count` resamples (with replacement) of `subjects` subject indices, seeded by `seed`.
pub fn resamples(subjects: usize, count: usize, seed: u64) -> Vec<Vec<usize>> {
    let mut rng = Rng::new(derive(seed, "bootstrap", 0));
    (0..count).map(|_| (0..subjects).map(|_| rng.below(subjects)).collect()).collect()
}

/// A figure of per-subject values summed over a draw of subjects: `per(m, s)` is model `m`'s
/// value on subject `s`, and `figure` reads the sums per model through its argument. The value
/// is the figure on all subjects, the interval its 2.5 and 97.5 percentiles over `resamples`.
pub fn interval<T: Copy + Default + AddAssign>(resamples: &[Vec<usize>], subjects: usize, figure: &dyn Fn(&dyn Fn(usize) -> T) -> f64, per: &dyn Fn(usize, usize) -> T) -> Interval {
    let summed = |draw: &mut dyn Iterator<Item = usize>, m: usize| {
        let mut a = T::default();
        for s in draw {
            a += per(m, s);
        }
        a
    };
    let value = figure(&|m| summed(&mut (0..subjects), m));
    let mut draws: Vec<f64> = resamples.iter().map(|r| figure(&|m| summed(&mut r.iter().copied(), m))).filter(|v| v.is_finite()).collect();
    draws.sort_by(f64::total_cmp);
    let at = |q: f64| if draws.is_empty() { f64::NAN } else { draws[((q * (draws.len() - 1) as f64).round() as usize).min(draws.len() - 1)] };
    Interval { value, low: at(0.025), high: at(0.975) }
}

/// The mean over subjects of `per_subject[m]` for each model m's list alone (`minus` None), or
/// of model `m`'s minus model `minus`'s, paired on the same resamples.
pub fn mean_interval(resamples: &[Vec<usize>], per_subject: &[&[f32]], m: usize, minus: Option<usize>) -> Interval {
    let n = per_subject[m].len();
    let per = |k: usize, s: usize| per_subject[k][s] as f64;
    match minus {
        None => interval(resamples, n, &|get| get(m) / n as f64, &per),
        Some(o) => interval(resamples, n, &|get| (get(m) - get(o)) / n as f64, &per),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_constant_has_a_point_interval_and_a_paired_difference_cancels_shared_spread() {
        let r = resamples(20, 200, 3);
        let flat = [2.0f32; 20];
        let i = mean_interval(&r, &[&flat], 0, None);
        assert_eq!((i.value, i.low, i.high), (2.0, 2.0, 2.0));
        // Subjects differ a lot, but b is always a + 0.1: the difference's interval is a point
        // while each model's own interval is wide.
        let a: Vec<f32> = (0..20).map(|s| s as f32).collect();
        let b: Vec<f32> = a.iter().map(|x| x + 0.1).collect();
        let own = mean_interval(&r, &[&a, &b], 1, None);
        let diff = mean_interval(&r, &[&a, &b], 1, Some(0));
        assert!(own.high - own.low > 2.0, "{own:?}");
        assert!((diff.low - 0.1).abs() < 1e-5 && (diff.high - 0.1).abs() < 1e-5, "{diff:?}");
    }
}
