//! The ground-truth rig on ICT-FaceKit's head (issue 33 items 2 and 3): one identity's neutral
//! (ICT's head at its identity coefficients) and blendweights over ICT's 57 expressions → its
//! positions in mm. The linear part is ICT's: neutral + Σₑ bₑ·δₑ. On top of it, five mechanisms
//! a linear blendshape cannot do, each a function below with what it models:
//!
//! - [`HeadRig::apply_jaw`]: the lower teeth, lower gums and tongue and the jaw's skin turn about
//!   an identity's own hinge axis (an arc where the blendshape moves in a line); the teeth are
//!   exactly the skull's (upper) or the jaw's (lower) rigid transform.
//! - [`HeadRig::apply_gaze`]: each eyeball turns rigidly about its fitted centre.
//! - [`HeadRig::apply_lids`]: a blink's lids follow the eyeball's sphere (an arc, not ICT's
//!   chord), and no lid vertex is left inside the eyeball.
//! - [`HeadRig::apply_lip_seal`]: lips press and seal without crossing.
//! - [`HeadRig::apply_correctives`]: combinations correct each other through smoothstep onsets.
//!
//! What the identity sets (item 2): [`IdentityTraits`], a deterministic function of the identity
//! coefficients (fixed projections of them, not a fresh random draw), so the identity-specific
//! part of expression follows the head shape; the hinge, the eyeball centres and radii and the
//! jaw's skinning also follow the identity's own neutral. docs/synth.md ("The ICT head's rig")
//! has each mechanism and its measured share of the non-additive part.

use super::curve::smoothstep;
use super::expressions::HARD_RANGE;
use super::head::Head;
use crate::random::SplitMix64;
use crate::{Error, Result};
use std::sync::{Arc, OnceLock};

/// ICT-FaceKit's unit; the rig's output is in mm.
const MM_PER_CM: f32 = 10.0;
/// A lid vertex stays at least this far (cm) outside its eyeball's sphere.
pub const LID_MARGIN_CM: f32 = 0.02;
/// Sealed lips keep this gap (cm) between an upper-lip vertex and its lower-lip partner.
pub const LIP_SEAL_GAP_CM: f32 = 0.0;
/// Gaze at weight 1, in degrees, before the identity's scale: ARKit's eyeLook range.
pub const GAZE_DEGREES: Gaze = Gaze { up: 25.0, down: 30.0, inward: 30.0, outward: 35.0 };

/// Degrees of each gaze direction at weight 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gaze {
    pub up: f32,
    pub down: f32,
    pub inward: f32,
    pub outward: f32,
}

/// Which mechanisms run (all by default); switching one off leaves ICT's linear deltas there.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Mechanisms {
    pub jaw: bool,
    pub gaze: bool,
    pub lids: bool,
    pub lips: bool,
    pub correctives: bool,
    pub tissue: bool,
}

impl Mechanisms {
    pub const ALL: Mechanisms = Mechanisms { jaw: true, gaze: true, lids: true, lips: true, correctives: true, tissue: true };
    pub const NONE: Mechanisms = Mechanisms { jaw: false, gaze: false, lids: false, lips: false, correctives: false, tissue: false };
    /// Each mechanism's name and `ALL` with it switched off.
    pub fn each_off() -> [(&'static str, Mechanisms); 6] {
        let all = Mechanisms::ALL;
        [
            ("jaw", Mechanisms { jaw: false, ..all }),
            ("gaze", Mechanisms { gaze: false, ..all }),
            ("lids", Mechanisms { lids: false, ..all }),
            ("lips", Mechanisms { lips: false, ..all }),
            ("correctives", Mechanisms { correctives: false, ..all }),
            ("tissue", Mechanisms { tissue: false, ..all }),
        ]
    }
}

/// Combinations that correct each other: when both `a` and `b` are on, `strength` × ICT's delta
/// of `shape` is added, ramped in by a smoothstep of min(bₐ, b_b) from the identity's onset. The
/// strengths are fractions of the shape's own delta, before the identity's scale.
const CORRECTIVES: [(&str, &str, &str, f32); 11] = [
    // The lips work harder to stay sealed the wider the jaw is open.
    ("jawOpen", "mouthClose", "mouthClose", 0.5),
    // A smile with a cheek raise bunches the cheek further.
    ("mouthSmile_L", "cheekSquint_L", "cheekSquint_L", 0.6),
    ("mouthSmile_R", "cheekSquint_R", "cheekSquint_R", 0.6),
    // A smile with an open jaw stretches the mouth corners.
    ("mouthSmile_L", "jawOpen", "mouthStretch_L", 0.5),
    ("mouthSmile_R", "jawOpen", "mouthStretch_R", 0.5),
    // A closed upper lid holds back the squint's lower lid.
    ("eyeBlink_L", "eyeSquint_L", "eyeSquint_L", -0.5),
    ("eyeBlink_R", "eyeSquint_R", "eyeSquint_R", -0.5),
    // Brows lowered and raised at once: the lowering wins over the inner raise.
    ("browInnerUp_L", "browDown_L", "browInnerUp_L", -0.6),
    ("browInnerUp_R", "browDown_R", "browInnerUp_R", -0.6),
    // A funnel with an open jaw rounds less.
    ("mouthFunnel", "jawOpen", "mouthFunnel", -0.4),
    // A pucker against a smile: the smile flattens the pucker.
    ("mouthPucker", "mouthSmile_L", "mouthPucker", -0.4),
];
/// Width of every corrective's smoothstep ramp (in weight).
const CORRECTIVE_RAMP: f32 = 0.35;

/// The jaw's four expressions, in the order of [`HeadRig`]'s jaw residuals.
const JAW_EXPRESSIONS: [&str; 4] = ["jawOpen", "jawLeft", "jawRight", "jawForward"];
const PUPIL: [&str; 2] = ["PupilDilate_L", "PupilDilate_R"];
const SIDES: [&str; 2] = ["L", "R"];
/// ICT's parts on each side, in [`SIDES`] order: the eyeball, then what moves with the lids.
const EYEBALLS: [&str; 2] = ["eyeball_left", "eyeball_right"];
const LID_PARTS: [[&str; 3]; 2] = [["lacrimal_fluid_left", "eye_occlusion_left", "eyelashes_left"], ["lacrimal_fluid_right", "eye_occlusion_right", "eyelashes_right"]];

/// What an identity sets in the rig, each in [0, 1] (see [`IdentityTraits::of`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IdentityTraits {
    /// The hinge's height against the jaw line's top (landmarks 0 and 16): −8 to +8 mm.
    pub hinge_height: f32,
    /// How far a weight-1 look turns the eye, up/down and in/out apart: 0.6 to 1.4 ×
    /// [`GAZE_DEGREES`] (ARKit's weights are calibrated per person, not per degree).
    pub gaze_vertical: f32,
    pub gaze_horizontal: f32,
    /// Each corrective's onset (0.1 to 0.6 in weight) and strength (0.2 to 1.8 × its own).
    pub corrective_onset: [f32; CORRECTIVES.len()],
    pub corrective_strength: [f32; CORRECTIVES.len()],
    /// Left against right: a side's corrective strength × 1 ± 0.35.
    pub corrective_asymmetry: f32,
    /// How far the jaw's skinning weight reaches (0.7 to 1.3 × ICT's delta field's ratio).
    pub jaw_reach: f32,
    /// Where the face's skin starts to resist stretching: 0.75 to 1.25 × the largest single
    /// expression's displacement at each vertex.
    pub tissue_knee: f32,
}

