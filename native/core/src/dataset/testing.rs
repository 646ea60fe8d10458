//! Test fixtures for the importers: small procedural faces (a bumpy quad grid with UVs) whose
//! expressions deform the lower half, written as folders in the layouts the importers read.

use crate::io::obj::write_obj;
use crate::mesh::Mesh;
use std::path::Path;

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
