//! Contact pairs and the loss that keeps them apart. Closed lips (and lids) are two rows of
//! vertices that touch but are far apart on the surface; a decode whose error moves one row past
//! the other by a hair makes the lip triangles pass through each other, which L1 on each vertex
//! alone does not see. The pairs are found once, on the training data; the loss is one-sided:
//! a pair may open wider than its target (the L1 pulls it back), never close past it.

use crate::dataset::Dataset;
use std::collections::{HashMap, HashSet};
use tch::{Device, Kind, Tensor};

/// Vertices closer than this many median edge lengths in a training shape count as touching.
/// Why 1: on the quality bar's database (3,008 vertices; docs/model.md) half an edge found only
/// the lips' coinciding middle columns (30 pairs, x within ±15 mm) while a trained model's
/// held-out crossings were toward the mouth corners (x ±19–24 mm); one edge finds 173 pairs
/// along the whole lip line and the closed lids, 1.5 edges 1,677 (mostly skin that is merely
/// curved, three rings apart).
pub const CONTACT_RADIUS_EDGES: f32 = 1.0;
/// More pairs than this many per vertex means the search found more than lips and lids (noise per
/// vertex, self-intersections, or a mesh whose edges are far from uniform, as ICT-FaceKit's face:
/// docs/model.md "Contact pairs"): the search warns, since the loss's cost grows with the pairs.
pub const CONTACT_PAIRS_PER_VERTEX_WARNING: usize = 2;
/// Training subjects whose static shapes are searched for contacts: where lips and lids touch
/// follows the template's topology, not the face, so a few subjects find every pair.
pub const CONTACT_SEARCH_SUBJECTS: usize = 8;

/// Vertex pairs (`first[k]`, `second[k]`) that touch somewhere in the training data without
/// sharing a neighbour, and for each the direction from `second`'s side to `first`'s (the
/// difference of their one-ring centroids where they touched, unit length).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ContactPairs {
    pub first: Vec<u32>,
    pub second: Vec<u32>,
    pub direction: Vec<[f32; 3]>,
}

impl ContactPairs {
    pub fn len(&self) -> usize {
        self.first.len()
    }
    pub fn is_empty(&self) -> bool {
        self.first.is_empty()
    }
}

fn one_rings(vertex_count: usize, triangles: &[[u32; 3]]) -> Vec<Vec<u32>> {
    let mut rings: Vec<Vec<u32>> = vec![Vec::new(); vertex_count];
    for t in triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            rings[a as usize].push(b);
            rings[b as usize].push(a);
        }
    }
    for r in &mut rings {
        r.sort_unstable();
        r.dedup();
    }
    rings
}

