//! The ground-truth face rig of one subject: a nonlinear deformer from blendweights to a mesh.
//! Jaw rotates about the condyles, lids about the eyeball centres, mouth corners and brows slide
//! along arcs around the face, lips compress with volume-preserving bulges; every pivot and
//! region extent comes from the subject's anatomy, so the same expression differs per identity.

use super::albedo;
use super::curve::{bump, compact, smoothstep};
use super::expressions::{check_blendweights, Drives};
use super::identity::{neutral, Anatomy, Identity};
use super::template::{Opening, Side, Template};
use crate::Result;
use std::sync::Arc;

/// Per-vertex influence of each deformer, computed once per subject from its neutral.
#[derive(Clone, Debug, Default)]
struct Regions {
    jaw: Vec<f32>,
    mouth: Vec<f32>,
    corner: [Vec<f32>; 2],
    cheek: Vec<f32>,
    upper_lip: Vec<f32>,
    lower_lip: Vec<f32>,
    lips: Vec<f32>,
    vermilion: Vec<f32>,
    puff: Vec<f32>,
    chin: Vec<f32>,
    nose_side: Vec<f32>,
    bridge: Vec<f32>,
    brow: Vec<f32>,
    brow_inner: Vec<f32>,
    forehead: Vec<f32>,
    /// Lid rotation (rad) at full closure for the upper and lower lid, and which eye (0/1).
    lid_upper: Vec<f32>,
    lid_lower: Vec<f32>,
    /// Change of distance from the eyeball axis at full closure, so closed lids meet exactly.
    lid_upper_dr: Vec<f32>,
    lid_lower_dr: Vec<f32>,
    eye: Vec<u8>,
    /// How much a vertex faces forward (0 at the sides and back of the head).
    front: Vec<f32>,
    /// Signed lip-roll weight: + upper lip, − lower lip, 0 off the lips and on the contact line.
    roll: Vec<f32>,
    /// Nasolabial fold, per side: weight along the fold line and signed distance from it (mm,
    /// + toward the cheek).
    fold: [Vec<f32>; 2],
    fold_s: [Vec<f32>; 2],
}

/// A mesh and its per-vertex linear albedo.
#[derive(Clone, Debug, PartialEq)]
pub struct Shape {
    pub positions: Vec<[f32; 3]>,
    pub albedo: Vec<[f32; 3]>,
}

/// One subject's rig.
#[derive(Clone, Debug)]
pub struct Rig {
    pub template: Arc<Template>,
    pub identity: Identity,
    pub anatomy: Anatomy,
    /// The neutral mesh (all-zero blendweights).
    pub neutral: Vec<[f32; 3]>,
    /// Per vertex: face-plane position (x, y) where albedo is evaluated, and the identity's albedo.
    pub face_xy: Vec<[f32; 2]>,
    pub identity_albedo: Vec<[f32; 3]>,
    regions: Regions,
}

/// Rotates `p` about the x-axis through `c`, adding `a` to the elevation atan2(y, z).
fn rotate_x(p: [f32; 3], c: [f32; 3], a: f32) -> [f32; 3] {
    let (dy, dz) = (p[1] - c[1], p[2] - c[2]);
    let (s, k) = a.sin_cos();
    [p[0], c[1] + dy * k + dz * s, c[2] - dy * s + dz * k]
}

/// Rotates `p` about the y-axis through `c`, adding `a` to the azimuth atan2(x, z).
fn rotate_y(p: [f32; 3], c: [f32; 3], a: f32) -> [f32; 3] {
    let (dx, dz) = (p[0] - c[0], p[2] - c[2]);
    let (s, k) = a.sin_cos();
    [c[0] + dx * k + dz * s, p[1], c[2] - dx * s + dz * k]
}

impl Rig {
    pub fn new(template: Arc<Template>, identity: Identity) -> Self {
        let anatomy = Anatomy::new(&identity, &template);
        let neutral = neutral(&identity, &template);
        let regions = Regions::new(&template, &anatomy, &neutral);
        let (face_xy, identity_albedo) = albedo::identity_albedo(&template, &identity, &anatomy);
        Rig { template, identity, anatomy, neutral, face_xy, identity_albedo, regions }
    }

    /// Mesh and albedo for any blendweight vector (one weight per [`super::EXPRESSIONS`] entry,
    /// clamped to the hard range [−1, 2]).
    pub fn evaluate(&self, blendweights: &[f32]) -> Result<Shape> {
        check_blendweights(blendweights)?;
        let drives = self.drives(blendweights);
        Ok(Shape { positions: self.deform(&drives), albedo: albedo::vertex_albedo(&self.face_xy, &self.identity_albedo, &self.anatomy, &drives) })
    }

    /// Only the mesh for `blendweights`.
    pub fn positions(&self, blendweights: &[f32]) -> Result<Vec<[f32; 3]>> {
        check_blendweights(blendweights)?;
        Ok(self.deform(&self.drives(blendweights)))
    }

