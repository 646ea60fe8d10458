//! Where a sampled identity comes from. A draw from the VAE's prior N(0, I) leaves the span of a
//! small training set: on the built-in head (32 training faces) 7 of 40 such draws decode an
//! albedo below 0.05 on the skin and render black (docs/builtin-head.md). So a model trained by
//! sdfm keeps its training subjects' identity codes, and a sampled identity is a random blend of
//! a few of them: inside their convex hull, where the decoder was taught, and a new face.

use serde::{Deserialize, Serialize};

use crate::random::SplitMix64;

/// How many training faces one sampled identity blends (fewer: near-copies of training faces;
/// more: every draw drifts toward the average face).
pub const BLENDED_FACES: usize = 3;

/// The training subjects' identity codes (μ_id of each one's neutral), as the file stores them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct IdentityPrior {
    /// One code of n_id values per training subject, in `provenance.train_subjects` order.
    pub codes: Vec<Vec<f32>>,
}

impl IdentityPrior {
    /// z_id = Σ wⱼ·codeⱼ over [`BLENDED_FACES`] distinct codes drawn from `seed`, the weights
    /// uniform on the simplex (normalised exponentials); portable, like every sdfm draw.
    pub fn sample(&self, seed: u64) -> Vec<f32> {
        let mut rng = SplitMix64(seed);
        let n = self.codes.len();
        let mut order: Vec<usize> = (0..n).collect();
        let k = BLENDED_FACES.min(n);
        for i in 0..k {
            let j = i + rng.below(n - i);
            order.swap(i, j);
        }
        let weights: Vec<f64> = (0..k).map(|_| -rng.next_unit().ln()).collect();
        let total: f64 = weights.iter().sum();
        let mut z = vec![0.0f32; self.codes.first().map_or(0, Vec::len)];
        for (&i, w) in order[..k].iter().zip(&weights) {
            for (out, &c) in z.iter_mut().zip(&self.codes[i]) {
                *out += (w / total) as f32 * c;
            }
        }
        z
    }

    /// Why the codes cannot be a prior of a model with `n_id` identity dimensions, if they cannot.
    pub fn check(&self, n_id: usize) -> std::result::Result<(), String> {
        if self.codes.is_empty() {
            return Err("codes is empty: a prior keeps at least one training subject's code".into());
        }
        for (i, code) in self.codes.iter().enumerate() {
            if code.len() != n_id {
                return Err(format!("codes[{i}] has {} values, the model's n_id is {n_id}", code.len()));
            }
            if let Some(bad) = code.iter().find(|x| !x.is_finite()) {
                return Err(format!("codes[{i}] holds {bad}: codes must be finite"));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn prior() -> IdentityPrior {
        IdentityPrior { codes: (0..6).map(|i| vec![i as f32, -(i as f32), 1.0]).collect() }
    }

    #[test]
    fn a_sample_is_a_convex_blend_of_a_few_training_codes() {
        let p = prior();
        for seed in 0..50 {
            let z = p.sample(seed);
            // Every code has z₂ = 1 and z₁ = −z₀: a convex blend keeps both.
            assert!((z[2] - 1.0).abs() < 1e-5, "seed {seed}: weights sum to {}", z[2]);
            assert!((z[0] + z[1]).abs() < 1e-5);
            assert!((0.0..=5.0).contains(&z[0]), "seed {seed}: {z:?} leaves the codes' range");
        }
        assert_eq!(p.sample(3), p.sample(3));
        assert_ne!(p.sample(3), p.sample(4));
    }

    #[test]
    fn one_code_is_sampled_as_itself_and_bad_codes_are_named() {
        let one = IdentityPrior { codes: vec![vec![0.5, 2.0]] };
        assert_eq!(one.sample(9), vec![0.5, 2.0]);
        assert!(one.check(2).is_ok());
        assert!(one.check(3).unwrap_err().contains("codes[0] has 2 values"));
        assert!(IdentityPrior::default().check(2).unwrap_err().contains("empty"));
        assert!(IdentityPrior { codes: vec![vec![f32::NAN]] }.check(1).unwrap_err().contains("NaN"));
    }
}