fn median_edge(positions: &[[f32; 3]], rings: &[Vec<u32>]) -> f32 {
    let mut lengths: Vec<f32> = rings
        .iter()
        .enumerate()
        .flat_map(|(i, r)| r.iter().filter(move |&&j| (j as usize) > i).map(move |&j| (i, j as usize)))
        .map(|(i, j)| dist(positions[i], positions[j]))
        .collect();
    if lengths.is_empty() {
        return 0.0;
    }
    let mid = lengths.len() / 2;
    *lengths.select_nth_unstable_by(mid, f32::total_cmp).1
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The contact pairs of `shapes` (absolute positions on the mesh `triangles`): vertices within
/// [`CONTACT_RADIUS_EDGES`] median edges of each other (measured on the first shape) that are
/// neither neighbours nor share one. A pair keeps the direction of the first shape it touches in.
pub fn find_contact_pairs<'a>(triangles: &[[u32; 3]], shapes: impl IntoIterator<Item = &'a [[f32; 3]]>) -> ContactPairs {
    let mut shapes = shapes.into_iter().peekable();
    let Some(first_shape) = shapes.peek() else { return ContactPairs::default() };
    let n = first_shape.len();
    let rings = one_rings(n, triangles);
    let radius = CONTACT_RADIUS_EDGES * median_edge(first_shape, &rings);
    if !(radius > 0.0) {
        return ContactPairs::default();
    }
    let near_on_surface = |i: u32, j: u32| {
        let (ri, rj) = (&rings[i as usize], &rings[j as usize]);
        ri.binary_search(&j).is_ok() || ri.iter().any(|k| rj.binary_search(k).is_ok())
    };
    let mut seen = HashSet::new();
    let mut out = ContactPairs::default();
    for shape in shapes {
        let cell = |p: [f32; 3]| [(p[0] / radius).floor() as i64, (p[1] / radius).floor() as i64, (p[2] / radius).floor() as i64];
        let mut grid: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
        for (i, &p) in shape.iter().enumerate() {
            grid.entry(cell(p)).or_default().push(i as u32);
        }
        let centroid = |i: u32| {
            let r = &rings[i as usize];
            let mut c = [0.0f32; 3];
            for &k in r {
                for a in 0..3 {
                    c[a] += shape[k as usize][a] / r.len().max(1) as f32;
                }
            }
            c
        };
        for (i, &p) in shape.iter().enumerate() {
            let i = i as u32;
            let c = cell(p);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let Some(bucket) = grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) else { continue };
                        for &j in bucket {
                            if j <= i || dist(p, shape[j as usize]) >= radius || seen.contains(&(i, j)) || near_on_surface(i, j) {
                                continue;
                            }
                            let (ci, cj) = (centroid(i), centroid(j));
                            let d = [ci[0] - cj[0], ci[1] - cj[1], ci[2] - cj[2]];
                            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                            if len < 1e-6 * radius.max(1e-6) {
                                continue; // no side to keep: the rings overlap
                            }
                            seen.insert((i, j));
                            out.first.push(i);
                            out.second.push(j);
                            out.direction.push([d[0] / len, d[1] / len, d[2] / len]);
                        }
                    }
                }
            }
        }
    }
    if out.len() > CONTACT_PAIRS_PER_VERTEX_WARNING * n {
        crate::progress::warn(format!(
            "the contact search found {} touching vertex pairs on {n} vertices (more than {CONTACT_PAIRS_PER_VERTEX_WARNING} a vertex): more than lips and lids touch (noisy or self-intersecting shapes, or edges far from uniform); the contact loss's cost grows with them (set contact_weight = 0 if training is slow); `sdfm dataset contacts --png` shows where they are",
            out.len()
        ));
    }
    out
}

/// The contact pairs of `dataset`'s training data: its static shapes (neutral and expressions)
/// of the first [`CONTACT_SEARCH_SUBJECTS`] subjects in `train_samples`.
pub fn dataset_contact_pairs(dataset: &Dataset, train_samples: &[usize]) -> ContactPairs {
    let mut subjects: Vec<u32> = Vec::new();
    let mut shapes: Vec<Vec<[f32; 3]>> = Vec::new();
    for &i in train_samples {
        if !dataset.is_static(i) {
            continue;
        }
        let s = dataset.subject(i);
        if !subjects.contains(&s) {
            if subjects.len() == CONTACT_SEARCH_SUBJECTS {
                continue;
            }
            subjects.push(s);
        }
        shapes.push(dataset.positions(i));
    }
    find_contact_pairs(dataset.triangles(), shapes.iter().map(Vec::as_slice))
}

/// The pairs as tensors for the loss.
pub struct ContactLoss {
    first: Tensor,
    second: Tensor,
    direction: Tensor,
}

impl ContactLoss {
    pub fn new(pairs: &ContactPairs, device: Device) -> Option<Self> {
        if pairs.is_empty() {
            return None;
        }
        let index = |v: &[u32]| Tensor::from_slice(&v.iter().map(|&x| x as i64).collect::<Vec<_>>()).to_device(device);
        let direction = Tensor::from_slice(bytemuck::cast_slice::<[f32; 3], f32>(&pairs.direction)).view([-1, 3]).to_device(device);
        Some(ContactLoss { first: index(&pairs.first), second: index(&pairs.second), direction })
    }

