//! The 23 named expressions (neutral is the zero vector) and how a blendweight vector becomes the
//! rig's muscle drives: saturating responses, per-sign limits and interactions (the smile opens
//! the lips only past ~0.6; mouth_left with mouth_right compresses the lips instead of cancelling).

use super::curve::{saturate, smoothstep};
use crate::{Error, Result};

/// The expressions of the built-in database, in blendweight order (the animator's sliders).
pub const EXPRESSIONS: [&str; 23] = [
    "jaw_open",
    "smile",
    "smile_left",
    "smile_right",
    "frown",
    "pucker",
    "funnel",
    "mouth_left",
    "mouth_right",
    "lips_press",
    "lip_upper_raise",
    "lip_lower_depress",
    "cheek_puff",
    "cheek_suck",
    "brow_raise",
    "brow_lower",
    "brow_inner_up",
    "eye_blink",
    "eye_squint",
    "eye_wide",
    "nose_wrinkle",
    "jaw_left",
    "jaw_right",
];

/// Blendweights outside this hard range are clamped (CONVENTIONS: hard range [−1, 2]).
pub const HARD_RANGE: (f32, f32) = (-1.0, 2.0);

/// Index of an expression by name.
pub fn expression_index(name: &str) -> Option<usize> {
    EXPRESSIONS.iter().position(|&n| n == name)
}

/// A blendweight vector with one expression at `weight`.
pub fn one_hot(name: &str, weight: f32) -> Vec<f32> {
    let mut b = vec![0.0; EXPRESSIONS.len()];
    if let Some(i) = expression_index(name) {
        b[i] = weight;
    }
    b
}

/// Checks a blendweight vector's length and finiteness.
pub fn check_blendweights(b: &[f32]) -> Result<()> {
    if b.len() != EXPRESSIONS.len() {
        return Err(Error::invalid("blendweights", format!("{} values", b.len()), format!("the built-in rig has {} expressions", EXPRESSIONS.len())));
    }
    if let Some(i) = b.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid(format!("blendweights[{i}] ({})", EXPRESSIONS[i]), b[i], "not finite"));
    }
    Ok(())
}

/// Pairs of expressions that pull against each other: probed at full weight by the yardstick
/// (`eval::nonlinearity`) and sampled by the "combinations" performances.
pub const CONFLICTING_PAIRS: [(&str, &str); 12] = [
    ("mouth_left", "mouth_right"),
    ("smile", "frown"),
    ("jaw_open", "lips_press"),
    ("pucker", "smile"),
    ("funnel", "smile"),
    ("brow_raise", "brow_lower"),
    ("eye_blink", "eye_wide"),
    ("cheek_puff", "cheek_suck"),
    ("jaw_left", "jaw_right"),
    ("smile_left", "smile_right"),
    ("jaw_open", "smile"),
    ("lips_press", "funnel"),
];

/// Where one identity's expressions change character: thresholds and onsets that come from its
/// anatomy (fuller lips hold a smile closed longer and keep their seal further into a jaw drop,
/// a long jaw hinges longer before it glides, a protruding eyeball slows the lid's last travel),
/// and how soon its muscles saturate. Because they move *where* a response bends, not only how
/// far it goes, the same blendweights make a different nonlinear expression on each face — what
/// no model linear in the identity can hold.
#[derive(Clone, Debug, PartialEq)]
pub struct Onsets {
    /// Smile drive at which the lips start to part (and the span over which they open).
    pub smile_open: f32,
    pub smile_open_span: f32,
    /// Jaw angles (rad) over which closed lips come apart, and pressed lips.
    pub seal_break: (f32, f32),
    pub press_break: (f32, f32),
    /// Jaw angles (rad) over which the condyles start to glide forward.
    pub glide: (f32, f32),
    /// The blink closes as 1 − (1 − b)^k.
    pub lid_exponent: f32,
    /// Saturation limits of the mouth-corner pull and of the jaw drop.
    pub corner_limit: f32,
    pub jaw_limit: f32,
    /// Power of the smooth maximum that merges drives sharing a muscle (3: the cubic norm; lower
    /// adds them more, higher takes the larger).
    pub shared_muscle_power: f32,
    /// How hard opposite mouth pulls compress and press the lips.
    pub fight_gain: f32,
    /// How much a cheek suck takes out of a puff (soft cheeks give more way).
    pub suck_against_puff: f32,
}

