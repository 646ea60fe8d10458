//! Identities: named shape parameters, appearance and asymmetry drawn from a seed, and the
//! anatomy they imply (feature heights and widths, jaw condyles, eyeball centres) that shapes the
//! neutral face and places the rig's pivots. Parameters act nonlinearly: they move features along
//! monotone splines, change profiles and bend the surface, not only scale it.

use super::curve::{bump, smoothstep, Spline};
use super::expressions::Onsets;
use super::random::{derive, Rng, WaveField};
use super::template::{Side, Template, EYE_T, MOUTH_T};
use serde::{Deserialize, Serialize};

/// Names of the continuous shape parameters (each a clipped standard normal).
pub const SHAPE_PARAMETERS: [&str; 19] = [
    "face_length",
    "face_width",
    "jaw_width",
    "chin_protrusion",
    "chin_height",
    "cheekbones",
    "nose_length",
    "nose_width",
    "nose_bridge",
    "nose_tip",
    "eye_spacing",
    "eye_size",
    "eye_depth",
    "lip_fullness",
    "mouth_width",
    "brow_ridge",
    "forehead_slope",
    "fullness",
    "expressiveness",
];

/// Index of a shape parameter by name.
pub fn shape_index(name: &str) -> Option<usize> {
    SHAPE_PARAMETERS.iter().position(|&n| n == name)
}

/// Skin and hair colour parameters, all in [0, 1] except where noted.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Appearance {
    /// Melanin: 0 very light, 1 very dark skin.
    pub melanin: f32,
    /// Haemoglobin (clipped normal): redness of the skin.
    pub redness: f32,
    /// Density of freckles.
    pub freckles: f32,
    /// Darkness of brow hair.
    pub brow_darkness: f32,
    /// Lip tint (clipped normal).
    pub lip_tint: f32,
    /// Number of moles.
    pub moles: u32,
}

/// Left-right differences in mm (right side gets −½, left side +½ of each).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Asymmetry {
    pub eye_height: f32,
    pub mouth_corner: f32,
    pub nose_deviation: f32,
    pub brow_height: f32,
}

/// The per-identity surface-detail field: `waves` random plane waves with wavelengths in
/// [`DETAIL_WAVELENGTHS`] and an RMS of about `rms_mm` on the front of the face. It is fine
/// structure of a single face (no low-dimensional identity code holds it), so it sets the
/// identity floor of every model: the quality bar's default keeps that floor under 0.1 mm for a
/// PCA-32 identity (docs/synth.md).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detail {
    pub rms_mm: f32,
    pub waves: usize,
}

/// Shortest and longest wavelength (mm) of the surface-detail waves.
pub const DETAIL_WAVELENGTHS: (f32, f32) = (25.0, 90.0);

impl Default for Detail {
    /// The quality bar's: PCA-32 holds held-out neutrals to ≤ 0.1 mm RMS per vertex with it
    /// (measured in docs/synth.md; generator version 1 had 0.6 mm, 87 % of the bar's error).
    fn default() -> Self {
        Detail { rms_mm: DEFAULT_DETAIL_RMS_MM, waves: 14 }
    }
}

/// See [`Detail::default`].
pub const DEFAULT_DETAIL_RMS_MM: f32 = 0.05;

/// One subject's ground-truth identity.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Identity {
    /// Values of [`SHAPE_PARAMETERS`], in that order.
    pub shape: Vec<f32>,
    pub appearance: Appearance,
    pub asymmetry: Asymmetry,
    /// Seed of the smooth surface detail field and of skin detail (freckles, pores, moles).
    pub detail_seed: u64,
    /// Amplitude and structure of the surface detail field.
    pub detail: Detail,
}

impl Identity {
    /// Subject `index` of the database generated from `seed`.
    pub fn random(seed: u64, index: usize) -> Self {
        let mut rng = Rng::new(derive(seed, "identity", index as u64));
        let shape = SHAPE_PARAMETERS.iter().map(|_| rng.clipped_normal(2.5)).collect();
        let appearance = Appearance {
            melanin: rng.uniform().powf(1.3),
            redness: rng.clipped_normal(2.0),
            freckles: (rng.uniform() - 0.45).max(0.0) / 0.55,
            brow_darkness: rng.range(0.3, 1.0),
            lip_tint: rng.clipped_normal(2.0),
            moles: rng.below(7) as u32,
        };
        let asymmetry = Asymmetry {
            eye_height: rng.clipped_normal(2.0) * 1.2,
            mouth_corner: rng.clipped_normal(2.0) * 1.0,
            nose_deviation: rng.clipped_normal(2.0) * 1.0,
            brow_height: rng.clipped_normal(2.0) * 1.5,
        };
        Identity { shape, appearance, asymmetry, detail_seed: derive(seed, "detail", index as u64), detail: Detail::default() }
    }