/// Fixed seed of the projections from identity coefficients to traits.
const TRAIT_SEED: u64 = 0x6963_745f_7472_6169;

impl IdentityTraits {
    /// The traits of the identity with coefficients `c` (ICT's N(0, 1) modes): trait j is
    /// ½ + ½·tanh(⟨wⱼ, c⟩ / ‖wⱼ‖) with fixed random directions wⱼ, so two identities with the
    /// same coefficients share every trait, and traits spread over [0, 1] across the scans
    /// (standard deviation about 0.3).
    pub fn of(c: &[f32]) -> IdentityTraits {
        let project = |j: u64| -> f32 {
            let mut rng = SplitMix64(TRAIT_SEED ^ j.wrapping_mul(0x9e37_79b9_7f4a_7c15));
            let (mut dot, mut norm) = (0.0f64, 0.0f64);
            for &x in c {
                let w = rng.uniform() as f64 * 2.0 - 1.0;
                dot += w * x as f64;
                norm += w * w;
            }
            if norm == 0.0 { 0.5 } else { (0.5 + 0.5 * (dot / norm.sqrt()).tanh()) as f32 }
        };
        IdentityTraits {
            hinge_height: project(0),
            gaze_vertical: project(1),
            gaze_horizontal: project(2),
            corrective_onset: std::array::from_fn(|k| project(100 + k as u64)),
            corrective_strength: std::array::from_fn(|k| project(200 + k as u64)),
            corrective_asymmetry: project(4),
            jaw_reach: project(5),
            tissue_knee: project(6),
        }
    }
}

type V3 = [f32; 3];

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn add_scaled(a: V3, d: V3, w: f32) -> V3 {
    [a[0] + w * d[0], a[1] + w * d[1], a[2] + w * d[2]]
}
fn length(a: V3) -> f32 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// A rigid transform p ↦ R·(p − pivot) + pivot + t.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Rigid {
    r: [[f32; 3]; 3],
    pivot: V3,
    t: V3,
}

impl Rigid {
    /// A turn by `angle` radians about the axis `axis` (0 x, 1 y) through `pivot`.
    fn turn(axis: usize, angle: f32, pivot: V3) -> Rigid {
        let (s, c) = angle.sin_cos();
        let r = if axis == 0 { [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]] } else { [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]] };
        Rigid { r, pivot, t: [0.0; 3] }
    }

    fn apply(&self, p: V3) -> V3 {
        let q = sub(p, self.pivot);
        let m = &self.r;
        [0, 1, 2].map(|i| m[i][0] * q[0] + m[i][1] * q[1] + m[i][2] * q[2] + self.pivot[i] + self.t[i])
    }

    /// `self` after `first`, as one transform (pivot 0).
    fn after(&self, first: &Rigid) -> Rigid {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x = (0..3).map(|k| self.r[i][k] * first.r[k][j]).sum();
            }
        }
        Rigid { r, pivot: [0.0; 3], t: self.apply(first.apply([0.0; 3])) }
    }
}

/// The signed angle (radians) that turns `from` onto `to` about axis `axis` (0 x, 1 y), both
/// measured from `pivot` in the plane across the axis.
fn angle_about(axis: usize, pivot: V3, from: V3, to: V3) -> f32 {
    let (a, b) = (sub(from, pivot), sub(to, pivot));
    // Right-handed: about x the plane is (y, z); about y it is (z, x).
    let (i, j) = if axis == 0 { (1, 2) } else { (2, 0) };
    b[j].atan2(b[i]) - a[j].atan2(a[i])
}

/// The least-squares sphere through `points`: (centre, radius).
fn fit_sphere(points: &[V3]) -> (V3, f32) {
    // |p|² = 2 p·c + (r² − |c|²): linear in (c, k); normal equations, 4 × 4.
    let mut a = [[0.0f64; 5]; 4];
    for p in points {
        let row = [2.0 * p[0] as f64, 2.0 * p[1] as f64, 2.0 * p[2] as f64, 1.0];
        let f = (p[0] as f64).powi(2) + (p[1] as f64).powi(2) + (p[2] as f64).powi(2);
        for i in 0..4 {
            for j in 0..4 {
                a[i][j] += row[i] * row[j];
            }
            a[i][4] += row[i] * f;
        }
    }
    for col in 0..4 {
        let pivot = (col..4).max_by(|&x, &y| a[x][col].abs().total_cmp(&a[y][col].abs())).unwrap_or(col);
        a.swap(col, pivot);
        for row in 0..4 {
            if row != col && a[col][col] != 0.0 {
                let f = a[row][col] / a[col][col];
                for k in col..5 {
                    a[row][k] -= f * a[col][k];
                }
            }
        }
    }
    let s: Vec<f64> = (0..4).map(|i| if a[i][i] != 0.0 { a[i][4] / a[i][i] } else { 0.0 }).collect();
    let c = [s[0], s[1], s[2]];
    let r = (s[3] + c.iter().map(|x| x * x).sum::<f64>()).max(0.0).sqrt();
    (c.map(|x| x as f32), r as f32)
}

/// Which vertices each mechanism moves, found once per head from ICT's parts and deltas on its
/// mean neutral.
#[derive(Debug)]
pub struct RigLayout {
    pub head: Arc<Head>,
    jaw: [usize; 4],
    pupil: [usize; 2],
    /// eyeLook{Up, Down, In, Out} per side.
    gaze: [[usize; 4]; 2],
    blink: [usize; 2],
    /// Skin (face, head and neck, mouth socket) the jaw moves.
    jaw_skin: Vec<u32>,
    /// Lower teeth, gums and tongue: exactly the jaw's transform.
    lower_rigid: Vec<u32>,
    /// Upper teeth and gums: exactly the skull (the neutral).
    upper_rigid: Vec<u32>,
    eyeballs: [[usize; 2]; 2],
    /// Per side: the lid vertices (the face's that a blink moves near the eye, and the lacrimal
    /// fluid, eye occlusion and lashes).
    lids: [Vec<u32>; 2],
    /// (upper-lip vertex, its lower-lip partner), picked from the mean neutral.
    lip_pairs: Vec<(u32, u32)>,
    /// (a, b, shape, strength, side: 0 left, 1 right, 2 centre) of [`CORRECTIVES`].
    correctives: Vec<(usize, usize, usize, f32, usize)>,
    /// The face's vertices and, per vertex, the largest displacement any single expression
    /// other than the jaw's gives it (cm): the skin's stretch scale.
    face: [usize; 2],
    largest_single: Vec<f32>,
    /// Why the mechanisms are off, for a head without ICT's parts, expressions or landmarks
    /// (another FaceXModel-like folder): its rig is ICT's deltas alone, linear.
    pub linear_because: Option<String>,
}

impl RigLayout {
    /// The layout of `head`: its mechanisms where it has ICT's parts, expressions and
    /// landmarks, none (a linear rig, [`RigLayout::linear_because`] saying why) where not.
    pub fn new(head: Arc<Head>) -> Self {
        RigLayout::of_ict(head.clone()).unwrap_or_else(|e| RigLayout {
            jaw: [0; 4],
            pupil: [0; 2],
            gaze: [[0; 4]; 2],
            blink: [0; 2],
            jaw_skin: Vec::new(),
            lower_rigid: Vec::new(),
            upper_rigid: Vec::new(),
            eyeballs: [[0, 0]; 2],
            lids: [Vec::new(), Vec::new()],
            lip_pairs: Vec::new(),
            correctives: Vec::new(),
            face: [0, 0],
            largest_single: Vec::new(),
            linear_because: Some(e.to_string()),
            head,
        })
    }

