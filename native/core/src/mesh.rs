//! A triangle mesh in canonical space (+Y up, looking toward +Z, units recorded by the owner),
//! with UVs that may be split at seams (per-corner UV indices, as in OBJ).

use glam::Vec3;

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    pub positions: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
    /// UV coordinates, (0, 0) at the bottom-left.
    pub uvs: Vec<[f32; 2]>,
    /// For each triangle, indices into `uvs` (empty when the mesh has no UVs).
    pub triangle_uvs: Vec<[u32; 3]>,
    /// Optional per-vertex linear RGB in [0, 1].
    pub colors: Option<Vec<[f32; 3]>>,
}

impl Mesh {
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Area-weighted vertex normals.
    pub fn vertex_normals(&self) -> Vec<[f32; 3]> {
        vertex_normals(&self.positions, &self.triangles)
    }
}

/// Visits every texel centre of a `width × height` texture that a UV triangle covers: for each
/// triangle `t` of `corners` (its corners in UV, (0, 0) at the bottom-left) and each texel
/// centre inside it, `visit(t, uv_row, column, barycentrics)`, with UV rows counted from the
/// bottom (`io::image::uv_row_to_image_row` turns one into a storage row). Edges are inclusive
/// with a little slack so texel centres on shared edges are not lost; degenerate triangles and
/// texels outside [0, 1]² are skipped. The one rasteriser of UV triangles: per-vertex values
/// (`texture::rasterize`) and per-texel surface points (`synth::head_albedo`) both go through it.
pub fn for_each_uv_texel(corners: impl IntoIterator<Item = [[f32; 2]; 3]>, width: usize, height: usize, mut visit: impl FnMut(usize, usize, usize, [f32; 3])) {
    let (wf, hf) = (width as f32, height as f32);
    let eps = -1e-6f32;
    for (t, uv) in corners.into_iter().enumerate() {
        // Corners in texel units, y counted up from the bottom like v.
        let p: [[f32; 2]; 3] = uv.map(|q| [q[0] * wf, q[1] * hf]);
        let area = (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[2][0] - p[0][0]) * (p[1][1] - p[0][1]);
        if area.abs() < 1e-12 {
            continue;
        }
        let lo = |a: f32| (a - 0.5).ceil().max(0.0) as usize;
        let hi = |a: f32, n: usize| ((a - 0.5).floor() as i64).min(n as i64 - 1);
        let (x0, x1) = (lo(p[0][0].min(p[1][0]).min(p[2][0])), hi(p[0][0].max(p[1][0]).max(p[2][0]), width));
        let (y0, y1) = (lo(p[0][1].min(p[1][1]).min(p[2][1])), hi(p[0][1].max(p[1][1]).max(p[2][1]), height));
        if x1 < 0 || y1 < 0 {
            continue;
        }
        for row in y0..=y1 as usize {
            let y = row as f32 + 0.5;
            for col in x0..=x1 as usize {
                let x = col as f32 + 0.5;
                let w0 = ((p[1][0] - x) * (p[2][1] - y) - (p[2][0] - x) * (p[1][1] - y)) / area;
                let w1 = ((p[2][0] - x) * (p[0][1] - y) - (p[0][0] - x) * (p[2][1] - y)) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < eps || w1 < eps || w2 < eps {
                    continue;
                }
                visit(t, row, col, [w0, w1, w2]);
            }
        }
    }
}

pub fn triangle_normal(p: &[[f32; 3]], t: [u32; 3]) -> Vec3 {
    let a = Vec3::from(p[t[0] as usize]);
    let b = Vec3::from(p[t[1] as usize]);
    let c = Vec3::from(p[t[2] as usize]);
    (b - a).cross(c - a)
}

/// Area-weighted, normalised vertex normals of `positions` over `triangles`.
pub fn vertex_normals(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> Vec<[f32; 3]> {
    let mut acc = vec![Vec3::ZERO; positions.len()];
    for &t in triangles {
        let n = triangle_normal(positions, t);
        for &i in &t {
            acc[i as usize] += n;
        }
    }
    acc.into_iter().map(|n| n.normalize_or_zero().to_array()).collect()
}

/// Triangles whose normal points against the same triangle's normal in `reference` (a flip),
/// or whose area collapsed below `min_area_ratio` of the reference area.
pub fn flipped_or_degenerate(reference: &[[f32; 3]], deformed: &[[f32; 3]], triangles: &[[u32; 3]], min_area_ratio: f32) -> usize {
    triangles
        .iter()
        .filter(|&&t| {
            let r = triangle_normal(reference, t);
            let d = triangle_normal(deformed, t);
            r.dot(d) <= 0.0 || d.length() < min_area_ratio * r.length()
        })
        .count()
}

/// Pairs of non-adjacent triangles that pass through each other, found through a uniform grid
/// over triangle bounding boxes and a segment–triangle test (Möller–Trumbore on each edge).
/// Contact is not penetration: an edge that only touches the other triangle's boundary (closed
/// lips, whose two rows lie on one line) does not count.
pub fn self_intersections(positions: &[f32], triangles: &[[u32; 3]]) -> usize {
    let p: &[[f32; 3]] = bytemuck::cast_slice(positions);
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
