//! Per-vertex albedo from a texture beside a mesh (`<stem>.png|.exr` or `<stem>_albedo.png|.exr`):
//! bilinear samples at each vertex's UV. Decoding is `sdfm::io::image`'s (PNG sRGB → linear, EXR
//! linear as stored).

use crate::io::image::{read_exr, read_png_with_srgb8, Rgb32Image};
use crate::mesh::Mesh;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// A decoded albedo texture.
#[derive(Clone, Debug)]
pub struct AlbedoTexture {
    /// Linear RGB, top row first.
    pub image: Rgb32Image,
    /// The PNG's pixels as 8-bit sRGB (RGB, top row first), for storing; `None` for EXR.
    pub srgb8: Option<Vec<u8>>,
}

/// The albedo texture that sits beside `mesh_path`, if any.
pub fn find_texture(mesh_path: &Path) -> Option<PathBuf> {
    let stem = mesh_path.file_stem()?.to_str()?;
    let dir = mesh_path.parent()?;
    ["", "_albedo"].iter().flat_map(|suffix| ["png", "exr"].map(|ext| dir.join(format!("{stem}{suffix}.{ext}")))).find(|p| p.is_file())
}

/// Reads a PNG (sRGB) or EXR (linear) texture; EXR values not finite or beyond
/// ±[`crate::io::image::EXR_VALUE_BOUND`] are an error ([`read_exr`]).
pub fn load_texture(path: &Path) -> Result<AlbedoTexture> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    if ext == "exr" {
        return Ok(AlbedoTexture { image: read_exr(path)?, srgb8: None });
    }
    let (image, srgb8) = read_png_with_srgb8(path)?;
    Ok(AlbedoTexture { image, srgb8: Some(srgb8) })
}

impl AlbedoTexture {
    /// Bilinear sample at `uv` ((0, 0) bottom-left; clamped to the edge, so u = 1 is the right
    /// border, not the left one as wrapping would give).
    pub fn sample(&self, uv: [f32; 2]) -> [f32; 3] {
        let (w, h) = (self.image.width, self.image.height);
        // UV v runs bottom → top, rows top → bottom: the one flip.
        let x = uv[0].clamp(0.0, 1.0) * w as f32 - 0.5;
        let y = (1.0 - uv[1].clamp(0.0, 1.0)) * h as f32 - 0.5;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let at = |xi: f32, yi: f32| self.image.pixel((xi as i64).clamp(0, w as i64 - 1) as usize, (yi as i64).clamp(0, h as i64 - 1) as usize);
        let (a, b, c, d) = (at(x0, y0), at(x0 + 1.0, y0), at(x0, y0 + 1.0), at(x0 + 1.0, y0 + 1.0));
        std::array::from_fn(|k| (a[k] * (1.0 - fx) + b[k] * fx) * (1.0 - fy) + (c[k] * (1.0 - fx) + d[k] * fx) * fy)
    }

    /// The albedo of every vertex of `mesh`, sampled at the UV of its first face corner; vertices
    /// in no face get the mean of the others.
    pub fn sample_vertices(&self, mesh: &Mesh, path: &Path) -> Result<Vec<[f32; 3]>> {
        if mesh.triangle_uvs.is_empty() || self.image.width == 0 || self.image.height == 0 {
            return Err(Error::format(path, None, "an albedo texture needs a mesh with UVs and a non-empty image"));
        }
        let mut uv_of: Vec<Option<u32>> = vec![None; mesh.positions.len()];
        for (t, tu) in mesh.triangles.iter().zip(&mesh.triangle_uvs) {
            for k in 0..3 {
                uv_of[t[k] as usize].get_or_insert(tu[k]);
            }
        }
        let sampled: Vec<Option<[f32; 3]>> = uv_of.iter().map(|u| u.map(|u| self.sample(mesh.uvs[u as usize]))).collect();
        let found: Vec<[f32; 3]> = sampled.iter().flatten().copied().collect();
        let mean: [f32; 3] = std::array::from_fn(|k| found.iter().map(|c| c[k]).sum::<f32>() / found.len().max(1) as f32);
        Ok(sampled.into_iter().map(|c| c.unwrap_or(mean)).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::image::write_png_srgb8;

    #[test]
    fn png_is_sampled_bilinearly_in_linear_space_with_v_up() {
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("neutral.png");
        // 2×2: top row red, white; bottom row black, blue.
        let px = [255u8, 0, 0, 255, 255, 255, 0, 0, 0, 0, 0, 255];
        write_png_srgb8(&png, 2, 2, &px).unwrap();
        let mesh_path = dir.path().join("neutral.obj");
        assert_eq!(find_texture(&mesh_path).unwrap(), png);
        let tex = load_texture(&png).unwrap();
        assert_eq!(tex.srgb8.as_deref(), Some(&px[..]));
        assert_eq!(tex.sample([0.25, 0.75]), [1.0, 0.0, 0.0]); // top-left texel centre
        assert_eq!(tex.sample([0.75, 0.25]), [0.0, 0.0, 1.0]); // bottom-right
        let mid = tex.sample([0.5, 0.5]);
        assert!((mid[0] - 0.5).abs() < 1e-6 && (mid[2] - 0.5).abs() < 1e-6, "{mid:?}");
        let mesh = Mesh {
            positions: vec![[0.0; 3]; 4],
            triangles: vec![[0, 1, 2]],
            uvs: vec![[0.25, 0.75], [0.75, 0.25], [0.5, 0.5]],
            triangle_uvs: vec![[0, 1, 2]],
            colors: None,
        };
        let c = tex.sample_vertices(&mesh, &png).unwrap();
        assert_eq!(c[0], [1.0, 0.0, 0.0]);
        assert_eq!(c[3], [(1.0 + 0.5) / 3.0, 0.25 / 3.0, (1.0 + 0.5) / 3.0]);
    }

    #[test]
    fn non_finite_exr_values_and_unreadable_files_are_errors() {
        use crate::io::image::{write_exr, ExrPrecision};
        let dir = tempfile::tempdir().unwrap();
        let mut img = Rgb32Image::new(3, 2);
        img.set_pixel(1, 1, [0.5, f32::NAN, 0.5]);
        let exr = dir.path().join("nan.exr");
        write_exr(&exr, &img, ExrPrecision::Float).unwrap();
        let e = load_texture(&exr).unwrap_err().to_string();
        assert!(e.contains("nan.exr") && e.contains("not finite"), "{e}");
        let png = dir.path().join("bad.png");
        std::fs::write(&png, b"\x89PNG\r\n\x1a\n garbage").unwrap();
        let e = load_texture(&png).unwrap_err().to_string();
        assert!(e.contains("bad.png") && e.contains("PNG"), "{e}");
    }
}