    /// The average face: every shape parameter 0, medium skin, no asymmetry.
    pub fn average() -> Self {
        Identity {
            shape: vec![0.0; SHAPE_PARAMETERS.len()],
            appearance: Appearance { melanin: 0.35, redness: 0.0, freckles: 0.0, brow_darkness: 0.7, lip_tint: 0.0, moles: 0 },
            asymmetry: Asymmetry { eye_height: 0.0, mouth_corner: 0.0, nose_deviation: 0.0, brow_height: 0.0 },
            detail_seed: 0,
            detail: Detail::default(),
        }
    }

    /// The named shape parameter (0 when absent).
    pub fn p(&self, name: &str) -> f32 {
        shape_index(name).and_then(|i| self.shape.get(i)).copied().unwrap_or(0.0)
    }
}

/// What an identity implies in millimetres: feature positions, pivots and extents.
#[derive(Clone, Debug)]
pub struct Anatomy {
    y_of_t: Spline,
    half_width_of_t: Spline,
    depth_of_t: Spline,
    /// θ(s) on the eye row and on the mouth row; blended in between.
    theta_eyes: Spline,
    theta_mouth: Spline,
    detail: WaveField,
    pub nose_base_y: f32,
    pub mouth_y: f32,
    pub mouth_half_width: f32,
    pub chin_y: f32,
    pub eye_y: f32,
    pub brow_y: f32,
    pub top_y: f32,
    /// x of the eye corners (inner, outer) of the subject's left eye; the right is mirrored.
    pub eye_inner_x: f32,
    pub eye_outer_x: f32,
    /// Half heights of the eye opening: upper lid above, lower lid below the eye line.
    pub lid_upper_open: f32,
    pub lid_lower_open: f32,
    pub eyeball_radius: f32,
    /// Eyeball centres, subject's right then left.
    pub eyeball: [[f32; 3]; 2],
    /// Jaw hinge: midpoint of the condyles (the hinge axis is x).
    pub condyle: [f32; 3],
    /// Centre of the cylinder the mouth corners slide around.
    pub mouth_arc_center: [f32; 3],
    /// Front z of the face at the mouth corners.
    pub mouth_z: f32,
    /// Centre of the skull arc the brows slide along.
    pub skull_center: [f32; 3],
    pub face_half_width: f32,
    /// Scales expression amplitudes.
    pub expressiveness: f32,
    pub alar_half_width: f32,
    pub nose_tip_y: f32,
    pub nose_tip_height: f32,
    pub lip_fullness: f32,
    /// Where this face's expressions change character.
    pub onsets: Onsets,
}

/// Knot parameters t of the vertical map; the mouth and eye rows come from the template.
fn t_knots(template: &Template) -> [f32; 7] {
    [0.0, 0.10, template.mouth.t, 0.40, template.eyes[0].t, 0.67, 1.0]
}

const THETA_MAX: f32 = 1.75;

