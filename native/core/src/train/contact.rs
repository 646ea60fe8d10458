//! Contact pairs and the loss that keeps them apart. Closed lips (and lids) are two rows of
//! vertices that touch but are far apart on the surface; a decode whose error moves one row past
//! the other by a hair makes the lip triangles pass through each other, which L1 on each vertex
//! alone does not see. The pairs are found once, on the training data; the loss is one-sided:
//! a pair may open wider than its target (the L1 pulls it back), never close past it.

use crate::dataset::Dataset;
use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap, HashSet};
use tch::{Device, Kind, Tensor};

/// Vertices closer than this many median edge lengths in a training shape count as touching.
/// Why 1: on the quality bar's database (3,008 vertices; docs/model.md) half an edge found only
/// the lips' coinciding middle columns (30 pairs, x within ±15 mm) while a trained model's
/// held-out crossings were toward the mouth corners (x ±19–24 mm); one edge finds 173 pairs
/// along the whole lip line and the closed lids, 1.5 edges 1,677 (mostly skin that is merely
/// curved, three rings apart).
pub const CONTACT_RADIUS_EDGES: f32 = 1.0;
/// Vertices that close within [`CONTACT_RADIUS_EDGES`] are a pair only when the surface between
/// them, in the first shape, is longer than this many median edges (the shortest path over the
/// mesh's edges). Why: on a mesh whose edges are far from uniform (ICT-FaceKit's dense lids, lips
/// and nostrils) one median edge spans several rings, and neighbours on the dense patch are "close"
/// without touching (106,267 pairs on ICT's face crop with the ring test alone); upper and lower
/// lips, or closing lids, are far apart along the surface (around the mouth corner, or the eye)
/// however dense the mesh. Why 2.5: a dense patch's vertices within one median edge
/// are at most about 1.5 edges apart along its edges; the quality bar's lip and lid pairs (173,
/// `sdfm synth --subjects 300 --vertices 3000 --seed 91`) are all more than 2.5 apart and kept,
/// 3 drops 63 of them toward the mouth corners, where the lips meet. On ICT's face crop it leaves
/// 43,149 of the 106,267 (docs/model.md "Contact pairs": the rest are ICT's expressions folding
/// skin onto itself, around the mouth, nose and under the chin). Pairs are also on one connected
/// piece of the mesh: the whole ICT head's eyeballs, shells, lashes, teeth and tongue lie on the
/// skin at rest (878,712 pairs with the surface test alone, 46,927 with both).
pub const CONTACT_SURFACE_DISTANCE_EDGES: f32 = 2.5;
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

