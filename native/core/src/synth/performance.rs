//! Dynamic performances: smooth random trajectories through blendweight space — a "speech"
//! sequence (visemes on a syllable rhythm, blinks, brow accents) and a "workout" sequence
//! (expressions and co-activations with onsets, holds and releases), a "combinations" sequence
//! that sweeps broadly over single expressions at any intensity, pairs (conflicting ones
//! included) and triples, for the yardstick's true-weight frames — and the least-squares fit
//! of a subject's linear blendshape model to each frame, whose weights the dataset stores (§3.2).

use super::curve::smoothstep;
use super::expressions::{expression_index, CONFLICTING_PAIRS, EXPRESSIONS};
use super::random::Rng;
use crate::dataset::blendweight_fit::BlendshapeBasis;

/// Expressions that tend to fire together (co-activations in the workout).
const GROUPS: [&[(&str, f32)]; 14] = [
    &[("smile", 1.0), ("eye_squint", 0.5)],
    &[("smile", 0.8), ("jaw_open", 0.4), ("brow_raise", 0.3)],
    &[("jaw_open", 1.0), ("brow_raise", 0.6), ("eye_wide", 0.5)],
    &[("frown", 0.9), ("brow_lower", 0.7)],
    &[("pucker", 1.0)],
    &[("funnel", 0.9), ("jaw_open", 0.2)],
    &[("mouth_left", 1.0), ("jaw_left", 0.3)],
    &[("mouth_right", 1.0), ("jaw_right", 0.3)],
    &[("lips_press", 1.0), ("brow_lower", 0.3)],
    &[("lip_upper_raise", 0.8), ("nose_wrinkle", 0.7)],
    &[("lip_lower_depress", 0.9), ("frown", 0.3)],
    &[("cheek_puff", 1.0)],
    &[("cheek_suck", 0.9), ("pucker", 0.3)],
    &[("brow_inner_up", 1.0), ("frown", 0.4)],
];

/// Visemes of the speech sequence (the last: a bilabial release, lips still pressed as the jaw
/// drops).
const VISEMES: [&[(&str, f32)]; 9] = [
    &[("jaw_open", 0.55)],
    &[("jaw_open", 0.3), ("smile", 0.25)],
    &[("funnel", 0.6), ("jaw_open", 0.2)],
    &[("pucker", 0.6)],
    &[("lips_press", 0.7)],
    &[("lip_lower_depress", 0.5), ("jaw_open", 0.2)],
    &[("jaw_open", 0.15)],
    &[("lip_upper_raise", 0.3), ("jaw_open", 0.3)],
    &[("lips_press", 0.6), ("jaw_open", 0.35)],
];

/// The expressions a trajectory drives: the procedural rig's 23 ([`EXPRESSIONS`]), or ICT's
/// ARKit-named ones, onto which each gesture (a name of [`EXPRESSIONS`]) maps through
/// [`ARKIT_GESTURES`]; ARKit's eyes also look around (saccades), which the procedural rig's
/// cannot.
#[derive(Clone, Copy)]
pub enum Vocabulary<'a> {
    Procedural,
    Arkit(&'a [String]),
}

/// Each procedural gesture as ARKit's shapes, each at the gesture's weight. ARKit has no cheek
/// suck: the lips rolled in are its nearest.
pub const ARKIT_GESTURES: [(&str, &[&str]); 23] = [
    ("jaw_open", &["jawOpen"]),
    ("smile", &["mouthSmile_L", "mouthSmile_R"]),
    ("smile_left", &["mouthSmile_L"]),
    ("smile_right", &["mouthSmile_R"]),
    ("frown", &["mouthFrown_L", "mouthFrown_R"]),
    ("pucker", &["mouthPucker"]),
    ("funnel", &["mouthFunnel"]),
    ("mouth_left", &["mouthLeft"]),
    ("mouth_right", &["mouthRight"]),
    ("lips_press", &["mouthPress_L", "mouthPress_R"]),
    ("lip_upper_raise", &["mouthUpperUp_L", "mouthUpperUp_R"]),
    ("lip_lower_depress", &["mouthLowerDown_L", "mouthLowerDown_R"]),
    ("cheek_puff", &["cheekPuff_L", "cheekPuff_R"]),
    ("cheek_suck", &["mouthRollLower", "mouthRollUpper"]),
    ("brow_raise", &["browOuterUp_L", "browOuterUp_R", "browInnerUp_L", "browInnerUp_R"]),
    ("brow_lower", &["browDown_L", "browDown_R"]),
    ("brow_inner_up", &["browInnerUp_L", "browInnerUp_R"]),
    ("eye_blink", &["eyeBlink_L", "eyeBlink_R"]),
    ("eye_squint", &["eyeSquint_L", "eyeSquint_R"]),
    ("eye_wide", &["eyeWide_L", "eyeWide_R"]),
    ("nose_wrinkle", &["noseSneer_L", "noseSneer_R"]),
    ("jaw_left", &["jawLeft"]),
    ("jaw_right", &["jawRight"]),
];