impl Onsets {
    /// The average face's (every shape parameter 0): the rig before identities moved its onsets.
    pub fn average() -> Self {
        Onsets { smile_open: 0.58, smile_open_span: 0.37, seal_break: (0.015, 0.07), press_break: (0.08, 0.22), glide: (0.08, 0.3), lid_exponent: 2.0, corner_limit: 1.3, jaw_limit: 1.4, shared_muscle_power: 3.0, fight_gain: 1.0, suck_against_puff: 0.8 }
    }

    /// The onsets of a face with these shape parameters (each about a standard normal, clipped
    /// at ±2.5): `lip_fullness`, `jaw_length` (face length and chin height together),
    /// `eye_protrusion` (eye size against eye depth), `fullness` (soft tissue), `jaw_width` and
    /// `mouth_width`.
    pub fn from_shape(lip_fullness: f32, jaw_length: f32, eye_protrusion: f32, fullness: f32, jaw_width: f32, mouth_width: f32) -> Self {
        let a = Onsets::average();
        let seal = (0.8 * lip_fullness).exp();
        let press = (0.7 * lip_fullness).exp();
        let glide = (0.7 * jaw_length).exp();
        Onsets {
            smile_open: (a.smile_open + 0.18 * lip_fullness).clamp(0.3, 0.9),
            smile_open_span: a.smile_open_span * (1.0 + 0.15 * lip_fullness).clamp(0.6, 1.4),
            seal_break: (a.seal_break.0 * seal, a.seal_break.1 * seal),
            press_break: (a.press_break.0 * press, a.press_break.1 * press),
            glide: (a.glide.0 * glide, a.glide.1 * glide.sqrt()),
            lid_exponent: a.lid_exponent * (0.5 * eye_protrusion).exp(),
            corner_limit: a.corner_limit * (-0.35 * fullness).exp(),
            jaw_limit: a.jaw_limit * (0.25 * jaw_width).exp(),
            shared_muscle_power: (a.shared_muscle_power * (-0.5 * fullness).exp()).clamp(1.3, 8.0),
            fight_gain: (0.7 * mouth_width).exp(),
            suck_against_puff: a.suck_against_puff * (0.7 * fullness).exp(),
        }
    }
}

/// A smooth maximum of two non-negative drives (the p-norm).
fn soft_max(a: f32, b: f32, p: f32) -> f32 {
    (a.max(0.0).powf(p) + b.max(0.0).powf(p)).powf(1.0 / p)
}

/// Muscle drives after saturation and interactions; angles in radians, lengths in mm (before the
/// identity's expressiveness scales them).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Drives {
    pub jaw_angle: f32,
    pub jaw_side: f32,
    /// Per side (subject's right, left): corner pull along the cheek arc (+ smile, − frown).
    pub corner_pull: [f32; 2],
    pub corner_down: [f32; 2],
    pub upper_lip_up: f32,
    pub lower_lip_down: f32,
    /// Lip compression toward the mouth centre (pucker, funnel, mouth_left+right).
    pub compress: f32,
    pub protrude: f32,
    pub mouth_shift: f32,
    pub press: f32,
    pub lip_thin: f32,
    pub cheek_raise: f32,
    pub puff: f32,
    pub chin_raise: f32,
    pub nose_wrinkle: f32,
    pub brow_up: f32,
    pub brow_down: f32,
    pub brow_inner: f32,
    /// Upper lid travel toward the meeting line (1 closed, negative opens wider).
    pub upper_lid: f32,
    pub lower_lid: f32,
    /// Blood flow: flush (smile, puff), lip blanching (press).
    pub flush: f32,
    pub blanch: f32,
    /// Lip roll about the lips' contact line (rad): + rolls the lips in (pressing), − everts them
    /// (funnel, pucker).
    pub lip_roll: f32,
}