    /// This face's muscle drives for `blendweights` (its own thresholds and onsets).
    pub fn drives(&self, blendweights: &[f32]) -> Drives {
        Drives::with_onsets(blendweights, &self.anatomy.onsets)
    }

    fn deform(&self, d: &Drives) -> Vec<[f32; 3]> {
        let deformer = Deformer::new(self, d);
        (0..self.neutral.len()).map(|i| deformer.vertex(i)).collect()
    }
}

/// One drive vector applied to a rig, vertex by vertex: every deformer in a fixed order (later
/// ones move the skin from where earlier ones put it).
#[derive(Clone, Copy)]
struct Deformer<'a> {
    neutral: &'a [[f32; 3]],
    a: &'a Anatomy,
    r: &'a Regions,
    d: &'a Drives,
    /// The identity's expressiveness, the mouth's half width, the arc the mouth slides along.
    e: f32,
    mw: f32,
    arc: [f32; 3],
    arc_radius: f32,
}

impl<'a> Deformer<'a> {
    fn new(rig: &'a Rig, d: &'a Drives) -> Self {
        let a = &rig.anatomy;
        let arc = a.mouth_arc_center;
        Deformer { neutral: &rig.neutral, a, r: &rig.regions, d, e: a.expressiveness, mw: a.mouth_half_width, arc, arc_radius: (a.mouth_z - arc[2]).max(20.0) }
    }

    fn vertex(&self, i: usize) -> [f32; 3] {
        let n0 = self.neutral[i];
        let p = self.mouth(n0, i, n0);
        let p = self.cheeks_and_nose(p, i, n0);
        let p = self.brows(p, i, n0);
        let p = self.lids(p, i);
        self.jaw(p, i, n0)
    }

    /// Mouth corners, lip thinning, parting, rolling and compression, the mouth's slide.
    fn mouth(&self, mut p: [f32; 3], i: usize, n0: [f32; 3]) -> [f32; 3] {
        let Deformer { a, r, d, e, arc, arc_radius, .. } = *self;
        // Mouth corners slide along the cheek cylinder (an arc), rising with the smile.
        for k in 0..2 {
            let w = r.corner[k][i];
            if w > 0.0 && (d.corner_pull[k] != 0.0 || d.corner_down[k] != 0.0) {
                let sign = if k == 0 { -1.0 } else { 1.0 };
                let travel = e * (11.0 * d.corner_pull[k] + 2.0 * d.corner_down[k]);
                p = rotate_y(p, arc, sign * w * travel / arc_radius);
                // The corner first slides sideways, then rises: up ∝ pull^1.5.
                p[1] += w * e * (6.5 * d.corner_pull[k].max(0.0).powf(1.5) - 5.5 * d.corner_down[k] + 1.5 * d.corner_pull[k].min(0.0));
                p[2] -= w * e * 1.5 * d.corner_down[k];
            }
        }
        // Lips thin toward the mouth line (stretch in a smile, pressing).
        let v = r.vermilion[i];
        if v > 0.0 && d.lip_thin != 0.0 {
            p[1] -= (n0[1] - a.mouth_y) * v * d.lip_thin.min(0.7);
            p[2] -= v * e * 3.0 * d.press.max(0.0);
        }
        // Lips part: upper lip up, lower lip down (the jaw adds its own rotation below).
        p[1] += r.upper_lip[i] * e * d.upper_lip_up - r.lower_lip[i] * e * d.lower_lip_down;
        p[2] += r.upper_lip[i] * 0.25 * d.upper_lip_up + r.lower_lip[i] * 0.3 * d.lower_lip_down;
        // The lips roll about their contact line (in when pressing, out in a funnel): a
        // rotation of a few mm radius, so half a roll is not half the displacement.
        if r.roll[i] != 0.0 && d.lip_roll != 0.0 {
            p = rotate_x(p, [0.0, a.mouth_y, p[2]], r.roll[i] * d.lip_roll);
        }
        // Compression toward the centre with a volume-preserving forward bulge.
        let l = r.lips[i];
        if l > 0.0 && (d.compress != 0.0 || d.protrude != 0.0) {
            let squeeze = (d.compress * l).clamp(-0.3, 0.6);
            p[0] = p[0] * (1.0 - squeeze) - squeeze * 0.0;
            let bulge = v.max(0.3 * l) * 5.0 * (1.0 / (1.0 - squeeze) - 1.0);
            p[2] += e * (l * d.protrude + bulge);
        }
        // The whole mouth slides around the face (mouth_left/right).
        if r.mouth[i] > 0.0 && d.mouth_shift != 0.0 {
            p = rotate_y(p, arc, r.mouth[i] * e * 12.0 * d.mouth_shift / arc_radius);
        }
        p
    }

