//! Error and mesh-quality measures. Positions are flat (3V) f32 slices in dataset units;
//! [`ErrorStats`] converts to millimetres when the unit is known.

use crate::dataset::Unit;
use glam::Vec3;
use serde::Serialize;

/// Euclidean distance per vertex between two flat position arrays.
pub fn vertex_errors(predicted: &[f32], truth: &[f32]) -> Vec<f32> {
    predicted.chunks_exact(3).zip(truth.chunks_exact(3)).map(|(p, t)| (Vec3::from_slice(p) - Vec3::from_slice(t)).length()).collect()
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ErrorStats {
    pub mean: f32,
    pub p95: f32,
    pub max: f32,
    /// How many per-vertex errors were pooled.
    pub count: usize,
}

impl ErrorStats {
    /// Mean, 95th percentile and max of `errors`, scaled to mm when `unit` is known.
    pub fn of(errors: &[f32], unit: Unit) -> ErrorStats {
        let scale = unit.to_mm().unwrap_or(1.0);
        if errors.is_empty() {
            return ErrorStats { mean: f32::NAN, p95: f32::NAN, max: f32::NAN, count: 0 };
        }
        let mut sorted: Vec<f32> = errors.to_vec();
        sorted.sort_by(f32::total_cmp);
        let p95_index = ((sorted.len() as f64 * 0.95).ceil() as usize).clamp(1, sorted.len()) - 1;
        let mean = (sorted.iter().map(|&e| e as f64).sum::<f64>() / sorted.len() as f64) as f32;
        ErrorStats { mean: mean * scale, p95: sorted[p95_index] * scale, max: sorted[sorted.len() - 1] * scale, count: sorted.len() }
    }
}

/// Unique undirected edges of a triangle list.
pub fn edges(triangles: &[[u32; 3]]) -> Vec<[u32; 2]> {
    let mut e: Vec<[u32; 2]> = triangles
        .iter()
        .flat_map(|t| [[t[0], t[1]], [t[1], t[2]], [t[2], t[0]]])
        .map(|[a, b]| if a < b { [a, b] } else { [b, a] })
        .collect();
    e.sort_unstable();
    e.dedup();
    e
}

/// Mean |l / l_ref − 1| over edges: how much a deformation stretches or squashes the surface
/// relative to `reference` (e.g. the same identity's neutral).
pub fn edge_strain(reference: &[f32], deformed: &[f32], edges: &[[u32; 2]]) -> f32 {
    let at = |p: &[f32], i: u32| Vec3::from_slice(&p[i as usize * 3..i as usize * 3 + 3]);
    let total: f64 = edges
        .iter()
        .map(|&[a, b]| {
            let l0 = (at(reference, a) - at(reference, b)).length();
            let l1 = (at(deformed, a) - at(deformed, b)).length();
            if l0 > 0.0 {
                (l1 / l0 - 1.0).abs() as f64
            } else {
                0.0
            }
        })
        .sum();
    (total / edges.len().max(1) as f64) as f32
}

fn positions3(flat: &[f32]) -> &[[f32; 3]] {
    bytemuck::cast_slice(flat)
}

/// Triangles flipped or collapsed relative to `reference`.
pub fn flipped_triangles(reference: &[f32], deformed: &[f32], triangles: &[[u32; 3]]) -> usize {
    crate::mesh::flipped_or_degenerate(positions3(reference), positions3(deformed), triangles, 1e-4)
}

/// Pairs of non-adjacent triangles that pass through each other, found through a uniform grid
/// over triangle bounding boxes and a segment–triangle test (Möller–Trumbore on each edge).
/// Contact is not penetration: an edge that only touches the other triangle's boundary (closed
/// lips, whose two rows lie on one line) does not count.
pub fn self_intersections(positions: &[f32], triangles: &[[u32; 3]]) -> usize {
    let p = positions3(positions);
    if triangles.is_empty() {
        return 0;
    }
    let tri = |t: [u32; 3]| [Vec3::from(p[t[0] as usize]), Vec3::from(p[t[1] as usize]), Vec3::from(p[t[2] as usize])];
    let (mut lo, mut hi) = (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN));
    for v in p {
        lo = lo.min(Vec3::from(*v));
        hi = hi.max(Vec3::from(*v));
    }
    let cells_per_axis = ((triangles.len() as f32).cbrt().ceil() as usize).clamp(1, 128);
    let cell = ((hi - lo) / cells_per_axis as f32).max(Vec3::splat(1e-9));
    let index = |v: Vec3| ((v - lo) / cell).floor().as_ivec3().clamp(glam::IVec3::ZERO, glam::IVec3::splat(cells_per_axis as i32 - 1));
    let mut grid: std::collections::HashMap<glam::IVec3, Vec<usize>> = std::collections::HashMap::new();
    for (i, &t) in triangles.iter().enumerate() {
        let [a, b, c] = tri(t);
        let (l, h) = (index(a.min(b).min(c)), index(a.max(b).max(c)));
        for x in l.x..=h.x {
            for y in l.y..=h.y {
                for z in l.z..=h.z {
                    grid.entry(glam::IVec3::new(x, y, z)).or_default().push(i);
                }
            }
        }
    }
    let mut pairs = std::collections::HashSet::new();
    for cell_tris in grid.values() {
        for (k, &i) in cell_tris.iter().enumerate() {
            for &j in &cell_tris[k + 1..] {
                let (ti, tj) = (triangles[i], triangles[j]);
                if ti.iter().any(|v| tj.contains(v)) {
                    continue; // adjacent triangles share a vertex: not a self-intersection
                }
                let key = (i.min(j), i.max(j));
                if !pairs.contains(&key) && triangles_intersect(tri(ti), tri(tj)) {
                    pairs.insert(key);
                }
            }
        }
    }
    pairs.len()
}

