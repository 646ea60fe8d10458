//! The trained [`FaceModel`] as a [`FaceRig`]: E_id's μ through the model's own API, E_exp's μ and
//! D on tensors (differentiable, weights frozen), positions un-normalised to the model's unit.

use super::rig::FaceRig;
use crate::dataset::Unit;
use crate::model::FaceModel;
use crate::Result;
use std::path::Path;
use tch::{Device, Tensor};

pub struct ModelRig {
    pub model: FaceModel,
    /// R, 1 × 3V on the model's device.
    reference: Tensor,
}

impl ModelRig {
    pub fn new(mut model: FaceModel) -> Self {
        // Gradients flow through the network to the codes, never into its weights.
        model.vs.freeze();
        let reference = Tensor::from_slice(bytemuck::cast_slice::<[f32; 3], f32>(&model.template.reference)).view([1, -1]).to_device(model.device());
        ModelRig { model, reference }
    }

    pub fn load(path: &Path, device: Device) -> Result<Self> {
        Ok(ModelRig::new(FaceModel::load(path, device)?))
    }
}

impl FaceRig for ModelRig {
    fn expressions(&self) -> &[String] {
        self.model.expressions()
    }
    fn vertex_count(&self) -> usize {
        self.model.vertex_count()
    }
    fn unit(&self) -> Unit {
        self.model.meta.unit
    }
    fn device(&self) -> Device {
        self.model.device()
    }
    fn identity_dim(&self) -> i64 {
        self.model.n_id() as i64
    }
    fn expression_dim(&self) -> i64 {
        self.model.n_exp() as i64
    }
    fn identity_code(&self, neutral: &[f32]) -> Result<Tensor> {
        Ok(Tensor::from_slice(&self.model.encode_identity(neutral, None)?).to_device(self.device()))
    }
    fn expression_code(&self, b: &Tensor) -> Result<Tensor> {
        Ok(self.model.net.expression.mean(b))
    }
    fn decode(&self, z_id: &Tensor, z_exp: &Tensor) -> Result<Tensor> {
        let (geometry, _) = self.model.net.decoder.forward(z_id, z_exp);
        Ok(geometry.f_mul_scalar(self.model.meta.normalisation.geometry_scale as f64)?.f_add(&self.reference)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::apps::fit::{fit_meshes, FitConfig};
    use crate::apps::performance::Performance;
    use crate::apps::retarget::retarget;
    use crate::apps::rig::{decode_blendweights, vertex_error};
    use crate::tensor_ops::to_host_f32;
    use crate::apps::testing::{dataset, TestRig};
    use crate::dataset::Dataset;
    use crate::model::Config;
    use crate::progress::Silent;
    use crate::train::{train, TrainOptions};

    #[test]
    fn trained_model_as_a_rig_fits_and_retargets_its_own_actor() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.sdfm");
        dataset(&path, &TestRig::new(3), 6, 8).unwrap();
        let data = Dataset::open(&path).unwrap();
        let config = Config { architecture: crate::model::Architecture { n_id: 8, n_exp: 16, decoder_widths: vec![64, 64], ..Default::default() }, training: crate::model::Training { batch_size: 16, epochs: 80, learning_rate: 3e-3, kl_warmup_epochs: 5, validate_every: 80, device: crate::device::DeviceChoice::Cpu, ..Default::default() } };
        let (model, _) = train(&data, &TrainOptions::new(config).unwrap(), &Silent).unwrap();
        let rig = ModelRig::new(model);

        // The tensor path agrees with the model's own inference API.
        let neutral: Vec<f32> = data.positions(data.neutral_of(0).unwrap()).into_iter().flatten().collect();
        let z_id = rig.identity_code(&neutral).unwrap();
        let b = [0.2f32, 0.7, 0.0, 1.0, 0.0, 0.3];
        let ours = decode_blendweights(&rig, &z_id, &b).unwrap();
        let theirs = rig.model.decode_blendweights(&to_host_f32(&z_id).unwrap(), &b).unwrap().vertices;
        assert!(ours.iter().zip(&theirs).all(|(a, c)| (a - c).abs() < 1e-3));

        // Subject 0's dynamic frames: fit, then retarget onto its own neutral.
        let frames: Vec<usize> = data.samples_of(0).into_iter().filter(|&i| !data.is_static(i)).collect();
        let truth: Vec<Vec<f32>> = frames.iter().map(|&i| data.positions(i).into_iter().flatten().collect()).collect();
        let numbers: Vec<i64> = (0..frames.len() as i64).collect();
        let fitted = fit_meshes(&rig, &z_id, None, &truth, &numbers, &FitConfig { optimize_latent: true, ..FitConfig::default() }, &Silent).unwrap();
        let (linear, at_linear, refined, latent) = fitted.mean_rms();
        eprintln!("RMS mm: linear {linear:.3}, network at linear {at_linear:.3}, refined {refined:.3}, latent {latent:?}");
        assert!(refined <= at_linear + 1e-4, "refining through the network made it worse: {refined} vs {at_linear}");
        assert!(latent.unwrap() <= refined + 1e-4);
        let perf = Performance { fps: 24.0, expressions: rig.expressions().to_vec(), frames: numbers.clone(), weights: fitted.weights.clone() };
        let own = retarget(&rig, &neutral, &perf, Path::new("fit"), &Silent).unwrap();
        let truth_flat = truth.concat();
        let err = vertex_error(&own.positions, &truth_flat, rig.unit());
        // What the model reaches knowing the true blendweights.
        let gt: Vec<f32> = frames.iter().flat_map(|&i| data.blendweights(i).to_vec()).collect();
        let known = vertex_error(&decode_blendweights(&rig, &z_id, &gt).unwrap(), &truth_flat, rig.unit());
        eprintln!("own-identity retarget {err:?}; with the true weights {known:?}");
        assert!(err.rms <= known.rms * 1.05 + 1e-3, "fitted weights reproduce the source worse than the true ones");
    }
}
