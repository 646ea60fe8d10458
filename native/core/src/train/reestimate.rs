//! Blendweights re-estimated through the network (`reestimate_turns`): what a studio can do
//! without a rig or true weights. A performance frame's stored weights are a least-squares fit
//! onto the subject's linear blendshapes, which has already absorbed whatever a linear model can
//! express; fitted instead through the decoder (the subject's identity code fixed, the weights
//! bounded and sparse), they are the weights under which the current model explains the frame,
//! and training again on them can teach the network the rest. Starts from the stored fit
//! (`dataset::blendweight_fit`); `eval::nonlinearity::weight_recovery` measures how close either is to the weights
//! that made the frames, where a dataset knows them (the built-in database).

use crate::dataset::Dataset;
use crate::model::weight_fit::{fit_weights, WeightSearch};
use crate::model::FaceModel;
use crate::progress::{check, Progress};
use crate::tensor_ops::to_host_f32;
use crate::Result;
use std::collections::BTreeMap;
use tch::{Kind, Tensor};

/// Bounds of re-estimated weights: non-negative, as the sliders and the stored fits are, up to the
/// hard maximum (the built-in database's fits reach it).
pub const BOUNDS: (f32, f32) = crate::synth::performance::FIT_BOUNDS;
/// The search per frame: 120 projected Adam steps at 0.01 (in weight units), and 1e-4·Σb beside
/// the frame's mean squared error on the normalised geometry, a small pull toward the fewest
/// muscles that explain the frame.
pub const SEARCH: WeightSearch = WeightSearch { steps: 120, learning_rate: 0.01, bounds: BOUNDS, sparsity: 1e-4 };
/// Frames fitted at once.
const CHUNK: usize = 256;

/// Replaces rows `frames` of `weights` (sample-major, E per sample) by weights fitted through
/// `model`, each starting from its current row: the frame's subject's identity code μ_id of its
/// neutral, then [`SEARCH`] on b for D(z_id, μ_exp(b)) against the frame's normalised
/// displacement ([`fit_through`]). Returns the frames' mean
/// vertex error (model units) before and after.
pub fn reestimate(model: &FaceModel, dataset: &Dataset, frames: &[usize], weights: &mut [f32], progress: &dyn Progress) -> Result<(f64, f64)> {
    let e = dataset.expression_count();
    let (v3, device) = (dataset.vertex_count() * 3, model.device());
    let scale = model.meta.normalisation.geometry_scale as f64;
    // Each subject's identity code, once; frames of subjects without a neutral keep their weights.
    let mut codes: BTreeMap<u32, Tensor> = BTreeMap::new();
    let mut fitted = Vec::with_capacity(frames.len());
    for &i in frames {
        let subject = dataset.subject(i);
        if !codes.contains_key(&subject) {
            let Some(n) = dataset.neutral_of(subject) else { continue };
            check(progress)?;
            let z_id = tch::no_grad(|| {
                let d = Tensor::from_slice(bytemuck::cast_slice::<[f32; 3], f32>(dataset.displacement(n))).view([1, v3 as i64]).to_device(device);
                let a = dataset.albedo_delta(n).filter(|_| model.has_albedo()).map(|t| Tensor::from_slice(bytemuck::cast_slice::<[f32; 3], f32>(t)).view([1, v3 as i64]).to_device(device));
                model.net.identity.mean(&model.identity_input(&d, a.as_ref()))
            });
            codes.insert(subject, z_id);
        }
        fitted.push(i);
    }
    let (mut before, mut after) = (0.0f64, 0.0f64);
    // Frames of several subjects share a chunk (each row its own identity code): one large
    // batch per step costs far less than a small one per subject.
    for part in fitted.chunks(CHUNK) {
        check(progress)?;
        let rows = part.len() as i64;
        let target: Vec<f32> = part.iter().flat_map(|&i| bytemuck::cast_slice::<[f32; 3], f32>(dataset.displacement(i)).iter().copied()).collect();
        let target = Tensor::from_slice(&target).view([rows, v3 as i64]).to_device(device) / scale;
        let start: Vec<f32> = part.iter().flat_map(|&i| weights[i * e..(i + 1) * e].iter().copied()).collect();
        let z = Tensor::cat(&part.iter().map(|&i| &codes[&dataset.subject(i)]).collect::<Vec<_>>(), 0);
        let b = Tensor::from_slice(&start).view([rows, e as i64]).to_device(device);
        before += vertex_error(&tch::no_grad(|| decode(model, &z, &b)), &target)? * scale * rows as f64;
        let b = fit_through(model, &z, &target, &b)?;
        after += vertex_error(&tch::no_grad(|| decode(model, &z, &b)), &target)? * scale * rows as f64;
        for (k, row) in to_host_f32(&b)?.chunks(e).enumerate() {
            let i = part[k];
            weights[i * e..(i + 1) * e].copy_from_slice(row);
        }
    }
    let mean = |x: f64| if fitted.is_empty() { 0.0 } else { x / fitted.len() as f64 };
    Ok((mean(before), mean(after)))
}

