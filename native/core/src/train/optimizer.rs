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
}

impl Adam {
    pub fn new(vs: &nn::VarStore, learning_rate: f64) -> Self {
        let mut vars: Vec<(String, Tensor)> = vs.variables().into_iter().filter(|(_, t)| t.requires_grad()).collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        let params = vars
            .into_iter()
            .map(|(n, p)| {
                let (m, v) = (p.zeros_like(), p.zeros_like());
                (n, p, m, v)
            })
            .collect();
        Adam { learning_rate, step: 0, params }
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
            for (_, p, m, v) in &mut self.params {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                let _ = m.g_mul_scalar_(BETA1).g_add_(&(&g * (1.0 - BETA1)));
                let _ = v.g_mul_scalar_(BETA2).g_add_(&(g.square() * (1.0 - BETA2)));
                let denom = (&*v / bc2).sqrt() + EPS;
                let _ = p.g_sub_(&((&*m / denom) * (lr / bc1)));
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
