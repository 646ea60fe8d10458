//! Memory read bandwidth of this machine, measured now: the floor under any decode is the
//! decoder's weight bytes divided by it (every weight is read once per decode).

use rayon::prelude::*;

/// Independent partial sums per chunk: a single running f32 sum is one dependent add per
/// element (float addition is not reassociated), which caps it at ~1 element per add latency,
/// i.e. it measured the adder (~3–4 GB/s per core), not the memory. Sixteen lanes vectorise.
const LANES: usize = 16;

fn lane_sum(chunk: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let mut blocks = chunk.chunks_exact(LANES);
    for b in &mut blocks {
        for (a, x) in acc.iter_mut().zip(b) {
            *a += x;
        }
    }
    acc.iter().sum::<f32>() + blocks.remainder().iter().sum::<f32>()
}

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

    #[test]
    fn lane_sum_adds_every_element() {
        let v: Vec<f32> = (0..1000).map(|i| (i % 5) as f32).collect();
        assert_eq!(super::lane_sum(&v), v.iter().sum::<f32>());
        assert_eq!(super::lane_sum(&v[..7]), v[..7].iter().sum::<f32>());
    }
}
