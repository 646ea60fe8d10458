//! Small tch computations on host arrays; also the smoke test of the whole chain
//! (Blender → numpy → Rust → libtorch → back), see tests/test_chain_bpy.py.

use crate::{Error, Result};
use tch::{Device, Kind, Tensor};

/// A host copy of any tensor (any device, kind or layout), flattened row-major as f32: the one
/// way sdfm brings values back from libtorch.
pub fn to_host_f32(t: &Tensor) -> Result<Vec<f32>> {
    let t = t.f_detach()?.f_to_device(Device::Cpu)?.f_to_kind(Kind::Float)?.f_contiguous()?;
    Ok(Vec::<f32>::try_from(t.f_view([-1])?)?)
}

/// Whether `t` is a contiguous f32 CPU tensor of `numel` values: one whose storage a host loop
/// may read (or write) as a `[f32]` of that length, in place of a chain of tensor ops.
pub fn is_host_f32(t: &Tensor, numel: usize) -> bool {
    t.device() == Device::Cpu && t.kind() == Kind::Float && t.is_contiguous() && t.numel() == numel
}

/// Independent partial sums in the host reductions below: a single running f32 sum is one
/// dependent add per element (float addition is not reassociated), which caps it at ~1 element
/// per add latency (~3–4 GB/s per core), far under the memory. Sixteen lanes vectorise.
const LANES: usize = 16;

/// Σ a, in [`LANES`] partial sums.
pub fn lane_sum(a: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let mut blocks = a.chunks_exact(LANES);
    for b in &mut blocks {
        for (s, x) in acc.iter_mut().zip(b) {
            *s += x;
        }
    }
    acc.iter().sum::<f32>() + blocks.remainder().iter().sum::<f32>()
}

/// a · b (equal lengths), in [`LANES`] partial sums.
pub fn lane_dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let (mut xs, mut ys) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    for (x, y) in (&mut xs).zip(&mut ys) {
        for l in 0..LANES {
            acc[l] += x[l] * y[l];
        }
    }
    acc.iter().sum::<f32>() + xs.remainder().iter().zip(ys.remainder()).map(|(x, y)| x * y).sum::<f32>()
}

/// a · b (equal lengths) with `a` in half precision, widened to f32 in the dot: half the bytes
/// of [`lane_dot`]'s `a` for a decode bound by reading its weights. The kernel is
/// [`half_dot_kernel`]'s choice for this CPU.
pub fn half_dot(a: &[half::f16], b: &[f32]) -> f32 {
    half_dot_kernel()(a, b)
}

/// The fastest [`half_dot`] this CPU runs: F16C's widening and FMA on x86-64 where it has them
/// (detected at run time: the build targets baseline x86-64), else half's portable conversion in
/// [`LANES`] partial sums. Loops over many rows take it once.
pub fn half_dot_kernel() -> fn(&[half::f16], &[f32]) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("f16c") && std::arch::is_x86_feature_detected!("fma") && std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU has the features the kernel is compiled for (checked just above).
        return |a, b| unsafe { half_dot_f16c(a, b) };
    }
    half_dot_portable
}

fn half_dot_portable(a: &[half::f16], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let (mut xs, mut ys) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    for (x, y) in (&mut xs).zip(&mut ys) {
        for l in 0..LANES {
            acc[l] += x[l].to_f32() * y[l];
        }
    }
    acc.iter().sum::<f32>() + xs.remainder().iter().zip(ys.remainder()).map(|(x, y)| x.to_f32() * y).sum::<f32>()
}

/// [`half_dot`] 16 at a time: two 8-wide F16C widenings and FMAs into two accumulators.
///
/// # Safety
/// The CPU must have AVX, F16C and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx,f16c,fma")]
unsafe fn half_dot_f16c(a: &[half::f16], b: &[f32]) -> f32 {
    use std::arch::x86_64::*;
    let n = a.len().min(b.len());
    let (pa, pb) = (a.as_ptr() as *const u16, b.as_ptr());
    let (mut acc0, mut acc1) = (_mm256_setzero_ps(), _mm256_setzero_ps());
    let mut i = 0;
    // Every load reads 8 u16 of `a` or 8 f32 of `b` at i or i + 8, with i + 16 <= n.
    while i + 16 <= n {
        let x0 = _mm256_cvtph_ps(_mm_loadu_si128(pa.add(i) as *const __m128i));
        let x1 = _mm256_cvtph_ps(_mm_loadu_si128(pa.add(i + 8) as *const __m128i));
        acc0 = _mm256_fmadd_ps(x0, _mm256_loadu_ps(pb.add(i)), acc0);
        acc1 = _mm256_fmadd_ps(x1, _mm256_loadu_ps(pb.add(i + 8)), acc1);
        i += 16;
    }
    let mut lanes = [0.0f32; 8];
    _mm256_storeu_ps(lanes.as_mut_ptr(), _mm256_add_ps(acc0, acc1));
    lanes.iter().sum::<f32>() + a[i..n].iter().zip(&b[i..n]).map(|(x, y)| x.to_f32() * y).sum::<f32>()
}

