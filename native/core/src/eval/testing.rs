//! Small datasets with known structure for the evaluation's tests.

use crate::dataset::testing::noise;
use crate::dataset::{DatasetHeader, DatasetMeta, DatasetWriter, Sample, Splits, Unit};
use std::path::Path;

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

/// A well-spread value in [−1, 1) for integer arguments (`noise` is coarse for large ones).
fn wave(i: usize, k: usize) -> f32 {
    crate::synth::random::hash01(7, i as i64, k as i64) * 2.0 - 1.0
}

/// A face whose expressions have a known non-additive part: P(s, b) = N_s + Σₑ bₑLₑ + g(b)·v_s,
/// with g(b) = b₀b₁ + ½b₂² + 0.2b₀³ and v_s = v + c_s·u. v and u have the same values on both
/// halves of the vertices, so a model that gets g(b)·v_s right on the first half only recovers
/// exactly half of R's energy (and of its identity-specific part).
pub struct KnownFace {
    pub vertices: usize,
    pub subjects: usize,
}

impl KnownFace {
    pub const EXPRESSIONS: usize = 3;

    fn g(b: &[f32]) -> f32 {
        b[0] * b[1] + 0.5 * b[2] * b[2] + 0.2 * b[0].powi(3)
    }

    /// Positions (flat 3V) of subject `s` at `b`; `half` keeps g(b)·v_s on the first half only.
    pub fn shape(&self, s: usize, b: &[f32], half: bool) -> Vec<f32> {
        let v = self.vertices;
        let c = wave(s, 3) * 2.0;
        let g = Self::g(b);
        (0..v * 3)
            .map(|x| {
                let (i, k) = (x / 3, x % 3);
                let mirrored = i % (v / 2);
                let neutral = i as f32 * 0.5 + wave(s, 91) * wave(i, k + 1) * 3.0;
                let linear: f32 = b.iter().enumerate().map(|(e, w)| w * wave(i, 10 + 3 * e + k)).sum();
                let nonlinear = if half && i >= v / 2 { 0.0 } else { g * (wave(mirrored, 40 + k) + c * wave(mirrored, 50 + k)) };
                neutral + linear + nonlinear
            })
            .collect()
    }

    /// Writes the subjects' statics (and, with `frames`, that many dynamic frames of the last
    /// subject at random weights, stored as their blendweights) with expression names `names`.
    pub fn write(&self, path: &Path, names: &[&str], frames: usize) -> crate::Result<()> {
        let (v, e) = (self.vertices, Self::EXPRESSIONS);
        let rows = |flat: Vec<f32>| -> Vec<[f32; 3]> { flat.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect() };
        let neutrals: Vec<Vec<[f32; 3]>> = (0..self.subjects).map(|s| rows(self.shape(s, &[0.0; 3], false))).collect();
        let reference: Vec<[f32; 3]> = (0..v).map(|i| std::array::from_fn(|c| neutrals.iter().map(|n| n[i][c]).sum::<f32>() / self.subjects as f32)).collect();
        let n = self.subjects as u32;
        let splits = Splits { train: (0..n / 2).collect(), validation: vec![], test: (n / 2..n).collect() };
        let mut meta = DatasetMeta::new(Unit::Mm, names.iter().map(|s| s.to_string()).collect(), (0..self.subjects).map(|s| format!("s{s}")).collect(), splits);
        if frames > 0 {
            meta.sequences = vec!["last/performance".into()];
        }
        let header = DatasetHeader {
            meta,
            reference,
            mean_albedo: None,
            triangles: (0..v as u32 - 2).map(|i| [i, i + 1, i + 2]).collect(),
            uvs: vec![],
            triangle_uvs: vec![],
            landmark_vertices: None,
            sample_count: self.subjects * (e + 1) + frames,
            texture_count: 0,
            texture_size: 0,
        };
        let mut w = DatasetWriter::create(path, header)?;
        let mut push = |s: usize, b: &[f32], sequence: i32, frame: i32| {
            let positions = rows(self.shape(s, b, false));
            w.push(&Sample { subject: s as u32, sequence, frame, blendweights: b, positions: &positions, albedo: None, linear_fit_residual: 0.0, landmarks: None, camera: None, texture: None }).map(|_| ())
        };
        for s in 0..self.subjects {
            for k in 0..=e {
                let b: Vec<f32> = (0..e).map(|j| if k == j + 1 { 1.0 } else { 0.0 }).collect();
                push(s, &b, -1, -1)?;
            }
        }
        for f in 0..frames {
            let b: Vec<f32> = (0..e).map(|j| 0.5 * (wave(f, 70 + j) + 1.0)).collect();
            push(self.subjects - 1, &b, 0, f as i32)?;
        }
        drop(push);
        w.finish()
    }
}
