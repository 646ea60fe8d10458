//! The comparisons of the report, written once for every face model: anything that turns an
//! identity's neutral and blendweights into shapes implements [`ShapeModel`] — the network, the
//! PCA + delta-blendshape baseline, the multilinear model, a subject's own linear rig.

use super::baselines::{Bilinear, LinearRig, PcaBlendshapes, Tucker};
use super::metrics::{self, ErrorStats};
use crate::dataset::{Dataset, Unit};
use crate::Result;
use crate::tensor_ops::to_host_f32;
use serde::Serialize;
use tch::{Kind, Tensor};

pub trait ShapeModel {
    fn name(&self) -> String;
    /// Flat shapes (n × 3V) of the identity whose neutral is `neutral` (3V), for `blendweights`
    /// (n × E, row-major).
    fn shapes(&self, neutral: &[f32], blendweights: &[f32]) -> Result<Vec<f32>>;
}

/// The network as a [`ShapeModel`]: identity encoded from the neutral (μ), then decoded.
pub struct Network<'a> {
    pub model: &'a crate::model::FaceModel,
    pub label: String,
}

impl ShapeModel for Network<'_> {
    fn name(&self) -> String {
        self.label.clone()
    }
    fn shapes(&self, neutral: &[f32], blendweights: &[f32]) -> Result<Vec<f32>> {
        let z_id = self.model.encode_identity(neutral, None)?;
        Ok(self.model.decode_blendweights(&z_id, blendweights)?.vertices)
    }
}

/// Ground truth beyond the dataset's samples (the built-in rig evaluates any blendweights).
pub trait GroundTruth {
    /// Flat shapes (n × 3V) of dataset subject `subject` for `blendweights` (n × E).
    fn shapes(&self, subject: u32, blendweights: &[f32]) -> Result<Vec<f32>>;
}


fn rows(values: &[f32], cols: usize) -> Result<Tensor> {
    Ok(Tensor::from_slice(values).f_view([(values.len() / cols.max(1)) as i64, cols as i64])?.f_to_kind(Kind::Double)?)
}

/// Shapes of a linear rig for flat blendweights (n × E).
fn rig_shapes(rig: &LinearRig, blendweights: &[f32]) -> Result<Vec<f32>> {
    let e = rig.deltas.size()[0] as usize;
    to_host_f32(&rig.evaluate(&rows(blendweights, e)?)?)
}

impl ShapeModel for PcaBlendshapes {
    fn name(&self) -> String {
        format!("PCA-{} + delta blendshapes", self.identity.components())
    }
    fn shapes(&self, neutral: &[f32], blendweights: &[f32]) -> Result<Vec<f32>> {
        rig_shapes(&self.rig_for(&Tensor::from_slice(neutral))?, blendweights)
    }
}

impl ShapeModel for Bilinear {
    fn name(&self) -> String {
        format!("bilinear (PCA-{} code × deltas, closed form)", self.identity.components())
    }
    fn shapes(&self, neutral: &[f32], blendweights: &[f32]) -> Result<Vec<f32>> {
        rig_shapes(&self.rig_for(&Tensor::from_slice(neutral))?, blendweights)
    }
}

impl ShapeModel for Tucker {
    fn name(&self) -> String {
        let s = self.core.size();
        format!("multilinear {}×{}", s[1], s[2])
    }
    fn shapes(&self, neutral: &[f32], blendweights: &[f32]) -> Result<Vec<f32>> {
        let e = self.expression_factors.size()[0] as usize - 1;
        let b = rows(blendweights, e)?;
        let n = b.size()[0];
        let w_id = self.fit_identity(&Tensor::from_slice(neutral))?.f_unsqueeze(0)?.f_repeat([n, 1])?;
        to_host_f32(&Tucker::shapes(self, &w_id, &self.expression_weights(&b)?)?)
    }
}

/// A subject's own linear rig, which ignores the neutral it is given.
pub struct OwnRig {
    pub rig: LinearRig,
}

