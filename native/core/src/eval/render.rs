//! A small software rasteriser for report figures (no GPU needed): front view, z-buffer, Lambert
//! shading, per-vertex colours (e.g. error heat maps), images tiled into sheets.

use glam::Vec3;
use image::{Rgb, RgbImage};

/// The paper's heat-map colours: 0 = blue → 1 = red (through cyan, green, yellow).
pub fn heat_color(t: f32) -> [f32; 3] {
    let t = t.clamp(0.0, 1.0);
    let stops = [[0.0, 0.0, 1.0], [0.0, 1.0, 1.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0], [1.0, 0.0, 0.0]];
    let x = t * 4.0;
    let i = (x.floor() as usize).min(3);
    let f = x - i as f32;
    let (a, b) = (stops[i], stops[i + 1]);
    [a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f, a[2] + (b[2] - a[2]) * f]
}

/// Heat colours of per-vertex `values` over [0, `max`].
pub fn heat_colors(values: &[f32], max: f32) -> Vec<[f32; 3]> {
    values.iter().map(|&v| heat_color(if max > 0.0 { v / max } else { 0.0 })).collect()
}

/// The frame shared by several renders so they line up: centre and half-extent of a box.
#[derive(Clone, Copy, Debug)]
pub struct View {
    pub center: Vec3,
    pub half_extent: f32,
}

impl View {
    /// Frames the bounding box of `positions` (flat 3V), seen from +Z.
    pub fn fit(positions: &[f32]) -> View {
        let (mut lo, mut hi) = (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN));
        for p in positions.chunks_exact(3) {
            lo = lo.min(Vec3::from_slice(p));
            hi = hi.max(Vec3::from_slice(p));
        }
        let half = ((hi - lo).x.max((hi - lo).y) * 0.55).max(1e-6);
        View { center: (lo + hi) * 0.5, half_extent: half }
    }
}

/// Renders `positions` (flat 3V) over `triangles`, orthographic from +Z, each pixel Lambert-shaded
/// `colors` (per vertex, linear RGB; light grey when `None`), on a white background.
pub fn render(positions: &[f32], triangles: &[[u32; 3]], colors: Option<&[[f32; 3]]>, view: View, size: u32) -> RgbImage {
    let mut img = RgbImage::from_pixel(size, size, Rgb([255, 255, 255]));
    let mut depth = vec![f32::MIN; (size * size) as usize];
    let s = size as f32;
    let to_screen = |p: Vec3| {
        let q = (p - view.center) / view.half_extent;
        Vec3::new((q.x * 0.5 + 0.5) * s, (0.5 - q.y * 0.5) * s, q.z)
    };
    let at = |i: u32| Vec3::from_slice(&positions[i as usize * 3..i as usize * 3 + 3]);
    let light = Vec3::new(0.3, 0.4, 1.0).normalize();
    for t in triangles {
        let (a, b, c) = (at(t[0]), at(t[1]), at(t[2]));
        let n = (b - a).cross(c - a).normalize_or_zero();
        if n.z <= 0.0 {
            continue; // back-facing from +Z
        }
        let shade = 0.25 + 0.75 * n.dot(light).max(0.0);
        let (sa, sb, sc) = (to_screen(a), to_screen(b), to_screen(c));
        let area = (sb.x - sa.x) * (sc.y - sa.y) - (sb.y - sa.y) * (sc.x - sa.x);
        if area.abs() < 1e-12 {
            continue;
        }
        let x0 = sa.x.min(sb.x).min(sc.x).floor().max(0.0) as u32;
        let x1 = sa.x.max(sb.x).max(sc.x).ceil().min(s - 1.0) as u32;
        let y0 = sa.y.min(sb.y).min(sc.y).floor().max(0.0) as u32;
        let y1 = sa.y.max(sb.y).max(sc.y).ceil().min(s - 1.0) as u32;
        let cols = colors.map(|c| [Vec3::from(c[t[0] as usize]), Vec3::from(c[t[1] as usize]), Vec3::from(c[t[2] as usize])]);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
                let w0 = ((sb.x - px) * (sc.y - py) - (sb.y - py) * (sc.x - px)) / area;
                let w1 = ((sc.x - px) * (sa.y - py) - (sc.y - py) * (sa.x - px)) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let z = w0 * sa.z + w1 * sb.z + w2 * sc.z;
                let k = (y * size + x) as usize;
                if z <= depth[k] {
                    continue;
                }
                depth[k] = z;
                let base = cols.map_or(Vec3::splat(0.8), |c| c[0] * w0 + c[1] * w1 + c[2] * w2);
                let rgb = crate::eval::render::linear_to_srgb8(base * shade);
                img.put_pixel(x, y, Rgb(rgb));
            }
        }
    }
    img
}

/// Linear RGB → sRGB 8-bit, for figures.
pub fn linear_to_srgb8(c: Vec3) -> [u8; 3] {
    let enc = |v: f32| {
        let v = v.clamp(0.0, 1.0);
        let s = if v <= 0.003_130_8 { v * 12.92 } else { 1.055 * v.powf(1.0 / 2.4) - 0.055 };
        (s * 255.0 + 0.5) as u8
    };
    [enc(c.x), enc(c.y), enc(c.z)]
}

/// Tiles equally sized images into rows of `columns`.
pub fn sheet(images: &[RgbImage], columns: usize) -> RgbImage {
    let Some(first) = images.first() else { return RgbImage::new(1, 1) };
    let (w, h) = first.dimensions();
    let columns = columns.max(1);
    let rows = images.len().div_ceil(columns);
    let mut out = RgbImage::from_pixel(w * columns as u32, h * rows as u32, Rgb([255, 255, 255]));
    for (i, im) in images.iter().enumerate() {
        image::imageops::replace(&mut out, im, ((i % columns) as u32 * w) as i64, ((i / columns) as u32 * h) as i64);
    }
    out
}

/// Writes an image as PNG, atomically.
pub fn save_png(path: &std::path::Path, img: &RgbImage) -> crate::Result<()> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|e| crate::Error::format(path, None, format!("PNG encoding failed: {e}")))?;
    crate::io::write_atomic_bytes(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_a_front_facing_triangle_and_culls_the_back() {
        let p = [-1.0, -1.0, 0.0, 1.0, -1.0, 0.0, 0.0, 1.0, 0.0];
        let view = View::fit(&p);
        let front = render(&p, &[[0, 1, 2]], Some(&[[1.0, 0.0, 0.0]; 3]), view, 64);
        let center = front.get_pixel(32, 36).0;
        assert!(center[0] > 150 && center[1] < 30 && center[2] < 30, "{center:?}");
        assert_eq!(front.get_pixel(1, 1).0, [255, 255, 255]);
        let back = render(&p, &[[0, 2, 1]], None, view, 64);
        assert_eq!(back.get_pixel(32, 36).0, [255, 255, 255]);
    }

    #[test]
    fn heat_map_runs_blue_to_red() {
        assert_eq!(heat_color(0.0), [0.0, 0.0, 1.0]);
        assert_eq!(heat_color(1.0), [1.0, 0.0, 0.0]);
        assert_eq!(heat_color(0.5), [0.0, 1.0, 0.0]);
        let s = sheet(&[RgbImage::new(4, 4), RgbImage::new(4, 4), RgbImage::new(4, 4)], 2);
        assert_eq!(s.dimensions(), (8, 8));
    }
}