impl Vocabulary<'_> {
    pub fn len(&self) -> usize {
        match self {
            Vocabulary::Procedural => EXPRESSIONS.len(),
            Vocabulary::Arkit(names) => names.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn index(&self, name: &str) -> Option<usize> {
        match self {
            Vocabulary::Procedural => expression_index(name),
            Vocabulary::Arkit(names) => names.iter().position(|n| n == name),
        }
    }

    /// The expressions (indices) gesture `name` moves; ARKit's shapes the head lacks are left out.
    fn gesture(&self, name: &str) -> Vec<usize> {
        match self {
            Vocabulary::Procedural => vec![expression_index(name).expect("known expression")],
            Vocabulary::Arkit(_) => ARKIT_GESTURES.iter().find(|(g, _)| *g == name).expect("every gesture is mapped").1.iter().filter_map(|n| self.index(n)).collect(),
        }
    }

    fn vector(&self, pairs: &[(&str, f32)], scale: f32) -> Vec<f32> {
        let mut b = vec![0.0; self.len()];
        for (name, w) in pairs {
            for k in self.gesture(name) {
                b[k] += w * scale;
            }
        }
        b
    }
}

/// Adds a trapezoid envelope (smooth attack, hold, smooth release) of `target` starting at `onset`.
fn add_event(frames: &mut [Vec<f32>], target: &[f32], onset: usize, attack: usize, hold: usize, release: usize) {
    let end = onset + attack + hold + release;
    for (f, frame) in frames.iter_mut().enumerate().take(end.min(usize::MAX)).skip(onset) {
        let t = (f - onset) as f32;
        let env = smoothstep(0.0, attack as f32, t) * (1.0 - smoothstep((attack + hold) as f32, (attack + hold + release) as f32, t));
        for (w, x) in frame.iter_mut().zip(target) {
            *w += env * x;
        }
    }
}

/// Blinks every 2–5 seconds at 30 fps.
fn add_blinks(vocabulary: &Vocabulary, frames: &mut [Vec<f32>], rng: &mut Rng) {
    let blink = vocabulary.vector(&[("eye_blink", 1.0)], 1.0);
    let mut f = rng.below(60);
    while f < frames.len() {
        add_event(frames, &blink, f, 2, 1, 3);
        f += 60 + rng.below(90);
    }
}

/// Gaze shifts (ARKit's eyes): both eyes turn together to a new direction every 0.3–2 s at
/// 30 fps, in 2–4 frames (a saccade), and hold; a third of the fixations look straight ahead.
fn add_saccades(vocabulary: &Vocabulary, frames: &mut [Vec<f32>], rng: &mut Rng) {
    let look: Vec<Option<usize>> = ["eyeLookOut_L", "eyeLookIn_L", "eyeLookIn_R", "eyeLookOut_R", "eyeLookUp_L", "eyeLookUp_R", "eyeLookDown_L", "eyeLookDown_R"].iter().map(|n| vocabulary.index(n)).collect();
    if look.iter().all(Option::is_none) {
        return;
    }
    // (horizontal, vertical) in [-1, 1]: + is the subject's left and up.
    let direction = |h: f32, v: f32| -> Vec<f32> {
        let mut b = vec![0.0f32; vocabulary.len()];
        let amounts = [h.max(0.0), (-h).max(0.0), h.max(0.0), (-h).max(0.0), v.max(0.0), v.max(0.0), (-v).max(0.0), (-v).max(0.0)];
        // Looking left is the left eye out and the right eye in.
        for (e, a) in look.iter().zip(amounts) {
            if let Some(e) = e {
                b[*e] = a;
            }
        }
        b
    };
    let (mut from, mut f) = ((0.0f32, 0.0f32), rng.below(20));
    while f < frames.len() {
        let to = if rng.uniform() < 0.33 { (0.0, 0.0) } else { (rng.range(-0.9, 0.9), rng.range(-0.6, 0.6)) };
        let (shift, hold) = (2 + rng.below(3), 9 + rng.below(51));
        for (t, frame) in frames.iter_mut().enumerate().skip(f).take(shift + hold) {
            let k = smoothstep(0.0, shift as f32, (t - f + 1) as f32);
            let b = direction(from.0 + k * (to.0 - from.0), from.1 + k * (to.1 - from.1));
            for (w, x) in frame.iter_mut().zip(&b) {
                *w += x;
            }
        }
        from = to;
        f += shift + hold;
    }
}

/// A random combination pose: one expression at any intensity, a pair (a fifth of the time one
/// that pulls against itself), or three to four expressions at once.
fn combination(vocabulary: &Vocabulary, rng: &mut Rng) -> Vec<f32> {
    let e = vocabulary.len();
    let mut b = vec![0.0f32; e];
    let pick = rng.uniform();
    if pick < 0.2 {
        b[rng.below(e)] = rng.range(0.1, 1.0);
    } else if pick < 0.4 {
        let (x, y) = CONFLICTING_PAIRS[rng.below(CONFLICTING_PAIRS.len())];
        for gesture in [x, y] {
            let w = rng.range(0.4, 1.0);
            for k in vocabulary.gesture(gesture) {
                b[k] = w;
            }
        }
    } else {
        // A head with fewer expressions than the set (a crafted FaceXModel folder) takes them all.
        let count = (if pick < 0.7 { 2 } else { 3 + rng.below(2) }).min(e);
        let mut chosen = 0;
        while chosen < count {
            let k = rng.below(e);
            if b[k] == 0.0 {
                b[k] = rng.range(0.15, 1.0);
                chosen += 1;
            }
        }
    }
    b
}

/// The ground-truth blendweights of a `frames`-long sequence of `kind` ("speech", "workout" or
/// "combinations") on the procedural rig's expressions.
pub fn trajectory(kind: &str, frames: usize, rng: &mut Rng) -> Vec<Vec<f32>> {
    trajectory_on(&Vocabulary::Procedural, kind, frames, rng)
}

/// [`trajectory`] on `vocabulary`'s expressions: the same gestures, visemes and combinations
/// (on the procedural rig's, the same weights from the same `rng`), and on ARKit's, saccades.
pub fn trajectory_on(vocabulary: &Vocabulary, kind: &str, frames: usize, rng: &mut Rng) -> Vec<Vec<f32>> {
    let e = vocabulary.len();
    let mut out = vec![vec![0.0f32; e]; frames];
    if e == 0 {
        return out;
    }
    if kind == "combinations" {
        // A new pose every 3–5 frames, each frame a smooth blend from the last pose to the next:
        // no two frames alike, so every frame adds a combination or an intensity.
        let (mut from, mut to) = (vec![0.0f32; e], combination(vocabulary, rng));
        let (mut start, mut len) = (0, 3 + rng.below(3));
        for (f, frame) in out.iter_mut().enumerate() {
            if f >= start + len {
                (from, to) = (to, combination(vocabulary, rng));
                (start, len) = (f, 3 + rng.below(3));
            }
            let k = smoothstep(0.0, len as f32, (f - start + 1) as f32);
            for ((w, a), b) in frame.iter_mut().zip(&from).zip(&to) {
                *w = a + k * (b - a);
            }
        }
        return out;
    }
    if kind == "speech" {
        // Syllables: viseme targets every 4–9 frames, blended smoothly.
        let mut f = 0;
        while f < frames {
            let len = 4 + rng.below(6);
            let target = vocabulary.vector(VISEMES[rng.below(VISEMES.len())], rng.range(0.6, 1.3));
            add_event(&mut out, &target, f.saturating_sub(2), 3, len.saturating_sub(3), 3);
            f += len + if rng.uniform() < 0.1 { 10 + rng.below(15) } else { 0 };
        }
        let mut f = rng.below(40);
        while f < frames {
            let accent = vocabulary.vector(&[("brow_raise", rng.range(0.3, 0.8))], 1.0);
            add_event(&mut out, &accent, f, 5, 5 + rng.below(15), 8);
            f += 40 + rng.below(80);
        }
    } else {
        let mut f = 0;
        while f < frames {
            let (attack, hold, release) = (6 + rng.below(10), 5 + rng.below(25), 6 + rng.below(10));
            let target = vocabulary.vector(GROUPS[rng.below(GROUPS.len())], rng.range(0.5, 1.2));
            add_event(&mut out, &target, f, attack, hold, release);
            // Events overlap sometimes: the next one may start before this one is released.
            f += attack + hold + release - rng.below(release + attack / 2);
        }
    }
    add_blinks(vocabulary, &mut out, rng);
    add_saccades(vocabulary, &mut out, rng);
    for frame in &mut out {
        for w in frame.iter_mut() {
            *w = w.clamp(0.0, 1.3);
        }
    }
    out
}

/// A subject's linear blendshape model N + Σ b_k (E_k − N), prepared for least-squares fits.
pub struct LinearModel {
    neutral: Vec<[f32; 3]>,
    deltas: Vec<Vec<[f32; 3]>>,
    /// The dataset's own fit (`dataset::blendweight_fit`), on the same deltas.
    basis: BlendshapeBasis,
}

/// Bounds of fitted weights: non-negative (like an animator's sliders) up to the hard maximum.
/// Unbounded least squares "explains" a nonlinear jaw with funnel = 1.5 and pucker = −1.
pub const FIT_BOUNDS: (f32, f32) = (0.0, super::expressions::HARD_RANGE.1);

impl LinearModel {
    /// From the neutral and the E static expressions (each at weight 1).
    pub fn new(neutral: &[[f32; 3]], expressions: &[Vec<[f32; 3]>]) -> Self {
        let deltas: Vec<Vec<[f32; 3]>> = expressions.iter().map(|e| e.iter().zip(neutral).map(|(p, n)| [p[0] - n[0], p[1] - n[1], p[2] - n[2]]).collect()).collect();
        let refs: Vec<&[[f32; 3]]> = deltas.iter().map(Vec::as_slice).collect();
        let basis = BlendshapeBasis::new(neutral, &refs).expect("a rig's shapes share its vertex count");
        LinearModel { neutral: neutral.to_vec(), deltas, basis }
    }

    /// The box-constrained ([`FIT_BOUNDS`]) least-squares blendweights of `target` and the RMS
    /// per-vertex residual of the fit.
    pub fn fit(&self, target: &[[f32; 3]]) -> (Vec<f32>, f32) {
        self.basis.fit_within(target, Some(FIT_BOUNDS)).expect("a rig's frames share its vertex count")
    }

    pub fn evaluate(&self, b: &[f32]) -> Vec<[f32; 3]> {
        let mut out = self.neutral.clone();
        for (w, d) in b.iter().zip(&self.deltas) {
            if *w != 0.0 {
                for (o, d) in out.iter_mut().zip(d) {
                    o[0] += w * d[0];
                    o[1] += w * d[1];
                    o[2] += w * d[2];
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trajectories_are_smooth_reproducible_and_coactivate() {
        let a = trajectory("workout", 300, &mut Rng::new(3));
        assert_eq!(a, trajectory("workout", 300, &mut Rng::new(3)));
        let max_step = a.windows(2).flat_map(|w| w[0].iter().zip(&w[1]).map(|(x, y)| (x - y).abs())).fold(0.0, f32::max);
        assert!(max_step < 0.6, "jumps by {max_step} between frames");
        let co = a.iter().filter(|f| f.iter().filter(|&&w| w > 0.2).count() >= 2).count();
        assert!(co > 20, "only {co} frames with co-activations");
        let s = trajectory("speech", 200, &mut Rng::new(3));
        let jaw = expression_index("jaw_open").unwrap();
        assert!(s.iter().filter(|f| f[jaw] > 0.2).count() > 30);
    }

    #[test]
    fn combinations_cover_intensities_pairs_conflicts_and_triples_without_repeating_a_frame() {
        let c = trajectory("combinations", 400, &mut Rng::new(5));
        assert_eq!(c, trajectory("combinations", 400, &mut Rng::new(5)));
        let active = |f: &Vec<f32>| f.iter().filter(|&&w| w > 0.05).count();
        assert!(c.iter().filter(|f| active(f) == 1).count() > 10);
        assert!(c.iter().filter(|f| active(f) >= 3).count() > 60);
        let conflicting = |f: &Vec<f32>| CONFLICTING_PAIRS.iter().any(|(a, b)| f[expression_index(a).unwrap()] > 0.3 && f[expression_index(b).unwrap()] > 0.3);
        assert!(c.iter().filter(|f| conflicting(f)).count() > 30);
        let intermediate = c.iter().flatten().filter(|&&w| w > 0.1 && w < 0.9).count();
        assert!(intermediate > 400, "{intermediate}");
        assert!(c.windows(2).all(|w| w[0] != w[1]), "a frame repeats");
        assert!(c.iter().flatten().all(|&w| (0.0..=1.0).contains(&w)));
    }

    #[test]
    fn on_arkit_names_the_gestures_map_and_both_eyes_look_around_together() {
        let names: Vec<String> = ["jawOpen", "mouthSmile_L", "mouthSmile_R", "eyeBlink_L", "eyeBlink_R", "eyeLookOut_L", "eyeLookIn_L", "eyeLookIn_R", "eyeLookOut_R", "eyeLookUp_L", "eyeLookUp_R", "eyeLookDown_L", "eyeLookDown_R", "browInnerUp_L", "browInnerUp_R"].iter().map(|s| s.to_string()).collect();
        let arkit = Vocabulary::Arkit(&names);
        let at = |n: &str| names.iter().position(|x| x == n).unwrap();
        let s = trajectory_on(&arkit, "speech", 300, &mut Rng::new(3));
        assert_eq!(s, trajectory_on(&arkit, "speech", 300, &mut Rng::new(3)));
        assert!(s.iter().all(|f| f.len() == names.len()));
        assert!(s.iter().filter(|f| f[at("jawOpen")] > 0.2).count() > 30);
        // Blinks close both lids; gaze turns both eyes the same way (left: left out, right in).
        assert!(s.iter().any(|f| f[at("eyeBlink_L")] > 0.5) && s.iter().all(|f| f[at("eyeBlink_L")] == f[at("eyeBlink_R")]));
        assert!(s.iter().all(|f| f[at("eyeLookOut_L")] == f[at("eyeLookIn_R")] && f[at("eyeLookUp_L")] == f[at("eyeLookUp_R")]));
        let off_centre = s.iter().filter(|f| ["eyeLookOut_L", "eyeLookIn_L", "eyeLookUp_L", "eyeLookDown_L"].iter().any(|n| f[at(n)] > 0.1)).count();
        assert!(off_centre > 100 && off_centre < 290, "the eyes are off centre in {off_centre} of 300 frames");
        let max_step = s.windows(2).flat_map(|w| w[0].iter().zip(&w[1]).map(|(x, y)| (x - y).abs())).fold(0.0, f32::max);
        assert!(max_step < 0.8, "jumps by {max_step} between frames");
        // On the procedural rig's names the trajectories are what they were (no saccades).
        assert_eq!(trajectory_on(&Vocabulary::Procedural, "workout", 200, &mut Rng::new(4)), trajectory("workout", 200, &mut Rng::new(4)));
        let c = trajectory_on(&arkit, "combinations", 200, &mut Rng::new(5));
        assert!(c.iter().any(|f| f[at("mouthSmile_L")] > 0.3 && f[at("mouthSmile_L")] == f[at("mouthSmile_R")]), "a conflicting pair's smile is both sides");
        // A head with fewer expressions than a combination's set, or none, still gets its frames.
        let two: Vec<String> = vec!["jawOpen".into(), "eyeBlink_L".into()];
        let few = trajectory_on(&Vocabulary::Arkit(&two), "combinations", 100, &mut Rng::new(6));
        assert!(few.len() == 100 && few.iter().any(|f| f.iter().all(|&w| w > 0.0)));
        assert_eq!(trajectory_on(&Vocabulary::Arkit(&[]), "speech", 5, &mut Rng::new(6)), vec![Vec::<f32>::new(); 5]);
    }

    #[test]
    fn linear_fit_recovers_linear_combinations() {
        let n: Vec<[f32; 3]> = (0..30).map(|i| [i as f32, 0.0, 0.0]).collect();
        let e: Vec<Vec<[f32; 3]>> = (0..3).map(|k| n.iter().enumerate().map(|(i, p)| [p[0], ((i * (k + 1)) as f32).sin(), (k as f32) * (i as f32).cos()]).collect()).collect();
        let m = LinearModel::new(&n, &e);
        let target = m.evaluate(&[0.3, 0.5, 1.2]);
        let (b, res) = m.fit(&target);
        assert!((b[0] - 0.3).abs() < 1e-3 && (b[1] - 0.5).abs() < 1e-3 && (b[2] - 1.2).abs() < 1e-3, "{b:?}");
        assert!(res < 1e-3);
        // Outside the bounds the fit clamps and leaves a residual.
        let (b, res) = m.fit(&m.evaluate(&[0.3, -0.5, 1.2]));
        assert!(b.iter().all(|&w| (FIT_BOUNDS.0..=FIT_BOUNDS.1).contains(&w)) && res > 0.01, "{b:?} {res}");
    }
}
