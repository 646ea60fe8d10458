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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::self_intersections;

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
