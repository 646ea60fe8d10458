//! The multilinear identity × expression model (Vlasic et al. 2005; FaceWarehouse's bilinear
//! model): a Tucker decomposition of the (subject, expression, coordinate) tensor by HOSVD.
//! Blendweights enter linearly through the expression factors: w_exp(b) = u_0 + Σ b_e (u_e − u_0),
//! with u_0 the neutral's row.

use crate::{Error, Result};
use tch::{Kind, Tensor};

pub struct Tucker {
    /// (D,) mean shape of the training tensor.
    pub mean: Tensor,
    /// (D, k_id, k_exp)
    pub core: Tensor,
    /// (S, k_id): identity weights of the training subjects.
    pub identity_factors: Tensor,
    /// (E + 1, k_exp): expression weights; row 0 is the neutral.
    pub expression_factors: Tensor,
}

fn leading_left_singular_vectors(unfolded: &Tensor, k: i64) -> Result<Tensor> {
    let (u, _s, _v) = unfolded.f_svd(true, true)?;
    let k = k.min(u.size()[1]);
    Ok(u.f_narrow(1, 0, k)?)
}

impl Tucker {
    /// `data`: (S, E + 1, D) absolute shapes, neutral first.
    pub fn fit(data: &Tensor, k_id: usize, k_exp: usize) -> Result<Tucker> {
        let data = data.to_kind(Kind::Double);
        let size = data.size();
        if size.len() != 3 || size[0] < 1 || size[1] < 2 {
            return Err(Error::invalid("tucker data", format!("{size:?}"), "expected (subjects, expressions + 1, coordinates)"));
        }
        let (s, e1, d) = (size[0], size[1], size[2]);
        let mean = data.f_mean_dim([0i64, 1].as_slice(), false, Kind::Double)?;
        let centered = data.f_sub(&mean)?;
        let identity_factors = leading_left_singular_vectors(&centered.f_reshape([s, e1 * d])?, k_id as i64)?;
        let expression_factors = leading_left_singular_vectors(&centered.f_permute([1, 0, 2])?.f_reshape([e1, s * d])?, k_exp as i64)?;
        let core = Tensor::f_einsum("sed,si,ej->dij", &[&centered, &identity_factors, &expression_factors], None::<i64>)?;
        Ok(Tucker { mean, core, identity_factors, expression_factors })
    }

    /// Expression weights (n, k_exp) for blendweights (n, E).
    pub fn expression_weights(&self, blendweights: &Tensor) -> Result<Tensor> {
        let neutral = self.expression_factors.f_narrow(0, 0, 1)?;
        let e1 = self.expression_factors.size()[0];
        let deltas = self.expression_factors.f_narrow(0, 1, e1 - 1)?.f_sub(&neutral)?;
        Ok(blendweights.to_kind(Kind::Double).f_matmul(&deltas)?.f_add(&neutral)?)
    }

    /// Shapes (n, D) for identity weights (n, k_id) and expression weights (n, k_exp).
    pub fn shapes(&self, identity: &Tensor, expression: &Tensor) -> Result<Tensor> {
        Ok(Tensor::f_einsum("dij,ni,nj->nd", &[&self.core, identity, expression], None::<i64>)?.f_add(&self.mean)?)
    }

    /// Least-squares identity weights (k_id,) that reproduce `neutral` (D,) at the neutral expression.
    pub fn fit_identity(&self, neutral: &Tensor) -> Result<Tensor> {
        let w0 = self.expression_factors.f_get(0)?;
        let m = Tensor::f_einsum("dij,j->di", &[&self.core, &w0], None::<i64>)?;
        let rhs = neutral.to_kind(Kind::Double).f_sub(&self.mean)?.f_unsqueeze(1)?;
        let (solution, _, _, _) = m.f_linalg_lstsq(&rhs, None, "gelsd")?;
        Ok(solution.f_squeeze_dim(1)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reproduces_exactly_multilinear_data() {
        tch::manual_seed(5);
        let opts = (Kind::Double, tch::Device::Cpu);
        let (s, e1, d, ki, ke) = (7i64, 6i64, 40i64, 3i64, 4i64);
        let core = Tensor::randn([d, ki, ke], opts);
        let a = Tensor::randn([s, ki], opts);
        let b = Tensor::randn([e1, ke], opts);
        let mean = Tensor::randn([d], opts);
        let data = Tensor::einsum("dij,si,ej->sed", &[&core, &a, &b], None::<i64>) + &mean;
        // HOSVD centres by the data mean; multilinear data centred stays multilinear only with the
        // constant absorbed, so fit one extra component per mode.
        let t = Tucker::fit(&data, (ki + 1) as usize, (ke + 1) as usize).unwrap();
        let back = t.shapes(&t.identity_factors.repeat_interleave_self_int(e1, 0, None), &t.expression_factors.repeat([s, 1])).unwrap();
        let err = (back.view([s, e1, d]) - &data).abs().max().double_value(&[]);
        assert!(err < 1e-8, "multilinear data not reproduced: {err}");
        // a held-out identity of the same multilinear family is recovered from its neutral
        let a_new = Tensor::randn([1, ki], opts);
        let shapes_new = Tensor::einsum("dij,si,ej->sed", &[&core, &a_new, &b], None::<i64>) + &mean;
        let w = t.fit_identity(&shapes_new.get(0).get(0)).unwrap();
        let pred = t.shapes(&w.unsqueeze(0).repeat([e1, 1]), &t.expression_factors).unwrap();
        let err = (pred - shapes_new.get(0)).abs().max().double_value(&[]);
        assert!(err < 1e-6, "held-out identity: {err}");
    }
}