/// Normalised geometry D(z_id, μ_exp(b)), rows × V·3.
fn decode(model: &FaceModel, z_id: &Tensor, b: &Tensor) -> Tensor {
    model.net.decoder.forward(z_id, &model.net.expression.mean(b)).0
}

/// Weights (rows × E) under which `model` decodes identity codes `z_id` (rows × n_id) closest to
/// `target` (normalised geometry, rows × V·3), from `start`: [`SEARCH`].
pub fn fit_through(model: &FaceModel, z_id: &Tensor, target: &Tensor, start: &Tensor) -> Result<Tensor> {
    fit_weights(&|b| Ok(decode(model, z_id, b)), target, start, 1.0, &SEARCH, &mut || Ok(()))
}

/// Mean per-vertex distance between rows of two (rows, V·3) tensors.
fn vertex_error(a: &Tensor, b: &Tensor) -> Result<f64> {
    let d = (a - b).view([a.size()[0], -1, 3]).square().sum_dim_intlist([2i64].as_slice(), false, Kind::Double).sqrt();
    Ok(d.mean(Kind::Double).double_value(&[]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Split;
    use crate::model::face_model::tests::tiny_model;

    #[test]
    fn weights_fitted_through_the_network_move_toward_the_weights_that_made_the_frames_turn_by_turn() {
        let dir = tempfile::tempdir().unwrap();
        let (d, mut m) = tiny_model(dir.path(), false);
        // The linear start: a model whose expressions are the training data's blendshapes.
        crate::train::linear_start::apply(&mut m, &d, &d.samples_in(Split::Train)).unwrap().expect("the tiny dataset holds a linear start");
        let e = d.expression_count();
        let n = d.neutral_of(0).unwrap();
        let v3 = (d.vertex_count() * 3) as i64;
        let neutral = Tensor::from_slice(bytemuck::cast_slice::<[f32; 3], f32>(d.displacement(n))).view([1, v3]);
        let z = tch::no_grad(|| m.net.identity.mean(&m.identity_input(&neutral, None))).repeat([3, 1]);
        // Frames the model makes at known weights; the search starts far from them.
        let truth = Tensor::from_slice(&[0.2f32, 0.7, 0.0, 0.4, 0.9, 0.0, 0.3, 0.0, 0.0, 0.5, 0.5, 0.1]).view([3, e as i64]);
        let frames = tch::no_grad(|| decode(&m, &z, &truth));
        let start = (&truth + Tensor::from_slice(&[0.9f32, -0.6, 1.0, 0.8]).view([1, e as i64])).clamp(BOUNDS.0 as f64, BOUNDS.1 as f64);
        let rms = |b: &Tensor| (b - &truth).square().mean(Kind::Double).sqrt().double_value(&[]);
        let first = fit_through(&m, &z, &frames, &start).unwrap();
        let second = fit_through(&m, &z, &frames, &first).unwrap();
        let (r0, r1, r2) = (rms(&start), rms(&first), rms(&second));
        eprintln!("RMS to the true weights: start {r0:.4}, turn 1 {r1:.4}, turn 2 {r2:.4}");
        assert!(r1 < 0.5 * r0 && r2 < 0.7 * r1, "{r0} → {r1} → {r2}");
        assert!(second.min().double_value(&[]) >= BOUNDS.0 as f64 && second.max().double_value(&[]) <= BOUNDS.1 as f64);
    }
}
