//! Seeded, portable randomness (SplitMix64) shared by every layer: identity sampling from a
//! seed, epoch shuffles, batch and crop choices, test fixtures.

/// A small, portable generator (SplitMix64) for what must replay identically everywhere and
/// must not touch torch's global generator: identity sampling from a seed, epoch shuffles.
#[derive(Clone, Debug)]
pub struct SplitMix64(pub u64);

/// The state's step: 2⁶⁴ / φ, odd.
pub const GOLDEN_GAMMA: u64 = 0x9e37_79b9_7f4a_7c15;

impl SplitMix64 {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(GOLDEN_GAMMA);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1) on a 2⁻²⁴ grid (the top 24 bits).
    pub fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
    /// Uniform in 0..n (0 when n is 0); the modulo bias is below 2⁻³⁰ for any n sdfm draws from.
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }
    /// Uniform in (0, 1].
    pub fn next_unit(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64
    }
    /// `n` standard normal values (Box–Muller).
    pub fn normals(&mut self, n: usize) -> Vec<f32> {
        let mut out = Vec::with_capacity(n + 1);
        while out.len() < n {
            let (u1, u2) = (self.next_unit(), self.next_unit());
            let r = (-2.0 * u1.ln()).sqrt();
            let a = std::f64::consts::TAU * u2;
            out.push((r * a.cos()) as f32);
            out.push((r * a.sin()) as f32);
        }
        out.truncate(n);
        out
    }
    /// Fisher–Yates shuffle.
    pub fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            let j = (self.next_u64() % (i as u64 + 1)) as usize;
            items.swap(i, j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::SplitMix64;

    #[test]
    fn the_stream_is_the_published_splitmix64() {
        // Vigna's reference splitmix64.c from state 0, and a few draws every caller relies on.
        let mut r = SplitMix64(0);
        assert_eq!(r.next_u64(), 0xe220_a839_7b1d_cdaf);
        let mut r = SplitMix64(7);
        assert_eq!([r.next_u64(), r.next_u64()], [0x63cb_e1e4_5932_0dd7, 0x044c_3cd7_f43c_661c]);
        let mut r = SplitMix64(7);
        assert_eq!(r.uniform(), (0x63cb_e1e4_5932_0dd7u64 >> 40) as f32 / (1u64 << 24) as f32);
        assert_eq!(r.below(10), (0x044c_3cd7_f43c_661cu64 % 10) as usize);
    }
}
