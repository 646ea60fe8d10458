//! The ICT head's appearance: a per-identity albedo (linear RGB) for every part, as textures in
//! ICT's UV layout and as per-vertex colours, deterministic from the seed and the subject.
//!
//! ICT lays its parts out as UDIM tiles (u's integer part): the face on tile 0, head, neck and
//! the mouth and eye sockets on 1, gums and tongue on 2, teeth on 3, the lacrimal films on 4
//! and 5, the lashes on 6; its eyeballs (an outer sclera/cornea shell and an inner iris shell
//! each), eye blends and eye occlusions also sit on tile 0, over the face and over each other.
//! [`HeadAlbedo::tiled_uvs`] moves those eight onto tiles 7–14 ([`TILES`]) so that every texel
//! of a tile belongs to one surface: the dataset's UVs are these, and its texture (what
//! `sdfm train-albedo` super-resolves) is tile 0, the face's skin.
//!
//! Every texel's colour is a function of the surface point it shows (the identity's neutral,
//! rasterised through the UVs), so features keep their size in millimetres whatever the UV
//! stretch, and the per-vertex albedo is the same function at the vertices without the detail
//! smaller than their spacing (pores, freckles, moles, follicles), which is what super-resolution
//! has to restore. The skin model and its measured statistics are docs/synth.md's "The ICT
//! head's appearance".

use super::curve::{bump, smoothstep};
use super::head::Head;
use super::random::{derive, hash01_3, value_noise, value_noise3, Rng};
use super::texture::MAX_TEXTURE_SIZE;
use crate::io::image::{uv_row_to_image_row, Rgb32Image};
use crate::mesh::{for_each_uv_texel, vertex_normals};
use crate::{Error, Result};
use rayon::prelude::*;
use serde::Serialize;

/// Each part's UDIM tile in [`HeadAlbedo::tiled_uvs`]: ICT's own tile, or the one the eight
/// parts that overlap on tile 0 move to (eyeballs split into their sclera and iris shells).
pub const TILES: [(&str, usize); 19] = [
    ("face", 0),
    ("head_and_neck", 1),
    ("mouth_socket", 1),
    ("eye_socket_left", 1),
    ("eye_socket_right", 1),
    ("gums_and_tongue", 2),
    ("teeth", 3),
    ("lacrimal_fluid_left", 4),
    ("lacrimal_fluid_right", 5),
    ("eyelashes_left", 6),
    ("eyelashes_right", 6),
    ("eyeball_left/sclera", 7),
    ("eyeball_left/iris", 8),
    ("eyeball_right/sclera", 9),
    ("eyeball_right/iris", 10),
    ("eye_blend_left", 11),
    ("eye_blend_right", 12),
    ("eye_occlusion_left", 13),
    ("eye_occlusion_right", 14),
];
/// The tile the dataset stores (the face's skin).
pub const FACE_TILE: usize = 0;
/// Vertices of each ICT eyeball's outer (sclera and cornea) shell, first in the part; the rest
/// are the iris shell (FaceXModel's material groups: M_ScleraLeft's polygons use vertices
/// 21,451–22,220, M_IrisLeft's 22,221–23,020).
const SCLERA_SHELL_VERTICES: usize = 770;

/// What a surface is made of.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Material {
    /// The face: skin with lips, brows, stubble, freckles, moles.
    Face,
    /// Head, neck and ears: skin without the face's features (stubble reaches the neck).
    HeadSkin,
    MouthSocket,
    EyeSocket,
    GumsAndTongue,
    Teeth,
    /// Sclera and iris of eye 0 (left) or 1 (right), on both of ICT's shells.
    Eye(usize),
    LacrimalFluid,
    EyeBlend,
    EyeOcclusion,
    Lashes,
}

fn material_of(part: &str) -> Material {
    match part {
        "face" | "whole" => Material::Face,
        "head_and_neck" => Material::HeadSkin,
        "mouth_socket" => Material::MouthSocket,
        "eye_socket_left" | "eye_socket_right" => Material::EyeSocket,
        "gums_and_tongue" => Material::GumsAndTongue,
        "teeth" => Material::Teeth,
        "eyeball_left" => Material::Eye(0),
        "eyeball_right" => Material::Eye(1),
        "lacrimal_fluid_left" | "lacrimal_fluid_right" => Material::LacrimalFluid,
        "eye_blend_left" | "eye_blend_right" => Material::EyeBlend,
        "eye_occlusion_left" | "eye_occlusion_right" => Material::EyeOcclusion,
        "eyelashes_left" | "eyelashes_right" => Material::Lashes,
        _ => Material::HeadSkin,
    }
}

/// An identity's appearance parameters, drawn from `derive(seed, "head_albedo", subject)`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Appearance {
    /// Epidermal melanin, 0 (the palest skin) to 1 (the darkest): uniform, so every tone of the
    /// human range is as likely as any other.
    pub melanin: f32,
    /// Dermal haemoglobin (blood), ~N(0.5, 0.1²) clipped to [0.25, 0.8].
    pub haemoglobin: f32,
    /// Extra blood in the lips, cheeks and nose (×1 ± 0.3).
    pub lip_tint: f32,
    pub redness: f32,
    /// Freckle density in [0, 1]: zero for most, frequent only on pale skin.
    pub freckles: f32,
    /// Number of moles on the face and neck (0–12).
    pub moles: usize,
    /// Hair (brows, stubble, lashes) linear RGB, and the brows' density and half-width (mm).
    pub hair: [f32; 3],
    pub brow_density: f32,
    pub brow_half_width: f32,
    /// Beard stubble density in [0, 1] (zero for half the identities).
    pub stubble: f32,
    /// Iris pigment: 0 blue, 0.35 green-grey, 0.7 hazel/brown, 1 dark brown.
    pub iris: f32,
    pub pupil_radius_mm: f32,
    /// Sclera veins' visibility in [0, 1]; teeth's yellowing in [0, 1].
    pub veins: f32,
    pub teeth_yellow: f32,
    /// Pore spacing scale (×1 ± 0.15) and depth (darkening, 0.15–0.35).
    pub pore_scale: f32,
    pub pore_depth: f32,
    pub seed: u64,
}