    /// Cheek raise, puff, the nasolabial fold, chin raise, nose wrinkle.
    fn cheeks_and_nose(&self, mut p: [f32; 3], i: usize, n0: [f32; 3]) -> [f32; 3] {
        let Deformer { a, r, d, e, mw, .. } = *self;
        // Cheeks rise and bunch forward; puff bulges outward along the surface normal.
        if r.cheek[i] > 0.0 && d.cheek_raise != 0.0 {
            let c = r.cheek[i] * e * d.cheek_raise;
            p[1] += 4.0 * c;
            p[2] += 2.5 * c * c.abs().sqrt().min(1.5);
        }
        // The puff's air pocket sits in the skull, not in the skin: its extent is taken
        // where the skin is now, so a puff over a smile or a shifted mouth bulges other
        // skin than a puff alone.
        // A little air fills the pocket's centre; more spreads it toward the jaw and eyes.
        let spread = 0.65 + 0.35 * d.puff.clamp(0.0, 1.25);
        let puff_here = compact(p[0].abs() - 0.9 * mw - 18.0, p[1] - a.mouth_y - 6.0, 26.0 * spread, 26.0 * spread) * r.front[i];
        if puff_here > 0.0 && d.puff != 0.0 {
            let amount = puff_here * e * 10.0 * d.puff;
            let nx = (n0[0] / 10.0).tanh() * 0.65;
            p[0] += nx * amount;
            p[2] += 0.76 * amount;
        }
        // The nasolabial fold deepens and slides toward the mouth as the cheek bunches: a
        // travelling ridge, which no fixed blendshape direction can follow.
        for k in 0..2 {
            let (w, pull) = (r.fold[k][i], d.corner_pull[k].max(0.0));
            if w > 0.0 && pull > 0.0 {
                let s = r.fold_s[k][i] - (3.0 - 4.0 * pull.min(1.5));
                let profile = (-((s - 3.0) / 4.0).powi(2)).exp() - 0.6 * (-((s + 1.5) / 2.0).powi(2)).exp();
                p[2] += w * e * 2.6 * pull.powf(1.2) * profile;
            }
        }
        if r.chin[i] > 0.0 && d.chin_raise != 0.0 {
            p[1] += r.chin[i] * e * 3.0 * d.chin_raise;
            p[2] += r.chin[i] * e * 1.5 * d.chin_raise;
        }
        // Nose wrinkle: nose sides lift, bridge skin folds.
        if d.nose_wrinkle != 0.0 {
            p[1] += r.nose_side[i] * e * 4.5 * d.nose_wrinkle;
            p[2] += r.nose_side[i] * e * 1.0 * d.nose_wrinkle.max(0.0);
            p[2] += r.bridge[i] * 0.9 * d.nose_wrinkle.max(0.0) * ((n0[1] - 0.6 * a.eye_y) / 3.5).sin();
        }
        p
    }

    /// Brow raise and frown, forehead wrinkles, frown lines.
    fn brows(&self, mut p: [f32; 3], i: usize, n0: [f32; 3]) -> [f32; 3] {
        let Deformer { a, r, d, e, .. } = *self;
        // Brows slide along the skull (rotation about its centre); forehead wrinkles
        // grow faster than linearly with the raise.
        let b = r.brow[i];
        let inner = r.brow_inner[i];
        if b > 0.0 || inner > 0.0 {
            let angle = e * (0.085 * d.brow_up * b - 0.045 * d.brow_down * b + 0.085 * d.brow_inner * inner);
            if angle != 0.0 {
                p = rotate_x(p, a.skull_center, angle);
            }
            if d.brow_down != 0.0 {
                p[0] -= (n0[0] / 8.0).tanh() * b * e * 2.5 * d.brow_down * (1.0 - (n0[0].abs() / 60.0).min(1.0));
                p[2] += b * 1.5 * d.brow_down.max(0.0);
            }
        }
        let f = r.forehead[i];
        // Forehead wrinkles deepen faster than the raise and ride up with the compressed
        // skin; frown lines between the brows gather toward the midline.
        if f > 0.0 && d.brow_up > 0.0 {
            p[2] += f * 1.1 * d.brow_up.powf(1.5) * (std::f32::consts::TAU * (n0[1] - a.brow_y - 3.5 * d.brow_up) / 11.0).sin();
        }
        if inner > 0.0 && d.brow_down > 0.0 {
            let glabella = inner * compact(n0[0], 0.0, 16.0, 1.0);
            p[2] -= glabella * 0.9 * d.brow_down * (std::f32::consts::TAU * (n0[0].abs() - 2.0 * d.brow_down.min(1.5)) / 9.0).cos().max(0.0);
        }
        p
    }

