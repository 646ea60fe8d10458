//! Per-vertex albedo from a texture beside a mesh (`<stem>.png|.exr` or `<stem>_albedo.png|.exr`):
//! bilinear samples at each vertex's UV, PNG decoded sRGB → linear, EXR taken as linear. Decoding
//! uses the `image` and `exr` crates directly (once `sdfm::io::image` lands, it can take over).

use crate::io::vertex_color::srgb_to_linear;
use crate::mesh::Mesh;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// A decoded albedo texture: linear RGB, top row first.
#[derive(Clone, Debug)]
pub struct AlbedoTexture {
    pub width: usize,
    pub height: usize,
    pub linear: Vec<[f32; 3]>,
    /// The 8-bit sRGB pixels (RGB, top row first) when the file was an 8-bit PNG, for storing.
    pub srgb8: Option<Vec<u8>>,
}

/// The albedo texture that sits beside `mesh_path`, if any.
pub fn find_texture(mesh_path: &Path) -> Option<PathBuf> {
    let stem = mesh_path.file_stem()?.to_str()?;
    let dir = mesh_path.parent()?;
    ["", "_albedo"].iter().flat_map(|suffix| ["png", "exr"].map(|ext| dir.join(format!("{stem}{suffix}.{ext}")))).find(|p| p.is_file())
}

/// Reads a PNG (sRGB) or EXR (linear) texture.
pub fn load_texture(path: &Path) -> Result<AlbedoTexture> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    if ext == "exr" {
        let image = exr::prelude::read_first_rgba_layer_from_file(
            path,
            |size, _| (size.width(), vec![[0.0f32; 3]; size.width() * size.height()]),
            |(w, px): &mut (usize, Vec<[f32; 3]>), pos, (r, g, b, _a): (f32, f32, f32, f32)| px[pos.y() * *w + pos.x()] = [r, g, b],
        )
        .map_err(|e| Error::format(path, None, format!("cannot read EXR: {e}")))?;
        let size = image.layer_data.size;
        let (_, linear) = image.layer_data.channel_data.pixels;
        if let Some(bad) = linear.iter().flatten().find(|v| !v.is_finite()) {
            return Err(Error::format(path, None, format!("texture value {bad} is not finite")));
        }
        return Ok(AlbedoTexture { width: size.width(), height: size.height(), linear, srgb8: None });
    }
    let img = image::open(path).map_err(|e| Error::format(path, None, format!("cannot read image: {e}")))?;
    let rgb = img.to_rgb8();
    let (width, height) = (rgb.width() as usize, rgb.height() as usize);
    let lut: Vec<f32> = (0..256).map(|i| srgb_to_linear(i as f32 / 255.0)).collect();
    let bytes = rgb.into_raw();
    let linear = bytes.chunks_exact(3).map(|p| [lut[p[0] as usize], lut[p[1] as usize], lut[p[2] as usize]]).collect();
    Ok(AlbedoTexture { width, height, linear, srgb8: Some(bytes) })
}

impl AlbedoTexture {
    /// Bilinear sample at `uv` ((0, 0) bottom-left; wraps like a repeating texture).
    pub fn sample(&self, uv: [f32; 2]) -> [f32; 3] {
        let (w, h) = (self.width, self.height);
        // UV v runs bottom → top, rows top → bottom: the one flip.
        let x = uv[0].rem_euclid(1.0) * w as f32 - 0.5;
        let y = (1.0 - uv[1].rem_euclid(1.0)) * h as f32 - 0.5;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let at = |xi: f32, yi: f32| self.linear[(yi as i64).clamp(0, h as i64 - 1) as usize * w + (xi as i64).clamp(0, w as i64 - 1) as usize];
        let (a, b, c, d) = (at(x0, y0), at(x0 + 1.0, y0), at(x0, y0 + 1.0), at(x0 + 1.0, y0 + 1.0));
        std::array::from_fn(|k| (a[k] * (1.0 - fx) + b[k] * fx) * (1.0 - fy) + (c[k] * (1.0 - fx) + d[k] * fx) * fy)
    }

    /// The albedo of every vertex of `mesh`, sampled at the UV of its first face corner; vertices
    /// in no face get the mean of the others.
    pub fn sample_vertices(&self, mesh: &Mesh, path: &Path) -> Result<Vec<[f32; 3]>> {
        if mesh.triangle_uvs.is_empty() || self.width == 0 || self.height == 0 {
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

/// Writes 8-bit sRGB RGB pixels (top row first) as a PNG, atomically.
pub fn write_png_srgb8(path: &Path, size: usize, pixels: &[u8]) -> Result<()> {
    let mut bytes = Vec::new();
    image::ImageEncoder::write_image(image::codecs::png::PngEncoder::new(&mut bytes), pixels, size as u32, size as u32, image::ExtendedColorType::Rgb8)
        .map_err(|e| Error::format(path, None, format!("cannot encode PNG: {e}")))?;
    crate::io::write_atomic_bytes(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_is_sampled_bilinearly_in_linear_space_with_v_up() {
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("neutral.png");
        // 2×2: top row red, white; bottom row black, blue.
        let px = [255u8, 0, 0, 255, 255, 255, 0, 0, 0, 0, 0, 255];
        write_png_srgb8(&png, 2, &px).unwrap();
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
}