impl Appearance {
    pub fn random(seed: u64, subject: usize) -> Self {
        let stream = derive(seed, "head_albedo", subject as u64);
        let mut rng = Rng::new(stream);
        let melanin = rng.uniform();
        let haemoglobin = (0.5 + 0.1 * rng.normal()).clamp(0.25, 0.8);
        let lip_tint = 1.0 + 0.3 * rng.clipped_normal(1.0);
        let redness = 1.0 + 0.3 * rng.clipped_normal(1.0);
        let freckles = (rng.uniform() * 1.6 - 0.6 - 1.2 * melanin).clamp(0.0, 1.0);
        let moles = (rng.uniform().powi(2) * 12.99) as usize;
        // Hair from black to light brown, lighter shades only on paler skin; some grey.
        let lightness = rng.uniform() * (1.0 - melanin).powi(2);
        let black = [0.012f32, 0.009, 0.007];
        let light_brown = [0.20f32, 0.12, 0.06];
        let mut hair: [f32; 3] = std::array::from_fn(|k| black[k] + (light_brown[k] - black[k]) * lightness);
        let grey = rng.uniform().powi(6) * 0.6;
        hair = hair.map(|c| c + (0.25 - c) * grey);
        // Hair reads darker than the skin it grows from (grey or blond brows on dark skin are
        // rare enough to leave out): at most 60 % of the skin's reflectance per channel.
        let skin = skin_reflectance(melanin, haemoglobin);
        hair = std::array::from_fn(|k| hair[k].min(0.6 * skin[k]));
        let brow_density = rng.range(0.55, 1.0);
        let brow_half_width = rng.range(2.2, 4.0);
        let stubble = (rng.uniform() * 2.0 - 1.0).max(0.0);
        let iris = (rng.uniform() * (1.0 - 0.7 * melanin) + 0.7 * melanin).clamp(0.0, 1.0);
        let pupil_radius_mm = rng.range(1.5, 2.3);
        let veins = rng.range(0.2, 1.0);
        let teeth_yellow = rng.uniform();
        let pore_scale = 1.0 + 0.15 * rng.clipped_normal(1.0);
        let pore_depth = rng.range(0.15, 0.35);
        Appearance { melanin, haemoglobin, lip_tint, redness, freckles, moles, hair, brow_density, brow_half_width, stubble, iris, pupil_radius_mm, veins, teeth_yellow, pore_scale, pore_depth, seed: stream }
    }
}

/// Skin reflectance (linear RGB) of a two-layer melanin/haemoglobin model:
/// `R_c = R0_c · exp(−m·μm_c − h·μh_c)`, with effective per-channel absorptions calibrated so
/// that m = 0.1 gives the ColorChecker's "light skin" patch (linear 0.54, 0.30, 0.22 at h = 0.5),
/// m = 0.6 its "dark skin" (0.171, 0.085, 0.058) and m = 1 the darkest measured skin (about
/// 0.068, 0.031, 0.020). Melanin absorbs more toward blue (its λ^−3.46 slope, flattened by broad
/// RGB bands and scattering); haemoglobin absorbs green and blue, so blood reddens.
pub fn skin_reflectance(melanin: f32, haemoglobin: f32) -> [f32; 3] {
    const R0: [f32; 3] = [0.697, 0.483, 0.333];
    const MU_MELANIN: [f32; 3] = [2.30, 2.52, 2.67];
    const MU_BLOOD: [f32; 3] = [0.05, 0.45, 0.30];
    std::array::from_fn(|c| R0[c] * (-(melanin * MU_MELANIN[c]) - haemoglobin * MU_BLOOD[c]).exp())
}

/// A disc of radius `r` seen through a texel footprint `sigma` (mm, both), at distance `d`: a
/// Gaussian whose integral stays that of the disc, so a detail smaller than a texel fades
/// rather than aliases.
fn blob(d2: f32, r: f32, sigma: f32) -> f32 {
    let s_r2 = (r / 1.5).powi(2);
    let s2 = s_r2 + sigma * sigma;
    (s_r2 / s2) * (-d2 / (2.0 * s2)).exp()
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn mix3(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    std::array::from_fn(|k| a[k] + (b[k] - a[k]) * t)
}

/// Distance from `p` to the polyline `line` in the xy (front) plane.
fn polyline_distance(p: [f32; 2], line: &[[f32; 2]]) -> f32 {
    line.windows(2)
        .map(|s| {
            let (a, b) = (s[0], s[1]);
            let ab = [b[0] - a[0], b[1] - a[1]];
            let t = (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / (ab[0] * ab[0] + ab[1] * ab[1]).max(1e-9)).clamp(0.0, 1.0);
            ((p[0] - a[0] - t * ab[0]).powi(2) + (p[1] - a[1] - t * ab[1]).powi(2)).sqrt()
        })
        .fold(f32::INFINITY, f32::min)
}

/// Signed distance (negative inside) from `p` to the closed polygon `poly` in the xy plane.
fn polygon_signed_distance(p: [f32; 2], poly: &[[f32; 2]]) -> f32 {
    let mut closed = poly.to_vec();
    closed.push(poly[0]);
    let d = polyline_distance(p, &closed);
    let mut inside = false;
    for s in closed.windows(2) {
        let (a, b) = (s[0], s[1]);
        if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]) {
            inside = !inside;
        }
    }
    if inside {
        -d
    } else {
        d
    }
}

/// The face's features located from an identity's iBUG-68 landmarks (mm, front plane xy).
struct FaceFrame {
    lips: Vec<[f32; 2]>,
    brows: [Vec<[f32; 2]>; 2],
    eyes: [[f32; 2]; 2],
    nose_tip: [f32; 2],
    cheeks: [[f32; 2]; 2],
    /// The beard's upper edge: y at x = 0 (below the nose) and at the jaw's side, whose |x| is
    /// `jaw_half_width`; the chin's y.
    beard_top: [f32; 2],
    jaw_half_width: f32,
    chin_y: f32,
    brow_y: f32,
}

