//! The closed-form bilinear model: identity from the neutral's PCA code (as in
//! [`super::PcaBlendshapes`]), and each expression's delta linear in that code,
//! Δₑ(z) = Mₑ + Σⱼ zⱼ·Gₑⱼ, fitted by ridge least squares over the training subjects' static
//! shapes. Blendweights still enter linearly, so it is the yardstick's example of what an
//! identity-aware blendshape model holds and what it cannot: its non-additive part is exactly 0.

use super::linear_rig::LinearRig;
use super::pca::Pca;
use crate::{Error, Result};
use tch::{Kind, Tensor};

/// Ridge weight on the whitened codes (unit variance over the training subjects), as the linear
/// start's bilinear fit (`train::linear_start`, where λ = 10 held out best of 0, 10, 100, 1000).
const RIDGE: f64 = 10.0;

pub struct Bilinear {
    pub identity: Pca,
    /// (k + 1, E·D): row 0 the mean deltas Mₑ, rows 1.. the deltas' change per whitened code unit.
    pub coefficients: Tensor,
    expressions: i64,
}

impl Bilinear {
    /// `train`: (S, E + 1, D) static shapes of the training subjects; `n_id` PCA components.
    pub fn fit(train: &Tensor, n_id: usize) -> Result<Bilinear> {
        let train = train.to_kind(Kind::Double);
        let size = train.size();
        let (s, e1, d) = (size[0], size[1], size[2]);
        let neutrals = train.f_select(1, 0)?;
        let identity = Pca::fit(&neutrals, n_id)?;
        let codes = whiten(&identity, &identity.project(&neutrals)?)?;
        let x = Tensor::f_cat(&[Tensor::f_ones([s, 1], (Kind::Double, tch::Device::Cpu))?, codes], 1)?;
        let y = train.f_narrow(1, 1, e1 - 1)?.f_sub(&neutrals.f_unsqueeze(1)?)?.f_reshape([s, (e1 - 1) * d])?;
        let k1 = x.size()[1];
        // No ridge on the intercept: row 0 is then the mean delta when the codes are centred.
        let ridge = Tensor::f_eye(k1, (Kind::Double, tch::Device::Cpu))?.f_mul_scalar(RIDGE)?;
        let _ = ridge.f_get(0)?.f_get(0)?.f_fill_(0.0)?;
        let coefficients = Tensor::f_linalg_solve(&x.f_tr()?.f_matmul(&x)?.f_add(&ridge)?, &x.f_tr()?.f_matmul(&y)?, true)?;
        if coefficients.f_isfinite()?.f_all()?.int64_value(&[]) != 1 {
            return Err(Error::invalid("bilinear fit", "NaN or inf", "the training shapes are not finite"));
        }
        Ok(Bilinear { identity, coefficients, expressions: e1 - 1 })
    }

    /// The rig of an unseen identity: its neutral through the PCA, deltas at its code.
    pub fn rig_for(&self, neutral: &Tensor) -> Result<LinearRig> {
        let row = neutral.to_kind(Kind::Double).f_unsqueeze(0)?;
        let code = self.identity.project(&row)?;
        let recon = self.identity.reconstruct(&code)?.f_squeeze_dim(0)?;
        let x = Tensor::f_cat(&[Tensor::f_ones([1, 1], (Kind::Double, tch::Device::Cpu))?, whiten(&self.identity, &code)?], 1)?;
        let deltas = x.f_matmul(&self.coefficients)?.f_view([self.expressions, -1])?;
        Ok(LinearRig { neutral: recon, deltas })
    }
}

/// PCA coefficients (n, k) over each component's standard deviation.
fn whiten(pca: &Pca, coefficients: &Tensor) -> Result<Tensor> {
    Ok(coefficients.f_div(&pca.variances.f_clamp_min(1e-12)?.f_sqrt()?)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_deltas_that_are_linear_in_the_identity() {
        tch::manual_seed(17);
        let opts = (Kind::Double, tch::Device::Cpu);
        let (s, e, d, k) = (400i64, 3i64, 30i64, 2i64);
        let a = Tensor::randn([s, k], opts);
        let modes = Tensor::randn([k, d], opts);
        let neutrals = a.matmul(&modes);
        let (mean_deltas, change) = (Tensor::randn([e, d], opts), Tensor::randn([k, e, d], opts) * 0.3);
        let deltas = mean_deltas.unsqueeze(0) + Tensor::einsum("sk,ked->sed", &[&a, &change], None::<i64>);
        let train = Tensor::cat(&[neutrals.unsqueeze(1), neutrals.unsqueeze(1) + &deltas], 1);
        let model = Bilinear::fit(&train, k as usize).unwrap();
        let rig = model.rig_for(&neutrals.get(3)).unwrap();
        // Ridge shrinks a little: close, and far closer than the mean deltas.
        let err = (&rig.deltas - deltas.get(3)).abs().mean(Kind::Double).double_value(&[]);
        let mean_err = (&mean_deltas - deltas.get(3)).abs().mean(Kind::Double).double_value(&[]);
        assert!(err < 0.1 * mean_err, "bilinear {err} vs mean deltas {mean_err}");
    }
}
