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
