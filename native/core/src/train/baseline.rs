//! The quality bar: a linear model with the same latent sizes from the same training subjects —
//! PCA identity (n_id components over the training neutrals) plus mean delta blendshapes (per
//! expression, the mean over training subjects of E_k − N_s) applied to a held-out neutral's PCA
//! reconstruction — against the trained model, on held-out subjects whose identity the model
//! encodes from their neutral.

use super::geometry::{held_out_error, held_out_subjects, vertex_error_sum};
use crate::dataset::Dataset;
use crate::model::FaceModel;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LinearComparison {
    /// Mean vertex error of the model, in `unit`.
    pub model_error: f64,
    /// Mean vertex error of the linear model, in `unit`.
    pub linear_error: f64,
    pub unit: String,
    pub frames: usize,
    pub held_out_subjects: Vec<u32>,
    /// PCA components used (n_id, or fewer when there are fewer training subjects).
    pub identity_components: usize,
    /// Expressions with a delta blendshape (a one-hot static sample in some training subject).
    pub expressions_with_deltas: usize,
}

/// The linear baseline fitted on the training split.
pub struct LinearModel {
    /// Mean training neutral displacement, 1 × V·3.
    mean: Tensor,
    /// k × V·3 orthonormal identity components.
    components: Tensor,
    /// E × V·3 mean deltas (zero for expressions never seen one-hot).
    deltas: Tensor,
    pub expressions_with_deltas: usize,
}

fn row(values: &[[f32; 3]]) -> Tensor {
    Tensor::from_slice(bytemuck::cast_slice::<[f32; 3], f32>(values)).view([1, -1])
}

impl LinearModel {
    pub fn fit(dataset: &Dataset, n_id: usize) -> Result<Self> {
        let subjects = &dataset.meta().splits.train;
        let neutrals: Vec<(u32, usize)> = subjects.iter().filter_map(|&s| dataset.neutral_of(s).map(|n| (s, n))).collect();
        if neutrals.is_empty() {
            return Err(Error::format(dataset.path(), None, "no training subject has a neutral; the linear baseline needs them"));
        }
        let x = Tensor::cat(&neutrals.iter().map(|&(_, n)| row(dataset.displacement(n))).collect::<Vec<_>>(), 0);
        let mean = x.mean_dim(0, true, Kind::Float);
        let centred = &x - &mean;
        let k = n_id.min(neutrals.len());
        // Reduced SVD (tch's linalg_svd passes a driver name, which the CPU backend rejects).
        let (_, _, v) = centred.f_svd(true, true)?;
        let components = v.f_transpose(0, 1)?.f_narrow(0, 0, k as i64)?.f_contiguous()?;

        let e = dataset.expression_count();
        let v3 = dataset.vertex_count() * 3;
        let mut sums = vec![vec![0.0f64; v3]; e];
        let mut counts = vec![0usize; e];
        for &(s, n) in &neutrals {
            let neutral = dataset.displacement(n);
            for i in dataset.samples_of(s) {
                let b = dataset.blendweights(i);
                let hot: Vec<usize> = (0..e).filter(|&j| b[j] != 0.0).collect();
                if !dataset.is_static(i) || hot.len() != 1 || b[hot[0]] != 1.0 {
                    continue;
                }
                let acc = &mut sums[hot[0]];
                for (a, (d, nd)) in acc.chunks_exact_mut(3).zip(dataset.displacement(i).iter().zip(neutral)) {
                    for c in 0..3 {
                        a[c] += (d[c] - nd[c]) as f64;
                    }
                }
                counts[hot[0]] += 1;
            }
        }
        let deltas: Vec<f32> = sums.iter().zip(&counts).flat_map(|(s, &c)| s.iter().map(move |&x| if c > 0 { (x / c as f64) as f32 } else { 0.0 })).collect();
        Ok(LinearModel {
            mean,
            components,
            deltas: Tensor::from_slice(&deltas).view([e as i64, v3 as i64]),
            expressions_with_deltas: counts.iter().filter(|&&c| c > 0).count(),
        })
    }

    pub fn identity_components(&self) -> usize {
        self.components.size()[0] as usize
    }

    /// Displacements (frames × V·3) for a neutral displacement row and blendweights (frames × E).
    pub fn predict(&self, neutral: &[[f32; 3]], blendweights: &[f32]) -> Result<Vec<f32>> {
        let e = self.deltas.size()[0];
        let centred = row(neutral) - &self.mean;
        let reconstruction = &self.mean + centred.matmul(&self.components.tr()).matmul(&self.components);
        let b = Tensor::from_slice(blendweights).view([-1, e]);
        let out = reconstruction + b.matmul(&self.deltas);
        Ok(Vec::<f32>::try_from(out.to_device(Device::Cpu).contiguous().view([-1]))?)
    }
}

/// The model and the linear baseline on the dataset's held-out subjects (validation, else test).
pub fn compare_linear(model: &FaceModel, dataset: &Dataset) -> Result<LinearComparison> {
    if model.vertex_count() != dataset.vertex_count() || model.expressions() != dataset.meta().expressions.as_slice() {
        return Err(Error::invalid(
            "dataset",
            dataset.path().display(),
            format!("has {} vertices and expressions {:?}; the model has {} and {:?}", dataset.vertex_count(), dataset.meta().expressions, model.vertex_count(), model.expressions()),
        ));
    }
    let subjects = held_out_subjects(dataset);
    if subjects.is_empty() {
        return Err(Error::format(dataset.path(), Some("metadata 'splits'".into()), "no validation or test subjects to compare on"));
    }
    let linear = LinearModel::fit(dataset, model.n_id())?;
    let v = dataset.vertex_count();
    let (mut sum, mut frames) = (0.0f64, 0usize);
    let zero = vec![0.0f32; v * 3];
    for &s in &subjects {
        let Some(n) = dataset.neutral_of(s) else { continue };
        let neutral = dataset.displacement(n);
        for i in dataset.samples_of(s).into_iter().filter(|&i| i != n) {
            let pred = linear.predict(neutral, dataset.blendweights(i))?;
            // `pred` is a displacement: compare against d with a zero reference.
            sum += vertex_error_sum(&pred, bytemuck::cast_slice(&zero), dataset.displacement(i));
            frames += 1;
        }
    }
    let model_error = held_out_error(model, dataset, &subjects)?
        .ok_or_else(|| Error::format(dataset.path(), None, "the held-out subjects have no neutral or no expressions"))?;
    let scale = dataset.meta().unit.to_mm().unwrap_or(1.0) as f64;
    Ok(LinearComparison {
        model_error: model_error.mean * scale,
        linear_error: sum / (frames * v) as f64 * scale,
        unit: dataset.meta().unit.report_name().into(),
        frames,
        held_out_subjects: subjects,
        identity_components: linear.identity_components(),
        expressions_with_deltas: linear.expressions_with_deltas,
    })
}