    /// Lids closing about the eyeball centre.
    fn lids(&self, mut p: [f32; 3], i: usize) -> [f32; 3] {
        let Deformer { a, r, d, .. } = *self;
        // Lids rotate about the eyeball centre toward the meeting line.
        let lid = d.upper_lid * r.lid_upper[i] + d.lower_lid * r.lid_lower[i];
        if lid != 0.0 {
            let c = a.lid_pivot(r.eye[i] as usize);
            p = rotate_x(p, c, lid);
            let dr = d.upper_lid * r.lid_upper_dr[i] + d.lower_lid * r.lid_lower_dr[i];
            let rho = (p[1] - c[1]).hypot(p[2] - c[2]).max(1e-3);
            let k = (rho + dr).max(0.1 * rho) / rho;
            p[1] = c[1] + (p[1] - c[1]) * k;
            p[2] = c[2] + (p[2] - c[2]) * k;
        }
        p
    }

    /// The jaw's hinge, glide and sideways turn, and the lips' seal.
    fn jaw(&self, mut p: [f32; 3], i: usize, n0: [f32; 3]) -> [f32; 3] {
        let Deformer { a, r, d, e, mw, .. } = *self;
        // The jaw carries everything on it: hinge about the condyles, then sideways.
        let j = r.jaw[i];
        if j > 0.0 {
            let before_jaw = p;
            if d.jaw_angle != 0.0 {
                p = rotate_x(p, a.condyle, -j * d.jaw_angle * e.sqrt());
                // Hinge, then glide: past about a third of its range the jaw stops
                // only rotating and the condyles slide forward out of their sockets.
                let glide = smoothstep(a.onsets.glide.0, a.onsets.glide.1, d.jaw_angle);
                p[1] -= j * 3.5 * glide;
                p[2] += j * 7.0 * glide;
            }
            if d.jaw_side != 0.0 {
                // Skin near the mouth corners follows a sideways jaw less than the chin.
                p = rotate_y(p, a.condyle, j * j * d.jaw_side);
            }
            // Closed lips stick: a small jaw drop stretches the lower lip instead of
            // parting the lips, until the seal breaks; pressed lips hold much longer.
            // Where the seal breaks follows the lips' thickness (`Onsets`).
            let (seal_break, press_break) = (a.onsets.seal_break, a.onsets.press_break);
            let seal = (0.8 * (1.0 - smoothstep(seal_break.0, seal_break.1, d.jaw_angle))).max(d.press.clamp(0.0, 1.0) * (1.0 - smoothstep(press_break.0, press_break.1, d.jaw_angle)));
            let stick = r.lower_lip[i] * (-(n0[0] / (0.6 * mw)).powi(2)).exp() * seal;
            if stick > 0.0 {
                for c in 0..3 {
                    p[c] += 0.9 * stick * (before_jaw[c] - p[c]);
                }
            }
        }
        p
    }
}

impl Regions {
    fn new(t: &Template, a: &Anatomy, neutral: &[[f32; 3]]) -> Self {
        let mut r = Regions::zeroed(neutral.len());
        for i in 0..neutral.len() {
            r.set_vertex(i, t, a, neutral);
        }
        r.set_lids(t, a, neutral);
        r
    }

    /// Every influence zero, for `n` vertices.
    fn zeroed(n: usize) -> Self {
        Regions {
            jaw: vec![0.0; n],
            mouth: vec![0.0; n],
            corner: [vec![0.0; n], vec![0.0; n]],
            cheek: vec![0.0; n],
            upper_lip: vec![0.0; n],
            lower_lip: vec![0.0; n],
            lips: vec![0.0; n],
            vermilion: vec![0.0; n],
            puff: vec![0.0; n],
            chin: vec![0.0; n],
            nose_side: vec![0.0; n],
            bridge: vec![0.0; n],
            brow: vec![0.0; n],
            brow_inner: vec![0.0; n],
            forehead: vec![0.0; n],
            lid_upper: vec![0.0; n],
            lid_lower: vec![0.0; n],
            lid_upper_dr: vec![0.0; n],
            lid_lower_dr: vec![0.0; n],
            eye: vec![0; n],
            front: vec![0.0; n],
            roll: vec![0.0; n],
            fold: [vec![0.0; n], vec![0.0; n]],
            fold_s: [vec![0.0; n], vec![0.0; n]],
        }
    }

