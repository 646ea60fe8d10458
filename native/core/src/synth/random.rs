//! Seeded randomness for the generator: a small counter-based RNG (so every subject, sample and
//! texel draws from its own stream, independent of thread scheduling) and smooth noise fields.

use crate::random::{SplitMix64, GOLDEN_GAMMA};

/// SplitMix64 finaliser: a well-mixed 64-bit hash (SplitMix64's one output from state `z`).
pub fn mix(z: u64) -> u64 {
    SplitMix64(z).next_u64()
}

/// The seed of a named sub-stream: `(seed, stream, index)` → an independent seed.
pub fn derive(seed: u64, stream: &str, index: u64) -> u64 {
    let mut h = mix(seed);
    for b in stream.bytes() {
        h = mix(h ^ b as u64);
    }
    mix(h ^ index.wrapping_mul(0x2545_f491_4f6c_dd1d))
}

/// A sequential stream of random numbers from one seed: SplitMix64 whose first output is
/// `mix(mix(seed) + γ)`, the stream this generator has always drawn.
#[derive(Clone, Debug)]
pub struct Rng(SplitMix64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(SplitMix64(mix(seed).wrapping_add(GOLDEN_GAMMA)))
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f32 {
        self.0.uniform()
    }
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.uniform()
    }
    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f32 {
        let u1 = self.uniform().max(1e-7);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
    }
    /// Standard normal clipped to ±`limit`, so no subject is a monster.
    pub fn clipped_normal(&mut self, limit: f32) -> f32 {
        self.normal().clamp(-limit, limit)
    }
    pub fn below(&mut self, n: usize) -> usize {
        self.0.below(n)
    }
}

/// Uniform in [0, 1) from a hash of integer coordinates (stateless, for noise lattices).
pub fn hash01(seed: u64, x: i64, y: i64) -> f32 {
    let h = mix(seed ^ mix((x as u64).wrapping_mul(0x8cb9_2ba7_2f3d_8dd7) ^ (y as u64).wrapping_mul(0xd6e8_feb8_6659_fd93)));
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// Uniform in [0, 1) from a hash of 3D integer coordinates (lattices on a surface in space).
pub fn hash01_3(seed: u64, x: i64, y: i64, z: i64) -> f32 {
    hash01(seed ^ mix((z as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)), x, y)
}

fn fade(t: f32) -> f32 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// Smooth value noise in [-1, 1] with unit lattice spacing.
pub fn value_noise(seed: u64, x: f32, y: f32) -> f32 {
    let (xf, yf) = (x.floor(), y.floor());
    let (xi, yi) = (xf as i64, yf as i64);
    let (u, v) = (fade(x - xf), fade(y - yf));
    let c = |dx: i64, dy: i64| hash01(seed, xi + dx, yi + dy) * 2.0 - 1.0;
    let a = c(0, 0) + (c(1, 0) - c(0, 0)) * u;
    let b = c(0, 1) + (c(1, 1) - c(0, 1)) * u;
    a + (b - a) * v
}

/// Smooth value noise in [-1, 1] with unit lattice spacing in 3D: [`value_noise`] on the two
/// z-planes around `z`, blended (noise over a curved surface with no UV stretch).
pub fn value_noise3(seed: u64, x: f32, y: f32, z: f32) -> f32 {
    let zf = z.floor();
    let zi = zf as i64;
    let plane = |k: i64| value_noise(seed ^ mix((k as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)), x, y);
    let (a, b) = (plane(zi), plane(zi + 1));
    a + (b - a) * fade(z - zf)
}

/// Fractal sum of `octaves` value-noise layers, roughly in [-1, 1].
pub fn fbm(seed: u64, x: f32, y: f32, octaves: u32) -> f32 {
    let (mut sum, mut amp, mut freq, mut norm) = (0.0, 1.0, 1.0, 0.0);
    for o in 0..octaves {
        sum += amp * value_noise(seed.wrapping_add(o as u64 * 7919), x * freq, y * freq);
        norm += amp;
        amp *= 0.5;
        freq *= 2.03;
    }
    sum / norm
}

/// A smooth random field: a sum of plane waves with random directions, wavelengths and phases.
#[derive(Clone, Debug)]
pub struct WaveField {
    waves: Vec<[f32; 4]>, // kx, ky, phase, amplitude
}

impl WaveField {
    /// `count` waves with wavelengths in [`min_wavelength`, `max_wavelength`], RMS ≈ `amplitude`.
    pub fn new(seed: u64, count: usize, min_wavelength: f32, max_wavelength: f32, amplitude: f32) -> Self {
        let mut rng = Rng::new(seed);
        let per = amplitude * (2.0 / count.max(1) as f32).sqrt();
        let waves = (0..count)
            .map(|_| {
                let angle = rng.range(0.0, std::f32::consts::PI);
                let k = std::f32::consts::TAU / rng.range(min_wavelength, max_wavelength);
                [k * angle.cos(), k * angle.sin(), rng.range(0.0, std::f32::consts::TAU), per * rng.range(0.5, 1.5)]
            })
            .collect();
        WaveField { waves }
    }
    pub fn at(&self, x: f32, y: f32) -> f32 {
        self.waves.iter().map(|w| w[3] * (w[0] * x + w[1] * y + w[2]).sin()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_streams_are_the_ones_seeded_outputs_were_made_with() {
        assert_eq!(mix(42), 0xbdd7_3226_2feb_6e95);
        let mut r = Rng::new(7);
        assert_eq!([r.next_u64(), r.next_u64(), r.next_u64()], [0xa653_05fd_338e_c8fe, 0x8ca3_cbb6_ca63_129b, 0x9aaf_21d8_296e_1e3d]);
    }

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<u64> = (0..4).map(|_| 0).scan(Rng::new(derive(7, "id", 3)), |r, _| Some(r.next_u64())).collect();
        let b: Vec<u64> = (0..4).map(|_| 0).scan(Rng::new(derive(7, "id", 3)), |r, _| Some(r.next_u64())).collect();
        let c: Vec<u64> = (0..4).map(|_| 0).scan(Rng::new(derive(7, "id", 4)), |r, _| Some(r.next_u64())).collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
        let mut r = Rng::new(1);
        let mean: f32 = (0..20000).map(|_| r.normal()).sum::<f32>() / 20000.0;
        assert!(mean.abs() < 0.05, "{mean}");
    }

    #[test]
    fn noise_is_continuous_and_bounded() {
        for i in 0..1000 {
            let x = i as f32 * 0.137;
            let (a, b) = (value_noise(3, x, 0.5 * x), value_noise(3, x + 1e-3, 0.5 * x));
            assert!(a.abs() <= 1.0 && (a - b).abs() < 0.02);
        }
    }
}
