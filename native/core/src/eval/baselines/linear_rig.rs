//! A linear blendshape rig (neutral + Σ b_e Δ_e), and the PCA-identity + mean-delta baseline
//! that builds one for an unseen identity from its neutral alone.

use super::pca::Pca;
use crate::Result;
use tch::{Kind, Tensor};

pub struct LinearRig {
    /// (D,)
    pub neutral: Tensor,
    /// (E, D)
    pub deltas: Tensor,
}

impl LinearRig {
    /// A subject's own rig from its static shapes (E + 1, D), neutral first.
    pub fn from_static_shapes(shapes: &Tensor) -> Result<LinearRig> {
        let shapes = shapes.to_kind(Kind::Double);
        let n = shapes.size()[0];
        let neutral = shapes.f_get(0)?;
        let deltas = shapes.f_narrow(0, 1, n - 1)?.f_sub(&neutral)?;
        Ok(LinearRig { neutral, deltas })
    }

    /// Shapes (n, D) for blendweights (n, E).
    pub fn evaluate(&self, blendweights: &Tensor) -> Result<Tensor> {
        Ok(blendweights.to_kind(Kind::Double).f_matmul(&self.deltas)?.f_add(&self.neutral)?)
    }
}

/// PCA over training neutrals + the training subjects' mean delta per expression.
pub struct PcaBlendshapes {
    pub identity: Pca,
    /// (E, D)
    pub mean_deltas: Tensor,
}

impl PcaBlendshapes {
    /// `train`: (S, E + 1, D) static shapes of the training subjects; `n_id` PCA components.
    pub fn fit(train: &Tensor, n_id: usize) -> Result<PcaBlendshapes> {
        let train = train.to_kind(Kind::Double);
        let e1 = train.size()[1];
        let neutrals = train.f_select(1, 0)?;
        let identity = Pca::fit(&neutrals, n_id)?;
        let mean_deltas = train.f_narrow(1, 1, e1 - 1)?.f_sub(&neutrals.f_unsqueeze(1)?)?.f_mean_dim(0, false, Kind::Double)?;
        Ok(PcaBlendshapes { identity, mean_deltas })
    }

    /// The rig of an unseen identity: its neutral through the PCA, plus the mean deltas.
    pub fn rig_for(&self, neutral: &Tensor) -> Result<LinearRig> {
        let row = neutral.to_kind(Kind::Double).f_unsqueeze(0)?;
        let recon = self.identity.reconstruct(&self.identity.project(&row)?)?.f_squeeze_dim(0)?;
        Ok(LinearRig { neutral: recon, deltas: self.mean_deltas.shallow_clone() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reproduces_data_it_can_represent() {
        tch::manual_seed(11);
        let opts = (Kind::Double, tch::Device::Cpu);
        let (s, e, d) = (6i64, 3i64, 24i64);
        // identities in a rank-2 space, identity-independent deltas: exactly representable
        let neutrals = Tensor::randn([s, 2], opts).matmul(&Tensor::randn([2, d], opts));
        let deltas = Tensor::randn([e, d], opts);
        let weights = Tensor::eye(e, opts);
        let expressions = neutrals.unsqueeze(1) + weights.matmul(&deltas).unsqueeze(0);
        let train = Tensor::cat(&[neutrals.unsqueeze(1), expressions], 1);
        let model = PcaBlendshapes::fit(&train, 2).unwrap();
        let held_out = Tensor::randn([1, 2], opts).matmul(&neutrals.narrow(0, 0, 2)).squeeze_dim(0) * 0.5;
        let rig = model.rig_for(&held_out).unwrap();
        let b = Tensor::from_slice(&[0.3f64, -0.5, 1.5]).unsqueeze(0);
        let expect = b.matmul(&deltas) + &held_out;
        let err = (rig.evaluate(&b).unwrap() - expect).abs().max().double_value(&[]);
        assert!(err < 1e-9, "{err}");
        let own = LinearRig::from_static_shapes(&train.get(2)).unwrap();
        let err = (own.evaluate(&weights).unwrap() - train.get(2).narrow(0, 1, e)).abs().max().double_value(&[]);
        assert!(err < 1e-12);
    }
}
