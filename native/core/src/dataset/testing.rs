//! Test fixtures every layer's tests share (one module name, `testing`, in each layer that has
//! fixtures of its own: `eval::testing`, `apps::testing`):
//! - small procedural faces for the importers (a bumpy quad grid with UVs) whose expressions
//!   deform the lower half, written as folders in the layouts the importers read;
//! - a tiny nonlinear dataset file ([`write`], [`write_spec`]): subjects × static expressions
//!   (+ a few dynamic frames) on a small grid, each expression's deformation depending
//!   nonlinearly on the identity;
//! - [`noise`], the one deterministic pseudo-noise the fixtures draw from.

use crate::dataset::{DatasetHeader, DatasetMeta, DatasetWriter, Sample, Splits, Unit};
use crate::io::obj::write_obj;
use crate::mesh::Mesh;
use crate::random::SplitMix64;
use std::path::Path;

/// Deterministic pseudo-noise in [-1, 1) for index `i` and salt `k` (a golden-ratio hash): the
/// same fixture on every run and machine, without a random stream to thread through.
pub fn noise(i: usize, k: usize) -> f32 {
    let x = ((i as f64 * 7919.0 + k as f64 * 104729.0 + 0.5) * 0.618_033_988_7).fract() as f32;
    x * 2.0 - 1.0
}

/// An nx × ny grid of quads (two triangles each, fan order) with per-vertex UVs.
pub fn grid(nx: usize, ny: usize) -> Mesh {
    let mut m = Mesh::default();
    for y in 0..ny {
        for x in 0..nx {
            let (u, v) = (x as f32 / (nx - 1) as f32, y as f32 / (ny - 1) as f32);
            m.positions.push([u * 100.0, v * 120.0, 15.0 * ((u * 3.0).sin() + (v * 2.0).cos())]);
            m.uvs.push([u, v]);
        }
    }
    for y in 0..ny - 1 {
        for x in 0..nx - 1 {
            let i = (y * nx + x) as u32;
            let q = [i, i + 1, i + 1 + nx as u32, i + nx as u32];
            m.triangles.push([q[0], q[1], q[2]]);
            m.triangles.push([q[0], q[2], q[3]]);
        }
    }
    m.triangle_uvs = m.triangles.clone();
    m
}

/// Subject `s`'s neutral: the grid, widened and bulged per subject.
pub fn neutral(base: &Mesh, s: usize) -> Vec<[f32; 3]> {
    base.positions.iter().map(|p| [p[0] * (1.0 + 0.05 * s as f32), p[1], p[2] + 3.0 * s as f32 * (p[0] / 40.0).sin()]).collect()
}

/// Expression `k` of a neutral: a subject-independent deformation of the lower half.
pub fn expression_delta(n: &[[f32; 3]], k: usize) -> Vec<[f32; 3]> {
    n.iter()
        .map(|p| {
            let lower = (1.0 - p[1] / 60.0).max(0.0);
            let a = 6.0 * lower * lower;
            [a * (p[0] / 25.0 + k as f32).sin(), -a * (k as f32 * 0.7).cos(), a * 0.5 * (k as f32 + 1.0).sin()]
        })
        .collect()
}

pub fn add(a: &[[f32; 3]], d: &[[f32; 3]], w: f32) -> Vec<[f32; 3]> {
    a.iter().zip(d).map(|(p, q)| [p[0] + w * q[0], p[1] + w * q[1], p[2] + w * q[2]]).collect()
}

/// Writes `positions` on `base`'s topology as an OBJ (with UVs).
pub fn write_shape(path: &Path, base: &Mesh, positions: Vec<[f32; 3]>, colors: Option<Vec<[f32; 3]>>) {
    write_obj(path, &Mesh { positions, colors, ..base.clone() }).unwrap();
}

/// A generic-layout folder: `subjects` subjects with `neutral` + expressions `e0 … e{k-1}`.
pub fn generic_folder(root: &Path, base: &Mesh, subjects: usize, expressions: usize) {
    for s in 0..subjects {
        let dir = root.join(format!("subject_{s}"));
        let n = neutral(base, s);
        write_shape(&dir.join("neutral.obj"), base, n.clone(), None);
        for k in 0..expressions {
            write_shape(&dir.join(format!("e{k}.obj")), base, add(&n, &expression_delta(&n, k), 1.0), None);
        }
    }
}

/// What to generate.
#[derive(Clone, Copy, Debug)]
pub struct Spec {
    pub subjects: usize,
    pub expressions: usize,
    /// The grid is side × side vertices.
    pub side: usize,
    pub albedo: bool,
    /// Subjects held out at the end: `validation` of them for validation, then one for test.
    pub validation: usize,
    /// Dynamic frames of mixed blendweights per training subject among the first `dynamic_subjects`.
    pub dynamic_subjects: usize,
    pub frames: i32,
}

/// `subjects` subjects × (`expressions` + neutral) static samples plus 3 dynamic frames for
/// subject 0 on a 12 × 12 grid; splits: last subject test, the one before validation.
pub fn write(path: &Path, subjects: usize, expressions: usize, albedo: bool) {
    write_spec(path, Spec { subjects, expressions, side: 12, albedo, validation: 1, dynamic_subjects: 1, frames: 3 })
}

