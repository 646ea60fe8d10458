//! Albedo textures in the template's UV layout: the per-vertex albedo field evaluated per texel
//! (UV is the grid's parameter domain, so a texel maps straight to a face position) plus fine
//! identity-specific detail that vertex colour cannot hold — pores, freckles, moles. Stored sRGB
//! 8-bit, top row first, UV (0, 0) at the bottom-left.

use super::albedo::{expression_tint, skin};
use super::curve::{bump, smoothstep};
use super::expressions::Drives;
use super::random::{derive, hash01, value_noise, Rng};
use super::rig::Rig;
use crate::{Error, Result};

/// Largest supported texture side.
pub const MAX_TEXTURE_SIZE: usize = 4096;

/// The UV of the centre of texel (`row`, `col`) of a `size`² image stored top row first.
fn texel_uv(row: usize, col: usize, size: usize) -> [f32; 2] {
    [(col as f32 + 0.5) / size as f32, 1.0 - (row as f32 + 0.5) / size as f32]
}

/// Linear [0, 1] → sRGB 8-bit.
struct SrgbTable([u8; 4096]);

impl SrgbTable {
    fn new() -> Self {
        SrgbTable(std::array::from_fn(|i| {
            let l = i as f32 / 4095.0;
            let s = if l <= 0.003_130_8 { 12.92 * l } else { 1.055 * l.powf(1.0 / 2.4) - 0.055 };
            (s * 255.0).round().clamp(0.0, 255.0) as u8
        }))
    }
    fn get() -> &'static SrgbTable {
        static TABLE: std::sync::OnceLock<SrgbTable> = std::sync::OnceLock::new();
        TABLE.get_or_init(SrgbTable::new)
    }
    fn encode(&self, linear: f32) -> u8 {
        self.0[(linear.clamp(0.0, 1.0) * 4095.0).round() as usize]
    }
}

/// A mole: centre (x, y) in mm, radius, darkness.
struct Mole([f32; 4]);

/// An identity's texture without expression: linear RGB, top row first, reused for all its shapes.
pub struct IdentityTexture {
    size: usize,
    linear: Vec<[f32; 3]>,
    /// Face positions of a coarse grid (rows top first) for the smooth expression tint.
    coarse: usize,
    coarse_xy: Vec<[f32; 2]>,
}

impl IdentityTexture {
    pub fn new(rig: &Rig, size: usize) -> Result<Self> {
        if !(4..=MAX_TEXTURE_SIZE).contains(&size) {
            return Err(Error::invalid("texture_size", size, format!("expected 4 to {MAX_TEXTURE_SIZE}")));
        }
        let id = &rig.identity;
        let a = &rig.anatomy;
        let seed = id.detail_seed;
        let mut rng = Rng::new(derive(seed, "moles", 0));
        let moles: Vec<Mole> = (0..id.appearance.moles)
            .map(|_| Mole([rng.range(-70.0, 70.0), rng.range(a.chin_y, a.top_y), rng.range(0.6, 1.8), rng.range(0.35, 0.7)]))
            .collect();
        let freckles = id.appearance.freckles;
        let linear = (0..size * size)
            .map(|i| {
                let [u, v] = texel_uv(i / size, i % size, size);
                let [x, y] = a.face_xy(2.0 * u - 1.0, v);
                let mut c = skin(id, a, x, y);
                // Pores: fine cellular darkening, denser on the nose and cheeks.
                let pore_density = 0.6 + 0.4 * bump(x.abs() - 25.0, y - 10.0, 30.0, 25.0);
                let pore = value_noise(seed ^ 0x9e0, x / 0.55, y / 0.55).max(0.0).powi(2);
                let grain = 1.0 - 0.07 * pore_density * pore + 0.02 * value_noise(seed ^ 0x77, x / 1.7, y / 1.7);
                // Freckles: spots on a jittered 3 mm lattice, concentrated on nose and cheeks.
                let mut spot = 0.0f32;
                if freckles > 0.0 {
                    let where_ = freckles * (0.3 + bump(x.abs() - 25.0, y - 10.0, 28.0, 18.0));
                    let (cx, cy) = ((x / 3.0).floor() as i64, (y / 3.0).floor() as i64);
                    for dx in -1..=1 {
                        for dy in -1..=1 {
                            let (gx, gy) = (cx + dx, cy + dy);
                            if hash01(seed ^ 0xf4e, gx, gy) < 0.55 * where_ {
                                let fx = (gx as f32 + hash01(seed ^ 0xa1, gx, gy)) * 3.0;
                                let fy = (gy as f32 + hash01(seed ^ 0xa2, gx, gy)) * 3.0;
                                let r = 0.35 + 0.5 * hash01(seed ^ 0xa3, gx, gy);
                                spot = spot.max(0.55 * smoothstep(r, 0.6 * r, ((x - fx).powi(2) + (y - fy).powi(2)).sqrt()));
                            }
                        }
                    }
                }
                for m in &moles {
                    let d = ((x - m.0[0]).powi(2) + (y - m.0[1]).powi(2)).sqrt();
                    spot = spot.max(m.0[3] * smoothstep(m.0[2], 0.8 * m.0[2], d));
                }
                let spot = spot.min(1.0);
                let brown = [0.55f32, 0.42, 0.36];
                for k in 0..3 {
                    c[k] = c[k] * grain * (1.0 - spot + spot * brown[k] * (1.0 - 0.4 * spot));
                }
                c
            })
            .collect();
        let coarse = size.min(96);
        let coarse_xy = (0..coarse * coarse)
            .map(|i| {
                let [u, v] = texel_uv(i / coarse, i % coarse, coarse);
                a.face_xy(2.0 * u - 1.0, v)
            })
            .collect();
        Ok(IdentityTexture { size, linear, coarse, coarse_xy })
    }