    /// The layout of `head`, which must have ICT's parts, expressions and landmarks.
    fn of_ict(head: Arc<Head>) -> Result<Self> {
        let expr = |name: &str| head.expression_index(name).ok_or_else(|| Error::invalid("head", &head.origin, format!("has no expression {name}: the ICT rig needs ICT's 57")));
        let part = |name: &str| head.part(name).map(|p| p.vertices).ok_or_else(|| Error::invalid("head", &head.origin, format!("has no part {name}: the ICT rig needs ICT's 17 parts")));
        if head.landmarks.len() != super::landmarks::LANDMARK_COUNT {
            return Err(Error::invalid("head", &head.origin, "has no iBUG-68 landmarks: the ICT rig places its hinge and lips from them"));
        }
        let jaw = [expr(JAW_EXPRESSIONS[0])?, expr(JAW_EXPRESSIONS[1])?, expr(JAW_EXPRESSIONS[2])?, expr(JAW_EXPRESSIONS[3])?];
        let mut gaze = [[0; 4]; 2];
        let mut blink = [0; 2];
        for (s, side) in SIDES.iter().enumerate() {
            for (k, dir) in ["Up", "Down", "In", "Out"].iter().enumerate() {
                gaze[s][k] = expr(&format!("eyeLook{dir}_{side}"))?;
            }
            blink[s] = expr(&format!("eyeBlink_{side}"))?;
        }
        let p0 = &head.mesh.positions;
        let open = &head.expression_deltas[jaw[0]];
        let moved = |d: &[V3], i: usize| length(d[i]);
        // Teeth and gums: the lower ones move with jawOpen (the least of them, the back molars,
        // by 40 % of the most), the upper ones not at all.
        let (mut lower_rigid, mut upper_rigid) = (Vec::new(), Vec::new());
        for name in ["teeth", "gums_and_tongue"] {
            let [a, b] = part(name)?;
            let most = (a..b).map(|i| moved(open, i)).fold(0.0f32, f32::max);
            for i in a..b {
                if moved(open, i) > 0.2 * most { lower_rigid.push(i as u32) } else { upper_rigid.push(i as u32) }
            }
        }
        let jaw_deltas: Vec<&Vec<V3>> = jaw.iter().map(|&e| &head.expression_deltas[e]).collect();
        let mut jaw_skin = Vec::new();
        for name in ["face", "head_and_neck", "mouth_socket"] {
            let [a, b] = part(name)?;
            jaw_skin.extend((a..b).filter(|&i| jaw_deltas.iter().any(|d| moved(d, i) > 1e-4)).map(|i| i as u32));
        }
        let eyeballs = [part(EYEBALLS[0])?, part(EYEBALLS[1])?];
        let face = part("face")?;
        let mut lids: [Vec<u32>; 2] = [Vec::new(), Vec::new()];
        for s in 0..2 {
            let (centre, radius) = fit_sphere(&p0[eyeballs[s][0]..eyeballs[s][1]]);
            let bl = &head.expression_deltas[blink[s]];
            lids[s].extend((face[0]..face[1]).filter(|&i| moved(bl, i) > 1e-3 && length(sub(p0[i], centre)) < 2.5 * radius).map(|i| i as u32));
            for name in LID_PARTS[s] {
                let [a, b] = part(name)?;
                lids[s].extend((a..b).map(|i| i as u32));
            }
        }
        let lip_pairs = lip_pairs(&head, face, open);
        let mut correctives = Vec::new();
        for &(a, b, shape, strength) in &CORRECTIVES {
            let side = if shape.ends_with("_L") { 0 } else if shape.ends_with("_R") { 1 } else { 2 };
            correctives.push((expr(a)?, expr(b)?, expr(shape)?, strength, side));
        }
        let largest_single = (face[0]..face[1])
            .map(|i| head.expression_deltas.iter().enumerate().filter(|(e, _)| !jaw.contains(e)).map(|(_, d)| length(d[i])).fold(0.0f32, f32::max))
            .collect();
        Ok(RigLayout { jaw, pupil: [expr(PUPIL[0])?, expr(PUPIL[1])?], gaze, blink, jaw_skin, lower_rigid, upper_rigid, eyeballs, lids, lip_pairs, correctives, face, largest_single, linear_because: None, head })
    }

    /// The lower and upper teeth's vertices (lower, upper) and the eyeballs' ranges: what the
    /// rig keeps rigid.
    pub fn rigid_parts(&self) -> (Vec<u32>, [[usize; 2]; 2]) {
        let teeth = self.head.part("teeth").map(|p| p.vertices).unwrap_or([0, 0]);
        let in_teeth = |i: &&u32| (teeth[0]..teeth[1]).contains(&(**i as usize));
        (self.lower_rigid.iter().chain(&self.upper_rigid).filter(in_teeth).copied().collect(), self.eyeballs)
    }

    /// The lower teeth's vertices.
    pub fn lower_teeth(&self) -> Vec<u32> {
        let teeth = self.head.part("teeth").map(|p| p.vertices).unwrap_or([0, 0]);
        self.lower_rigid.iter().filter(|&&i| (teeth[0]..teeth[1]).contains(&(i as usize))).copied().collect()
    }

    pub fn lids(&self, side: usize) -> &[u32] {
        &self.lids[side]
    }

}

/// Upper-lip vertices and their lower-lip partners on the mean neutral: face vertices around
/// the mouth (inside its corners, within 1.5 cm of the inner lip line's height), upper where
/// jawOpen moves them by under 35 % of the chin, lower over 50 %; a pair is an upper vertex and
/// the lower one nearest it across (x, z) within 1.5 mm, that it lies 0–3 mm above.
fn lip_pairs(head: &Head, face: [usize; 2], open: &[V3]) -> Vec<(u32, u32)> {
    let p = &head.mesh.positions;
    let lm = |k: usize| p[head.landmarks[k] as usize];
    let corner = lm(48)[0].abs().max(lm(54)[0].abs());
    let inner: Vec<V3> = (60..68).map(lm).collect();
    let centre_y = inner.iter().map(|q| q[1]).sum::<f32>() / inner.len() as f32;
    let front_z = inner.iter().map(|q| q[2]).fold(f32::MAX, f32::min) - 1.0;
    let chin = length(open[head.landmarks[8] as usize]).max(1e-6);
    let region: Vec<usize> = (face[0]..face[1]).filter(|&i| p[i][0].abs() < corner && (p[i][1] - centre_y).abs() < 1.5 && p[i][2] > front_z).collect();
    let upper: Vec<usize> = region.iter().copied().filter(|&i| length(open[i]) < 0.35 * chin).collect();
    let lower: Vec<usize> = region.iter().copied().filter(|&i| length(open[i]) > 0.5 * chin).collect();
    let mut pairs = Vec::new();
    for &u in &upper {
        let across = |l: usize| (p[l][0] - p[u][0]).hypot(p[l][2] - p[u][2]);
        if let Some(&l) = lower.iter().min_by(|&&a, &&b| across(a).total_cmp(&across(b))) {
            let gap = p[u][1] - p[l][1];
            if across(l) < 0.15 && (0.0..0.3).contains(&gap) {
                pairs.push((u as u32, l as u32));
            }
        }
    }
    pairs
}