    /// The influences of vertex `i` from where it sits on the neutral.
    fn set_vertex(&mut self, i: usize, t: &Template, a: &Anatomy, neutral: &[[f32; 3]]) {
        let r = self;
        let mw = a.mouth_half_width;
        let my = a.mouth_y;
        let mouth_t = t.mouth.t;
        let [x, y, z] = neutral[i];
        let ax = x.abs();
        let [_, pt] = t.params[i];
        let front = smoothstep(-0.1, 0.5, z / a.face_half_width.max(1.0));
        // Below or above the mouth line, decided by topology so the lips separate cleanly.
        let on_mouth = t.cut_of(i).is_some_and(|c| c.opening == Opening::Mouth);
        let lower_side = (on_mouth && t.side[i] == Side::Lower) || (!on_mouth && pt < mouth_t - 1e-6);
        let on_line = on_mouth && t.side[i] == Side::None;
        // Near the corners the lips blend into each other (the corner itself moves half), so
        // the jaw's weight has no jump there at any resolution.
        let prox = smoothstep(mw - 9.0, mw, ax);
        let inner = if on_line {
            0.5
        } else if lower_side {
            1.0 - 0.5 * prox * (1.0 - smoothstep(0.0, 10.0, my - y))
        } else {
            0.5 * prox * (1.0 - smoothstep(0.0, 10.0, y - my))
        };
        // Lateral of the corners the hinge line rises toward the ear.
        let hinge_y = my + (ax - mw).max(0.0) * 0.75;
        let band = smoothstep(hinge_y + 14.0, hinge_y - 10.0, y);
        let c = smoothstep(mw - 3.0, mw + 10.0, ax);
        r.jaw[i] = ((1.0 - c) * inner + c * band) * smoothstep(a.condyle[1] + 5.0, a.condyle[1] - 15.0, y).max(inner * (1.0 - c));
        r.mouth[i] = compact(x, y - my, 2.1 * mw, 30.0) * front;
        for (k, sign) in [(0usize, -1.0f32), (1, 1.0)] {
            let corner = compact(x - sign * mw, y - my, 1.3 * mw, 22.0) + 0.6 * compact(x - sign * 1.5 * mw, y - my - 10.0, 1.0 * mw, 25.0);
            // Toward the other corner the pull fades (both lips follow the corner halfway).
            r.corner[k][i] = (corner.min(1.0) * smoothstep(-0.8 * mw, 0.4 * mw, sign * x)) * front;
        }
        r.cheek[i] = compact(ax - 40.0, y - 4.0, 24.0, 20.0) * front;
        let lip_mask = (1.0 - (x / (1.05 * mw)).powi(2)).max(0.0);
        let up_fall = 1.0 - smoothstep(0.0, 16.0, y - my);
        let down_fall = 1.0 - smoothstep(0.0, 22.0, my - y);
        r.upper_lip[i] = if lower_side || on_line { 0.0 } else { lip_mask * up_fall };
        r.lower_lip[i] = if lower_side { lip_mask * down_fall } else { 0.0 };
        r.lips[i] = compact(x, y - my, 1.6 * mw, 20.0) * front;
        r.vermilion[i] = lip_mask.sqrt() * compact(0.0, y - my, 1.0, 11.0);
        r.front[i] = front;
        // The roll fades out well before the corners, where the two lips meet at an angle
        // and rolling them in opposite senses would cross them.
        let roll = lip_mask.powi(2) * compact(0.0, y - my, 1.0, 11.0) * front;
        r.roll[i] = if on_line { 0.0 } else if lower_side { -roll } else { roll };
        // The fold runs from beside the nose wing to below and beyond the mouth corner.
        for (k, sign) in [(0usize, -1.0f32), (1, 1.0)] {
            let (ax0, ay0) = (sign * (a.alar_half_width + 3.0), a.nose_base_y + 2.0);
            let (dx, dy) = (sign * (mw + 10.0) - ax0, my - 10.0 - ay0);
            let len2 = dx * dx + dy * dy;
            let t_along = ((x - ax0) * dx + (y - ay0) * dy) / len2;
            // Perpendicular distance, + away from the midline.
            let s = ((x - ax0) * dy - (y - ay0) * dx) / len2.sqrt() * if sign * dy < 0.0 { -1.0 } else { 1.0 };
            let along = smoothstep(-0.15, 0.1, t_along) * (1.0 - smoothstep(0.8, 1.1, t_along));
            r.fold[k][i] = along * compact(s, 0.0, 18.0, 1.0) * front;
            r.fold_s[k][i] = s;
        }
        r.puff[i] = compact(ax - 0.9 * mw - 18.0, y - my - 6.0, 26.0, 26.0) * front;
        r.chin[i] = compact(x, y - (a.chin_y + 18.0), 22.0, 18.0);
        r.nose_side[i] = compact(ax - 11.0, y - 14.0, 10.0, 14.0);
        r.bridge[i] = compact(x, y - 0.6 * a.eye_y, 12.0, 0.35 * a.eye_y);
        // The brows' influence fades over the upper lid, so skin between brow and lid
        // stretches or folds gradually.
        let above_lids = smoothstep(a.eye_y + a.lid_upper_open + 1.0, a.eye_y + 22.0, y);
        r.brow[i] = compact(x, y - a.brow_y, 68.0, 30.0) * above_lids * front;
        r.brow_inner[i] = compact(x, y - a.brow_y, 28.0, 26.0) * above_lids * front;
        r.forehead[i] = compact(x, y - (a.brow_y + 28.0), 50.0, 22.0) * front;
        let _ = bump;
    }

