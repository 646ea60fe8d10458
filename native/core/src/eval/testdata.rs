//! Small datasets with known structure for the evaluation's tests.

use crate::dataset::{DatasetHeader, DatasetMeta, DatasetWriter, Sample, Splits, Unit};
use std::path::Path;

fn noise(i: usize, k: usize) -> f32 {
    let x = ((i * 7919 + k * 104729) as f32 * 0.618_034).fract();
    x * 2.0 - 1.0
}

/// `subjects` identities in a rank-2 identity space, each with `expressions` identity-independent
/// delta blendshapes, on a `vertices`-vertex strip: exactly representable by PCA-2 + deltas.
pub fn linear_dataset(path: &Path, subjects: usize, expressions: usize, vertices: usize) -> crate::Result<()> {
    let base: Vec<[f32; 3]> = (0..vertices).map(|i| [i as f32, (i % 2) as f32, 0.0]).collect();
    let mode = |m: usize| -> Vec<[f32; 3]> { (0..vertices).map(|i| [noise(i, m), noise(i, m + 1), noise(i, m + 2)]).collect() };
    let (m1, m2) = (mode(1), mode(5));
    let deltas: Vec<Vec<[f32; 3]>> = (0..expressions).map(|e| mode(10 + 3 * e)).collect();
    let neutrals: Vec<Vec<[f32; 3]>> = (0..subjects)
        .map(|s| {
            let (a, b) = (noise(s, 91), noise(s, 97));
            (0..vertices).map(|i| std::array::from_fn(|c| base[i][c] + a * m1[i][c] + b * m2[i][c])).collect()
        })
        .collect();
    let reference: Vec<[f32; 3]> = (0..vertices).map(|i| std::array::from_fn(|c| neutrals.iter().map(|n| n[i][c]).sum::<f32>() / subjects as f32)).collect();
    let triangles: Vec<[u32; 3]> = (0..vertices as u32 - 2).map(|i| if i % 2 == 0 { [i, i + 1, i + 2] } else { [i + 1, i, i + 2] }).collect();
    let names = (0..expressions).map(|e| format!("expr{e}")).collect();
    let subject_names = (0..subjects).map(|s| format!("s{s}")).collect();
    let header = DatasetHeader {
        meta: DatasetMeta::new(Unit::Mm, names, subject_names, Splits::by_seed(subjects, 1, 1, 1)),
        reference,
        mean_albedo: None,
        triangles,
        uvs: vec![],
        triangle_uvs: vec![],
        landmark_vertices: None,
        sample_count: subjects * (expressions + 1),
        texture_count: 0,
        texture_size: 0,
    };
    let mut w = DatasetWriter::create(path, header)?;
    for (s, n) in neutrals.iter().enumerate() {
        for k in 0..=expressions {
            let mut b = vec![0.0; expressions];
            let shape: Vec<[f32; 3]> = if k == 0 {
                n.clone()
            } else {
                b[k - 1] = 1.0;
                n.iter().zip(&deltas[k - 1]).map(|(p, d)| [p[0] + d[0], p[1] + d[1], p[2] + d[2]]).collect()
            };
            w.push(&Sample {
                subject: s as u32,
                sequence: -1,
                frame: -1,
                blendweights: &b,
                positions: &shape,
                albedo: None,
                linear_fit_residual: 0.0,
                landmarks: None,
                camera: None,
                texture: None,
            })?;
        }
    }
    w.finish()
}