/// `points` (N×3, row-major) transformed by the 4×4 row-major affine `matrix`, computed by
/// libtorch on `device`.
pub fn affine_transform(points: &[f32], matrix: &[f32], device: Device) -> Result<Vec<f32>> {
    if points.len() % 3 != 0 {
        return Err(Error::invalid("points", format!("{} floats", points.len()), "expected N×3 values"));
    }
    if matrix.len() != 16 {
        return Err(Error::invalid("matrix", format!("{} floats", matrix.len()), "expected 4×4 values"));
    }
    if let Some(bad) = points.iter().chain(matrix).find(|v| !v.is_finite()) {
        return Err(Error::invalid("points", bad, "values must be finite"));
    }
    let n = (points.len() / 3) as i64;
    let p = Tensor::from_slice(points).view([n, 3]).to_device(device);
    let m = Tensor::from_slice(matrix).view([4, 4]).to_device(device);
    let linear = m.f_narrow(0, 0, 3)?.f_narrow(1, 0, 3)?;
    let translation = m.f_narrow(0, 0, 3)?.f_narrow(1, 3, 1)?.f_view([1, 3])?;
    let out = p.f_matmul(&linear.f_transpose(0, 1)?)?.f_add(&translation)?;
    to_host_f32(&out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn translation_and_scale() {
        let m = [2.0, 0., 0., 1., 0., 2., 0., 2., 0., 0., 2., 3., 0., 0., 0., 1.];
        let out = affine_transform(&[1.0, 1.0, 1.0, 0.0, 0.0, 0.0], &m, Device::Cpu).unwrap();
        assert_eq!(out, vec![3.0, 4.0, 5.0, 1.0, 2.0, 3.0]);
    }

    #[test]
    fn lane_sum_adds_every_element() {
        let v: Vec<f32> = (0..1000).map(|i| (i % 5) as f32).collect();
        assert_eq!(lane_sum(&v), v.iter().sum::<f32>());
        assert_eq!(lane_sum(&v[..7]), v[..7].iter().sum::<f32>());
    }

    #[test]
    fn lane_dot_multiplies_every_pair_tail_included() {
        let (a, b): (Vec<f32>, Vec<f32>) = (0..37).map(|i| ((i % 5) as f32, (i % 3) as f32 - 1.0)).unzip();
        assert_eq!(lane_dot(&a, &b), a.iter().zip(&b).map(|(x, y)| x * y).sum::<f32>());
    }

    #[test]
    fn half_dot_widens_every_pair_on_each_kernel_tail_included() {
        // 37 values: two blocks of 16 and a tail of 5; halves of small integers are exact.
        let (a, b): (Vec<half::f16>, Vec<f32>) = (0..37).map(|i| (half::f16::from_f32((i % 5) as f32 - 2.0), (i % 3) as f32 - 1.5)).unzip();
        let want: f32 = a.iter().zip(&b).map(|(x, y)| x.to_f32() * y).sum();
        assert_eq!(half_dot_portable(&a, &b), want);
        assert_eq!(half_dot(&a, &b), want);
    }

    #[test]
    fn rejects_bad_shapes_and_nan() {
        let eye = [1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.];
        assert!(affine_transform(&[1.0, 2.0], &eye, Device::Cpu).unwrap_err().to_string().contains("points"));
        assert!(affine_transform(&[1.0, 2.0, 3.0], &eye[..9], Device::Cpu).is_err());
        assert!(affine_transform(&[f32::NAN, 2.0, 3.0], &eye, Device::Cpu).unwrap_err().to_string().contains("finite"));
    }
}