    /// Lids: per eye column, the rotation and radial change that bring each lid to the
    /// meeting line (both lid rows end at the same elevation and distance from the axis).
    fn set_lids(&mut self, t: &Template, a: &Anatomy, neutral: &[[f32; 3]]) {
        let r = self;
        for (k, cut) in t.eyes.iter().enumerate() {
            let c = a.lid_pivot(k);
            let polar = |p: [f32; 3]| ((p[1] - c[1]).atan2(p[2] - c[2]), (p[1] - c[1]).hypot(p[2] - c[2]));
            for (m, (&u, &l)) in cut.upper.iter().zip(&cut.lower).enumerate() {
                let column = cut.first_column + 1 + m;
                let (pu, pl) = (neutral[u as usize], neutral[l as usize]);
                let ((eu, ru), (el, rl)) = (polar(pu), polar(pl));
                let (meet, meet_r) = (el + 0.3 * (eu - el), rl + 0.3 * (ru - rl));
                // Every vertex of this column near the eye follows its lid with a falloff.
                for row in 0..t.rows {
                    let mut column_vertices = vec![(t.grid_vertex(column, row), row > cut.row || row == cut.row)];
                    if row == cut.row {
                        column_vertices.push((l, false));
                    }
                    for (v, upper) in column_vertices {
                        let vi = v as usize;
                        let p = neutral[vi];
                        let w = if upper { 1.0 - smoothstep(0.0, 11.0, p[1] - pu[1]) } else { 1.0 - smoothstep(0.0, 7.0, pl[1] - p[1]) };
                        if upper {
                            r.lid_upper[vi] = (meet - eu) * w;
                            r.lid_upper_dr[vi] = (meet_r - ru) * w;
                        } else {
                            r.lid_lower[vi] = (meet - el) * w;
                            r.lid_lower_dr[vi] = (meet_r - rl) * w;
                        }
                        r.eye[vi] = k as u8;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::expressions::{expression_index, one_hot, EXPRESSIONS};
    use super::*;
    use crate::mesh::flipped_or_degenerate;

    fn rig(seed: u64, subject: usize) -> Rig {
        Rig::new(Arc::new(Template::new(2_000).unwrap()), Identity::random(seed, subject))
    }

    fn rms(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
        let s: f32 = a.iter().zip(b).map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f32>()).sum();
        (s / a.len() as f32).sqrt()
    }

    fn max_dist(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
        a.iter().zip(b).map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f32>().sqrt()).fold(0.0, f32::max)
    }

    /// Gap between the centre vertices of the upper and lower lip rows.
    fn lip_gap(r: &Rig, p: &[[f32; 3]]) -> f32 {
        let m = r.template.mouth.upper.len() / 2;
        let (u, l) = (p[r.template.mouth.upper[m] as usize], p[r.template.mouth.lower[m] as usize]);
        ((u[0] - l[0]).powi(2) + (u[1] - l[1]).powi(2) + (u[2] - l[2]).powi(2)).sqrt()
    }

    #[test]
    fn every_static_expression_moves_without_nan_or_flips() {
        for subject in 0..3 {
            let r = rig(21, subject);
            assert_eq!(r.evaluate(&[0.0; 23]).unwrap().positions, r.neutral);
            for name in EXPRESSIONS {
                let p = r.positions(&one_hot(name, 1.0)).unwrap();
                assert!(p.iter().flatten().all(|v| v.is_finite()), "{name} has NaN");
                let flips = flipped_or_degenerate(&r.neutral, &p, &r.template.triangles, 0.05);
                assert_eq!(flips, 0, "subject {subject}: {name} flips {flips} triangles");
                assert!(max_dist(&p, &r.neutral) > 2.0, "{name} barely moves the face ({} mm)", max_dist(&p, &r.neutral));
            }
        }
    }

    #[test]
    fn neutral_and_static_expressions_do_not_pass_through_themselves() {
        use crate::mesh::self_intersections;
        let r = rig(21, 1);
        let flat = |p: &[[f32; 3]]| p.iter().flatten().copied().collect::<Vec<f32>>();
        assert_eq!(self_intersections(&flat(&r.neutral), &r.template.triangles), 0, "the neutral");
        for name in EXPRESSIONS {
            let p = r.positions(&one_hot(name, 1.0)).unwrap();
            // Known: at the outer eye corners the closed lids' skin triangles graze by a pair to
            // three (the lid rows meet on one line there).
            let allowed = if name == "eye_blink" { 3 } else { 0 };
            let crossing = self_intersections(&flat(&p), &r.template.triangles);
            assert!(crossing <= allowed, "{name}: {crossing} triangle pairs pass through each other");
        }
    }

    #[test]
    fn no_flips_at_a_finer_resolution_either() {
        // Region extents are in mm, not grid steps: a 10k template must deform as cleanly.
        let r = Rig::new(Arc::new(Template::new(10_000).unwrap()), Identity::random(3, 2));
        for name in EXPRESSIONS {
            let p = r.positions(&one_hot(name, 1.0)).unwrap();
            assert_eq!(flipped_or_degenerate(&r.neutral, &p, &r.template.triangles, 0.05), 0, "{name} flips at 10k vertices");
        }
    }

    #[test]
    fn smile_is_closed_below_the_faces_threshold_and_open_above() {
        for subject in 0..3 {
            let r = rig(4, subject);
            let o = &r.anatomy.onsets;
            for w in [0.2, 0.4, o.smile_open - 0.02] {
                let p = r.positions(&one_hot("smile", w)).unwrap();
                assert!(lip_gap(&r, &p) < 0.3, "smile {w}: lips open by {}", lip_gap(&r, &p));
            }
            let open = r.positions(&one_hot("smile", (o.smile_open + o.smile_open_span).max(1.0))).unwrap();
            assert!(lip_gap(&r, &open) > 3.0, "full smile gap {}", lip_gap(&r, &open));
            let jaw = r.positions(&one_hot("jaw_open", 1.0)).unwrap();
            assert!(lip_gap(&r, &jaw) > 12.0, "jaw open gap {}", lip_gap(&r, &jaw));
        }
    }

    #[test]
    fn onsets_follow_the_identity_so_the_same_weight_opens_one_smile_and_not_another() {
        let t = Arc::new(Template::new(2_000).unwrap());
        let with_lips = |fullness: f32| {
            let mut id = Identity::random(4, 0);
            id.shape[super::super::identity::shape_index("lip_fullness").unwrap()] = fullness;
            Rig::new(t.clone(), id)
        };
        let (thin, full) = (with_lips(-2.0), with_lips(2.0));
        assert!(thin.anatomy.onsets.smile_open + 0.3 < full.anatomy.onsets.smile_open);
        assert!(thin.anatomy.onsets.seal_break.1 < full.anatomy.onsets.seal_break.1);
        let smile = one_hot("smile", 0.7);
        let (a, b) = (lip_gap(&thin, &thin.positions(&smile).unwrap()), lip_gap(&full, &full.positions(&smile).unwrap()));
        assert!(a > 1.0 && b < 0.3, "smile 0.7: thin lips open by {a} mm, full lips by {b} mm");
    }

    #[test]
    fn blink_closes_the_lids_and_saturates() {
        let r = rig(4, 1);
        let closed = r.positions(&one_hot("eye_blink", 1.0)).unwrap();
        for eye in &r.template.eyes {
            for (&u, &l) in eye.upper.iter().zip(&eye.lower) {
                let (a, b) = (closed[u as usize], closed[l as usize]);
                let d = ((a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
                assert!(d < 0.05, "lids apart by {d} mm when closed");
            }
        }
        // Past 1 the lids stay shut instead of crossing.
        let over = r.positions(&one_hot("eye_blink", 2.0)).unwrap();
        let e = &r.template.eyes[0];
        let m = e.upper.len() / 2;
        assert!(over[e.upper[m] as usize][1] >= over[e.lower[m] as usize][1] - 0.05);
    }

    #[test]
    fn opposite_mouth_pulls_compress_instead_of_cancelling() {
        let r = rig(9, 0);
        let mut b = one_hot("mouth_left", 1.0);
        b[expression_index("mouth_right").unwrap()] = 1.0;
        let both = r.positions(&b).unwrap();
        assert!(max_dist(&both, &r.neutral) > 2.0, "mouth_left + mouth_right is the neutral");
        // The mouth gets narrower, not shifted: corners move toward each other.
        let m = &r.template.mouth;
        let width = |p: &[[f32; 3]]| p[r.template.grid_vertex(m.last_column, m.row) as usize][0] - p[r.template.grid_vertex(m.first_column, m.row) as usize][0];
        assert!(width(&both) < width(&r.neutral) - 2.0, "{} vs {}", width(&both), width(&r.neutral));
    }

    /// A subject's linear blendshape model: N + Σ b_k (E_k − N) from its own 24 static shapes.
    fn linear(r: &Rig, b: &[f32]) -> Vec<[f32; 3]> {
        let shapes: Vec<Vec<[f32; 3]>> = EXPRESSIONS.iter().map(|n| r.positions(&one_hot(n, 1.0)).unwrap()).collect();
        let mut out = r.neutral.clone();
        for (k, s) in shapes.iter().enumerate() {
            for i in 0..out.len() {
                for c in 0..3 {
                    out[i][c] += b[k] * (s[i][c] - r.neutral[i][c]);
                }
            }
        }
        out
    }

    #[test]
    fn a_linear_blendshape_model_misses_combinations_and_extrapolations() {
        let r = rig(13, 2);
        let pairs: [&[(&str, f32)]; 6] = [
            &[("smile", 1.0), ("jaw_open", 1.0)],
            &[("mouth_left", 1.0), ("mouth_right", 1.0)],
            &[("pucker", 1.0), ("smile", 1.0)],
            &[("smile", 1.7)],
            &[("jaw_open", -0.8)],
            &[("eye_blink", 1.8), ("brow_raise", -1.0)],
        ];
        for combo in pairs {
            let mut b = vec![0.0; 23];
            for (n, w) in combo {
                b[expression_index(n).unwrap()] = *w;
            }
            let rigged = r.positions(&b).unwrap();
            let lin = linear(&r, &b);
            let err = max_dist(&rigged, &lin);
            let motion = max_dist(&rigged, &r.neutral).max(max_dist(&lin, &r.neutral));
            assert!(err > 2.0 && err > 0.15 * motion, "{combo:?}: linear error {err} mm of {motion} mm motion");
        }
        // Inside [0, 1] a single expression is nonlinear too (the half smile is not half the smile).
        let half = r.positions(&one_hot("smile", 0.5)).unwrap();
        assert!(max_dist(&half, &linear(&r, &one_hot("smile", 0.5))) > 1.0);
    }

    #[test]
    fn even_the_best_linear_fit_misses_coactivations_by_millimetres() {
        // The dataset's own blendweight fit (bounded least squares on the subject's 23 static
        // shapes) gets every free weight to explain a frame, not only the true ones: what it
        // still misses is shape no blendshape direction holds (rolls, travelling folds, contact).
        use super::super::performance::LinearModel;
        let r = rig(13, 1);
        let shapes: Vec<Vec<[f32; 3]>> = EXPRESSIONS.iter().map(|n| r.positions(&one_hot(n, 1.0)).unwrap()).collect();
        let model = LinearModel::new(&r.neutral, &shapes);
        // Each exercises one mechanism: the jaw's glide past a third of its range, closed and
        // pressed lips sticking, the fold and the glide under a smile, the puff's pocket fixed in
        // the skull, the lips' roll in a funnel.
        let combos: [&[(&str, f32)]; 6] = [
            &[("jaw_open", 0.15)],
            &[("jaw_open", 0.4)],
            &[("lips_press", 0.8), ("jaw_open", 0.3)],
            &[("smile", 1.0), ("jaw_open", 0.6)],
            &[("smile", 0.8), ("cheek_puff", 0.8)],
            &[("funnel", 1.0), ("jaw_open", 0.4)],
        ];
        let mut misses = Vec::new();
        for combo in combos {
            let mut b = vec![0.0; 23];
            for (n, w) in combo {
                b[expression_index(n).unwrap()] = *w;
            }
            let target = r.positions(&b).unwrap();
            let (fit, _) = model.fit(&target);
            let err = max_dist(&model.evaluate(&fit), &target);
            eprintln!("{combo:?}: best linear fit misses by up to {err:.2} mm");
            misses.push((combo, err));
        }
        assert!(misses.iter().all(|(_, err)| *err > 1.0), "{misses:?}");
    }

    /// Residual RMS after the best rigid (rotation + translation) alignment of `a` onto `b`
    /// (the dataset's own Horn's-method fit).
    fn procrustes_residual(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
        let all: Vec<u32> = (0..a.len() as u32).collect();
        let t = crate::dataset::stabilize::procrustes(a, b, &all, None, false);
        let s: f64 = a.iter().zip(b).map(|(p, q)| t.apply(*p).iter().zip(q).map(|(x, y)| ((x - y) as f64).powi(2)).sum::<f64>()).sum();
        (s / a.len() as f64).sqrt() as f32
    }

    #[test]
    fn procrustes_removes_a_rigid_motion() {
        let a: Vec<[f32; 3]> = (0..50).map(|i| [(i as f32 * 0.7).sin() * 5.0, (i as f32 * 1.3).cos() * 3.0, i as f32 * 0.1]).collect();
        let rot = glam::Quat::from_euler(glam::EulerRot::XYZ, 0.4, -0.3, 0.2);
        let b: Vec<[f32; 3]> = a.iter().map(|p| (rot * glam::Vec3::from(*p) + glam::Vec3::new(1.0, 2.0, 3.0)).to_array()).collect();
        assert!(procrustes_residual(&a, &b) < 1e-3);
    }

    #[test]
    fn the_same_expression_differs_across_identities_beyond_a_rigid_motion() {
        let (r1, r2) = (rig(31, 0), rig(31, 1));
        for name in ["jaw_open", "smile", "eye_blink", "brow_raise", "pucker"] {
            let b = one_hot(name, 1.0);
            let d = |r: &Rig| -> Vec<[f32; 3]> { r.positions(&b).unwrap().iter().zip(&r.neutral).map(|(p, n)| [p[0] - n[0], p[1] - n[1], p[2] - n[2]]).collect() };
            let (d1, d2) = (d(&r1), d(&r2));
            let scale = rms(&d2, &vec![[0.0; 3]; d2.len()]);
            let residual = procrustes_residual(&d1, &d2);
            assert!(residual > 0.15 * scale, "{name}: residual {residual} of {scale}");
        }
    }
}
