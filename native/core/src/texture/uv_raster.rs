//! Per-vertex values rasterised into the template's UV layout with barycentric interpolation.

use crate::io::image::{uv_row_to_image_row, Rgb32Image};
use crate::mesh::{for_each_uv_texel, Mesh};
use crate::{Error, Result};

/// Where each triangle corner lands in UV space; UVs may be split at seams (per-corner indices).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct UvLayout {
    /// UV coordinates, (0, 0) at the bottom-left.
    pub uvs: Vec<[f32; 2]>,
    /// For each triangle, indices into `uvs`.
    pub triangle_uvs: Vec<[u32; 3]>,
    /// For each triangle, indices into the per-vertex values.
    pub triangles: Vec<[u32; 3]>,
}

/// A rasterised texture and which texels a triangle covers (before dilation).
#[derive(Clone, Debug)]
pub struct UvRaster {
    pub image: Rgb32Image,
    /// `height × width`, top row first, like `image`.
    pub coverage: Vec<bool>,
}

impl UvLayout {
    pub fn from_mesh(mesh: &Mesh) -> Result<Self> {
        let layout = UvLayout { uvs: mesh.uvs.clone(), triangle_uvs: mesh.triangle_uvs.clone(), triangles: mesh.triangles.clone() };
        layout.validate(mesh.vertex_count())?;
        Ok(layout)
    }

    /// From flat arrays as they cross the Python boundary: uvs (U×2), triangle_uvs (F×3),
    /// triangles (F×3).
    pub fn from_flat(uvs: &[f32], triangle_uvs: &[i32], triangles: &[i32]) -> Result<Self> {
        let idx = |name: &str, a: &[i32]| -> Result<Vec<[u32; 3]>> {
            if a.len() % 3 != 0 {
                return Err(Error::invalid(name, format!("{} ints", a.len()), "expected (F, 3)"));
            }
            if let Some(bad) = a.iter().find(|&&i| i < 0) {
                return Err(Error::invalid(name, bad, "indices must be non-negative"));
            }
            Ok(a.chunks_exact(3).map(|c| [c[0] as u32, c[1] as u32, c[2] as u32]).collect())
        };
        if uvs.len() % 2 != 0 {
            return Err(Error::invalid("uvs", format!("{} floats", uvs.len()), "expected (U, 2)"));
        }
        Ok(UvLayout {
            uvs: uvs.chunks_exact(2).map(|c| [c[0], c[1]]).collect(),
            triangle_uvs: idx("triangle_uvs", triangle_uvs)?,
            triangles: idx("triangles", triangles)?,
        })
    }

    /// Checks indices against `vertex_count` and the UV list, and that UVs are finite.
    pub fn validate(&self, vertex_count: usize) -> Result<()> {
        if self.triangle_uvs.len() != self.triangles.len() {
            return Err(Error::invalid(
                "triangle_uvs",
                format!("{} rows", self.triangle_uvs.len()),
                format!("expected one per triangle ({})", self.triangles.len()),
            ));
        }
        if let Some((f, t)) = self.triangles.iter().enumerate().find(|(_, t)| t.iter().any(|&i| i as usize >= vertex_count)) {
            return Err(Error::invalid(format!("triangles[{f}]"), format!("{t:?}"), format!("index beyond {vertex_count} vertices")));
        }
        let n = self.uvs.len();
        if let Some((f, t)) = self.triangle_uvs.iter().enumerate().find(|(_, t)| t.iter().any(|&i| i as usize >= n)) {
            return Err(Error::invalid(format!("triangle_uvs[{f}]"), format!("{t:?}"), format!("index beyond {n} UVs")));
        }
        if let Some(bad) = self.uvs.iter().flatten().find(|v| !v.is_finite()) {
            return Err(Error::invalid("uvs", bad, "UVs must be finite"));
        }
        Ok(())
    }
}