impl Anatomy {
    pub fn new(id: &Identity, template: &Template) -> Self {
        let p = |n: &str| id.p(n);
        let lower = 68.0 * (1.0 + 0.06 * p("face_length")) * (1.0 + 0.05 * p("chin_height"));
        let mouth_y = -lower * (0.33 + 0.025 * p("chin_height"));
        let chin_y = -lower;
        let eye_y = 46.0 * (1.0 + 0.07 * p("nose_length"));
        let brow_y = eye_y + 18.0 + 2.0 * p("brow_ridge");
        let top_y = brow_y + 62.0 * (1.0 + 0.07 * p("face_length"));
        let y_knots = [chin_y - 30.0, chin_y, mouth_y, 0.0, eye_y, brow_y, top_y];
        let tk = t_knots(template);
        let y_of_t = Spline::new(&tk, &y_knots, true);

        let fw = 1.0 + 0.05 * p("face_width");
        let jw = 1.0 + 0.07 * p("jaw_width");
        let full = 1.0 + 0.04 * p("fullness");
        let cheek = 1.0 + 0.03 * p("cheekbones");
        let half_width = [50.0 * full, 44.0 * jw * full, 60.0 * jw * full, 70.0 * cheek, 72.0, 71.0, 62.0].map(|w| w * fw);
        let depth = [62.0, 84.0 + 3.0 * p("chin_protrusion"), 95.0, 100.0, 97.0, 97.0, 84.0 - 4.0 * p("forehead_slope")];
        let half_width_of_t = Spline::new(&tk, &half_width, false);
        let depth_of_t = Spline::new(&tk, &depth, false);

        let eye_inner_x = 15.5 + 2.0 * p("eye_spacing");
        let eye_width = 28.0 * (1.0 + 0.06 * p("eye_size"));
        let eye_outer_x = eye_inner_x + eye_width;
        let mouth_half_width = 24.0 * (1.0 + 0.07 * p("mouth_width"));
        let a_eye = half_width_of_t.at(template.eyes[0].t);
        let a_mouth = half_width_of_t.at(template.mouth.t);
        let (e0, e1) = (template.eyes[1].s0, template.eyes[1].s1);
        let (ti, to) = ((eye_inner_x / a_eye).asin(), (eye_outer_x / a_eye).asin());
        let theta_eyes = Spline::new(&[-1.0, -e1, -e0, 0.0, e0, e1, 1.0], &[-THETA_MAX, -to, -ti, 0.0, ti, to, THETA_MAX], true);
        let ms = template.mouth.s1;
        let tm = (mouth_half_width / a_mouth).asin();
        let theta_mouth = Spline::new(&[-1.0, -ms, 0.0, ms, 1.0], &[-THETA_MAX, -tm, 0.0, tm, THETA_MAX], true);

        let eyeball_radius = 12.0 * (1.0 + 0.03 * p("eye_size"));
        let lid_upper_open = 5.0 * (1.0 + 0.1 * p("eye_size"));
        let lid_lower_open = 3.2 * (1.0 + 0.08 * p("eye_size"));
        let expressiveness = (1.0 + 0.15 * p("expressiveness")).max(0.5);
        let mut anatomy = Anatomy {
            y_of_t,
            half_width_of_t,
            depth_of_t,
            theta_eyes,
            theta_mouth,
            detail: WaveField::new(id.detail_seed, id.detail.waves, DETAIL_WAVELENGTHS.0, DETAIL_WAVELENGTHS.1, id.detail.rms_mm),
            nose_base_y: 0.0,
            mouth_y,
            mouth_half_width,
            chin_y,
            eye_y,
            brow_y,
            top_y,
            eye_inner_x,
            eye_outer_x,
            lid_upper_open,
            lid_lower_open,
            eyeball_radius,
            eyeball: [[0.0; 3]; 2],
            condyle: [0.0; 3],
            mouth_arc_center: [0.0; 3],
            mouth_z: 0.0,
            skull_center: [0.0; 3],
            face_half_width: 70.0 * fw,
            expressiveness,
            alar_half_width: 17.0 * (1.0 + 0.08 * p("nose_width")),
            nose_tip_y: 7.0 + 1.5 * p("nose_tip"),
            nose_tip_height: 22.0 + 2.5 * p("nose_tip") + 1.0 * p("nose_length"),
            lip_fullness: p("lip_fullness"),
            onsets: Onsets::from_shape(
                p("lip_fullness"),
                (p("face_length") + p("chin_height")) / std::f32::consts::SQRT_2,
                (p("eye_size") - p("eye_depth")) / std::f32::consts::SQRT_2,
                p("fullness"),
                p("jaw_width"),
                p("mouth_width"),
            ),
        };
        // Pivots follow the anatomy: the eyeball sits behind the lids, the condyles in front of the
        // ears at about the height of the nose base, the mouth corners on a cylinder whose radius
        // follows the face width.
        for (k, sign) in [(0usize, -1.0f32), (1, 1.0)] {
            let x = sign * 0.5 * (eye_inner_x + eye_outer_x);
            let y = eye_y + sign * 0.5 * id.asymmetry.eye_height;
            let front = anatomy.base_z(x, template.eyes[0].t) + anatomy.face_z(id, x, y, None);
            anatomy.eyeball[k] = [x, y, front + 1.5 - eyeball_radius];
        }
        let depth_mouth = anatomy.depth_of_t.at(template.mouth.t);
        anatomy.condyle = [0.0, 0.35 * mouth_y + 6.0, -0.28 * depth_mouth];
        anatomy.mouth_z = anatomy.base_z(mouth_half_width, template.mouth.t) + anatomy.face_z(id, mouth_half_width, mouth_y, None);
        anatomy.mouth_arc_center = [0.0, mouth_y, anatomy.mouth_z - 0.9 * a_mouth];
        anatomy.skull_center = [0.0, eye_y - 10.0, -0.5 * anatomy.depth_of_t.at(0.67)];
        anatomy
    }

