//! Adam (Kingma & Ba 2015) written out, because tch's `nn::Optimizer` cannot export its moments:
//! a checkpoint needs them to resume exactly.

use crate::model::file::HostTensor;
use crate::io::tensor_file::TensorFile;
use crate::Result;
use tch::{nn, Tensor};

pub const BETA1: f64 = 0.9;
pub const BETA2: f64 = 0.999;
pub const EPS: f64 = 1e-8;

pub struct Adam {
    pub learning_rate: f64,
    /// Updates applied so far (bias correction uses it).
    pub step: u64,
    /// (name, parameter, first moment, second moment), sorted by name.
    params: Vec<(String, Tensor, Tensor, Tensor)>,
    /// Per parameter (same order), an optional 0/1 mask of the gradient entries that train.
    masks: Vec<Option<Tensor>>,
}

impl Adam {
    /// Adam over every variable of `vs` that requires a gradient.
    pub fn new(vs: &nn::VarStore, learning_rate: f64) -> Self {
        Self::with_masks(vs, learning_rate, &[])
    }

    /// Adam whose updates of the named parameters are multiplied by their 0/1 masks
    /// (broadcastable to the parameter): masked entries keep their values.
    pub fn with_masks(vs: &nn::VarStore, learning_rate: f64, masks: &[(String, Tensor)]) -> Self {
        let mut vars: Vec<(String, Tensor)> = vs.variables().into_iter().filter(|(_, t)| t.requires_grad()).collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        let masks = vars.iter().map(|(n, _)| masks.iter().find(|(m, _)| m == n).map(|(_, t)| t.shallow_clone())).collect();
        let params = vars
            .into_iter()
            .map(|(n, p)| {
                let (m, v) = (p.zeros_like(), p.zeros_like());
                (n, p, m, v)
            })
            .collect();
        Adam { learning_rate, step: 0, params, masks }
    }

    pub fn zero_grad(&mut self) {
        for (_, p, _, _) in &mut self.params {
            p.zero_grad();
        }
    }

    /// One update from the gradients in the parameters.
    pub fn step(&mut self) {
        self.step += 1;
        let t = self.step as i32;
        let (bc1, bc2) = (1.0 - BETA1.powi(t), 1.0 - BETA2.powi(t));
        let lr = self.learning_rate;
        tch::no_grad(|| {
            for ((_, p, m, v), mask) in self.params.iter_mut().zip(&self.masks) {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                // A zero gradient keeps both moments, and so the update, at zero.
                let g = match mask {
                    Some(mask) => g * mask,
                    None => g,
                };
                if !step_on_host(p, &g, m, v, lr, bc1, bc2) {
                    let _ = m.g_mul_scalar_(BETA1).g_add_(&(&g * (1.0 - BETA1)));
                    let _ = v.g_mul_scalar_(BETA2).g_add_(&(g.square() * (1.0 - BETA2)));
                    let denom = (&*v / bc2).sqrt() + EPS;
                    let _ = p.g_sub_(&((&*m / denom) * (lr / bc1)));
                }
            }
        });
    }

    /// The moments as `adam.m.<name>` / `adam.v.<name>`.
    pub fn state_tensors(&self) -> Result<Vec<HostTensor>> {
        let mut out = Vec::with_capacity(self.params.len() * 2);
        for (n, _, m, v) in &self.params {
            out.push(HostTensor::from_tensor(format!("adam.m.{n}"), m)?);
            out.push(HostTensor::from_tensor(format!("adam.v.{n}"), v)?);
        }
        Ok(out)
    }

    /// Restores the moments from a checkpoint file (shapes checked) and the step count.
    pub fn load_state(&mut self, file: &TensorFile, step: u64) -> Result<()> {
        self.step = step;
        tch::no_grad(|| {
            for (n, _, m, v) in &mut self.params {
                for (which, t) in [("m", &mut *m), ("v", &mut *v)] {
                    let shape: Vec<Option<usize>> = t.size().iter().map(|&d| Some(d as usize)).collect();
                    let values = file.f32s(&format!("adam.{which}.{n}"), &shape)?;
                    t.f_copy_(&Tensor::from_slice(values).view(t.size().as_slice()).to_device(t.device()))?;
                }
            }
            Ok(())
        })
    }
}

/// The update in one pass over (p, g, m, v) when all four are contiguous f32 CPU tensors. Adam
/// is memory-bound, and the tensor form above makes eight passes with as many temporaries: at
/// the default sizes (3M parameters) that was most of a CPU training step. Returns false when
/// the tensors are elsewhere (CUDA), and the caller takes the tensor path.
fn step_on_host(p: &Tensor, g: &Tensor, m: &Tensor, v: &Tensor, lr: f64, bc1: f64, bc2: f64) -> bool {
    let n = p.numel();
    if ![p, g, m, v].iter().all(|t| crate::tensor_ops::is_host_f32(t, n)) {
        return false;
    }
    // SAFETY: four distinct contiguous f32 CPU buffers of n elements (checked above; a parameter,
    // its gradient and its two moments never share storage), and nothing else touches them
    // during the step (no_grad, single-threaded caller).
    let (p, g, m, v) = unsafe {
        (
            std::slice::from_raw_parts_mut(p.data_ptr() as *mut f32, n),
            std::slice::from_raw_parts(g.data_ptr() as *const f32, n),
            std::slice::from_raw_parts_mut(m.data_ptr() as *mut f32, n),
            std::slice::from_raw_parts_mut(v.data_ptr() as *mut f32, n),
        )
    };
    let (b1, b2, eps) = (BETA1 as f32, BETA2 as f32, EPS as f32);
    let (step, inv_bc2) = ((lr / bc1) as f32, (1.0 / bc2) as f32);
    for i in 0..n {
        let gi = g[i];
        m[i] = b1 * m[i] + (1.0 - b1) * gi;
        v[i] = b2 * v[i] + (1.0 - b2) * gi * gi;
        p[i] -= step * m[i] / ((v[i] * inv_bc2).sqrt() + eps);
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_step_matches_the_tensor_formula() {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let w = vs.root().var("w", &[5, 7], nn::Init::Randn { mean: 0.0, stdev: 1.0 });
        let target = Tensor::randn([5, 7], (tch::Kind::Float, tch::Device::Cpu));
        let mut adam = Adam::new(&vs, 1e-2);
        // The same three updates by the textbook formula, on copies.
        let (mut p, mut m, mut v) = (w.detach().copy(), w.zeros_like(), w.zeros_like());
        for t in 1..=3 {
            adam.zero_grad();
            let loss = (&w - &target).square().sum(tch::Kind::Float);
            loss.backward();
            let g = w.grad().copy();
            adam.step();
            m = &m * BETA1 + &g * (1.0 - BETA1);
            v = &v * BETA2 + g.square() * (1.0 - BETA2);
            let (bc1, bc2) = (1.0 - BETA1.powi(t), 1.0 - BETA2.powi(t));
            p = &p - (&m / ((&v / bc2).sqrt() + EPS)) * (1e-2 / bc1);
            let diff = (&w.detach() - &p).abs().max().double_value(&[]);
            assert!(diff < 1e-6, "step {t}: {diff}");
        }
    }
}