    /// How far, on average over the batch's pairs, a decode (`predicted`, B × V·3) closes a pair
    /// past its target (`target`, same shape and units): the relative error of the two vertices
    /// along the pair's direction, where it points from `first`'s side to `second`'s; 0 where the
    /// pair opens wider than the target.
    pub fn penalty(&self, predicted: &Tensor, target: &Tensor) -> Tensor {
        let b = predicted.size()[0];
        let error = (predicted - target).view([b, -1, 3]);
        let relative = error.index_select(1, &self.first) - error.index_select(1, &self.second);
        let along = (relative * &self.direction).sum_dim_intlist([2i64].as_slice(), false, Kind::Float);
        (-along).relu().mean(Kind::Float)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two strips of quads, one above the other, whose facing rows coincide (closed lips).
    fn closed_lips(columns: usize) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let mut p = Vec::new();
        for (y0, rows) in [(0.0f32, [-1.0f32, 0.0]), (0.0, [0.0, 1.0])] {
            for r in rows {
                for c in 0..columns {
                    p.push([c as f32, y0 + r, 0.0]);
                }
            }
        }
        let mut t = Vec::new();
        for strip in 0..2 {
            let base = (strip * 2 * columns) as u32;
            for c in 0..columns as u32 - 1 {
                let (a, b, d, e) = (base + c, base + c + 1, base + columns as u32 + c, base + columns as u32 + c + 1);
                t.push([a, b, e]);
                t.push([a, e, d]);
            }
        }
        (p, t)
    }

    #[test]
    fn coinciding_rows_pair_up_with_the_direction_from_lower_to_upper() {
        let (p, t) = closed_lips(6);
        let pairs = find_contact_pairs(&t, [p.as_slice()]);
        // The lower strip's top row (vertices 6..12) meets the upper strip's bottom row (12..18).
        assert_eq!(pairs.len(), 6, "{pairs:?}");
        for k in 0..pairs.len() {
            let (i, j) = (pairs.first[k], pairs.second[k]);
            assert_eq!(j, i + 6, "{pairs:?}");
            let d = pairs.direction[k];
            // first is the lower row: its ring lies below, so the direction points down (and a
            // little sideways, with the strips' diagonals).
            assert!(d[1] < -0.8 && d[2].abs() < 1e-6, "{d:?}");
        }
        // Neighbours along a row or across a strip are never pairs.
        assert!(pairs.first.iter().zip(&pairs.second).all(|(i, j)| j - i == 6));
    }

    #[test]
    fn the_penalty_counts_crossing_and_not_opening() {
        let (p, t) = closed_lips(4);
        let pairs = find_contact_pairs(&t, [p.as_slice()]);
        let loss = ContactLoss::new(&pairs, Device::Cpu).unwrap();
        let v = p.len();
        let target = Tensor::zeros([1, (v * 3) as i64], (Kind::Float, Device::Cpu));
        let moved = |dy_lower_row: f32| {
            let mut x = vec![0.0f32; v * 3];
            for i in 4..8 {
                x[i * 3 + 1] = dy_lower_row;
            }
            Tensor::from_slice(&x).view([1, -1])
        };
        // The lower lip's top row rising past the upper lip crosses: penalised by the distance
        // along each pair's direction.
        let expected = pairs.direction.iter().map(|d| -0.2 * d[1] as f64).sum::<f64>() / pairs.len() as f64;
        assert!(expected > 0.15);
        assert!((loss.penalty(&moved(0.2), &target).double_value(&[]) - expected).abs() < 1e-6);
        // Dropping (the mouth opening) is free, and so is the target itself.
        assert_eq!(loss.penalty(&moved(-0.2), &target).double_value(&[]), 0.0);
        assert_eq!(loss.penalty(&target, &target).double_value(&[]), 0.0);
    }

    #[test]
    fn no_shapes_or_a_mesh_without_contacts_gives_no_pairs() {
        let (p, t) = closed_lips(4);
        assert!(find_contact_pairs(&t, std::iter::empty()).is_empty());
        let apart: Vec<[f32; 3]> = p.iter().enumerate().map(|(i, q)| if i >= 8 { [q[0], q[1] + 1.5, q[2]] } else { *q }).collect();
        assert!(find_contact_pairs(&t, [apart.as_slice()]).is_empty());
        assert!(ContactLoss::new(&ContactPairs::default(), Device::Cpu).is_none());
    }
}
