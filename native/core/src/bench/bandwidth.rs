//! Memory read bandwidth of this machine, measured now: the floor under any decode is the
//! decoder's weight bytes divided by it (every weight is read once per decode).

use crate::tensor_ops::lane_sum;
use rayon::prelude::*;

/// Best-of-`runs` read bandwidth in bytes per second, summing a `megabytes` buffer on all of
/// rayon's threads (the way a matrix–vector product streams its weights).
pub fn read_bandwidth(megabytes: usize, runs: usize) -> f64 {
    let n = megabytes * 1024 * 1024 / 4;
    let data: Vec<f32> = (0..n).map(|i| (i % 7) as f32).collect();
    let t = super::timing::time(1, runs, || data.par_chunks(1 << 16).map(lane_sum).sum::<f32>());
    (n * 4) as f64 / t.best_s
}

#[cfg(test)]
mod tests {
    #[test]
    fn measures_a_positive_finite_rate() {
        let b = super::read_bandwidth(8, 2);
        assert!(b.is_finite() && b > 1e8, "{b}");
    }
}
