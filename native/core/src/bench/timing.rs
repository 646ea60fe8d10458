//! Repeated timing with warm-up; the median resists the other processes of a shared machine.

use std::time::Instant;

#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Timing {
    pub median_s: f64,
    pub best_s: f64,
    pub runs: usize,
}

/// Runs `f` `warmup` times untimed, then `runs` times timed.
pub fn time<T>(warmup: usize, runs: usize, mut f: impl FnMut() -> T) -> Timing {
    for _ in 0..warmup {
        std::hint::black_box(f());
    }
    Timing::of(
        (0..runs.max(1))
            .map(|_| {
                let t = Instant::now();
                std::hint::black_box(f());
                t.elapsed().as_secs_f64()
            })
            .collect(),
    )
}

impl Timing {
    /// The median and best of `samples` (seconds; at least one).
    pub fn of(mut samples: Vec<f64>) -> Timing {
        samples.sort_by(f64::total_cmp);
        Timing { median_s: samples[samples.len() / 2], best_s: samples[0], runs: samples.len() }
    }
}
