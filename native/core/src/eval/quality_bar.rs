//! The quality bar: the trained model against the evaluation's linear baseline with the same
//! latent sizes from the same training subjects (`eval::baselines::PcaBlendshapes`: PCA identity
//! with n_id components over the training neutrals + per-expression mean deltas, applied to a
//! held-out neutral's PCA reconstruction), on the validation subjects (the validation split, else
//! the test split), whose identity the model encodes from their neutral — over every non-neutral sample of those subjects (static and dynamic).

use crate::dataset::Dataset;
use super::baselines::PcaBlendshapes;
use super::compare::ShapeModel;
use super::metrics::vertex_errors;
use super::shapes::{flat_positions, StaticShapes};
use crate::model::FaceModel;
use crate::train::geometry::{held_out_error, training_blendweights, validation_subjects};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LinearComparison {
    /// Mean vertex error of the model, in `unit`.
    pub model_error: f64,
    /// Mean vertex error of the linear model, in `unit`.
    pub linear_error: f64,
    pub unit: String,
    pub frames: usize,
    /// The validation subjects compared on (the key's name is older than the distinction).
    pub held_out_subjects: Vec<u32>,
    pub train_subjects: usize,
    /// PCA components of the linear model (n_id, or fewer with fewer training subjects).
    pub identity_components: usize,
}

/// The model and the linear baseline on the dataset's validation subjects (the validation split,
/// else the test split: `train::geometry::validation_subjects`, what the training curve reads).
pub fn compare_linear(model: &FaceModel, dataset: &Dataset) -> Result<LinearComparison> {
    if model.vertex_count() != dataset.vertex_count() || model.expressions() != dataset.meta().expressions.as_slice() {
        return Err(Error::invalid(
            "dataset",
            dataset.path().display(),
            format!("has {} vertices and expressions {:?}; the model has {} and {:?}", dataset.vertex_count(), dataset.meta().expressions, model.vertex_count(), model.expressions()),
        ));
    }
    let subjects = validation_subjects(dataset);
    if subjects.is_empty() {
        return Err(Error::format(dataset.path(), Some("metadata 'splits'".into()), "no validation or test subjects to compare on"));
    }
    let train = &dataset.meta().splits.train;
    let linear = PcaBlendshapes::fit(&StaticShapes::from_dataset(dataset, train)?.data, model.n_id())?;
    // Both read the same weights: a model trained on true weights is fed them (`held_out_error`),
    // and so is the baseline; fitted weights, fitted to the frame itself, would tell the baseline
    // more about the frame than the weights that made it.
    let (weights, _) = training_blendweights(dataset, model.meta.training.true_weights);
    let e = dataset.expression_count();
    let (mut sum, mut count, mut frames) = (0.0f64, 0usize, 0usize);
    for &s in &subjects {
        let Some(n) = dataset.neutral_of(s) else { continue };
        let neutral = flat_positions(dataset, n);
        for i in dataset.samples_of(s).into_iter().filter(|&i| i != n) {
            let errors = vertex_errors(&linear.shapes(&neutral, &weights[i * e..(i + 1) * e])?, &flat_positions(dataset, i));
            sum += errors.iter().map(|&e| e as f64).sum::<f64>();
            count += errors.len();
            frames += 1;
        }
    }
    let model_error = held_out_error(model, dataset, &subjects)?
        .ok_or_else(|| Error::format(dataset.path(), None, "the held-out subjects have no neutral or no expressions"))?;
    let scale = dataset.meta().unit.to_mm().unwrap_or(1.0) as f64;
    Ok(LinearComparison {
        model_error: model_error.mean * scale,
        linear_error: sum / count as f64 * scale,
        unit: dataset.meta().unit.report_name().into(),
        frames,
        held_out_subjects: subjects,
        train_subjects: train.len(),
        identity_components: linear.identity.components(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::face_model::tests::small_config;
    use crate::train::{train, TrainOptions};

    #[test]
    fn comparison_covers_the_held_out_frames() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("tiny.sdfmdata");
        crate::dataset::testing::write(&path, 8, 6, false);
        let d = Dataset::open(&path).unwrap();
        let opts = TrainOptions::new({ let mut c = small_config(); c.training.epochs = 2; c }).unwrap();
        let (m, report) = train(&d, &opts, &crate::progress::Silent).unwrap();
        let c = compare_linear(&m, &d).unwrap();
        assert_eq!((c.frames, c.held_out_subjects.clone(), c.identity_components, c.unit.as_str()), (6, vec![6], 5, "mm"), "6 training subjects: PCA keeps 5 centred components");
        assert!((c.model_error - report.validation_error.unwrap()).abs() < 1e-9);
        assert!(c.linear_error > 0.0 && c.linear_error.is_finite());
    }
}

/// The quality bar on a larger generated nonlinear dataset (identity-dependent expression
/// deformations); not run by default (≈ a minute on 2 cores):
/// `cargo test --release -p sdfm quality_bar -- --ignored --nocapture`.
#[cfg(test)]
mod quality_bar {
    use super::*;
    use crate::dataset::testing::{write_spec, Spec};
    use crate::train::{train, TrainOptions};

    #[test]
    #[ignore]
    fn quality_bar() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bar.sdfmdata");
        write_spec(&path, Spec { subjects: 40, expressions: 12, side: 20, albedo: true, validation: 8, dynamic_subjects: 8, frames: 10 });
        let d = Dataset::open(&path).unwrap();
        tch::set_num_threads(1);
        let epochs = std::env::var("SDFM_BAR_EPOCHS").ok().and_then(|e| e.parse().ok()).unwrap_or(150);
        let config = crate::model::Config { architecture: Default::default(), training: crate::model::Training { epochs: epochs, device: crate::device::DeviceChoice::Cpu, ..Default::default() } };
        let (m, report) = train(&d, &TrainOptions::new(config).unwrap(), &crate::progress::Silent).unwrap();
        let c = compare_linear(&m, &d).unwrap();
        eprintln!("{} samples, {} vertices, train {} subjects; {} epochs in {:.1} s", d.sample_count(), d.vertex_count(), c.train_subjects, epochs, report.seconds);
        eprintln!("{}", serde_json::to_string(&c).unwrap());
        assert!(c.model_error < c.linear_error, "model {} ≥ linear {}", c.model_error, c.linear_error);
    }
}
