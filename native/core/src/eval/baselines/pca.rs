//! Principal component analysis of shapes (rows of a matrix), by a thin SVD.

use crate::{Error, Result};
use tch::{Kind, Tensor};

pub struct Pca {
    /// (D,)
    pub mean: Tensor,
    /// (k, D), orthonormal rows.
    pub basis: Tensor,
    /// (k,) variance along each component.
    pub variances: Tensor,
}

impl Pca {
    /// Fits `k` components to the rows of `data` (n, D); k is clipped to what n rows support.
    pub fn fit(data: &Tensor, k: usize) -> Result<Pca> {
        let data = data.to_kind(Kind::Double);
        let (n, _d) = data.size2()?;
        if n < 2 {
            return Err(Error::invalid("pca rows", n, "need at least two shapes"));
        }
        let mean = data.f_mean_dim(0, false, Kind::Double)?;
        let centered = data.f_sub(&mean)?;
        // torch.svd (reduced): V's columns are the principal directions. linalg_svd's `driver`
        // argument cannot be left unset through tch and is CUDA-only.
        let (_u, s, v) = centered.f_svd(true, true)?;
        let vt = v.f_transpose(0, 1)?;
        let k = (k as i64).min(n - 1).min(vt.size()[0]);
        Ok(Pca {
            mean,
            basis: vt.f_narrow(0, 0, k)?,
            variances: s.f_narrow(0, 0, k)?.f_square()?.f_divide_scalar((n - 1) as f64)?,
        })
    }

    pub fn components(&self) -> usize {
        self.basis.size()[0] as usize
    }

    /// Coefficients (n, k) of rows `x` (n, D).
    pub fn project(&self, x: &Tensor) -> Result<Tensor> {
        Ok(x.to_kind(Kind::Double).f_sub(&self.mean)?.f_matmul(&self.basis.f_transpose(0, 1)?)?)
    }

    /// Rows (n, D) from coefficients (n, k).
    pub fn reconstruct(&self, coefficients: &Tensor) -> Result<Tensor> {
        Ok(coefficients.f_matmul(&self.basis)?.f_add(&self.mean)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reproduces_rank_k_data_exactly() {
        tch::manual_seed(3);
        let (n, d, k) = (12, 30, 4);
        let mean = Tensor::randn([1, d], (Kind::Double, tch::Device::Cpu));
        let data = Tensor::randn([n, k], (Kind::Double, tch::Device::Cpu)).matmul(&Tensor::randn([k, d], (Kind::Double, tch::Device::Cpu))) + &mean;
        let pca = Pca::fit(&data, k as usize).unwrap();
        let back = pca.reconstruct(&pca.project(&data).unwrap()).unwrap();
        let err = (back - &data).abs().max().double_value(&[]);
        assert!(err < 1e-9, "rank-{k} data not reproduced: {err}");
        // one component fewer cannot represent it
        let small = Pca::fit(&data, k as usize - 1).unwrap();
        let err = (small.reconstruct(&small.project(&data).unwrap()).unwrap() - &data).abs().max().double_value(&[]);
        assert!(err > 1e-3);
    }
}