    pub fn size(&self) -> usize {
        self.size
    }

    /// The texture of `rig`'s face under drives `d`: sRGB 8-bit, size × size × 3, top row first.
    pub fn render(&self, rig: &Rig, d: &Drives) -> Vec<u8> {
        let srgb = SrgbTable::get();
        let (k, n) = (self.coarse, self.size);
        let mut out = Vec::with_capacity(n * n * 3);
        // The tint is smooth: evaluate it coarsely and interpolate bilinearly; most expressions
        // change no blood flow at all.
        let tint: Vec<[f32; 3]> = self.coarse_xy.iter().map(|q| expression_tint(&rig.anatomy, d, q[0], q[1])).collect();
        if tint.iter().all(|t| *t == [1.0; 3]) {
            out.extend(self.linear.iter().flat_map(|c| c.map(|v| srgb.encode(v))));
            return out;
        }
        let taps = |i: usize| {
            let f = ((i as f32 + 0.5) * k as f32 / n as f32 - 0.5).clamp(0.0, (k - 1) as f32);
            let i0 = f.floor() as usize;
            (i0, (i0 + 1).min(k - 1), f - i0 as f32)
        };
        let columns: Vec<(usize, usize, f32)> = (0..n).map(taps).collect();
        let mut row_tint = vec![[0.0f32; 3]; k];
        for row in 0..n {
            let (y0, y1, wy) = taps(row);
            for (x, t) in row_tint.iter_mut().enumerate() {
                *t = std::array::from_fn(|ch| tint[y0 * k + x][ch] * (1.0 - wy) + tint[y1 * k + x][ch] * wy);
            }
            for (col, &(x0, x1, wx)) in columns.iter().enumerate() {
                let c = self.linear[row * n + col];
                for ch in 0..3 {
                    let t = row_tint[x0][ch] * (1.0 - wx) + row_tint[x1][ch] * wx;
                    out.push(srgb.encode(c[ch] * t));
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::super::expressions::one_hot;
    use super::super::identity::Identity;
    use super::super::template::Template;
    use super::*;
    use std::sync::Arc;

    fn rig(subject: usize) -> Rig {
        Rig::new(Arc::new(Template::new(2_000).unwrap()), Identity::random(8, subject))
    }

    #[test]
    fn texture_matches_vertex_albedo_at_vertex_uvs_and_adds_detail() {
        let r = rig(0);
        let size = 128;
        let tex = IdentityTexture::new(&r, size).unwrap();
        let img = tex.render(&r, &Drives::new(&[0.0; 23]));
        assert_eq!(img.len(), size * size * 3);
        let shape = r.evaluate(&[0.0; 23]).unwrap();
        let srgb = SrgbTable::get();
        // At each vertex's UV the texture agrees with the vertex albedo up to the fine detail.
        let mut diffs = Vec::new();
        for (v, uv) in r.template.uvs.iter().enumerate() {
            let col = ((uv[0] * size as f32) as usize).min(size - 1);
            let row = (((1.0 - uv[1]) * size as f32) as usize).min(size - 1);
            let texel = img[(row * size + col) * 3] as f32;
            diffs.push((texel - srgb.encode(shape.albedo[v][0]) as f32).abs());
        }
        diffs.sort_by(f32::total_cmp);
        assert!(diffs[diffs.len() / 2] < 12.0, "median texel/vertex difference {}", diffs[diffs.len() / 2]);
        // Fine detail: neighbouring texels differ far more than a smooth field would.
        let rough: f32 = (0..size - 1).map(|c| (img[(size / 2 * size + c) * 3] as f32 - img[(size / 2 * size + c + 1) * 3] as f32).abs()).sum::<f32>() / size as f32;
        assert!(rough > 0.5, "texture has no fine detail ({rough})");
        assert!(IdentityTexture::new(&r, 1).is_err());
    }

    #[test]
    fn textures_are_identity_specific_and_follow_expressions() {
        let (a, b) = (rig(0), rig(1));
        let n = Drives::new(&[0.0; 23]);
        let ta = IdentityTexture::new(&a, 64).unwrap().render(&a, &n);
        let tb = IdentityTexture::new(&b, 64).unwrap().render(&b, &n);
        assert_ne!(ta, tb);
        let smile = IdentityTexture::new(&a, 64).unwrap().render(&a, &Drives::new(&one_hot("smile", 1.0)));
        assert_ne!(ta, smile);
        // Top row first: row 0 is the top of the forehead (v = 1).
        assert_eq!(texel_uv(0, 0, 4), [0.125, 0.875]);
    }
}