/// One eye of one identity.
#[derive(Clone, Copy, Debug)]
struct Eye {
    centre: V3,
    /// The eyeball's sphere, no larger than the nearest neutral lid vertex less the margin (so
    /// the neutral is untouched).
    radius: f32,
}

/// The ground-truth rig of one identity on ICT's head.
#[derive(Clone, Debug)]
pub struct HeadRig {
    pub layout: Arc<RigLayout>,
    /// The identity's neutral, cm.
    pub neutral: Vec<V3>,
    pub traits: IdentityTraits,
    /// The hinge's pivot (on the axis, x = 0) and the jaw's transforms at weight 1 of each jaw
    /// expression: jawOpen turns about the hinge (x), jawLeft/Right about a vertical axis through
    /// that side's condyle, jawForward translates.
    hinge: V3,
    jaw_angles: [f32; 3],
    condyles: [V3; 2],
    forward: V3,
    /// Per [`RigLayout::jaw_skin`] vertex: its skinning weight and, per jaw expression, what ICT's
    /// delta adds beyond the weighted rigid motion (so weight 1 alone lands on ICT's shape).
    jaw_weight: Vec<f32>,
    jaw_residual: [Vec<V3>; 4],
    eyes: [Eye; 2],
    gaze: Gaze,
    /// Per [`RigLayout::correctives`]: (onset, strength).
    correctives: Vec<(f32, f32)>,
    /// The layout's lip pairs whose upper vertex is not below its partner on this identity's
    /// neutral (the seal leaves the neutral as it is).
    lip_pairs: Vec<(u32, u32)>,
}

impl HeadRig {
    /// The rig of the identity with coefficients `coefficients` on `layout`'s head.
    pub fn new(layout: Arc<RigLayout>, coefficients: &[f32]) -> Self {
        let head = &layout.head;
        let neutral = head.identity(coefficients);
        let traits = IdentityTraits::of(coefficients);
        if layout.linear_because.is_some() {
            let eye = Eye { centre: [0.0; 3], radius: 0.0 };
            return HeadRig { layout: layout.clone(), neutral, traits, hinge: [0.0; 3], jaw_angles: [0.0; 3], condyles: [[0.0; 3]; 2], forward: [0.0; 3], jaw_weight: Vec::new(), jaw_residual: Default::default(), eyes: [eye; 2], gaze: GAZE_DEGREES, correctives: Vec::new(), lip_pairs: Vec::new() };
        }
        let lm = |k: usize| neutral[head.landmarks[k] as usize];
        let chin_index = head.landmarks[8] as usize;
        let chin = neutral[chin_index];
        let delta = |e: usize, i: usize| head.expression_deltas[e][i];
        // The hinge: at the jaw line's top (landmarks 0 and 16) ± the identity's 8 mm, and as far
        // back as puts it on the bisector of the chin's path, so the turn carries the chin onto
        // ICT's jawOpen shape exactly.
        let y = 0.5 * (lm(0)[1] + lm(16)[1]) + 1.6 * (traits.hinge_height - 0.5);
        let opened = add_scaled(chin, delta(layout.jaw[0], chin_index), 1.0);
        let (mid, dir) = ([0.5 * (chin[1] + opened[1]), 0.5 * (chin[2] + opened[2])], [opened[1] - chin[1], opened[2] - chin[2]]);
        let z = if dir[1].abs() > 1e-6 { mid[1] - (y - mid[0]) * dir[0] / dir[1] } else { 0.5 * (lm(0)[2] + lm(16)[2]) };
        let hinge = [0.0, y, z];
        let open_angle = angle_about(0, hinge, chin, opened);
        // Lateral: jawLeft turns about the left condyle (+x), jawRight about the right one.
        let condyles = [[lm(16)[0], y, z], [lm(0)[0], y, z]];
        let lateral = |k: usize| angle_about(1, condyles[k], chin, add_scaled(chin, delta(layout.jaw[1 + k], chin_index), 1.0));
        let jaw_angles = [open_angle, lateral(0), lateral(1)];
        let lower = &layout.lower_rigid;
        let forward = {
            let mut t = [0.0f32; 3];
            for &i in lower {
                t = add_scaled(t, delta(layout.jaw[3], i as usize), 1.0 / lower.len().max(1) as f32);
            }
            t
        };
        let mut rig = HeadRig {
            layout: layout.clone(),
            neutral,
            traits,
            hinge,
            jaw_angles,
            condyles,
            forward,
            jaw_weight: Vec::new(),
            jaw_residual: Default::default(),
            eyes: [Eye { centre: [0.0; 3], radius: 0.0 }; 2],
            gaze: GAZE_DEGREES,
            correctives: Vec::new(),
            lip_pairs: Vec::new(),
        };
        rig.lip_pairs = layout.lip_pairs.iter().copied().filter(|&(u, l)| rig.neutral[u as usize][1] >= rig.neutral[l as usize][1] + LIP_SEAL_GAP_CM).collect();
        // The skin's weight: how much of the rigid turn ICT's jawOpen delta has there (its length
        // over the turn's), widened or narrowed by the identity's reach.
        let reach = 0.7 + 0.6 * traits.jaw_reach;
        let unit = [0, 1, 2, 3].map(|k| {
            let mut w = [0.0; 4];
            w[k] = 1.0;
            rig.jaw_transform(&w)
        });
        for &i in &layout.jaw_skin {
            let (i, p) = (i as usize, rig.neutral[i as usize]);
            let turned = length(sub(unit[0].apply(p), p));
            let w = if turned > 1e-6 { (reach * length(delta(layout.jaw[0], i)) / turned).min(1.0) } else { 0.0 };
            rig.jaw_weight.push(w);
            for (k, u) in unit.iter().enumerate() {
                let rigid = sub(u.apply(p), p);
                rig.jaw_residual[k].push(add_scaled(delta(layout.jaw[k], i), rigid, -w));
            }
        }
        for s in 0..2 {
            let [a, b] = layout.eyeballs[s];
            let ball = &rig.neutral[a..b];
            let mean_z = ball.iter().map(|q| q[2]).sum::<f32>() / ball.len() as f32;
            // The sclera's sphere: the eyeball's back half (the front bulges into the cornea).
            let back: Vec<V3> = ball.iter().copied().filter(|q| q[2] < mean_z).collect();
            let (centre, fitted) = fit_sphere(&back);
            let nearest_lid = layout.lids[s].iter().map(|&i| length(sub(rig.neutral[i as usize], centre))).fold(f32::MAX, f32::min);
            rig.eyes[s] = Eye { centre, radius: fitted.min(nearest_lid - LID_MARGIN_CM) };
        }
        let (v, h) = (0.5 + 1.0 * traits.gaze_vertical, 0.5 + 1.0 * traits.gaze_horizontal);
        rig.gaze = Gaze { up: GAZE_DEGREES.up * v, down: GAZE_DEGREES.down * v, inward: GAZE_DEGREES.inward * h, outward: GAZE_DEGREES.outward * h };
        let asymmetry = 0.35 * (2.0 * traits.corrective_asymmetry - 1.0);
        rig.correctives = layout
            .correctives
            .iter()
            .enumerate()
            .map(|(k, &(_, _, _, base, side))| {
                let lean = match side {
                    0 => 1.0 + asymmetry,
                    1 => 1.0 - asymmetry,
                    _ => 1.0,
                };
                (0.1 + 0.5 * traits.corrective_onset[k], base * (0.2 + 1.6 * traits.corrective_strength[k]) * lean)
            })
            .collect();
        rig
    }