impl FaceFrame {
    fn new(landmarks: &[[f32; 3]]) -> Option<Self> {
        if landmarks.len() != 68 {
            return None;
        }
        let xy = |i: usize| [landmarks[i][0], landmarks[i][1]];
        let centroid = |r: std::ops::Range<usize>| {
            let n = r.len() as f32;
            let s = r.fold([0.0f32; 2], |a, i| [a[0] + xy(i)[0], a[1] + xy(i)[1]]);
            [s[0] / n, s[1] / n]
        };
        // Brows: the landmarks lie on the brows' lower edge; the hair centre is a little above.
        let brow = |r: std::ops::RangeInclusive<usize>| r.map(|i| [xy(i)[0], xy(i)[1] + 1.5]).collect::<Vec<_>>();
        let eyes = [centroid(36..42), centroid(42..48)];
        let cheek = |eye: [f32; 2], corner: [f32; 2]| {
            let out = eye[0].signum() * 8.0;
            [0.5 * (eye[0] + corner[0]) + out, 0.5 * (eye[1] + corner[1]) + 4.0]
        };
        Some(FaceFrame {
            lips: (48..60).map(xy).collect(),
            brows: [brow(17..=21), brow(22..=26)],
            eyes,
            nose_tip: xy(30),
            cheeks: [cheek(eyes[0], xy(48)), cheek(eyes[1], xy(54))],
            beard_top: [xy(33)[1] - 2.0, 0.5 * (xy(2)[1] + xy(14)[1])],
            jaw_half_width: 0.5 * (xy(14)[0] - xy(2)[0]).abs(),
            chin_y: xy(8)[1],
            brow_y: 0.5 * (xy(19)[1] + xy(24)[1]),
        })
    }

    /// The lips' (vermilion's) mask at `p`.
    fn lips(&self, p: [f32; 2]) -> f32 {
        smoothstep(0.8, -0.8, polygon_signed_distance(p, &self.lips))
    }

    /// How far into the beard region `p` is (0 outside, 1 well inside).
    fn beard(&self, p: [f32; 2]) -> f32 {
        let side = (p[0].abs() / self.jaw_half_width).min(1.3);
        let top = self.beard_top[0] + (self.beard_top[1] - self.beard_top[0]) * side.powi(2);
        let below_top = smoothstep(top + 2.0, top - 3.0, p[1]);
        let above_neck = smoothstep(self.chin_y - 55.0, self.chin_y - 35.0, p[1]);
        let sideburn = smoothstep(1.25, 1.05, side);
        let off_lips = 1.0 - smoothstep(3.0, 0.5, polygon_signed_distance(p, &self.lips));
        below_top * above_neck * sideburn * off_lips
    }
}

/// Per-head precomputation: each triangle's material and tile, the tiled UVs, how far each
/// gums-and-tongue vertex is from the teeth (the tongue is the part away from them).
pub struct HeadAlbedo<'a> {
    head: &'a Head,
    triangle_material: Vec<Material>,
    triangle_tile: Vec<usize>,
    uvs: Vec<[f32; 2]>,
    tongue: Vec<f32>,
}

impl<'a> HeadAlbedo<'a> {
    pub fn new(head: &'a Head) -> Self {
        let t = head.mesh.triangles.len();
        let mut triangle_material = vec![Material::HeadSkin; t];
        let mut triangle_tile = vec![0usize; t];
        let tile_named = |name: &str| TILES.iter().find(|(n, _)| *n == name).map(|(_, k)| *k);
        for part in &head.parts {
            let material = material_of(&part.name);
            for (i, tri) in head.mesh.triangles.iter().enumerate().take(part.triangles[1]).skip(part.triangles[0]) {
                triangle_material[i] = material;
                let name = match material {
                    Material::Eye(_) => {
                        let shell = if (tri.iter().copied().max().unwrap_or(0) as usize) < part.vertices[0] + SCLERA_SHELL_VERTICES { "sclera" } else { "iris" };
                        format!("{}/{shell}", part.name)
                    }
                    _ => part.name.clone(),
                };
                triangle_tile[i] = tile_named(&name).unwrap_or(0);
            }
        }
        // Move each UV to its triangle's tile (ICT's parts use disjoint UV indices).
        let mut uvs = head.mesh.uvs.clone();
        let mut moved = vec![false; uvs.len()];
        for (tuv, &tile) in head.mesh.triangle_uvs.iter().zip(&triangle_tile) {
            for &k in tuv {
                let k = k as usize;
                if !moved[k] {
                    moved[k] = true;
                    let native = head.mesh.uvs[k][0].floor().max(0.0);
                    uvs[k][0] = head.mesh.uvs[k][0] - native + tile as f32;
                }
            }
        }
        let tongue = match (head.part("gums_and_tongue"), head.part("teeth")) {
            (Some(g), Some(teeth)) => {
                let p = &head.mesh.positions;
                let teeth: Vec<[f32; 3]> = p[teeth.vertices[0]..teeth.vertices[1]].iter().step_by(4).copied().collect();
                let mut w = vec![0.0; head.vertex_count()];
                for (i, q) in p.iter().enumerate().take(g.vertices[1]).skip(g.vertices[0]) {
                    let d2 = teeth.iter().map(|t| dot(sub(*q, *t), sub(*q, *t))).fold(f32::INFINITY, f32::min);
                    // cm: gums hug the teeth, the tongue lies half a centimetre and more inside.
                    w[i] = smoothstep(0.25, 0.6, d2.sqrt());
                }
                w
            }
            _ => Vec::new(),
        };
        HeadAlbedo { head, triangle_material, triangle_tile, uvs, tongue }
    }

    /// ICT's UVs with every part on its own tile ([`TILES`]), indexed like `Head::mesh.uvs`.
    pub fn tiled_uvs(&self) -> &[[f32; 2]] {
        &self.uvs
    }

