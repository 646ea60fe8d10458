//! Evaluation: linear baselines built from the same training subjects, error metrics, mesh
//! quality measures, software renders and plots, the quality bar a trained model must pass
//! (`quality_bar`), and the `sdfm eval` report.

pub mod baselines;
pub mod bootstrap;
pub mod compare;
pub mod contact_map;
pub mod metrics;
pub mod nonlinearity;
pub mod plot;
pub mod quality_bar;
pub mod render;
pub mod report;
pub mod shapes;
pub mod sweep_quality;
pub mod training_curve;
#[cfg(test)]
pub(crate) mod testing;

/// Errors unless `model` (read from `model_path`) has `dataset`'s vertex count and expressions,
/// in the same order; the message names both files.
pub fn check_model_matches(model: &crate::model::FaceModel, model_path: &std::path::Path, dataset: &crate::dataset::Dataset) -> crate::Result<()> {
    if model.vertex_count() == dataset.vertex_count() && model.expressions() == dataset.meta().expressions.as_slice() {
        return Ok(());
    }
    Err(crate::Error::invalid(
        "dataset",
        dataset.path().display(),
        format!(
            "has {} vertices and expressions {:?}; the model {} has {} and {:?}",
            dataset.vertex_count(),
            dataset.meta().expressions,
            model_path.display(),
            model.vertex_count(),
            model.expressions()
        ),
    ))
}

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
        let rig = self.db.expression_names().len();
        if self.expressions != rig {
            return Err(crate::Error::invalid("expressions", self.expressions, format!("the built-in rig has {rig}")));
        }
        self.db.positions_of(subject as usize, blendweights)
    }
}