/// Rasterises per-vertex linear RGB `colors` (V×3, flat) into a `width × height` texture of
/// `layout`: each texel centre inside a UV triangle gets the barycentric blend of its corners'
/// colours. Texels outside every triangle stay black and uncovered (see [`super::dilate`]).
pub fn rasterize(layout: &UvLayout, colors: &[f32], width: usize, height: usize) -> Result<UvRaster> {
    if colors.len() % 3 != 0 {
        return Err(Error::invalid("per-vertex albedo", format!("{} floats", colors.len()), "expected (V, 3)"));
    }
    if width == 0 || height == 0 {
        return Err(Error::invalid("texture size", format!("{width}×{height}"), "must be at least 1×1"));
    }
    layout.validate(colors.len() / 3)?;
    let mut image = Rgb32Image::new(width, height);
    let mut coverage = vec![false; width * height];
    let corners = layout.triangle_uvs.iter().map(|tuv| tuv.map(|k| layout.uvs[k as usize]));
    for_each_uv_texel(corners, width, height, |t, row, col, w| {
        let rgb = std::array::from_fn(|ch| (0..3).map(|k| w[k] * colors[layout.triangles[t][k] as usize * 3 + ch]).sum());
        let out_row = uv_row_to_image_row(row, height);
        image.set_pixel(col, out_row, rgb);
        coverage[out_row * width + col] = true;
    });
    Ok(UvRaster { image, coverage })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// An `n × n` grid of quads over [lo, hi]² in UV, two triangles each; vertex i at uvs[i].
    pub fn grid_layout(n: usize, lo: f32, hi: f32) -> UvLayout {
        let mut uvs = Vec::new();
        for j in 0..=n {
            for i in 0..=n {
                uvs.push([lo + (hi - lo) * i as f32 / n as f32, lo + (hi - lo) * j as f32 / n as f32]);
            }
        }
        let id = |i: usize, j: usize| (j * (n + 1) + i) as u32;
        let mut tris = Vec::new();
        for j in 0..n {
            for i in 0..n {
                tris.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                tris.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
        UvLayout { uvs, triangle_uvs: tris.clone(), triangles: tris }
    }

    #[test]
    fn linear_field_is_reproduced_inside_triangles() {
        // A field linear in (u, v) is reproduced exactly by barycentric interpolation.
        let layout = grid_layout(5, 0.1, 0.9);
        let f = |u: f32, v: f32| [0.2 + 0.5 * u, 0.9 - 0.7 * v, 0.3 * u + 0.4 * v];
        let colors: Vec<f32> = layout.uvs.iter().flat_map(|uv| f(uv[0], uv[1])).collect();
        let (w, h) = (64, 48);
        let r = rasterize(&layout, &colors, w, h).unwrap();
        let mut inside = 0;
        for y in 0..h {
            for x in 0..w {
                let (u, v) = ((x as f32 + 0.5) / w as f32, 1.0 - (y as f32 + 0.5) / h as f32);
                let strictly_inside = (0.1 + 1e-3..0.9 - 1e-3).contains(&u) && (0.1 + 1e-3..0.9 - 1e-3).contains(&v);
                let strictly_outside = !(0.1 - 1e-3..=0.9 + 1e-3).contains(&u) || !(0.1 - 1e-3..=0.9 + 1e-3).contains(&v);
                let covered = r.coverage[y * w + x];
                if strictly_inside {
                    inside += 1;
                    assert!(covered, "texel ({x}, {y}) at uv ({u}, {v}) not covered");
                    let want = f(u, v);
                    let got = r.image.pixel(x, y);
                    for c in 0..3 {
                        assert!((got[c] - want[c]).abs() < 1e-5, "({x},{y}) ch {c}: {} vs {}", got[c], want[c]);
                    }
                }
                if strictly_outside {
                    assert!(!covered && r.image.pixel(x, y) == [0.0; 3]);
                }
            }
        }
        assert!(inside > 1500);
    }

    #[test]
    fn v_up_lands_in_the_top_rows() {
        // One triangle near v = 1 must appear in the first stored rows.
        let layout = UvLayout { uvs: vec![[0.0, 0.8], [1.0, 0.8], [0.5, 1.0]], triangle_uvs: vec![[0, 1, 2]], triangles: vec![[0, 1, 2]] };
        let r = rasterize(&layout, &[1.0; 9], 8, 10).unwrap();
        assert!(r.coverage[..8].iter().any(|&c| c) || r.coverage[8..16].iter().any(|&c| c));
        assert!(r.coverage[80 - 8..].iter().all(|&c| !c));
    }

    #[test]
    fn bad_indices_are_reported() {
        let mut layout = grid_layout(1, 0.0, 1.0);
        layout.triangles[1] = [0, 1, 9];
        let e = rasterize(&layout, &[0.5; 12], 4, 4).unwrap_err().to_string();
        assert!(e.contains("triangles[1]") && e.contains("4 vertices"), "{e}");
        assert!(rasterize(&grid_layout(1, 0.0, 1.0), &[0.5; 11], 4, 4).is_err());
    }
}