fn segment_hits_triangle(a: Vec3, b: Vec3, t: [Vec3; 3]) -> bool {
    let dir = b - a;
    let (e1, e2) = (t[1] - t[0], t[2] - t[0]);
    let h = dir.cross(e2);
    let det = e1.dot(h);
    if det.abs() < 1e-12 {
        return false;
    }
    let f = 1.0 / det;
    let s = a - t[0];
    // Strictly inside, by a relative margin, so touching is not crossing.
    const INSIDE: f32 = 1e-4;
    let u = f * s.dot(h);
    if u <= INSIDE || u >= 1.0 - INSIDE {
        return false;
    }
    let q = s.cross(e1);
    let v = f * dir.dot(q);
    if v <= INSIDE || u + v >= 1.0 - INSIDE {
        return false;
    }
    let along = f * e2.dot(q);
    along > INSIDE && along < 1.0 - INSIDE
}

fn triangles_intersect(a: [Vec3; 3], b: [Vec3; 3]) -> bool {
    (0..3).any(|k| segment_hits_triangle(a[k], a[(k + 1) % 3], b)) || (0..3).any(|k| segment_hits_triangle(b[k], b[(k + 1) % 3], a))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_on_hand_made_meshes() {
        let truth = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        // vertex k displaced by k+1 along an axis: errors 1, 2, 3, 4 (cm → mm ×10)
        let pred = [1.0, 0.0, 0.0, 1.0, 2.0, 0.0, 0.0, 1.0, 3.0, 4.0, 0.0, 1.0];
        let e = vertex_errors(&pred, &truth);
        assert_eq!(e, vec![1.0, 2.0, 3.0, 4.0]);
        let s = ErrorStats::of(&e, Unit::Cm);
        assert_eq!((s.mean, s.p95, s.max, s.count), (25.0, 40.0, 40.0, 4));
        let s = ErrorStats::of(&e, Unit::Unknown);
        assert_eq!(s.mean, 2.5);
    }

    #[test]
    fn strain_flips_and_intersections() {
        let reference = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        let tris = [[0u32, 1, 2]];
        let stretched = [0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        let e = edges(&tris);
        assert_eq!(e.len(), 3);
        // edges: 0-1 doubles (strain 1), 0-2 unchanged, 1-2 from √2 to √5
        let expect = (1.0 + 0.0 + ((5.0f32).sqrt() / (2.0f32).sqrt() - 1.0)) / 3.0;
        assert!((edge_strain(&reference, &stretched, &e) - expect).abs() < 1e-6);
        let mirrored = [0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        assert_eq!(flipped_triangles(&reference, &mirrored, &tris), 1);
        assert_eq!(flipped_triangles(&reference, &stretched, &tris), 0);
        // two crossing triangles (not sharing vertices) intersect; moved apart they do not
        let crossing = [0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.5, 0.5, -1.0, 0.5, 0.5, 1.0, 1.5, 0.5, 0.0];
        let two = [[0u32, 1, 2], [3, 4, 5]];
        assert_eq!(self_intersections(&crossing, &two), 1);
        let mut apart = crossing;
        for v in apart[9..].chunks_exact_mut(3) {
            v[0] += 10.0;
        }
        assert_eq!(self_intersections(&apart, &two), 0);
        // closed lips: two rows of distinct vertices on one line touch but do not cross
        let upper_row = [0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 1.0, 1.0, 0.0];
        let lower_row = [0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 1.0, -1.0, 0.2];
        let touching: Vec<f32> = upper_row.iter().chain(&lower_row).copied().collect();
        assert_eq!(self_intersections(&touching, &two), 0);
        // the lower lip pushed up through the upper one does
        let mut pushed = touching.clone();
        pushed[9..].copy_from_slice(&[0.5, 0.3, -1.0, 1.5, 0.3, -1.0, 1.0, 0.3, 1.0]);
        assert_eq!(self_intersections(&pushed, &two), 1);
    }
}