    /// The albedo of subject `subject` of a database seeded `seed`, on its neutral (mm).
    pub fn subject(&self, seed: u64, subject: usize, neutral_mm: &[[f32; 3]]) -> SubjectAlbedo<'_> {
        let appearance = Appearance::random(seed, subject);
        let landmarks: Vec<[f32; 3]> = self.head.landmarks.iter().map(|&i| neutral_mm[i as usize]).collect();
        let normals = vertex_normals(neutral_mm, &self.head.mesh.triangles);
        let eye = |part: &str| -> Option<Eye> {
            let p = self.head.part(part)?;
            let shell = &neutral_mm[p.vertices[0]..(p.vertices[0] + SCLERA_SHELL_VERTICES).min(p.vertices[1])];
            let (lo, hi) = shell.iter().fold(([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]), |(lo, hi), q| (std::array::from_fn(|k| lo[k].min(q[k])), std::array::from_fn(|k| hi[k].max(q[k]))));
            let centre: [f32; 3] = std::array::from_fn(|k| 0.5 * (lo[k] + hi[k]));
            let front = shell.iter().copied().max_by(|a, b| a[2].total_cmp(&b[2]))?;
            let axis = sub(front, centre);
            let n = dot(axis, axis).sqrt().max(1e-6);
            Some(Eye { centre, axis: axis.map(|v| v / n) })
        };
        let moles = {
            let mut rng = Rng::new(derive(appearance.seed, "moles", 0));
            let face = self.head.part("face").map(|p| p.vertices).unwrap_or([0, neutral_mm.len()]);
            (0..appearance.moles).map(|_| (neutral_mm[face[0] + rng.below(face[1] - face[0])], rng.range(0.6, 2.0), rng.range(0.5, 1.0))).collect()
        };
        SubjectAlbedo { owner: self, appearance, frame: FaceFrame::new(&landmarks), neutral: neutral_mm.to_vec(), normals, eyes: [eye("eyeball_left"), eye("eyeball_right")], moles }
    }
}

/// What a dataset on the head stores of each identity's albedo: its per-vertex albedo and, with
/// `texture_size` > 0, its face tile as sRGB 8-bit (top row first). `neutral_cm` is the
/// identity's neutral in the head's unit.
pub fn dataset_albedo(albedo: &HeadAlbedo, seed: u64, subject: usize, neutral_cm: &[[f32; 3]], texture_size: usize) -> Result<(Vec<[f32; 3]>, Option<Vec<u8>>)> {
    let neutral_mm: Vec<[f32; 3]> = neutral_cm.iter().map(|p| p.map(|x| 10.0 * x)).collect();
    let s = albedo.subject(seed, subject, &neutral_mm);
    let texture = if texture_size > 0 { Some(crate::io::image::to_srgb8(&s.texture(FACE_TILE, texture_size)?)) } else { None };
    Ok((s.vertex_albedo(), texture))
}

/// An eyeball's centre and gaze axis (unit), mm.
struct Eye {
    centre: [f32; 3],
    axis: [f32; 3],
}

/// One identity's albedo.
pub struct SubjectAlbedo<'a> {
    owner: &'a HeadAlbedo<'a>,
    pub appearance: Appearance,
    frame: Option<FaceFrame>,
    neutral: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    eyes: [Option<Eye>; 2],
    /// Centre (mm), radius (mm), extra melanin.
    moles: Vec<([f32; 3], f32, f32)>,
}

/// A surface point to colour: where, its normal, what it is, and how large a texel is there
/// (mm; `None` for a vertex: no detail below the vertex spacing).
struct Point {
    p: [f32; 3],
    n: [f32; 3],
    material: Material,
    tongue: f32,
    texel_mm: Option<f32>,
}