/// Each vertex's connected piece of the mesh (the smallest vertex index in it).
fn mesh_pieces(vertex_count: usize, triangles: &[[u32; 3]]) -> Vec<u32> {
    let mut parent: Vec<u32> = (0..vertex_count as u32).collect();
    fn root(parent: &mut [u32], mut v: u32) -> u32 {
        while parent[v as usize] != v {
            parent[v as usize] = parent[parent[v as usize] as usize];
            v = parent[v as usize];
        }
        v
    }
    for t in triangles {
        for k in 1..3 {
            let (a, b) = (root(&mut parent, t[0]), root(&mut parent, t[k]));
            parent[a.max(b) as usize] = a.min(b);
        }
    }
    (0..vertex_count as u32).map(|v| root(&mut parent, v)).collect()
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

/// Each vertex's distance over the mesh's edges (`rings`, lengths in `positions`) from `source`,
/// where it is below `limit`; `f32::INFINITY` elsewhere. `distance` (all infinite on entry) and
/// `reached` are the caller's, so a search costs its ball, not the mesh: the caller resets the
/// `reached` entries to infinity after reading them.
fn surface_distances_within(source: u32, limit: f32, positions: &[[f32; 3]], rings: &[Vec<u32>], distance: &mut [f32], reached: &mut Vec<u32>) {
    /// An f32 distance ordered for the heap (distances are finite and not NaN).
    #[derive(PartialEq, PartialOrd)]
    struct Ordered(f32);
    impl Eq for Ordered {}
    impl Ord for Ordered {
        fn cmp(&self, other: &Self) -> std::cmp::Ordering {
            self.0.total_cmp(&other.0)
        }
    }
    let mut heap = BinaryHeap::new();
    distance[source as usize] = 0.0;
    reached.push(source);
    heap.push(Reverse((Ordered(0.0), source)));
    while let Some(Reverse((Ordered(d), v))) = heap.pop() {
        if d > distance[v as usize] {
            continue; // a stale entry: v was reached shorter since
        }
        for &w in &rings[v as usize] {
            let dw = d + dist(positions[v as usize], positions[w as usize]);
            if dw < limit && dw < distance[w as usize] {
                if distance[w as usize] == f32::INFINITY {
                    reached.push(w);
                }
                distance[w as usize] = dw;
                heap.push(Reverse((Ordered(dw), w)));
            }
        }
    }
}

/// The contact pairs of `shapes` (absolute positions on the mesh `triangles`): vertices of one
/// connected piece of the mesh within [`CONTACT_RADIUS_EDGES`] median edges of each other that are
/// neither neighbours nor share one, and whose surface distance is above [`CONTACT_SURFACE_DISTANCE_EDGES`] median edges (both
/// measured on the first shape). A pair keeps the direction of the first shape it touches in.
pub fn find_contact_pairs<'a>(triangles: &[[u32; 3]], shapes: impl IntoIterator<Item = &'a [[f32; 3]]>) -> ContactPairs {
    let mut shapes = shapes.into_iter().peekable();
    let Some(&first_shape) = shapes.peek() else { return ContactPairs::default() };
    let n = first_shape.len();
    let rings = one_rings(n, triangles);
    let edge = median_edge(first_shape, &rings);
    let radius = CONTACT_RADIUS_EDGES * edge;
    if !(radius > 0.0) {
        return ContactPairs::default();
    }
    let piece = mesh_pieces(n, triangles);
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
                            if j <= i || piece[i as usize] != piece[j as usize] || dist(p, shape[j as usize]) >= radius || seen.contains(&(i, j)) || near_on_surface(i, j) {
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
    let out = far_along_the_surface(out, CONTACT_SURFACE_DISTANCE_EDGES * edge, first_shape, &rings);
    if out.len() > CONTACT_PAIRS_PER_VERTEX_WARNING * n {
        crate::progress::warn(format!(
            "the contact search found {} touching vertex pairs on {n} vertices (more than {CONTACT_PAIRS_PER_VERTEX_WARNING} a vertex): more than lips and lids touch (noisy or self-intersecting shapes, or edges far from uniform); the contact loss's cost grows with them (set contact_weight = 0 if training is slow); `sdfm dataset contacts --png` shows where they are",
            out.len()
        ));
    }
    out
}

/// The pairs of `candidates` whose vertices are more than `limit` apart along the surface
/// (`positions` on the mesh `rings`), in their order: one bounded search per distinct first vertex.
fn far_along_the_surface(candidates: ContactPairs, limit: f32, positions: &[[f32; 3]], rings: &[Vec<u32>]) -> ContactPairs {
    let mut by_first: Vec<usize> = (0..candidates.len()).collect();
    by_first.sort_by_key(|&k| candidates.first[k]);
    let mut keep = vec![false; candidates.len()];
    let mut distance = vec![f32::INFINITY; positions.len()];
    let mut reached = Vec::new();
    for group in by_first.chunk_by(|&a, &b| candidates.first[a] == candidates.first[b]) {
        surface_distances_within(candidates.first[group[0]], limit, positions, rings, &mut distance, &mut reached);
        for &k in group {
            keep[k] = distance[candidates.second[k] as usize] == f32::INFINITY;
        }
        for v in reached.drain(..) {
            distance[v as usize] = f32::INFINITY;
        }
    }
    let mut out = ContactPairs::default();
    for k in (0..candidates.len()).filter(|&k| keep[k]) {
        out.first.push(candidates.first[k]);
        out.second.push(candidates.second[k]);
        out.direction.push(candidates.direction[k]);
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

    /// Joins vertices `a` and `b` of the mesh (`p`, `t`) by two triangles through two new
    /// vertices far away (at `far`, one unit apart), as the skin around a mouth joins the lips.
    fn bridge(p: &mut Vec<[f32; 3]>, t: &mut Vec<[u32; 3]>, a: u32, b: u32, far: [f32; 3]) {
        let (near_a, near_b) = (p.len() as u32, p.len() as u32 + 1);
        p.push(far);
        p.push([far[0], far[1] + 1.0, far[2]]);
        t.push([a, near_a, near_b]);
        t.push([near_b, near_a, b]);
    }

    /// Two strips of quads, one above the other, whose facing rows coincide (closed lips), their
    /// outer rows joined far away (one piece of mesh, as a face is).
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
        bridge(&mut p, &mut t, 0, 3 * columns as u32, [-20.0, 0.0, 10.0]);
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

    /// A square grid patch of `side` × `side` vertices `spacing` apart at height `z`, appended to
    /// the mesh (`p`, `t`).
    fn add_patch(p: &mut Vec<[f32; 3]>, t: &mut Vec<[u32; 3]>, side: usize, spacing: f32, z: f32) {
        let base = p.len() as u32;
        for r in 0..side {
            for c in 0..side {
                p.push([c as f32 * spacing, r as f32 * spacing, z]);
            }
        }
        let at = |r: usize, c: usize| base + (r * side + c) as u32;
        for r in 0..side - 1 {
            for c in 0..side - 1 {
                t.push([at(r, c), at(r, c + 1), at(r + 1, c + 1)]);
                t.push([at(r, c), at(r + 1, c + 1), at(r + 1, c)]);
            }
        }
    }

    #[test]
    fn touching_sheets_pair_up_and_a_dense_patchs_neighbours_do_not() {
        // Lips of 40 columns one edge apart set the median edge (1); a patch five times denser
        // holds vertices within one edge that are three or four rings apart: close, not touching.
        let (mut p, mut t) = closed_lips(40);
        let lips = p.len() as u32;
        add_patch(&mut p, &mut t, 7, 0.2, 5.0);
        bridge(&mut p, &mut t, 0, lips, [-20.0, 5.0, -10.0]);
        assert!((median_edge(&p, &one_rings(p.len(), &t)) - 1.0).abs() < 1e-6);
        let pairs = find_contact_pairs(&t, [p.as_slice()]);
        assert_eq!(pairs.len(), 40, "{pairs:?}");
        assert!(pairs.first.iter().zip(&pairs.second).all(|(&i, &j)| j == i + 40 && j < lips), "{pairs:?}");
        // Another piece of mesh lying on the lips (as ICT's eyelashes or occlusion shells on the
        // lids and eyes) touches them but is not a pair.
        let mut layered = p.clone();
        let mut layered_t = t.clone();
        let base = layered.len() as u32;
        layered.extend((0..3).map(|c| [c as f32 + 0.1, 0.05, 0.0]));
        layered_t.push([base, base + 1, base + 2]);
        assert_eq!(find_contact_pairs(&layered_t, [layered.as_slice()]).len(), 40);
        // The rings alone would have paired the patch: its far corners are 1.2 apart, but its
        // vertices three rings apart (0.6) are within the radius.
        let patch_vertex = |r: usize, c: usize| lips as usize + r * 7 + c;
        assert!(dist(p[patch_vertex(0, 0)], p[patch_vertex(0, 3)]) < CONTACT_RADIUS_EDGES);
        // Sheets joined along one end (a mouth corner): pairs near it are neighbours along the
        // surface, the rest still touch.
        let (mut p, mut t) = closed_lips(12);
        let corner = p.len() as u32;
        p.push([-1.0, 0.0, 0.0]);
        for (a, b) in [(0u32, 12u32), (12, 24), (24, 36)] {
            t.push([corner, b, a]);
        }
        let pairs = find_contact_pairs(&t, [p.as_slice()]);
        assert!(!pairs.is_empty() && pairs.len() < 12, "{pairs:?}");
        assert!(pairs.first.iter().all(|&i| i >= 12 + 2), "the pairs by the corner are dropped: {pairs:?}");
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