    /// θ (azimuth) and y of parameter (s, t) before the eye openings.
    fn theta(&self, s: f32, t: f32) -> f32 {
        let w = 1.0 - smoothstep(MOUTH_T + 0.02, EYE_T - 0.02, t);
        (1.0 - w) * self.theta_eyes.at(s) + w * self.theta_mouth.at(s)
    }

    /// Front-of-face z offset of the features at (x, y); `eyes` blends in the eyeball surface.
    fn face_z(&self, id: &Identity, x: f32, y: f32, eye_base: Option<f32>) -> f32 {
        let p = |n: &str| id.p(n);
        let ax = x.abs();
        let side = x.signum();
        let mut z = 0.0;
        // Nose: a ridge from the nasion to the tip, its profile bent by bridge and tip parameters.
        let u = (y - self.nose_base_y) / (self.eye_y - self.nose_base_y);
        let nx = x - id.asymmetry.nose_deviation * u.clamp(0.0, 1.0);
        let hump = 1.5 * p("nose_bridge");
        let nasion = 6.5 + 1.3 * p("nose_bridge");
        let tip_u = self.nose_tip_y / self.eye_y;
        let profile = Spline::new(
            &[-0.16, 0.0, tip_u, 0.55, 1.0, 1.2],
            &[0.0, 10.0, self.nose_tip_height, 0.5 * (self.nose_tip_height + nasion) + hump, nasion, 0.5 * nasion],
            false,
        );
        if (-0.16..1.2).contains(&u) {
            let width = 8.0 + 6.0 * (1.0 - u.clamp(0.0, 1.0)) * (self.alar_half_width / 17.0);
            let across = (1.0 - (nx / width).powi(2)).max(0.0);
            z += profile.at(u).max(0.0) * across * across;
        }
        z += 5.0 * bump(ax - (self.alar_half_width - 4.0), y - 4.0, 5.0, 5.0);
        // Eye sockets and brow ridge.
        let eye_x = 0.5 * (self.eye_inner_x + self.eye_outer_x);
        let eye_y = self.eye_y + side * 0.5 * id.asymmetry.eye_height;
        z -= (6.0 + 1.5 * p("eye_depth")) * bump(ax - eye_x, y - eye_y, 20.0, 13.0);
        let brow_y = self.brow_y + side * 0.5 * id.asymmetry.brow_height;
        z += (4.0 + 1.5 * p("brow_ridge")) * bump(x, 0.0, 55.0, 1.0) * bump(0.0, y - (brow_y - 4.0), 1.0, 9.0);
        z += 2.0 * bump(x, y - (self.eye_y + 9.0), 10.0, 8.0);
        // Cheekbones and cheek fullness.
        z += (3.5 + 1.5 * p("cheekbones")) * bump(ax - 44.0, y - 12.0, 14.0, 11.0);
        z += (1.5 + 1.5 * p("fullness")) * bump(ax - 38.0, y - (self.mouth_y + 2.0), 18.0, 16.0);
        // Lips: vermilion bulges above and below the mouth line, corners inset.
        let mw = self.mouth_half_width;
        let corner_y = self.mouth_y + side * 0.5 * id.asymmetry.mouth_corner * (ax / mw).min(1.0);
        let lip_mask = (1.0 - (x / mw).powi(2)).max(0.0).powf(0.7);
        z += (4.0 + 1.2 * self.lip_fullness) * lip_mask * bump(0.0, y - (corner_y + 4.0), 1.0, 4.5);
        z += (4.5 + 1.4 * self.lip_fullness) * lip_mask * bump(0.0, y - (corner_y - 5.0), 1.0, 5.0);
        z += 4.0 * bump(x, y - (self.mouth_y + 11.0), 20.0, 8.0);
        z -= 2.5 * bump(ax - mw, y - corner_y, 5.0, 5.0);
        // Chin and the groove above it.
        z += (4.0 + 2.0 * p("chin_protrusion")) * bump(x, y - (self.chin_y + 16.0), 17.0, 13.0);
        z -= 2.0 * bump(x, y - (self.mouth_y - 13.0), 18.0, 3.5);
        // Forehead slope bends the upper face back.
        if y > self.brow_y {
            z -= (1.0 + 0.3 * p("forehead_slope")) * 12.0 * ((y - self.brow_y) / 60.0).powi(2) * bump(x, 0.0, 55.0, 1.0);
        }
        z += self.detail.at(x, y);
        if let Some(base) = eye_base {
            // Lids lie on the eyeball: blend towards the sphere near the eye.
            let k = (x > 0.0) as usize;
            let c = self.eyeball[k];
            let (dx, dy) = (x - c[0], y - c[1]);
            let r = (dx * dx + dy * dy).sqrt();
            let w = 1.0 - smoothstep(0.55 * self.eyeball_radius, 0.95 * self.eyeball_radius, r);
            if w > 0.0 {
                let sphere = c[2] + (self.eyeball_radius.powi(2) - r * r).max(0.0).sqrt();
                return (1.0 - w) * z + w * (sphere - base);
            }
        }
        z
    }