    pub fn vertex_count(&self) -> usize {
        self.neutral.len()
    }

    /// The hinge axis: a point on it (cm) and its direction (x).
    pub fn hinge_axis(&self) -> (V3, V3) {
        (self.hinge, [1.0, 0.0, 0.0])
    }

    /// The (upper-lip, lower-lip) vertex pairs the seal keeps from crossing.
    pub fn lip_pairs(&self) -> &[(u32, u32)] {
        &self.lip_pairs
    }

    /// The eyeball sphere of side `s` (0 left, 1 right): centre and radius, cm.
    pub fn eyeball_sphere(&self, s: usize) -> (V3, f32) {
        (self.eyes[s].centre, self.eyes[s].radius)
    }

    /// The jaw's rigid transform for blendweights `b`: the hinge turn, then the lateral turns,
    /// then the forward translation.
    fn jaw_transform(&self, b: &[f32]) -> Rigid {
        let w = |k: usize| b.get(k).copied().unwrap_or(0.0);
        let open = Rigid::turn(0, self.jaw_angles[0] * w(0), self.hinge);
        let left = Rigid::turn(1, self.jaw_angles[1] * w(1), self.condyles[0]);
        let right = Rigid::turn(1, self.jaw_angles[2] * w(2), self.condyles[1]);
        let mut t = right.after(&left.after(&open));
        t.t = add_scaled(t.t, self.forward, w(3));
        t
    }

    /// Positions (mm) for blendweights `b` over the head's expressions (clamped to [−1, 2]).
    pub fn positions(&self, b: &[f32]) -> Result<Vec<V3>> {
        self.positions_with(b, Mechanisms::ALL)
    }

    /// [`Self::positions`] with only `mechanisms` on.
    pub fn positions_with(&self, b: &[f32], mechanisms: Mechanisms) -> Result<Vec<V3>> {
        let mut p = self.positions_cm(b, mechanisms)?;
        for q in &mut p {
            *q = q.map(|x| x * MM_PER_CM);
        }
        Ok(p)
    }

    /// The rig's positions in the head's cm.
    pub fn positions_cm(&self, b: &[f32], m: Mechanisms) -> Result<Vec<V3>> {
        let head = &self.layout.head;
        let e = head.expressions.len();
        if b.len() != e {
            return Err(Error::invalid("blendweights", format!("{} values", b.len()), format!("the ICT head's rig has {e} expressions")));
        }
        if let Some(i) = b.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(format!("blendweights[{i}] ({})", head.expressions[i]), b[i], "not finite"));
        }
        let b: Vec<f32> = b.iter().map(|w| w.clamp(HARD_RANGE.0, HARD_RANGE.1)).collect();
        let m = if self.layout.linear_because.is_some() { Mechanisms::NONE } else { m };
        let mut p = self.neutral.clone();
        for (k, &w) in b.iter().enumerate() {
            if w != 0.0 {
                for (q, d) in p.iter_mut().zip(&head.expression_deltas[k]) {
                    *q = add_scaled(*q, *d, w);
                }
            }
        }
        if m.correctives {
            self.apply_correctives(&b, &mut p);
        }
        if m.tissue {
            self.apply_tissue(&b, &mut p);
        }
        if m.jaw {
            self.apply_jaw(&b, &mut p);
        }
        if m.lids {
            self.apply_lids(&b, &mut p);
        }
        if m.lips {
            self.apply_lip_seal(&mut p);
        }
        if m.gaze {
            self.apply_gaze(&b, &mut p);
        }
        Ok(p)
    }

    /// Combinations correct each other: each of [`CORRECTIVES`] adds its strength × ICT's delta
    /// of its shape × smoothstep(onset, onset + ramp, min(bₐ, b_b)), onset and strength (and a
    /// side's share) set by the identity. Zero for any single expression: purely non-additive.
    pub fn apply_correctives(&self, b: &[f32], p: &mut [V3]) {
        let deltas = &self.layout.head.expression_deltas;
        for (&(a, bb, shape, _, _), &(onset, strength)) in self.layout.correctives.iter().zip(&self.correctives) {
            let both = b[a].min(b[bb]);
            let w = strength * smoothstep(onset, onset + CORRECTIVE_RAMP, both);
            if w != 0.0 {
                for (q, d) in p.iter_mut().zip(&deltas[shape]) {
                    *q = add_scaled(*q, *d, w);
                }
            }
        }
    }

    /// The skin's stretch limit: on the face, the displacement the expressions other than the
    /// jaw's add up to (with the correctives) goes as it is up to the identity's knee (0.75 to
    /// 1.25 × the largest single expression's there), and beyond it saturates smoothly towards
    /// 1.5 × the knee — stacked expressions do not stretch skin without end, and where the knee
    /// is below 1 a single expression's path saturates too, by the identity's own amount.
    pub fn apply_tissue(&self, b: &[f32], p: &mut [V3]) {
        let l = &self.layout;
        let deltas = &l.head.expression_deltas;
        let k = 0.75 + 0.5 * self.traits.tissue_knee;
        for (j, i) in (l.face[0]..l.face[1]).enumerate() {
            let knee = k * l.largest_single[j];
            let mut jaw = self.neutral[i];
            for &e in &l.jaw {
                jaw = add_scaled(jaw, deltas[e][i], b[e]);
            }
            let d = sub(p[i], jaw);
            let x = length(d);
            if knee > 1e-6 && x > knee {
                let span = 0.5 * knee;
                let to = knee + span * ((x - knee) / span).tanh();
                p[i] = add_scaled(jaw, d, to / x);
            }
        }
    }

    /// The jaw turns: the lower teeth, gums and tongue are the jaw's rigid transform of their
    /// neutral (the upper ones stay the skull's neutral), whatever else is on; the jaw's skin
    /// swaps ICT's straight jaw deltas for its weighted share of the rigid transform (an arc)
    /// plus the remainder of ICT's delta, so each jaw expression at weight 1 alone lands on
    /// ICT's shape; the turn also carries what other expressions moved (a smile turns with the
    /// jaw).
    pub fn apply_jaw(&self, b: &[f32], p: &mut [V3]) {
        let l = &self.layout;
        let jw: Vec<f32> = l.jaw.iter().map(|&e| b[e]).collect();
        let jaw = self.jaw_transform(&jw);
        for &i in &l.lower_rigid {
            p[i as usize] = jaw.apply(self.neutral[i as usize]);
        }
        for &i in &l.upper_rigid {
            p[i as usize] = self.neutral[i as usize];
        }
        let deltas = &l.head.expression_deltas;
        for (k, &i) in l.jaw_skin.iter().enumerate() {
            let i = i as usize;
            let mut q = p[i];
            for (j, &e) in l.jaw.iter().enumerate() {
                q = add_scaled(q, deltas[e][i], -jw[j]);
            }
            let w = self.jaw_weight[k];
            let mut out = add_scaled(q, sub(jaw.apply(q), q), w);
            for j in 0..4 {
                out = add_scaled(out, self.jaw_residual[j][k], jw[j]);
            }
            p[i] = out;
        }
    }

    /// Gaze: each eyeball is its neutral (with its pupil's dilation) turned rigidly about its
    /// sphere's centre — up/down about x, in/out about y — in place of ICT's eyeLook deltas,
    /// which move the lids and sockets but not the eyeball.
    pub fn apply_gaze(&self, b: &[f32], p: &mut [V3]) {
        let l = &self.layout;
        let deltas = &l.head.expression_deltas;
        for s in 0..2 {
            let [up, down, inward, outward] = l.gaze[s].map(|e| b[e]);
            let pitch = (self.gaze.down * down - self.gaze.up * up).to_radians();
            // The left eye (+x) looks out towards +x, the right one towards −x.
            let sideways = (self.gaze.outward * outward - self.gaze.inward * inward).to_radians();
            let yaw = if s == 0 { sideways } else { -sideways };
            let centre = self.eyes[s].centre;
            let turn = Rigid::turn(1, yaw, centre).after(&Rigid::turn(0, pitch, centre));
            let still = yaw == 0.0 && pitch == 0.0;
            let pupil = b[l.pupil[s]];
            let [a, z] = l.eyeballs[s];
            for i in a..z {
                let q = add_scaled(self.neutral[i], deltas[l.pupil[s]][i], pupil);
                p[i] = if still { q } else { turn.apply(q) };
            }
        }
    }

    /// Lids over the eyeball: a blink's lid vertices follow the sphere about the eyeball's
    /// centre (their direction turns by the blink's share of the angle between neutral and
    /// closed, their distance goes linearly) in place of ICT's chord, and any lid vertex left
    /// inside the eyeball's sphere plus [`LID_MARGIN_CM`] by whatever moved it (blink, squint,
    /// wide, gaze's lid deltas, correctives) is pushed out onto it along the radius.
    pub fn apply_lids(&self, b: &[f32], p: &mut [V3]) {
        let l = &self.layout;
        let deltas = &l.head.expression_deltas;
        for s in 0..2 {
            let Eye { centre, radius } = self.eyes[s];
            let w = b[l.blink[s]];
            for &i in &l.lids[s] {
                let i = i as usize;
                if w != 0.0 {
                    let d = deltas[l.blink[s]][i];
                    let (from, to) = (sub(self.neutral[i], centre), sub(add_scaled(self.neutral[i], d, 1.0), centre));
                    let arc = slerp_lerp(from, to, w);
                    // Swap the chord's w·δ for the arc's displacement.
                    p[i] = add_scaled(add_scaled(p[i], d, -w), sub(arc, from), 1.0);
                }
                let r = sub(p[i], centre);
                let dist = length(r);
                let floor = radius + LID_MARGIN_CM;
                if dist < floor && dist > 1e-6 {
                    p[i] = add_scaled(centre, r, floor / dist);
                }
            }
        }
    }

    /// Lips seal without crossing: where an upper-lip vertex has come below its lower-lip
    /// partner (mouthClose, mouthPress, mouthRoll, a jaw combination), both meet at their mean
    /// height — the lips press flat against each other instead of passing through.
    pub fn apply_lip_seal(&self, p: &mut [V3]) {
        for &(u, l) in &self.lip_pairs {
            let (u, l) = (u as usize, l as usize);
            if p[u][1] < p[l][1] + LIP_SEAL_GAP_CM {
                let mid = 0.5 * (p[u][1] + p[l][1]);
                p[u][1] = mid + 0.5 * LIP_SEAL_GAP_CM;
                p[l][1] = mid - 0.5 * LIP_SEAL_GAP_CM;
            }
        }
    }
}