pub fn write_spec(path: &Path, spec: Spec) {
    write_spec_with_source(path, spec, serde_json::Value::Null)
}

/// [`write_spec`] whose metadata records `source` (what an importer or the generator records).
pub fn write_spec_with_source(path: &Path, spec: Spec, source: serde_json::Value) {
    let Spec { subjects, expressions, side, albedo, validation, dynamic_subjects, frames } = spec;
    let v = side * side;
    let grid: Vec<[f32; 3]> = (0..v).map(|i| [(i % side) as f32 / (side - 1) as f32 * 20.0 - 10.0, (i / side) as f32 / (side - 1) as f32 * 20.0 - 10.0, 0.0]).collect();
    let mut rng = SplitMix64(42);
    let ids: Vec<[f32; 3]> = (0..subjects).map(|_| { let n = rng.normals(3); [n[0], n[1], n[2]] }).collect();
    let shape = |id: &[f32; 3], b: &[f32]| -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
        let mut pos = Vec::with_capacity(v);
        let mut col = Vec::with_capacity(v);
        for p in &grid {
            let (x, y) = (p[0] / 10.0, p[1] / 10.0);
            let mut z = 2.0 * id[0] * (1.0 - x * x) + id[1] * y + 0.5 * id[2] * x * y;
            let mut dy = 0.0;
            for (k, &w) in b.iter().enumerate() {
                let f = 1.0 + k as f32;
                let amp = 1.5 * (1.0 + 0.6 * (id[0] + 0.5 * id[2]).tanh());
                z += w * amp * (f * x + id[1]).sin() * (1.0 - y * y);
                dy += w * w * 0.8 * (f * y).cos() * (1.0 + 0.3 * id[2]);
            }
            pos.push([p[0], p[1] + dy, z]);
            let t = 0.5 + 0.1 * id[0].tanh() + 0.05 * b.iter().sum::<f32>() * x;
            col.push([t, t * 0.8, t * 0.6 + 0.05 * id[1].tanh()]);
        }
        (pos, col)
    };
    let mut samples: Vec<(u32, i32, i32, Vec<f32>)> = Vec::new();
    for s in 0..subjects as u32 {
        for k in 0..=expressions {
            let mut b = vec![0.0; expressions];
            if k > 0 {
                b[k - 1] = 1.0;
            }
            samples.push((s, -1, -1, b));
        }
    }
    for s in 0..dynamic_subjects as u32 {
        for f in 0..frames {
            let b: Vec<f32> = (0..expressions).map(|k| ((f as usize * 3 + k + s as usize) % 4) as f32 * 0.25).collect();
            samples.push((s, 0, f, b));
        }
    }
    let neutrals: Vec<Vec<[f32; 3]>> = ids.iter().map(|id| shape(id, &vec![0.0; expressions]).0).collect();
    let reference: Vec<[f32; 3]> = (0..v).map(|i| { let mut r = [0.0; 3]; for n in &neutrals { for c in 0..3 { r[c] += n[i][c] / subjects as f32; } } r }).collect();
    let mut meta = DatasetMeta::new(
        Unit::Mm,
        (0..expressions).map(|k| format!("expr{k}")).collect(),
        (0..subjects).map(|s| format!("s{s}")).collect(),
        Splits {
            train: (0..(subjects - validation - 1) as u32).collect(),
            validation: ((subjects - validation - 1) as u32..subjects as u32 - 1).collect(),
            test: vec![subjects as u32 - 1],
        },
    );
    meta.sequences = vec!["talk".into()];
    meta.seed = Some(42);
    meta.source = source;
    let triangles: Vec<[u32; 3]> = (0..side - 1).flat_map(|y| (0..side - 1).flat_map(move |x| { let i = (y * side + x) as u32; let s = side as u32; [[i, i + 1, i + s], [i + 1, i + s + 1, i + s]] })).collect();
    let uvs: Vec<[f32; 2]> = grid.iter().map(|p| [p[0] / 20.0 + 0.5, p[1] / 20.0 + 0.5]).collect();
    let header = DatasetHeader {
        meta,
        reference,
        mean_albedo: albedo.then(|| vec![[0.5, 0.4, 0.3]; v]),
        triangle_uvs: triangles.clone(),
        triangles,
        uvs,
        landmark_vertices: None,
        sample_count: samples.len(),
        texture_count: 0,
        texture_size: 0,
    };
    let mut w = DatasetWriter::create(path, header).unwrap();
    for (s, seq, frame, b) in &samples {
        let (pos, col) = shape(&ids[*s as usize], b);
        w.push(&Sample {
            subject: *s,
            sequence: *seq,
            frame: *frame,
            blendweights: b,
            positions: &pos,
            albedo: albedo.then_some(&col[..]),
            linear_fit_residual: 0.0,
            landmarks: None,
            camera: None,
            texture: None,
        })
        .unwrap();
    }
    w.finish().unwrap();
}