    /// The point the lids of eye `k` rotate about: on the eyeball's optical axis, one radius behind
    /// its centre, so lid vertices beside the eyeball (at the corners) are far from the hinge axis
    /// and closing angles stay well-conditioned.
    pub fn lid_pivot(&self, k: usize) -> [f32; 3] {
        let c = self.eyeball[k];
        [c[0], c[1], c[2] - self.eyeball_radius]
    }

    /// Face-plane position (x, y) in mm of parameter (s, t), without the eye openings: where
    /// albedo and texture detail are evaluated, so vertex colours and texels agree.
    pub fn face_xy(&self, s: f32, t: f32) -> [f32; 2] {
        [self.half_width_of_t.at(t) * self.theta(s, t).sin(), self.y_of_t.at(t)]
    }

    /// [`face_xy`](Self::face_xy) and [`skin_mm`](Self::skin_mm) on a grid (rows of `t`, columns
    /// of `s`), evaluating each spline once per row or column instead of once per point.
    pub fn grid_coordinates(&self, s: &[f32], t: &[f32]) -> Vec<([f32; 2], [f32; 2])> {
        let eyes: Vec<f32> = s.iter().map(|&v| self.theta_eyes.at(v)).collect();
        let mouth: Vec<f32> = s.iter().map(|&v| self.theta_mouth.at(v)).collect();
        let mut out = Vec::with_capacity(s.len() * t.len());
        for &tv in t {
            let w = 1.0 - smoothstep(MOUTH_T + 0.02, EYE_T - 0.02, tv);
            let (a, y) = (self.half_width_of_t.at(tv), self.y_of_t.at(tv));
            for (e, m) in eyes.iter().zip(&mouth) {
                let theta = (1.0 - w) * e + w * m;
                out.push(([a * theta.sin(), y], [a * theta, y]));
            }
        }
        out
    }

    /// Arc-length coordinates (mm around the head, mm up) of parameter (s, t): nearly isometric
    /// on the sides of the head too, where face-plane x stalls; fine skin detail lives here.
    pub fn skin_mm(&self, s: f32, t: f32) -> [f32; 2] {
        [self.half_width_of_t.at(t) * self.theta(s, t), self.y_of_t.at(t)]
    }

    /// z of the plain head (before features) at x on row t.
    fn base_z(&self, x: f32, t: f32) -> f32 {
        let a = self.half_width_of_t.at(t);
        self.depth_of_t.at(t) * (1.0 - (x / a).powi(2)).max(0.0).sqrt()
    }

    /// Vertical offset of the eye opening for a vertex at (s, t, side) with base height y.
    fn eye_opening(&self, template: &Template, s: f32, y: f32, side: Side, on_row: bool) -> f32 {
        for cut in &template.eyes {
            if s <= cut.s0 || s >= cut.s1 {
                continue;
            }
            let q = (s - cut.s0) / (cut.s1 - cut.s0);
            // Almond: the upper lid peaks nearer the inner corner.
            let inner_first = if cut.s0 > 0.0 { q } else { 1.0 - q };
            let profile = (std::f32::consts::PI * inner_first.powf(0.85)).sin().max(0.0).powf(0.7);
            let row_y = self.y_of_t.at(cut.t);
            let upper = if on_row { side != Side::Lower } else { y > row_y };
            let (h, reach) = if upper { (self.lid_upper_open, 3.2 * self.lid_upper_open) } else { (self.lid_lower_open, 3.2 * self.lid_lower_open) };
            let d = ((y - row_y).abs() / reach).min(1.0);
            let fall = (1.0 - d).powi(2);
            return if upper { h * profile * fall } else { -h * profile * fall };
        }
        0.0
    }