impl SubjectAlbedo<'_> {
    /// Linear RGB per vertex: the albedo without its sub-vertex detail.
    pub fn vertex_albedo(&self) -> Vec<[f32; 3]> {
        let mut material = vec![Material::HeadSkin; self.neutral.len()];
        for (t, m) in self.owner.head.mesh.triangles.iter().zip(&self.owner.triangle_material) {
            for &i in t {
                material[i as usize] = *m;
            }
        }
        (0..self.neutral.len())
            .into_par_iter()
            .map(|i| self.colour(&Point { p: self.neutral[i], n: self.normals[i], material: material[i], tongue: self.owner.tongue.get(i).copied().unwrap_or(0.0), texel_mm: None }))
            .collect()
    }

    /// Tile `tile`'s texture, `size`², linear RGB, top row first; texels no triangle covers hold
    /// the identity's mean skin tone, so that bilinear lookups at seams do not fetch black.
    pub fn texture(&self, tile: usize, size: usize) -> Result<Rgb32Image> {
        if !(4..=MAX_TEXTURE_SIZE).contains(&size) {
            return Err(Error::invalid("texture_size", size, format!("expected 4 to {MAX_TEXTURE_SIZE}")));
        }
        let o = self.owner;
        let mesh = &o.head.mesh;
        let mut triangles = Vec::new();
        let mut corners = Vec::new();
        for (i, tuv) in mesh.triangle_uvs.iter().enumerate() {
            if o.triangle_tile[i] == tile {
                triangles.push(i);
                corners.push(tuv.map(|k| [o.uvs[k as usize][0] - tile as f32, o.uvs[k as usize][1]]));
            }
        }
        // Each triangle's texel size in mm: the square root of its surface per texel.
        let texel_mm: Vec<f32> = triangles
            .iter()
            .zip(&corners)
            .map(|(&t, c)| {
                let [a, b, d] = mesh.triangles[t].map(|i| self.neutral[i as usize]);
                let (e1, e2) = (sub(b, a), sub(d, a));
                let cross = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]];
                let area3 = 0.5 * dot(cross, cross).sqrt();
                let s = size as f32;
                let area_uv = 0.5 * ((c[1][0] - c[0][0]) * (c[2][1] - c[0][1]) - (c[2][0] - c[0][0]) * (c[1][1] - c[0][1])).abs() * s * s;
                (area3 / area_uv.max(1e-9)).sqrt()
            })
            .collect();
        let mut cover: Vec<Option<(u32, [f32; 3])>> = vec![None; size * size];
        for_each_uv_texel(corners, size, size, |t, row, col, w| {
            cover[uv_row_to_image_row(row, size) * size + col] = Some((t as u32, w));
        });
        let fill = skin_reflectance(self.appearance.melanin, self.appearance.haemoglobin);
        let data: Vec<f32> = cover
            .par_iter()
            .flat_map_iter(|c| {
                let rgb = match c {
                    None => fill,
                    Some((t, w)) => {
                        let tri = mesh.triangles[triangles[*t as usize]];
                        let lerp = |a: &[[f32; 3]]| -> [f32; 3] { std::array::from_fn(|k| (0..3).map(|j| w[j] * a[tri[j] as usize][k]).sum()) };
                        let tongue = (0..3).map(|j| w[j] * o.tongue.get(tri[j] as usize).copied().unwrap_or(0.0)).sum();
                        self.colour(&Point { p: lerp(&self.neutral), n: lerp(&self.normals), material: o.triangle_material[triangles[*t as usize]], tongue, texel_mm: Some(texel_mm[*t as usize]) })
                    }
                };
                rgb.into_iter()
            })
            .collect();
        Rgb32Image::from_data(size, size, data)
    }

    /// The albedo at one surface point.
    fn colour(&self, q: &Point) -> [f32; 3] {
        let a = &self.appearance;
        let c = match q.material {
            Material::Face | Material::HeadSkin | Material::EyeBlend => self.skin(q),
            Material::EyeOcclusion => self.skin(q).map(|v| 0.45 * v),
            Material::MouthSocket => [0.10, 0.025, 0.025],
            Material::EyeSocket => [0.42, 0.15, 0.13],
            Material::LacrimalFluid => [0.62, 0.50, 0.48],
            Material::Lashes => a.hair.map(|v| 0.6 * v),
            Material::Teeth => {
                let ivory = [0.80f32, 0.74, 0.60];
                let y = a.teeth_yellow;
                let base = [ivory[0], ivory[1] * (1.0 - 0.06 * y), ivory[2] * (1.0 - 0.25 * y)];
                let grain = if q.texel_mm.is_some() { 1.0 + 0.03 * value_noise3(a.seed ^ 0x7ee7, q.p[0] / 0.6, q.p[1] / 0.6, q.p[2] / 0.6) } else { 1.0 };
                base.map(|v| v * grain)
            }
            Material::GumsAndTongue => {
                let gums = [0.55f32, 0.17, 0.17];
                let tongue = [0.50f32, 0.19, 0.20];
                let mut c = mix3(gums, tongue, q.tongue);
                if q.texel_mm.is_some() {
                    // Papillae on the tongue: fine bright-dark speckle.
                    let s = 1.0 + 0.10 * q.tongue * value_noise3(a.seed ^ 0x709e, q.p[0] / 0.5, q.p[1] / 0.5, q.p[2] / 0.5);
                    c = c.map(|v| v * s);
                }
                c
            }
            Material::Eye(k) => self.eye(k, q),
        };
        c.map(|v| v.clamp(0.0, 1.0))
    }

    /// The skin's melanin and haemoglobin at `q` (mottled, with blood in the cheeks and nose,
    /// darker lids, the lips' tint) and how much brow and beard cover it: (m, h, brow, beard).
    fn pigments(&self, q: &Point, face: bool) -> (f32, f32, f32, f32) {
        let a = &self.appearance;
        let p = q.p;
        let xy = [p[0], p[1]];
        let (mut m, mut h) = (a.melanin, a.haemoglobin);
        // Low-frequency mottling (a few per cent of both pigments over ~2 cm).
        m *= 1.0 + 0.06 * value_noise3(a.seed ^ 0x5e1, p[0] / 20.0, p[1] / 20.0, p[2] / 20.0);
        h *= 1.0 + 0.10 * value_noise3(a.seed ^ 0x5e2, p[0] / 25.0, p[1] / 25.0, p[2] / 25.0);
        let (mut brow, mut beard) = (0.0f32, 0.0f32);
        if let Some(f) = &self.frame {
            beard = f.beard(xy);
            if face {
                // Blood near the surface: cheeks and nose redder, forehead a touch paler.
                let cheeks = f.cheeks.iter().map(|c| bump(xy[0] - c[0], xy[1] - c[1], 20.0, 16.0)).sum::<f32>();
                let nose = bump(xy[0] - f.nose_tip[0], xy[1] - f.nose_tip[1], 9.0, 11.0);
                let forehead = smoothstep(f.brow_y, f.brow_y + 30.0, xy[1]);
                h += a.redness * (0.30 * cheeks + 0.35 * nose) - 0.08 * forehead;
                // Eyelids: thin skin, slightly darker.
                let lids = f.eyes.iter().map(|e| bump(xy[0] - e[0], xy[1] - e[1], 16.0, 10.0)).sum::<f32>();
                m *= 1.0 + 0.12 * lids;
                let lip = f.lips(xy);
                h += lip * 1.6 * a.lip_tint;
                m *= 1.0 - 0.15 * lip;
                let ragged = 0.8 * value_noise(a.seed ^ 0xb70, xy[0] / 2.0, xy[1] / 2.0);
                brow = f
                    .brows
                    .iter()
                    .map(|b| {
                        // Thinner toward the tail (the outer end, the polyline's far end from the nose).
                        let d = polyline_distance(xy, b);
                        let tail = (xy[0].abs() - b[0][0].abs().min(b[4][0].abs())) / (b[0][0] - b[4][0]).abs().max(1.0);
                        let w = a.brow_half_width * (1.0 - 0.45 * tail.clamp(0.0, 1.0));
                        smoothstep(w + 1.0 + ragged, w - 0.5 + ragged, d)
                    })
                    .fold(0.0, f32::max)
                    * a.brow_density;
            }
        }
        (m, h, brow, beard)
    }

    /// Skin: the melanin/haemoglobin tone with regional blood and melanin, lips, brows, stubble,
    /// and (texels only) pores, fine grain, freckles, moles and stubble follicles.
    fn skin(&self, q: &Point) -> [f32; 3] {
        let a = &self.appearance;
        let p = q.p;
        let face = matches!(q.material, Material::Face);
        let (m, h, brow, beard) = self.pigments(q, face);
        let mut c = skin_reflectance(m.max(0.0), h.max(0.0));
        let stubble_shadow = 0.25 * a.stubble * beard;
        if let Some(texel) = q.texel_mm {
            // Fine detail on jittered 3D lattices: one candidate per cell, within half a cell of
            // the tangent plane, so each appears once per cell² of surface.
            let cell_hash = |i: i64, j: i64, k: i64| (hash01_3(a.seed ^ 0x5eed, i, j, k) * 16_777_216.0) as u64;
            let lattice = |cell: f32, salt: u64, reach: f32, visit: &mut dyn FnMut(f32, [f32; 3], u64)| {
                let base = p.map(|v| (v / cell).floor() as i64);
                let span = (reach / cell).ceil().max(1.0) as i64;
                for dx in -span..=span {
                    for dy in -span..=span {
                        for dz in -span..=span {
                            let (i, j, k) = (base[0] + dx, base[1] + dy, base[2] + dz);
                            let jitter = [hash01_3(a.seed ^ salt, i, j, k), hash01_3(a.seed ^ salt ^ 0x11, i, j, k), hash01_3(a.seed ^ salt ^ 0x22, i, j, k)];
                            let centre = [(i as f32 + jitter[0]) * cell, (j as f32 + jitter[1]) * cell, (k as f32 + jitter[2]) * cell];
                            let d = sub(p, centre);
                            let along = dot(d, q.n);
                            if along.abs() < 0.5 * cell {
                                let tangential = dot(d, d) - along * along;
                                visit(tangential, centre, cell_hash(i, j, k));
                            }
                        }
                    }
                }
            };
            let sigma = 0.5 * texel;
            // Pores: ~0.9 mm apart (larger and denser on the nose and cheeks), 0.08–0.4 mm in radius.
            let mut pores = 0.0f32;
            if sigma < 0.9 {
                let mid = self.frame.as_ref().map(|f| f.cheeks.iter().chain([&f.nose_tip]).map(|c| bump(p[0] - c[0], p[1] - c[1], 28.0, 22.0)).sum::<f32>().min(1.0)).unwrap_or(0.0);
                let cell = 0.9 * a.pore_scale * (1.0 - 0.2 * mid);
                lattice(cell, 0x9e0, 0.5 * cell, &mut |d2, _, h| {
                    let r = (0.08 + 0.17 * (h % 1000) as f32 / 1000.0) * (1.0 + 0.6 * mid);
                    pores = pores.max(blob(d2, r, sigma));
                });
            }
            // Freckles: 3 mm cells, on the nose and cheeks mostly, darker by extra melanin.
            let mut spots = 0.0f32;
            if a.freckles > 0.0 && face {
                let where_ = self.frame.as_ref().map(|f| 0.08 + f.cheeks.iter().chain([&f.nose_tip]).map(|c| bump(p[0] - c[0], p[1] - c[1], 30.0, 22.0)).sum::<f32>().min(1.0)).unwrap_or(0.3);
                lattice(3.0, 0xf4e, 1.5, &mut |d2, _, h| {
                    if ((h % 997) as f32 / 997.0) < 0.6 * a.freckles * where_ {
                        let r = 0.35 + 0.5 * ((h / 997) % 1000) as f32 / 1000.0;
                        spots = spots.max(0.5 * blob(d2, r, sigma));
                    }
                });
            }
            for (centre, r, dark) in &self.moles {
                let d = sub(p, *centre);
                if dot(d, d) < 25.0 * r * r {
                    let along = dot(d, q.n);
                    spots = spots.max(dark * blob(dot(d, d) - along * along, *r, sigma) * 1.6);
                }
            }
            if spots > 0.0 {
                c = skin_reflectance((m + 1.2 * spots.min(1.0)).max(0.0), h);
            }
            // Fine grain (micro-relief, ~0.35 mm) and pores.
            let grain = 1.0 + 0.04 * value_noise3(a.seed ^ 0x77, p[0] / 0.35, p[1] / 0.35, p[2] / 0.35);
            let dark = 1.0 - a.pore_depth * pores.min(1.0);
            c = c.map(|v| v * grain * dark);
            c = [c[0], c[1] * (1.0 - 0.03 * pores), c[2] * (1.0 - 0.03 * pores)];
            // Stubble follicles: 0.6 mm cells, each a dark hair tip 0.08–0.15 mm in radius.
            if a.stubble > 0.0 && beard > 0.0 && sigma < 0.6 {
                let mut hair = 0.0f32;
                lattice(0.6, 0x57b, 0.3, &mut |d2, _, h| {
                    if ((h % 991) as f32 / 991.0) < 0.85 * beard {
                        let r = 0.08 + 0.07 * ((h / 991) % 1000) as f32 / 1000.0;
                        hair = hair.max(blob(d2, r, sigma));
                    }
                });
                let cover = (a.stubble * hair * 1.2).min(0.9);
                c = mix3(c, a.hair, cover);
                c = c.map(|v| v * (1.0 - 0.5 * stubble_shadow));
            } else {
                c = mix3(c, a.hair, stubble_shadow);
            }
            if brow > 0.0 {
                // Hairs along the brow: streaks stretched sideways.
                let streak = 0.5 + 0.5 * value_noise3(a.seed ^ 0xb71, p[0] / 1.6, p[1] / 0.22, p[2] / 1.6);
                c = mix3(c, a.hair, (brow * (0.45 + 0.55 * streak)).min(0.95));
            }
        } else {
            c = mix3(c, a.hair, stubble_shadow);
            c = mix3(c, a.hair, 0.75 * brow);
        }
        c
    }

    /// Eye `k`: pupil, iris (brown to blue, radial fibres, a collarette and a dark limbal ring)
    /// and sclera (faintly yellow-pink, with veins toward the corners), by the distance from
    /// the gaze axis, on both shells (the cornea is clear: its albedo is what lies under it).
    fn eye(&self, k: usize, q: &Point) -> [f32; 3] {
        let a = &self.appearance;
        let Some(eye) = &self.eyes[k] else { return [0.7, 0.66, 0.6] };
        let d = sub(q.p, eye.centre);
        let along = dot(d, eye.axis);
        let rho = (dot(d, d) - along * along).max(0.0).sqrt();
        const IRIS_MM: f32 = 6.0;
        let front = along > 0.0;
        let sclera = {
            let base = [0.74f32, 0.69, 0.62];
            if let (true, Some(_)) = (rho > IRIS_MM || !front, q.texel_mm) {
                // Veins: thin ridges of noise, denser away from the iris.
                let ridge = 1.0 - (value_noise3(a.seed ^ 0xe7e + k as u64, q.p[0] / 1.8, q.p[1] / 1.8, q.p[2] / 1.8).abs() / 0.06).min(1.0);
                let vein = ridge * a.veins * smoothstep(IRIS_MM + 1.0, IRIS_MM + 9.0, rho);
                mix3(base, [0.55, 0.12, 0.10], 0.6 * vein)
            } else {
                base
            }
        };
        if !front || rho > IRIS_MM + 0.4 {
            return sclera;
        }
        let t = a.iris;
        let stops = [(0.0f32, [0.10f32, 0.19, 0.30]), (0.35, [0.15, 0.15, 0.10]), (0.7, [0.10, 0.045, 0.015]), (1.0, [0.026, 0.011, 0.006])];
        let iris_at = |t: f32| {
            let t = t.clamp(0.0, 1.0);
            let i = stops.windows(2).position(|w| t <= w[1].0).unwrap_or(2);
            let (l, r) = (stops[i], stops[i + 1]);
            mix3(l.1, r.1, (t - l.0) / (r.0 - l.0))
        };
        let r = rho / IRIS_MM;
        // Pigment rises toward the pupil (the collarette's ring at 0.45 of the radius).
        let mut c = iris_at(t + 0.25 * smoothstep(0.55, 0.35, r));
        if let Some(_texel) = q.texel_mm {
            let angle = d[1].atan2(dot(d, [eye.axis[2], 0.0, -eye.axis[0]]));
            let fibres = value_noise(a.seed ^ 0x1e15 + k as u64, angle * 9.0, r * 2.5);
            c = c.map(|v| v * (1.0 + 0.35 * fibres));
            let collarette = bump(r - 0.45, 0.0, 0.05, 1.0);
            c = c.map(|v| v * (1.0 + 0.3 * collarette));
        }
        // Limbal ring and the sclera beyond it.
        let limbus = smoothstep(0.8, 1.0, r);
        c = c.map(|v| v * (1.0 - 0.6 * limbus));
        let c = mix3(c, sclera, smoothstep(IRIS_MM - 0.1, IRIS_MM + 0.4, rho));
        let pupil = smoothstep(a.pupil_radius_mm + 0.15, a.pupil_radius_mm - 0.15, rho);
        mix3(c, [0.008, 0.008, 0.008], pupil)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::head::Head;

    fn head() -> &'static Head {
        static HEAD: std::sync::OnceLock<Head> = std::sync::OnceLock::new();
        HEAD.get_or_init(|| Head::builtin().unwrap())
    }

    fn neutral_mm(head: &Head, c: &[f32]) -> Vec<[f32; 3]> {
        head.identity(c).into_iter().map(|p| p.map(|x| 10.0 * x)).collect()
    }

    /// A texture's finest band over face texels whose 3×3 neighbourhood is covered, on
    /// luminance: (mean |I − box3(I)|², variance of I).
    fn fine_band(image: &Rgb32Image, covered: &[bool]) -> (f64, f64) {
        let (w, h) = (image.width, image.height);
        let lum = |x: usize, y: usize| {
            let c = image.pixel(x, y);
            (0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]) as f64
        };
        let mut inside = Vec::new();
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                if (0..9).all(|k| covered[(y + k / 3 - 1) * w + x + k % 3 - 1]) {
                    inside.push((x, y));
                }
            }
        }
        let n = inside.len() as f64;
        let mean = inside.iter().map(|&(x, y)| lum(x, y)).sum::<f64>() / n;
        let (mut fine, mut total) = (0.0, 0.0);
        for &(x, y) in &inside {
            let box3 = (0..9).map(|k| lum(x + k % 3 - 1, y + k / 3 - 1)).sum::<f64>() / 9.0;
            fine += (lum(x, y) - box3).powi(2);
            total += (lum(x, y) - mean).powi(2);
        }
        (fine / n, total / n)
    }

    /// Which texels of tile `tile` at `size` a triangle of that tile covers (top row first).
    fn coverage(albedo: &HeadAlbedo, tile: usize, size: usize) -> Vec<bool> {
        let mut covered = vec![false; size * size];
        let corners: Vec<[[f32; 2]; 3]> = albedo.head.mesh.triangle_uvs.iter().zip(&albedo.triangle_tile).filter(|(_, &t)| t == tile).map(|(tuv, _)| tuv.map(|k| [albedo.uvs[k as usize][0] - tile as f32, albedo.uvs[k as usize][1]])).collect();
        for_each_uv_texel(corners, size, size, |_, row, col, _| covered[uv_row_to_image_row(row, size) * size + col] = true);
        covered
    }

    #[test]
    fn tiles_separate_the_parts_that_share_ict_tile_zero() {
        let albedo = HeadAlbedo::new(head());
        let uvs = albedo.tiled_uvs();
        for (part, tile) in [("face", 0), ("eyeball_left", 7), ("eye_occlusion_right", 14), ("teeth", 3)] {
            let p = head().part(part).unwrap();
            let t = albedo.triangle_tile[p.triangles[0]];
            let u = uvs[head().mesh.triangle_uvs[p.triangles[0]][0] as usize][0];
            assert!(t == tile && (tile as f32..tile as f32 + 1.0).contains(&u), "{part}: tile {t}, u {u}");
        }
        // No texel of the face tile is claimed by another part.
        let face = head().part("face").unwrap().triangles;
        assert!(albedo.triangle_tile.iter().enumerate().all(|(i, &t)| (t == 0) == (face[0]..face[1]).contains(&i)));
        assert_eq!(albedo.triangle_material[head().part("eyeball_right").unwrap().triangles[0]], Material::Eye(1));
    }

    #[test]
    fn per_identity_statistics_are_those_of_human_skin_eyes_and_lips() {
        let h = head();
        let albedo = HeadAlbedo::new(h);
        let face = h.part("face").unwrap().vertices;
        let mut tones = Vec::new();
        for subject in 0..12 {
            let neutral = neutral_mm(h, &crate::dataset::ict::gaussians(3, 100 * (subject + 1))[100 * subject..]);
            let s = albedo.subject(3, subject, &neutral);
            let v = s.vertex_albedo();
            assert!(v.iter().flatten().all(|x| (0.0..=1.0).contains(x)));
            // Tone: the forehead's (above the brows, between them) is human skin: R > G > B, red
            // from 0.05 (the darkest skin) to 0.7 (the palest), R/G from 1.2 to 2.6.
            let brow_y = 0.5 * (neutral[h.landmarks[19] as usize][1] + neutral[h.landmarks[24] as usize][1]);
            let forehead: Vec<[f32; 3]> = (face[0]..face[1]).filter(|&i| neutral[i][0].abs() < 15.0 && (brow_y + 15.0..brow_y + 30.0).contains(&neutral[i][1]) && neutral[i][2] > 60.0).map(|i| v[i]).collect();
            assert!(forehead.len() > 20, "{} forehead vertices", forehead.len());
            let tone: [f32; 3] = std::array::from_fn(|c| forehead.iter().map(|q| q[c]).sum::<f32>() / forehead.len() as f32);
            assert!((0.05..0.72).contains(&tone[0]) && tone[0] > tone[1] && tone[1] > tone[2] && (1.2..2.6).contains(&(tone[0] / tone[1])), "subject {subject}: {tone:?} (melanin {})", s.appearance.melanin);
            tones.push(tone[0]);
            // Lips redder than the skin around them: the upper and lower lips' middle landmarks
            // against the skin 8 mm below the lower lip.
            let redness = |c: [f32; 3]| c[0] / c[1];
            let nearest = |a: usize, b: usize| {
                let (p, q) = (neutral[h.landmarks[a] as usize], neutral[h.landmarks[b] as usize]);
                let mid = [0.5 * (p[0] + q[0]), 0.5 * (p[1] + q[1])];
                (face[0]..face[1]).filter(|&i| neutral[i][2] > 80.0).min_by(|&i, &j| {
                    let d = |k: usize| (neutral[k][0] - mid[0]).powi(2) + (neutral[k][1] - mid[1]).powi(2);
                    d(i).total_cmp(&d(j))
                })
                .unwrap()
            };
            let lip = [(51usize, 62usize), (57, 66)].map(|(o, i)| redness(v[nearest(o, i)]));
            let chin_y = neutral[h.landmarks[57] as usize][1] - 8.0;
            let below = (face[0]..face[1]).filter(|&i| neutral[i][0].abs() < 6.0 && (neutral[i][1] - chin_y).abs() < 2.0 && neutral[i][2] > 60.0).map(|i| redness(v[i])).fold(0.0, f32::max);
            assert!(lip.iter().all(|&r| r > 1.15 * below), "subject {subject}: lips {lip:?} skin {below}");
            // Eyes: the sclera bright and near-neutral, the iris coloured and darker, the pupil black.
            let eye = s.eyes[0].as_ref().unwrap();
            let side = [eye.axis[2], 0.0, -eye.axis[0]];
            let at = |rho: f32| {
                let p: [f32; 3] = std::array::from_fn(|k| eye.centre[k] + 12.0 * eye.axis[k] + rho * side[k]);
                s.colour(&Point { p, n: eye.axis, material: Material::Eye(0), tongue: 0.0, texel_mm: None })
            };
            let (pupil, iris, sclera) = (at(0.0), at(4.0), at(9.0));
            assert!(sclera.iter().all(|&c| c > 0.55) && pupil.iter().all(|&c| c < 0.02), "{sclera:?} {pupil:?}");
            let chroma = iris.iter().fold(0.0f32, |m, &c| m.max(c)) - iris.iter().fold(1.0f32, |m, &c| m.min(c));
            assert!(iris[0] < 0.3 && chroma > 0.005, "subject {subject}: iris {iris:?}");
        }
        // Identities differ, over most of the human range.
        let (lo, hi) = tones.iter().fold((1.0f32, 0.0f32), |(l, h), &t| (l.min(t), h.max(t)));
        assert!(hi > 3.0 * lo, "red from {lo} to {hi}");
    }

    /// The face tile's finest band (texel-to-texel detail: pores, follicles, freckle edges) at
    /// 512² (a texel ≈ 0.5 mm, so pores are half-resolved; at 1024² see docs/synth.md): the
    /// energy of luminance minus its 3×3 mean, per covered texel. Measured on subject 0 of seed
    /// 5: 1.68e-4 (9.9 % of the texture's variance) against 7.34e-5 for the procedural
    /// database's texture of identity (5, 0) at the same size (`synth::texture`), 2.3×.
    #[test]
    fn face_texture_has_skin_fine_detail_is_deterministic_and_names_a_bad_size() {
        let h = head();
        let albedo = HeadAlbedo::new(h);
        let size = 512;
        let covered = coverage(&albedo, FACE_TILE, size);
        let neutral = neutral_mm(h, &crate::dataset::ict::gaussians(5, 100));
        let a = albedo.subject(5, 0, &neutral).texture(FACE_TILE, size).unwrap();
        let (ours, variance) = fine_band(&a, &covered);
        let again = albedo.subject(5, 0, &neutral).texture(FACE_TILE, size).unwrap();
        assert!(a == again, "same seed and subject, different texture");
        let other = albedo.subject(5, 1, &neutral).texture(FACE_TILE, size).unwrap();
        assert!(a != other);
        // Today's procedural texture at the same size.
        let rig = crate::synth::Rig::new(std::sync::Arc::new(crate::synth::Template::new(2_000).unwrap()), crate::synth::Identity::random(5, 0));
        let srgb = crate::synth::texture::IdentityTexture::new(&rig, size).unwrap().render(&rig, &rig.drives(&[0.0; 23]));
        let procedural = crate::io::image::from_srgb8(size, size, &srgb).unwrap();
        let (theirs, _) = fine_band(&procedural, &vec![true; size * size]);
        println!("finest band at {size}²: ICT head {ours:.3e} ({:.1} % of its variance), procedural {theirs:.3e}", 100.0 * ours / variance);
        assert!(ours > 2.0 * theirs && ours > 0.05 * variance, "finest band: ICT {ours} (variance {variance}), procedural {theirs}");
        let e = albedo.subject(5, 0, &neutral).texture(FACE_TILE, 2).unwrap_err().to_string();
        assert!(e.contains("texture_size") && e.contains('2'), "{e}");
    }

    #[test]
    fn skin_model_spans_the_human_range() {
        let palest = skin_reflectance(0.0, 0.5);
        let darkest = skin_reflectance(1.0, 0.5);
        assert!((0.6..0.75).contains(&palest[0]) && (0.05..0.08).contains(&darkest[0]), "{palest:?} {darkest:?}");
        let light = skin_reflectance(0.1, 0.5);
        assert!((light[0] - 0.54).abs() < 0.01 && (light[1] - 0.30).abs() < 0.01 && (light[2] - 0.22).abs() < 0.01, "{light:?}");
        let blood = skin_reflectance(0.3, 1.0);
        let pale = skin_reflectance(0.3, 0.5);
        assert!(blood[0] / blood[1] > 1.2 * pale[0] / pale[1]);
    }
}
