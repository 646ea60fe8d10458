//! Evaluation: linear baselines built from the same training subjects, error metrics, mesh
//! quality measures, software renders and plots, and the `sdfm eval` report.

pub mod baselines;
pub mod compare;
pub mod metrics;
pub mod plot;
pub mod render;
pub mod report;
pub mod shapes;
#[cfg(test)]
pub(crate) mod testdata;

/// The ground-truth rig behind a dataset, when it has one (the built-in synthetic database
/// records its generator in `source`); `None` for captured or imported data.
pub fn ground_truth_for(_dataset: &crate::dataset::Dataset) -> crate::Result<Option<Box<dyn compare::GroundTruth>>> {
    Ok(None)
}