/// The point at fraction `t` from `from` to `to` (both from a sphere's centre) along the
/// sphere: the direction turned by t × the angle between them, the length interpolated.
fn slerp_lerp(from: V3, to: V3, t: f32) -> V3 {
    let (ra, rb) = (length(from), length(to));
    if ra < 1e-6 || rb < 1e-6 {
        return add_scaled(from, sub(to, from), t);
    }
    let (ua, ub) = (from.map(|x| x / ra), to.map(|x| x / rb));
    let cos = (ua[0] * ub[0] + ua[1] * ub[1] + ua[2] * ub[2]).clamp(-1.0, 1.0);
    let angle = cos.acos();
    let r = ra + (rb - ra) * t;
    if angle < 1e-5 {
        return add_scaled(from, sub(to, from), t);
    }
    let (wa, wb) = (((1.0 - t) * angle).sin() / angle.sin(), (t * angle).sin() / angle.sin());
    [0, 1, 2].map(|k| r * (wa * ua[k] + wb * ub[k]))
}

/// The built-in head and its layout, decoded once per process (half a second) and shared.
pub fn builtin_layout() -> Result<Arc<RigLayout>> {
    static LAYOUT: OnceLock<std::result::Result<Arc<RigLayout>, String>> = OnceLock::new();
    LAYOUT
        .get_or_init(|| Head::builtin().map(|h| Arc::new(RigLayout::new(Arc::new(h)))).map_err(|e| e.to_string()))
        .clone()
        .map_err(|e| Error::invalid("head", "ict", e))
}

/// Energy (Σ‖·‖² over vertices and probes, cm²) of the non-additive part
/// truth(b) − (neutral + Σₑ bₑ·(truth(eₑ at 1) − neutral)) over `rigs` and `probes`, with
/// `mechanisms` on, and of its identity-specific part (minus its mean over the rigs, per probe
/// and vertex); the shares a mechanism holds are what the energy loses with it off
/// ([`mechanism_shares`]). `probes` are weight vectors over the head's expressions; singles
/// the additive model takes from the truth at weight 1 (as the probe's statics do).
pub fn non_additive_energy(rigs: &[HeadRig], probes: &[Vec<f32>], mechanisms: Mechanisms) -> Result<(f64, f64)> {
    let Some(first) = rigs.first() else { return Ok((0.0, 0.0)) };
    let (v, e) = (first.vertex_count(), first.layout.head.expressions.len());
    let used: Vec<usize> = (0..e).filter(|&k| probes.iter().any(|b| b.get(k).is_some_and(|&w| w != 0.0))).collect();
    // Per rig: its neutral and its single expressions' deltas at weight 1 (those the probes use).
    let mut bases: Vec<(Vec<V3>, Vec<Option<Vec<V3>>>)> = Vec::with_capacity(rigs.len());
    for rig in rigs {
        let neutral = rig.positions_cm(&vec![0.0; e], mechanisms)?;
        let mut singles: Vec<Option<Vec<V3>>> = vec![None; e];
        for &k in &used {
            let mut b = vec![0.0; e];
            b[k] = 1.0;
            singles[k] = Some(rig.positions_cm(&b, mechanisms)?.iter().zip(&neutral).map(|(p, n)| sub(*p, *n)).collect());
        }
        bases.push((neutral, singles));
    }
    let n = rigs.len() as f64;
    let (mut total, mut specific) = (0.0f64, 0.0f64);
    for b in probes {
        let mut residuals: Vec<Vec<V3>> = Vec::with_capacity(rigs.len());
        for (rig, (neutral, singles)) in rigs.iter().zip(&bases) {
            let mut r = rig.positions_cm(b, mechanisms)?;
            for i in 0..v {
                r[i] = sub(r[i], neutral[i]);
            }
            for &k in &used {
                if let (Some(s), true) = (&singles[k], b[k] != 0.0) {
                    for i in 0..v {
                        r[i] = add_scaled(r[i], s[i], -b[k]);
                    }
                }
            }
            residuals.push(r);
        }
        for i in 0..v {
            for c in 0..3 {
                let mean = residuals.iter().map(|r| r[i][c] as f64).sum::<f64>() / n;
                for r in &residuals {
                    let x = r[i][c] as f64;
                    total += x * x;
                    specific += (x - mean).powi(2);
                }
            }
        }
    }
    Ok((total, specific))
}

