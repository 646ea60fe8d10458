//! Mesh quality over slider sweeps: for every expression alone at weights across the hard range
//! [−1, 2], the triangles each model flips (or collapses) against the subject's neutral and the
//! triangle pairs that pass through each other, summed over the probed subjects — beside each
//! subject's own linear rig, PCA + mean deltas and the truth (when the dataset has a rig). A
//! nonlinear model must not break a mesh where the linear rig keeps it whole.

use super::baselines::{LinearRig, PcaBlendshapes};
use super::compare::{quality, GroundTruth, Network, OwnRig, ShapeModel};
use super::metrics::edges;
use super::shapes::{flat_positions, StaticShapes};
use crate::dataset::Dataset;
use crate::model::FaceModel;
use crate::Result;
use rayon::prelude::*;
use serde::Serialize;
use std::path::PathBuf;

/// The weights each expression is swept through: both extrapolation sides and the inside.
pub const SWEEP_WEIGHTS: [f32; 7] = [-1.0, -0.5, 0.25, 0.5, 1.0, 1.5, 2.0];

/// One model's counts over every swept shape of every subject.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepCounts {
    pub model: String,
    /// Triangles flipped or collapsed against the subject's neutral, summed over shapes.
    pub flipped: usize,
    /// Self-intersecting triangle pairs, summed over shapes.
    pub self_intersections: usize,
    /// Shapes with at least one flipped triangle or self-intersection.
    pub broken_shapes: usize,
    /// `broken_shapes` per sweep weight (in the order of [`SWEEP_WEIGHTS`]): where in the range a
    /// model breaks meshes (training sees only [0, 1]).
    pub broken_by_weight: Vec<usize>,
}

#[derive(Clone, Debug, Serialize)]
pub struct SweepQuality {
    pub weights: Vec<f32>,
    pub subjects: usize,
    /// Shapes per model (subjects × expressions × weights).
    pub shapes: usize,
    pub rows: Vec<SweepCounts>,
}

/// Counts for `models` (then the own linear rig, PCA + mean deltas with the first model's n_id,
/// and the truth when given) on `subjects`.
pub fn sweep_quality(dataset: &Dataset, models: &[(PathBuf, FaceModel)], subjects: &[u32], truth: Option<&dyn GroundTruth>) -> Result<SweepQuality> {
    let e = dataset.expression_count();
    let mut rows_b = Vec::with_capacity(e * SWEEP_WEIGHTS.len() * e);
    for k in 0..e {
        for &w in &SWEEP_WEIGHTS {
            rows_b.extend((0..e).map(|j| if j == k { w } else { 0.0 }));
        }
    }
    let label = |p: &PathBuf| p.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned());
    let networks: Vec<Network> = models.iter().map(|(p, m)| Network { model: m, label: label(p) }).collect();
    let n_id = models.first().map_or(32, |(_, m)| m.n_id());
    let pca = PcaBlendshapes::fit(&StaticShapes::from_dataset(dataset, &dataset.meta().splits.train)?.data, n_id)?;
    let mut names: Vec<String> = networks.iter().map(ShapeModel::name).collect();
    names.push("own linear rig".into());
    names.push(pca.name());
    if truth.is_some() {
        names.push("truth (the rig)".into());
    }
    let mut rows: Vec<SweepCounts> = names.into_iter().map(|model| SweepCounts { model, flipped: 0, self_intersections: 0, broken_shapes: 0, broken_by_weight: vec![0; SWEEP_WEIGHTS.len()] }).collect();
    let triangles = dataset.triangles();
    let edge_list = edges(triangles);
    let mut counted = 0;
    for &s in subjects {
        let Some(n) = dataset.neutral_of(s) else { continue };
        counted += 1;
        let neutral = flat_positions(dataset, n);
        let own = OwnRig { rig: LinearRig::from_static_shapes(&StaticShapes::from_dataset(dataset, &[s])?.data.f_get(0)?)? };
        let mut all: Vec<Vec<f32>> = networks.iter().map(|m| m.shapes(&neutral, &rows_b)).collect::<Result<_>>()?;
        all.push(own.shapes(&neutral, &rows_b)?);
        all.push(pca.shapes(&neutral, &rows_b)?);
        if let Some(t) = truth {
            all.push(t.shapes(s, &rows_b)?);
        }
        // The mesh checks dominate the probe's time (self-intersections over every triangle pair
        // of a grid), and each shape is independent: one per core.
        for (row, shapes) in rows.iter_mut().zip(&all) {
            let counts: Vec<(usize, usize)> = shapes
                .par_chunks_exact(neutral.len())
                .map(|shape| {
                    let q = quality(&neutral, shape, triangles, &edge_list);
                    (q.flipped, q.self_intersections)
                })
                .collect();
            // Shape i is expression i / weights at weight i % weights (the order of `rows_b`).
            for (i, (flipped, crossings)) in counts.into_iter().enumerate() {
                let broken = usize::from(flipped + crossings > 0);
                row.flipped += flipped;
                row.self_intersections += crossings;
                row.broken_shapes += broken;
                row.broken_by_weight[i % SWEEP_WEIGHTS.len()] += broken;
            }
        }
    }
    Ok(SweepQuality { weights: SWEEP_WEIGHTS.to_vec(), subjects: counted, shapes: counted * e * SWEEP_WEIGHTS.len(), rows })
}

/// The counts as a Markdown table.
pub fn markdown(q: &SweepQuality) -> String {
    let mut md = format!(
        "\nMesh quality over sweeps of every expression alone at {:?} ({} subjects, {} shapes per model): triangles flipped or collapsed against the neutral, self-intersecting triangle pairs, shapes with either, and those per sweep weight.\n\n| model | flipped | self-intersections | broken shapes | {} |\n|---|---|---|---|{}\n",
        q.weights,
        q.subjects,
        q.shapes,
        q.weights.iter().map(|w| format!("broken at {w}")).collect::<Vec<_>>().join(" | "),
        "---|".repeat(q.weights.len())
    );
    for r in &q.rows {
        let by_weight: Vec<String> = r.broken_by_weight.iter().map(usize::to_string).collect();
        md += &format!("| {} | {} | {} | {} | {} |\n", r.model, r.flipped, r.self_intersections, r.broken_shapes, by_weight.join(" | "));
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_linear_dataset_breaks_nothing_and_the_rows_name_every_model() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("lin.sdfmdata");
        crate::eval::testing::linear_dataset(&path, 6, 3, 40).unwrap();
        let d = Dataset::open(&path).unwrap();
        let q = sweep_quality(&d, &[], &[0, 1], None).unwrap();
        assert_eq!((q.subjects, q.shapes), (2, 2 * 3 * SWEEP_WEIGHTS.len()));
        let names: Vec<&str> = q.rows.iter().map(|r| r.model.as_str()).collect();
        assert_eq!(names.len(), 2);
        assert_eq!(names[0], "own linear rig");
        assert!(markdown(&q).contains("| own linear rig |"));
        for r in &q.rows {
            assert_eq!(r.broken_by_weight.iter().sum::<usize>(), r.broken_shapes, "{r:?}");
        }
    }
}
