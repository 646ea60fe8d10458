//! A diagonal Gaussian posterior q(z|x) = N(μ, diag(σ²)) with σ² stored as log σ²: the
//! reparametrised sample (Kingma & Welling) and the KL divergence to N(0, I).

use tch::Tensor;

pub struct DiagonalGaussian {
    pub mu: Tensor,
    pub logvar: Tensor,
}

impl DiagonalGaussian {
    /// z = μ + σ·ε, ε ~ N(0, I) from torch's generator (seeded by the caller).
    pub fn sample(&self) -> Tensor {
        self.sample_with(&self.mu.randn_like())
    }

    /// z = μ + σ·ε for a given noise ε (same shape as μ): training draws ε from its own seeded
    /// generator so runs replay exactly even while other threads use torch's global one.
    pub fn sample_with(&self, eps: &Tensor) -> Tensor {
        // Bounded as in Stable Diffusion's VAE, so one bad step cannot make σ overflow.
        let std = (self.logvar.clamp(-30.0, 20.0) * 0.5).exp();
        &self.mu + std * eps
    }

    /// KL(q ‖ N(0, I)) summed over latent dimensions, averaged over the batch.
    pub fn kl(&self) -> Tensor {
        let per_dim = self.logvar.exp() + self.mu.square() - 1.0 - &self.logvar;
        (per_dim.sum_dim_intlist(-1, false, tch::Kind::Float) * 0.5).mean(tch::Kind::Float)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kl_is_zero_for_the_prior_and_sample_has_its_moments() {
        let g = DiagonalGaussian { mu: Tensor::zeros([4, 3], tch::kind::FLOAT_CPU), logvar: Tensor::zeros([4, 3], tch::kind::FLOAT_CPU) };
        assert!(g.kl().double_value(&[]).abs() < 1e-7);
        let g = DiagonalGaussian { mu: Tensor::ones([1, 2], tch::kind::FLOAT_CPU), logvar: Tensor::zeros([1, 2], tch::kind::FLOAT_CPU) };
        assert!((g.kl().double_value(&[]) - 1.0).abs() < 1e-6);
        tch::manual_seed(1);
        let g = DiagonalGaussian { mu: Tensor::full([20000, 1], 3.0, tch::kind::FLOAT_CPU), logvar: Tensor::full([20000, 1], (0.25f64).ln(), tch::kind::FLOAT_CPU) };
        let z = g.sample();
        assert!((z.mean(tch::Kind::Float).double_value(&[]) - 3.0).abs() < 0.02);
        assert!((z.std(true).double_value(&[]) - 0.5).abs() < 0.02);
    }
}