/// Each mechanism's share of the non-additive energy (1 − energy with it off / with all on),
/// the identity-specific share with all on, and the total energy (cm²).
pub fn mechanism_shares(rigs: &[HeadRig], probes: &[Vec<f32>]) -> Result<(Vec<(&'static str, f64)>, f64, f64)> {
    let (total, specific) = non_additive_energy(rigs, probes, Mechanisms::ALL)?;
    let mut shares = Vec::new();
    for (name, m) in Mechanisms::each_off() {
        let (without, _) = non_additive_energy(rigs, probes, m)?;
        shares.push((name, if total > 0.0 { 1.0 - without / total } else { 0.0 }));
    }
    Ok((shares, if total > 0.0 { specific / total } else { 0.0 }, total))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::ict::gaussians;

    fn rigs(n: usize) -> Vec<HeadRig> {
        let layout = builtin_layout().unwrap();
        let k = layout.head.identity_modes.len();
        let c = gaussians(5, n * k);
        c.chunks(k).map(|c| HeadRig::new(layout.clone(), c)).collect()
    }

    fn weights(head: &Head, set: &[(&str, f32)]) -> Vec<f32> {
        let mut b = vec![0.0; head.expressions.len()];
        for &(n, w) in set {
            b[head.expression_index(n).unwrap()] = w;
        }
        b
    }

    fn random_weights(head: &Head, rng: &mut SplitMix64, names: &[&str]) -> Vec<f32> {
        let set: Vec<(&str, f32)> = names.iter().map(|&n| (n, rng.uniform() * 1.2 - 0.1)).collect();
        weights(head, &set)
    }

    fn dist(a: V3, b: V3) -> f32 {
        length(sub(a, b))
    }

    /// Distance of `p` from the x-axis through `a`.
    fn from_axis(p: V3, a: V3) -> f32 {
        (p[1] - a[1]).hypot(p[2] - a[2])
    }

    #[test]
    fn the_jaw_turns_on_an_arc_about_an_identity_specific_hinge() {
        let rigs = rigs(2);
        let layout = &rigs[0].layout;
        let head = &layout.head;
        let lower = layout.lower_teeth();
        assert!(lower.len() > 1000, "{} lower-teeth vertices", lower.len());
        let chin = head.landmarks[8] as usize;
        for rig in &rigs {
            let (axis, _) = rig.hinge_axis();
            let neutral = rig.positions_cm(&weights(head, &[]), Mechanisms::ALL).unwrap();
            // Lower teeth keep their distance from the hinge axis at every opening.
            for w in [0.25, 0.5, 1.0, 1.5] {
                let p = rig.positions_cm(&weights(head, &[("jawOpen", w)]), Mechanisms::ALL).unwrap();
                for &i in lower.iter().step_by(7) {
                    let i = i as usize;
                    assert!((from_axis(p[i], axis) - from_axis(neutral[i], axis)).abs() < 1e-3, "vertex {i} at {w}");
                }
            }
            // At weight 1 the chin lands on ICT's jawOpen shape; halfway it is off the chord.
            let full = rig.positions_cm(&weights(head, &[("jawOpen", 1.0)]), Mechanisms::ALL).unwrap();
            let ict = add_scaled(rig.neutral[chin], head.expression_deltas[layout.jaw[0]][chin], 1.0);
            assert!(dist(full[chin], ict) < 1e-3, "{:?} vs {ict:?}", full[chin]);
            let half = rig.positions_cm(&weights(head, &[("jawOpen", 0.5)]), Mechanisms::ALL).unwrap();
            let tooth = lower[lower.len() / 2] as usize;
            let chord = [0, 1, 2].map(|c| 0.5 * (neutral[tooth][c] + full[tooth][c]));
            assert!(dist(half[tooth], chord) > 0.01, "the path is curved: {} cm off the chord", dist(half[tooth], chord));
        }
        assert!(dist(rigs[0].hinge_axis().0, rigs[1].hinge_axis().0) > 0.01, "the hinge is the identity's");
    }

    #[test]
    fn teeth_and_eyeballs_keep_their_shape_under_random_weights() {
        let rig = &rigs(1)[0];
        let head = &rig.layout.head;
        let (teeth, eyeballs) = rig.layout.rigid_parts();
        let teeth_range = head.part("teeth").unwrap().triangles;
        let eye_ranges = [head.part("eyeball_left").unwrap().triangles, head.part("eyeball_right").unwrap().triangles];
        assert!(teeth.len() == 4412 && eyeballs[0][1] > eyeballs[0][0]);
        let edges = |p: &[V3], range: [usize; 2]| -> Vec<f32> { head.mesh.triangles[range[0]..range[1]].iter().flat_map(|t| [(t[0], t[1]), (t[1], t[2])]).map(|(a, b)| dist(p[a as usize], p[b as usize])).collect() };
        let neutral = rig.positions_cm(&vec![0.0; 57], Mechanisms::ALL).unwrap();
        let mut rng = SplitMix64(11);
        let names: Vec<&str> = head.expressions.iter().map(String::as_str).collect();
        for _ in 0..6 {
            // Every expression at once, random weights in [−0.1, 1.1]; the pupils alone change
            // the eyeball (its iris), so the eyeballs compare against the same pupils.
            let b = random_weights(head, &mut rng, &names);
            let p = rig.positions_cm(&b, Mechanisms::ALL).unwrap();
            let mut pupils_only = vec![0.0; 57];
            for e in rig.layout.pupil {
                pupils_only[e] = b[e];
            }
            let still = rig.positions_cm(&pupils_only, Mechanisms::ALL).unwrap();
            let same = |a: Vec<f32>, b: Vec<f32>| a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
            assert!(same(edges(&p, teeth_range), edges(&neutral, teeth_range)) < 1e-4);
            for r in eye_ranges {
                assert!(same(edges(&p, r), edges(&still, r)) < 1e-4);
            }
        }
        // Upper teeth do not move at all; the eyeball does turn.
        let b = weights(head, &[("jawOpen", 1.0), ("eyeLookUp_L", 1.0)]);
        let p = rig.positions_cm(&b, Mechanisms::ALL).unwrap();
        let upper: Vec<u32> = teeth.iter().copied().filter(|i| !rig.layout.lower_teeth().contains(i)).collect();
        assert!(upper.len() > 1000 && upper.iter().all(|&i| p[i as usize] == rig.neutral[i as usize]));
        let ball = eyeballs[0];
        let front = (ball[0]..ball[1]).max_by(|&a, &b| rig.neutral[a][2].total_cmp(&rig.neutral[b][2])).unwrap();
        assert!(p[front][1] - rig.neutral[front][1] > 0.3, "looking up raises the pupil: {}", p[front][1] - rig.neutral[front][1]);
    }

    #[test]
    fn no_lid_vertex_enters_the_eyeball() {
        let rigs = rigs(2);
        let head = &rigs[0].layout.head;
        let names = ["eyeBlink_L", "eyeBlink_R", "eyeSquint_L", "eyeSquint_R", "eyeWide_L", "eyeWide_R", "eyeLookUp_L", "eyeLookDown_L", "eyeLookIn_L", "eyeLookOut_L", "eyeLookUp_R", "eyeLookDown_R", "eyeLookIn_R", "eyeLookOut_R", "cheekSquint_L", "cheekSquint_R"];
        let mut rng = SplitMix64(3);
        let mut linear_inside = 0;
        for rig in &rigs {
            for _ in 0..8 {
                let b = random_weights(head, &mut rng, &names);
                let p = rig.positions_cm(&b, Mechanisms::ALL).unwrap();
                let lin = rig.positions_cm(&b, Mechanisms { lids: false, ..Mechanisms::ALL }).unwrap();
                for s in 0..2 {
                    let (c, r) = rig.eyeball_sphere(s);
                    for &i in rig.layout.lids(s) {
                        assert!(dist(p[i as usize], c) >= r + LID_MARGIN_CM - 1e-4, "lid vertex {i}");
                        linear_inside += (dist(lin[i as usize], c) < r) as usize;
                    }
                }
            }
        }
        assert!(linear_inside > 0, "ICT's linear lids do enter the eyeball's sphere somewhere");
        // The blink's lid follows the sphere: halfway, a moving lid vertex is no nearer the
        // centre than the chord's midpoint would put it.
        let rig = &rigs[0];
        let (c, _) = rig.eyeball_sphere(0);
        let half = rig.positions_cm(&weights(head, &[("eyeBlink_L", 0.5)]), Mechanisms::ALL).unwrap();
        let lin = rig.positions_cm(&weights(head, &[("eyeBlink_L", 0.5)]), Mechanisms::NONE).unwrap();
        let bl = &head.expression_deltas[rig.layout.blink[0]];
        let moving = rig.layout.lids(0).iter().map(|&i| i as usize).max_by(|&a, &b| length(bl[a]).total_cmp(&length(bl[b]))).unwrap();
        assert!(dist(half[moving], c) > dist(lin[moving], c) + 1e-3);
    }

    #[test]
    fn lips_do_not_cross() {
        let rig = &rigs(1)[0];
        let head = &rig.layout.head;
        let pairs = rig.lip_pairs();
        assert!(pairs.len() > 100, "{} lip pairs", pairs.len());
        let names = ["mouthClose", "mouthPress_L", "mouthPress_R", "mouthRollUpper", "mouthRollLower", "jawOpen", "mouthFunnel", "mouthPucker", "mouthShrugLower", "mouthShrugUpper"];
        let mut rng = SplitMix64(9);
        let mut crossed_linear = 0;
        for _ in 0..10 {
            let b = random_weights(head, &mut rng, &names);
            let p = rig.positions_cm(&b, Mechanisms::ALL).unwrap();
            let lin = rig.positions_cm(&b, Mechanisms::NONE).unwrap();
            for &(u, l) in pairs {
                assert!(p[u as usize][1] >= p[l as usize][1] - 1e-5, "pair ({u}, {l})");
                crossed_linear += (lin[u as usize][1] < lin[l as usize][1]) as usize;
            }
        }
        assert!(crossed_linear > 0, "ICT's linear lips do cross");
    }

    #[test]
    fn ict_rig_has_arkit_names_is_deterministic_and_its_traits_follow_the_identity() {
        let head = builtin_layout().unwrap().head.clone();
        assert_eq!(&head.expressions[..53], &crate::dataset::ict::ICT_EXPRESSIONS[..]);
        for name in ["jawOpen", "mouthClose", "eyeBlink_L", "eyeLookIn_R", "mouthSmile_L", "cheekSquint_R", "tongueOut"] {
            assert_eq!(head.expression_index(name).is_some(), name != "tongueOut", "{name}: ICT has no tongueOut");
        }
        let (a, b) = (rigs(2), rigs(2));
        let w = weights(&head, &[("jawOpen", 0.7), ("mouthClose", 0.6), ("mouthSmile_L", 0.8), ("cheekSquint_L", 0.9)]);
        assert!(a[1].positions(&w).unwrap() == b[1].positions(&w).unwrap());
        assert_eq!(a[0].traits, IdentityTraits::of(&gaussians(5, 100)));
        assert_ne!(a[0].traits, a[1].traits);
        // Correctives add nothing to a single expression; the neutral is the identity's.
        let single = weights(&head, &[("mouthSmile_L", 1.0)]);
        assert!(a[0].positions_cm(&single, Mechanisms::ALL).unwrap() == a[0].positions_cm(&single, Mechanisms { correctives: false, ..Mechanisms::ALL }).unwrap());
        assert!(a[0].positions_cm(&vec![0.0; 57], Mechanisms::ALL).unwrap() == a[0].neutral);
        let e = a[0].positions(&[0.0; 3]).unwrap_err().to_string();
        assert!(e.contains("blendweights") && e.contains("57"), "{e}");
        assert!(a[0].layout.linear_because.is_none());
        // A head without ICT's parts gets ICT's deltas alone.
        let mut bare = (*head).clone();
        bare.parts.clear();
        let linear = RigLayout::new(Arc::new(bare));
        assert!(linear.linear_because.as_deref().is_some_and(|why| why.contains("part")), "{:?}", linear.linear_because);
        let rig = HeadRig::new(Arc::new(linear), &gaussians(5, 100));
        let p = rig.positions_cm(&w, Mechanisms::ALL).unwrap();
        let want: Vec<V3> = (0..rig.vertex_count()).map(|i| w.iter().enumerate().fold(rig.neutral[i], |q, (e, &x)| add_scaled(q, head.expression_deltas[e][i], x))).collect();
        assert!(p.iter().zip(&want).all(|(a, b)| dist(*a, *b) < 1e-4));
    }

    #[test]
    fn each_mechanism_holds_a_share_of_the_non_additive_part() {
        let rigs = rigs(2);
        let head = &rigs[0].layout.head;
        let probes: Vec<Vec<f32>> = [
            vec![("jawOpen", 0.5)],
            vec![("jawOpen", 0.8), ("mouthClose", 0.7)],
            vec![("mouthSmile_L", 0.9), ("cheekSquint_L", 0.8)],
            vec![("eyeBlink_L", 0.5), ("eyeSquint_L", 0.6)],
            vec![("eyeLookUp_R", 0.7), ("eyeLookIn_R", 0.5)],
            vec![("mouthPress_L", 1.0), ("mouthPress_R", 1.0), ("mouthRollUpper", 0.8)],
            vec![("browInnerUp_L", 1.0), ("browOuterUp_L", 1.0), ("eyeWide_L", 1.0), ("mouthSmile_L", 1.0), ("mouthDimple_L", 1.0), ("cheekRaiser_L", 1.0)],
        ]
        .iter()
        .map(|set| weights(head, set))
        .collect();
        let (linear, _) = non_additive_energy(&rigs, &probes, Mechanisms::NONE).unwrap();
        assert!(linear < 1e-6, "ICT's deltas alone are additive: {linear}");
        let (shares, specific, total) = mechanism_shares(&rigs, &probes).unwrap();
        assert!(total > 0.1, "{total} cm²");
        for (name, share) in &shares {
            assert!(*share > 0.0, "{name}: {share}");
        }
        assert!((0.0..1.0).contains(&specific), "{specific}");
    }
}