    /// The neutral face (feature-free when `features` is false: the plain head the neutral is
    /// checked against for folds).
    pub fn surface(&self, id: &Identity, template: &Template, features: bool) -> Vec<[f32; 3]> {
        (0..template.vertex_count())
            .map(|v| {
                let [s, t] = template.params[v];
                let on_row = template.cut_of(v).is_some();
                let y0 = self.y_of_t.at(t);
                let y = y0 + self.eye_opening(template, s, y0, template.side[v], on_row);
                let theta = self.theta(s, t);
                let a = self.half_width_of_t.at(t);
                let b = self.depth_of_t.at(t);
                let x = a * theta.sin();
                let front = theta.cos();
                let mut z = b * front;
                if features {
                    // Features live on the front of the face and fade out toward the ears.
                    z += smoothstep(0.0, 0.35, front) * self.face_z(id, x, y, Some(z));
                }
                [x, y, z]
            })
            .collect()
    }
}

/// The neutral mesh of `id` on `template`.
pub fn neutral(id: &Identity, template: &Template) -> Vec<[f32; 3]> {
    Anatomy::new(id, template).surface(id, template, true)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::flipped_or_degenerate;

    #[test]
    fn neutrals_are_finite_unfolded_and_vary_by_identity() {
        let t = Template::new(2_000).unwrap();
        let mut previous: Option<Vec<[f32; 3]>> = None;
        for s in 0..6 {
            let id = Identity::random(11, s);
            let a = Anatomy::new(&id, &t);
            let n = a.surface(&id, &t, true);
            assert!(n.iter().flatten().all(|v| v.is_finite()));
            let plain = a.surface(&id, &t, false);
            assert_eq!(flipped_or_degenerate(&plain, &n, &t.triangles, 0.05), 0, "subject {s} folds");
            if let Some(p) = previous {
                let d: f32 = p.iter().zip(&n).map(|(a, b)| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sum();
                assert!((d / n.len() as f32).sqrt() > 1.0, "identities barely differ");
            }
            previous = Some(n);
        }
    }

    #[test]
    fn lips_touch_and_eyes_are_open_at_neutral() {
        let t = Template::new(2_000).unwrap();
        let id = Identity::random(3, 0);
        let n = neutral(&id, &t);
        for (u, l) in t.mouth.upper.iter().zip(&t.mouth.lower) {
            let (a, b) = (n[*u as usize], n[*l as usize]);
            assert!((a[1] - b[1]).abs() < 1e-4 && (a[2] - b[2]).abs() < 1e-4, "lips apart at neutral");
        }
        for eye in &t.eyes {
            let mid = eye.upper.len() / 2;
            let gap = n[eye.upper[mid] as usize][1] - n[eye.lower[mid] as usize][1];
            assert!(gap > 4.0, "eye opening {gap} mm");
        }
    }

    #[test]
    fn a_parameter_moves_and_bends_features_nonlinearly() {
        // Doubling a parameter step does not double the displacement: the response is not linear.
        let t = Template::new(2_000).unwrap();
        let base = Identity::random(5, 0);
        let with = |k: f32| {
            let mut id = base.clone();
            for name in ["nose_length", "nose_bridge", "chin_height", "eye_spacing"] {
                id.shape[shape_index(name).unwrap()] = k;
            }
            neutral(&id, &t)
        };
        let (a, b, c) = (with(0.0), with(1.0), with(2.0));
        // Linear response would give c − b = b − a exactly.
        let second: f32 = (0..a.len()).map(|i| (0..3).map(|k| (c[i][k] - 2.0 * b[i][k] + a[i][k]).powi(2)).sum::<f32>()).sum::<f32>();
        let first: f32 = (0..a.len()).map(|i| (0..3).map(|k| (b[i][k] - a[i][k]).powi(2)).sum::<f32>()).sum::<f32>();
        // (0.03 while the 0.6 mm detail field, sampled where features moved, added its own.)
        assert!(second.sqrt() > 0.02 * first.sqrt(), "second difference {} vs first {}", second.sqrt(), first.sqrt());
    }
}
