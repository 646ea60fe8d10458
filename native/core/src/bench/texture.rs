//! Speed of one super-resolved texture on the current device, next to plain bilinear upsampling
//! measured in the same run.

use crate::model::super_resolution::Config;
use crate::texture::pipeline::bilinear_upsample_tensor;
use crate::texture::sr_file::{SrMeta, SuperResolver};
use crate::Result;
use serde::Serialize;
use std::time::Instant;
use tch::{Device, Kind, Tensor};

#[derive(Clone, Debug, Serialize)]
pub struct BenchResult {
    pub size: usize,
    pub low_res: usize,
    pub parameters: i64,
    pub threads: i32,
    /// Median seconds for bilinear upsampling + G_Res on one texture.
    pub seconds_per_texture: f64,
    /// Median seconds for the bilinear upsampling alone.
    pub seconds_bilinear: f64,
}

/// Times `reps` (after one warm-up) super-resolutions of a random `low_res`² texture to `size`².
pub fn bench(cfg: &Config, low_res: usize, size: usize, reps: usize, device: Device) -> Result<BenchResult> {
    let sr = SuperResolver::new(SrMeta::untrained(cfg.clone(), low_res, size), device)?;
    let low = Tensor::rand([1, 3, low_res as i64, low_res as i64], (Kind::Float, device));
    let median = |mut v: Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        v[v.len() / 2]
    };
    let time = |f: &dyn Fn() -> Tensor| -> Vec<f64> {
        let _ = f().sum(Kind::Float).double_value(&[]);
        (0..reps.max(1))
            .map(|_| {
                let t = Instant::now();
                // Reading a value back waits for asynchronous (CUDA) work.
                let _ = f().sum(Kind::Float).double_value(&[]);
                t.elapsed().as_secs_f64()
            })
            .collect()
    };
    let full = time(&|| sr.upscale_tensor(&bilinear_upsample_tensor(&low, size)));
    let bilinear = time(&|| bilinear_upsample_tensor(&low, size));
    Ok(BenchResult {
        size,
        low_res,
        parameters: sr.parameter_count(),
        threads: tch::get_num_threads(),
        seconds_per_texture: median(full),
        seconds_bilinear: median(bilinear),
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn bench_reports_sizes_and_positive_times() {
        let r = super::bench(&super::Config::tiny(), 8, 32, 1, tch::Device::Cpu).unwrap();
        assert_eq!((r.size, r.low_res), (32, 8));
        assert!(r.parameters > 0 && r.seconds_per_texture > 0.0 && r.seconds_bilinear > 0.0);
    }
}
