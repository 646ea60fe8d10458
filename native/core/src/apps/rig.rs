//! What the applications need of a trained model: the identity encoder's μ, the expression
//! encoder's μ and the joint decoder, all frozen, on tensors (so fitting can differentiate
//! through them), plus batched helpers that return plain arrays.

use crate::dataset::Unit;
use crate::Result;
use crate::tensor_ops::to_host_f32;
use tch::{Device, Tensor};

/// Frames decoded per batch when only values (no gradients) are needed.
pub const DECODE_BATCH: usize = 128;

pub trait FaceRig {
    /// The model's expressions, in blendweight order.
    fn expressions(&self) -> &[String];
    fn vertex_count(&self) -> usize;
    fn unit(&self) -> Unit;
    fn device(&self) -> Device;
    fn identity_dim(&self) -> i64;
    fn expression_dim(&self) -> i64;
    /// z_id (n_id,) of a neutral mesh: absolute positions, 3V floats.
    fn identity_code(&self, neutral: &[f32]) -> Result<Tensor>;
    /// μ_exp (n, n_exp) of blendweights (n, E); differentiable with respect to `b`.
    fn expression_code(&self, b: &Tensor) -> Result<Tensor>;
    /// Absolute positions (n, 3V) for identity codes (n, n_id) and expression codes (n, n_exp);
    /// differentiable with respect to both. The rig's own weights stay frozen.
    fn decode(&self, z_id: &Tensor, z_exp: &Tensor) -> Result<Tensor>;
}


/// A (rows, cols) float tensor on `device` from row-major values.
pub(crate) fn rows_tensor(values: &[f32], cols: usize, device: Device) -> Result<Tensor> {
    Ok(Tensor::from_slice(values).f_view([(values.len() / cols.max(1)) as i64, cols as i64])?.f_to_device(device)?)
}

/// `z_id` (n_id,) repeated for `n` rows.
pub(crate) fn repeat_identity(z_id: &Tensor, n: i64) -> Result<Tensor> {
    Ok(z_id.f_view([1, -1])?.f_expand([n, -1], false)?)
}

/// Positions (n × 3V, row-major) of one identity for blendweights (n × E), in batches.
pub fn decode_blendweights(rig: &dyn FaceRig, z_id: &Tensor, weights: &[f32]) -> Result<Vec<f32>> {
    let e = rig.expressions().len();
    let mut out = Vec::with_capacity(weights.len() / e.max(1) * rig.vertex_count() * 3);
    tch::no_grad(|| -> Result<()> {
        for chunk in weights.chunks(DECODE_BATCH * e.max(1)) {
            let b = rows_tensor(chunk, e, rig.device())?;
            let z_exp = rig.expression_code(&b)?;
            let n = b.size()[0];
            out.extend(to_host_f32(&rig.decode(&repeat_identity(z_id, n)?, &z_exp)?)?);
        }
        Ok(())
    })?;
    Ok(out)
}

/// Positions (n × 3V) of one identity for expression codes (n × n_exp), in batches.
pub fn decode_latents(rig: &dyn FaceRig, z_id: &Tensor, z_exp: &[f32]) -> Result<Vec<f32>> {
    let k = rig.expression_dim() as usize;
    let mut out = Vec::with_capacity(z_exp.len() / k.max(1) * rig.vertex_count() * 3);
    tch::no_grad(|| -> Result<()> {
        for chunk in z_exp.chunks(DECODE_BATCH * k.max(1)) {
            let z = rows_tensor(chunk, k, rig.device())?;
            let n = z.size()[0];
            out.extend(to_host_f32(&rig.decode(&repeat_identity(z_id, n)?, &z)?)?);
        }
        Ok(())
    })?;
    Ok(out)
}

/// Per-vertex distance statistics of `a` against `b` (both 3V flat), in the report unit.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct VertexError {
    /// Root mean square per-vertex distance.
    pub rms: f32,
    /// Mean per-vertex distance.
    pub mean: f32,
}

pub fn vertex_error(a: &[f32], b: &[f32], unit: Unit) -> VertexError {
    let scale = unit.to_mm().unwrap_or(1.0) as f64;
    let v = (a.len() / 3).max(1) as f64;
    let (mut sq, mut sum) = (0.0f64, 0.0f64);
    for (p, q) in a.chunks_exact(3).zip(b.chunks_exact(3)) {
        let d2: f64 = (0..3).map(|c| ((p[c] - q[c]) as f64).powi(2)).sum();
        sq += d2;
        sum += d2.sqrt();
    }
    VertexError { rms: ((sq / v).sqrt() * scale) as f32, mean: (sum / v * scale) as f32 }
}