impl Drives {
    /// The average face's drives (see [`Onsets::average`]).
    pub fn new(blendweights: &[f32]) -> Drives {
        Drives::with_onsets(blendweights, &Onsets::average())
    }

    /// The drives of a face whose thresholds and onsets are `onsets`.
    pub fn with_onsets(blendweights: &[f32], onsets: &Onsets) -> Drives {
        let w = |name: &str| {
            let i = expression_index(name).expect("known expression");
            blendweights.get(i).copied().unwrap_or(0.0).clamp(HARD_RANGE.0, HARD_RANGE.1)
        };
        let smile = w("smile");
        let (smile_l, smile_r) = (w("smile_left"), w("smile_right"));
        // Each side's smile: bilateral plus unilateral, saturating (a smile cannot pull forever;
        // negative smiles turn down only a little).
        let side_smile = [smile + 0.9 * smile_r, smile + 0.9 * smile_l];
        let frown = w("frown");
        let mut d = Drives::default();
        for k in 0..2 {
            let s = side_smile[k];
            d.corner_pull[k] = saturate(s, onsets.corner_limit, 0.35) - 0.25 * saturate(frown, 1.2, 0.3);
            d.corner_down[k] = saturate(frown, 1.3, 0.3) + 0.4 * saturate(-s, 0.5, 0.1).max(0.0);
        }
        // The smile stays closed-mouth until the face's threshold (~0.6), then the lips part
        // (Fig. 5a).
        let smile_drive = 0.5 * (side_smile[0] + side_smile[1]);
        let opened = onsets.smile_open + onsets.smile_open_span;
        let smile_open = smoothstep(onsets.smile_open, opened, smile_drive) * (1.0 + 0.4 * saturate((smile_drive - opened).max(0.0), 0.8, 0.1));
        let funnel = saturate(w("funnel"), 1.3, 0.3);
        let pucker = saturate(w("pucker"), 1.3, 0.3);
        let (ml, mr) = (w("mouth_left"), w("mouth_right"));
        // Opposite pulls fight: the lips compress and press instead of cancelling.
        let fight = onsets.fight_gain * ml.min(mr).max(0.0);
        d.mouth_shift = saturate(ml - mr, 1.3, 1.3);
        d.compress = 0.4 * pucker + 0.28 * funnel + 0.3 * saturate(fight, 1.0, 0.1);
        d.protrude = 9.0 * pucker + 6.0 * funnel + 3.0 * saturate(fight, 1.0, 0.1);
        let press = saturate(w("lips_press"), 1.3, 0.3);
        d.press = press + 0.7 * saturate(fight, 1.0, 0.1);
        d.lip_thin = 0.25 * saturate(smile_drive, 1.2, 0.2).max(0.0) + 0.55 * d.press.max(0.0);
        let jaw = saturate(w("jaw_open"), onsets.jaw_limit, 0.08);
        // Drives that share a muscle combine by a soft maximum, not a sum: a smile's small jaw
        // drop is absorbed by an open jaw.
        let power = onsets.shared_muscle_power;
        d.jaw_angle = soft_max(0.30 * jaw.max(0.0), 0.07 * smile_open + 0.07 * funnel.max(0.0) + 0.02 * saturate(w("lip_lower_depress"), 1.2, 0.2).max(0.0), power) + 0.30 * jaw.min(0.0);
        d.jaw_side = 0.055 * saturate(w("jaw_left") - w("jaw_right"), 1.3, 1.3);
        let raise = saturate(w("lip_upper_raise"), 1.3, 0.4);
        d.upper_lip_up = soft_max(3.5 * smile_open + 3.5 * funnel.max(0.0), 4.5 * raise.max(0.0), power) + 4.5 * raise.min(0.0) + 2.0 * saturate(w("nose_wrinkle"), 1.2, 0.2).max(0.0);
        let depress = saturate(w("lip_lower_depress"), 1.3, 0.4);
        d.lower_lip_down = soft_max(2.0 * smile_open + 3.0 * funnel.max(0.0), 5.0 * depress.max(0.0), power) + 5.0 * depress.min(0.0);
        d.cheek_raise = 0.55 * (d.corner_pull[0] + d.corner_pull[1]).max(0.0) + 0.8 * saturate(w("eye_squint"), 1.2, 0.2).max(0.0) + 0.3 * saturate(w("nose_wrinkle"), 1.2, 0.1).max(0.0);
        let (puff, suck) = (w("cheek_puff"), w("cheek_suck"));
        d.puff = saturate(puff - onsets.suck_against_puff * suck, 1.25, 0.55);
        d.chin_raise = 0.6 * saturate(frown, 1.2, 0.2).max(0.0) + 0.5 * d.press.max(0.0);
        d.nose_wrinkle = saturate(w("nose_wrinkle"), 1.3, 0.2);
        let blink = w("eye_blink");
        d.brow_up = saturate(w("brow_raise"), 1.3, 0.25) + 0.25 * saturate(w("eye_wide"), 1.2, 0.1).max(0.0);
        // A blink past 1 squeezes: the brows come down and the cheeks up.
        let squeeze = saturate((blink - 1.0).max(0.0), 0.6, 0.1);
        d.brow_down = saturate(w("brow_lower"), 1.3, 0.25) + 0.5 * squeeze + 0.3 * d.nose_wrinkle.max(0.0);
        d.cheek_raise += 0.5 * squeeze;
        d.brow_inner = saturate(w("brow_inner_up"), 1.3, 0.3);
        // Lids cannot pass each other: closure saturates exactly at the meeting line.
        let wide = saturate(w("eye_wide"), 1.2, 0.3);
        // The lid moves fast first and slows as it meets the lower lid: 1 − (1 − b)^k, k ≈ 2.
        let blink_close = if blink >= 0.0 { 1.0 - (1.0 - blink.min(1.0)).powf(onsets.lid_exponent) } else { 0.35 * saturate(blink, 1.0, 1.0) };
        d.upper_lid = (blink_close - 0.4 * wide + 0.15 * saturate(w("eye_squint"), 1.0, 0.2).max(0.0) + 0.1 * d.brow_down.max(0.0)).clamp(-0.6, 1.0);
        d.lower_lid = (blink_close.max(0.0) + 0.6 * saturate(w("eye_squint"), 1.2, 0.3) + 0.25 * d.cheek_raise.max(0.0) - 0.1 * wide.max(0.0)).clamp(-0.3, 1.0);
        d.flush = 0.7 * saturate(smile_drive, 1.2, 0.2).max(0.0) + 0.4 * d.puff.max(0.0) + 0.2 * d.brow_down.max(0.0);
        d.blanch = (d.press.max(0.0) + 0.5 * pucker.max(0.0)).min(1.5);
        d.lip_roll = 0.6 * saturate(d.press, 1.1, 0.3) - 0.8 * funnel - 0.4 * pucker;
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_neutral_is_not_one() {
        for (i, n) in EXPRESSIONS.iter().enumerate() {
            assert!(!EXPRESSIONS[..i].contains(n));
        }
        assert!(expression_index("neutral").is_none());
        assert_eq!(Drives::new(&[0.0; 23]), Drives::default());
    }

    #[test]
    fn smile_opens_only_past_about_point_six_and_opposites_compress() {
        let open = |s: f32| Drives::new(&one_hot("smile", s)).upper_lip_up;
        assert_eq!(open(0.5), 0.0);
        assert!(open(0.8) > 0.5 && open(1.0) > open(0.8));
        let mut both = one_hot("mouth_left", 1.0);
        both[expression_index("mouth_right").unwrap()] = 1.0;
        let d = Drives::new(&both);
        assert!(d.mouth_shift.abs() < 1e-6 && d.compress > 0.2 && d.press > 0.5);
        assert!(check_blendweights(&[0.0; 3]).is_err());
    }
}