impl ShapeModel for OwnRig {
    fn name(&self) -> String {
        "linear rig (own static shapes)".into()
    }
    fn shapes(&self, _neutral: &[f32], blendweights: &[f32]) -> Result<Vec<f32>> {
        rig_shapes(&self.rig, blendweights)
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct ModelError {
    pub model: String,
    pub error: ErrorStats,
    /// Mean error of each subject (mm where the unit is known), in the order of the subjects
    /// asked for: what a bootstrap over subjects resamples. Empty where not kept.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub subject_means: Vec<f32>,
}

/// Error of each model on the static expressions of `subjects`, identity from each neutral.
pub fn static_reconstruction(dataset: &Dataset, subjects: &[u32], models: &[&dyn ShapeModel]) -> Result<Vec<ModelError>> {
    let shapes = super::shapes::StaticShapes::from_dataset(dataset, subjects)?;
    let e = dataset.expression_count();
    let d = dataset.vertex_count() * 3;
    let eye: Vec<f32> = (0..e * e).map(|i| if i / e == i % e { 1.0 } else { 0.0 }).collect();
    let unit = dataset.meta().unit;
    let mut out = Vec::new();
    for m in models {
        let mut errors = Vec::new();
        let mut subject_means = Vec::new();
        for s in 0..subjects.len() {
            let subject = to_host_f32(&shapes.data.f_get(s as i64)?)?;
            let (neutral, truth) = subject.split_at(d);
            let own = metrics::vertex_errors(&m.shapes(neutral, &eye)?, truth);
            subject_means.push(ErrorStats::of(&own, unit).mean);
            errors.extend(own);
        }
        out.push(ModelError { model: m.name(), error: ErrorStats::of(&errors, unit), subject_means });
    }
    Ok(out)
}

/// Mesh quality of one shape relative to the identity's neutral.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Quality {
    pub edge_strain: f32,
    pub flipped: usize,
    pub self_intersections: usize,
}

pub fn quality(neutral: &[f32], shape: &[f32], triangles: &[[u32; 3]], edges: &[[u32; 2]]) -> Quality {
    Quality {
        edge_strain: metrics::edge_strain(neutral, shape, edges),
        flipped: metrics::flipped_triangles(neutral, shape, triangles),
        self_intersections: crate::mesh::self_intersections(shape, triangles),
    }
}

/// One blendweight vector evaluated by one model: error against ground truth (if known) and quality.
#[derive(Clone, Debug, Serialize)]
pub struct Probe {
    pub model: String,
    pub label: String,
    pub error: Option<ErrorStats>,
    pub quality: Quality,
}

/// Evaluates `weights` (labelled rows of E) on `subject` for every model; `truth` adds errors.
pub fn probe(
    dataset: &Dataset,
    subject: u32,
    weights: &[(String, Vec<f32>)],
    models: &[&dyn ShapeModel],
    truth: Option<&dyn GroundTruth>,
    unit: Unit,
) -> Result<(Vec<Probe>, Vec<Vec<Vec<f32>>>)> {
    let neutral_i = dataset.neutral_of(subject).ok_or_else(|| crate::Error::invalid("subject", subject, "has no neutral"))?;
    let neutral = super::shapes::flat_positions(dataset, neutral_i);
    let triangles = dataset.triangles();
    let edges = metrics::edges(triangles);
    let flat: Vec<f32> = weights.iter().flat_map(|(_, w)| w.iter().copied()).collect();
    let d = neutral.len();
    let truth_shapes = truth.map(|t| t.shapes(subject, &flat)).transpose()?;
    let mut probes = Vec::new();
    let mut all_shapes = Vec::new();
    for m in models {
        let shapes = m.shapes(&neutral, &flat)?;
        let mut per_model = Vec::new();
        for (k, (label, _)) in weights.iter().enumerate() {
            let shape = &shapes[k * d..(k + 1) * d];
            let error = truth_shapes.as_ref().map(|t| ErrorStats::of(&metrics::vertex_errors(shape, &t[k * d..(k + 1) * d]), unit));
            probes.push(Probe { model: m.name(), label: label.clone(), error, quality: quality(&neutral, shape, triangles, &edges) });
            per_model.push(shape.to_vec());
        }
        all_shapes.push(per_model);
    }
    Ok((probes, all_shapes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::shapes::StaticShapes;

    #[test]
    fn baselines_reproduce_their_own_training_data() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("lin.sdfmdata");
        crate::eval::testing::linear_dataset(&path, 6, 3, 40).unwrap();
        let d = Dataset::open(&path).unwrap();
        let all: Vec<u32> = (0..6).collect();
        let train = StaticShapes::from_dataset(&d, &all).unwrap();
        // identity rank 2 + identity-independent deltas: PCA-2 + deltas is exact
        let pca = PcaBlendshapes::fit(&train.data, 2).unwrap();
        let tucker = Tucker::fit(&train.data, 3, 4).unwrap();
        let own = OwnRig { rig: LinearRig::from_static_shapes(&train.data.get(1)).unwrap() };
        let r = static_reconstruction(&d, &all, &[&pca, &tucker]).unwrap();
        assert!(r[0].error.max < 1e-3, "{:?}", r[0]);
        assert!(r[1].error.max < 1e-3, "{:?}", r[1]);
        let weights = vec![("smile 2".to_string(), vec![2.0, 0.0, 0.0]), ("pair".to_string(), vec![1.0, 1.0, 0.0])];
        let (probes, shapes) = probe(&d, 1, &weights, &[&own, &pca], None, d.meta().unit).unwrap();
        assert_eq!(probes.len(), 4);
        assert_eq!(shapes[0].len(), 2);
        let diff: f32 = shapes[0][1].iter().zip(&shapes[1][1]).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
        assert!(diff < 1e-3, "own rig and exact PCA rig disagree by {diff}");
    }
}
