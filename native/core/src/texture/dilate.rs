//! Gutter dilation: texels outside every UV triangle take their covered neighbours' colour, so
//! bilinear (and mip-mapped) sampling across a UV seam never blends in the black background.

use crate::io::image::Rgb32Image;
use rayon::prelude::*;

/// Grows the covered region of `image` by up to `passes` texels (`usize::MAX`: until every texel
/// is filled); each pass gives an uncovered texel the mean of its covered 8-neighbours. Returns
/// the coverage after dilation (`coverage` itself is the mask before it).
pub fn dilate(image: &mut Rgb32Image, coverage: &[bool], passes: usize) -> Vec<bool> {
    let (w, h) = (image.width, image.height);
    assert_eq!(coverage.len(), w * h, "coverage must have one entry per texel");
    let mut mask = coverage.to_vec();
    if !mask.iter().any(|&c| c) {
        return mask;
    }
    for _ in 0..passes {
        let src = image.data.clone();
        let before = mask.clone();
        let changed: usize = image
            .data
            .par_chunks_mut(w * 3)
            .zip(mask.par_chunks_mut(w))
            .enumerate()
            .map(|(y, (row, mrow))| {
                let mut changed = 0;
                for x in 0..w {
                    if before[y * w + x] {
                        continue;
                    }
                    let mut sum = [0.0f32; 3];
                    let mut n = 0;
                    for dy in -1i64..=1 {
                        for dx in -1i64..=1 {
                            let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                            if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                                continue;
                            }
                            let j = ny as usize * w + nx as usize;
                            if before[j] {
                                for c in 0..3 {
                                    sum[c] += src[j * 3 + c];
                                }
                                n += 1;
                            }
                        }
                    }
                    if n > 0 {
                        for c in 0..3 {
                            row[x * 3 + c] = sum[c] / n as f32;
                        }
                        mrow[x] = true;
                        changed += 1;
                    }
                }
                changed
            })
            .sum();
        if changed == 0 {
            break;
        }
    }
    mask
}

/// Bilinear sample of `image` at continuous storage coordinates (texel centres at +0.5), edges
/// clamped, as a renderer's sampler does.
pub fn sample_bilinear(image: &Rgb32Image, x: f32, y: f32) -> [f32; 3] {
    let fx = (x - 0.5).clamp(0.0, (image.width - 1) as f32);
    let fy = (y - 0.5).clamp(0.0, (image.height - 1) as f32);
    let (x0, y0) = (fx.floor() as usize, fy.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(image.width - 1), (y0 + 1).min(image.height - 1));
    let (tx, ty) = (fx - x0 as f32, fy - y0 as f32);
    let (a, b, c, d) = (image.pixel(x0, y0), image.pixel(x1, y0), image.pixel(x0, y1), image.pixel(x1, y1));
    std::array::from_fn(|k| (a[k] * (1.0 - tx) + b[k] * tx) * (1.0 - ty) + (c[k] * (1.0 - tx) + d[k] * tx) * ty)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::texture::uv_raster::{rasterize, tests::grid_layout, UvLayout};

    /// Two UV islands (a seam: the same surface split into two charts) with bright colours.
    fn two_islands() -> (UvLayout, Vec<f32>) {
        let a = grid_layout(3, 0.05, 0.45);
        let mut b = grid_layout(3, 0.55, 0.93);
        let off = a.uvs.len() as u32;
        for t in b.triangles.iter_mut().chain(b.triangle_uvs.iter_mut()) {
            for i in t.iter_mut() {
                *i += off;
            }
        }
        let layout = UvLayout {
            uvs: [a.uvs.clone(), b.uvs].concat(),
            triangle_uvs: [a.triangle_uvs.clone(), b.triangle_uvs].concat(),
            triangles: [a.triangles.clone(), b.triangles].concat(),
        };
        let n = layout.uvs.len();
        let colors = (0..n).flat_map(|i| if (i as u32) < off { [0.9, 0.6, 0.5] } else { [0.5, 0.8, 0.7] }).collect();
        (layout, colors)
    }

    /// The darkest bilinear sample taken anywhere a renderer could sample a triangle: at texel
    /// centres and corners of every texel within one texel of a covered one.
    fn darkest_sample_near_coverage(image: &Rgb32Image, coverage: &[bool]) -> f32 {
        let (w, h) = (image.width, image.height);
        let mut darkest = f32::MAX;
        for y in 0..h {
            for x in 0..w {
                let near = (y.saturating_sub(1)..(y + 2).min(h)).any(|yy| (x.saturating_sub(1)..(x + 2).min(w)).any(|xx| coverage[yy * w + xx]));
                if !near {
                    continue;
                }
                for (ox, oy) in [(0.5, 0.5), (0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (0.5, 0.0), (0.0, 0.5)] {
                    let s = sample_bilinear(image, x as f32 + ox, y as f32 + oy);
                    darkest = darkest.min(s[0].min(s[1]).min(s[2]));
                }
            }
        }
        darkest
    }

    #[test]
    fn seams_have_no_dark_rim_after_dilation() {
        let (layout, colors) = two_islands();
        let r = rasterize(&layout, &colors, 40, 40).unwrap();
        // Without gutters the rim is dark: the test can fail.
        assert!(darkest_sample_near_coverage(&r.image, &r.coverage) < 0.3);
        let mut img = r.image.clone();
        let grown = dilate(&mut img, &r.coverage, 4);
        assert!(darkest_sample_near_coverage(&img, &r.coverage) >= 0.5 - 1e-5);
        // Covered texels are untouched and the gutter is several texels wide.
        for i in 0..r.coverage.len() {
            if r.coverage[i] {
                assert_eq!(&img.data[i * 3..i * 3 + 3], &r.image.data[i * 3..i * 3 + 3]);
            }
        }
        assert!(grown.iter().filter(|&&c| c).count() > r.coverage.iter().filter(|&&c| c).count() + 4 * 40);
    }

    #[test]
    fn unlimited_passes_fill_everything() {
        let (layout, colors) = two_islands();
        let r = rasterize(&layout, &colors, 32, 32).unwrap();
        let mut img = r.image.clone();
        let grown = dilate(&mut img, &r.coverage, usize::MAX);
        assert!(grown.iter().all(|&c| c));
        assert!(img.data.iter().all(|&v| v >= 0.5 - 1e-6));
    }
}
