//! Evaluation: linear baselines built from the same training subjects, error metrics, mesh
//! quality measures, software renders and plots, and the `sdfm eval` report.

pub mod baselines;
pub mod compare;
pub mod metrics;
pub mod plot;
pub mod render;
pub mod report;
pub mod shapes;
pub mod training_curve;
#[cfg(test)]
pub(crate) mod testdata;

/// The ground-truth rig behind a dataset, when it has one (the built-in synthetic database
/// records its generator in `source`); `None` for captured or imported data.
pub fn ground_truth_for(dataset: &crate::dataset::Dataset) -> crate::Result<Option<Box<dyn compare::GroundTruth>>> {
    if dataset.meta().source.get("generator").is_none() {
        return Ok(None);
    }
    Ok(Some(Box::new(SynthTruth { db: crate::synth::SynthDatabase::from_dataset(dataset)?, expressions: dataset.expression_count() })))
}

/// The built-in database's rig as [`compare::GroundTruth`].
struct SynthTruth {
    db: crate::synth::SynthDatabase,
    expressions: usize,
}

impl compare::GroundTruth for SynthTruth {
    fn shapes(&self, subject: u32, blendweights: &[f32]) -> crate::Result<Vec<f32>> {
        let mut out = Vec::with_capacity(blendweights.len() / self.expressions.max(1) * self.db.template.vertex_count() * 3);
        for b in blendweights.chunks_exact(self.expressions) {
            out.extend(self.db.evaluate(subject as usize, b)?.positions.into_iter().flatten());
        }
        Ok(out)
    }
}
