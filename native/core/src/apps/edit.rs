//! Performance editing (the paper's supplementary video): add or scale one expression over a
//! frame range with smoothstep ease in/out, clamped to the sliders' hard range.

use super::performance::{Performance, HARD_RANGE};
use crate::{Error, Result};

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EditOp {
    /// b ← b + amount · envelope
    Add(f32),
    /// b ← b · (1 + (factor − 1) · envelope)
    Scale(f32),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Edit {
    pub expression: String,
    pub op: EditOp,
    /// First and last frame number (inclusive) of the edit.
    pub start: i64,
    pub end: i64,
    /// Length in frames of each smoothstep ramp (shortened to half the range when longer).
    pub ease: f32,
}

fn smoothstep(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

impl Edit {
    /// How much of the edit applies at `frame`: 0 outside [start, end] and at its ends when
    /// easing (so the result is continuous there), 1 on the plateau.
    pub fn envelope(&self, frame: i64) -> f32 {
        if frame < self.start || frame > self.end {
            return 0.0;
        }
        let ease = self.ease.min((self.end - self.start) as f32 / 2.0);
        if ease <= 0.0 {
            return 1.0;
        }
        let up = smoothstep((frame - self.start) as f32 / ease);
        let down = smoothstep((self.end - frame) as f32 / ease);
        up.min(down)
    }

    fn check(&self) -> Result<()> {
        if self.end < self.start {
            return Err(Error::invalid("frames", format!("{}-{}", self.start, self.end), "the range ends before it starts"));
        }
        if !(self.ease.is_finite() && self.ease >= 0.0) {
            return Err(Error::invalid("ease", self.ease, "must be a non-negative number of frames"));
        }
        let v = match self.op {
            EditOp::Add(v) | EditOp::Scale(v) => v,
        };
        if !v.is_finite() {
            return Err(Error::invalid("amount", v, "not finite"));
        }
        Ok(())
    }

    /// Applies the edit to rows of `weights` (frame numbers `frames`) in column `column`; edited
    /// values are clamped to the hard range, rows outside the range are left as they are.
    pub fn apply_rows(&self, frames: &[i64], weights: &mut [Vec<f32>], column: usize) -> Result<()> {
        self.check()?;
        for (f, row) in frames.iter().zip(weights.iter_mut()) {
            let w = self.envelope(*f);
            if *f < self.start || *f > self.end {
                continue;
            }
            let b = row[column];
            let edited = match self.op {
                EditOp::Add(a) => b + a * w,
                EditOp::Scale(s) => b * (1.0 + (s - 1.0) * w),
            };
            row[column] = edited.clamp(HARD_RANGE.0, HARD_RANGE.1);
        }
        Ok(())
    }

    /// The edited copy of `performance`.
    pub fn apply(&self, performance: &Performance) -> Result<Performance> {
        let column = performance.column(&self.expression)?;
        let mut out = performance.clone();
        self.apply_rows(&out.frames.clone(), &mut out.weights, column)?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp_performance(frames: usize) -> Performance {
        let names = vec!["smile".to_string(), "jaw_open".to_string()];
        let flat: Vec<f32> = (0..frames).flat_map(|f| [0.3 + 0.2 * (f as f32 * 0.1).sin(), 0.1]).collect();
        Performance::from_flat(names, &flat, 24.0).unwrap()
    }

    #[test]
    fn changes_only_the_range_and_is_continuous_at_its_edges() {
        let p = ramp_performance(120);
        let edit = Edit { expression: "smile".into(), op: EditOp::Add(0.5), start: 40, end: 80, ease: 8.0 };
        let out = edit.apply(&p).unwrap();
        for f in 0..120 {
            let (a, b) = (p.weights[f][0], out.weights[f][0]);
            if !(40..=80).contains(&f) {
                assert_eq!(a, b, "frame {f} outside the range changed");
            }
            assert_eq!(p.weights[f][1], out.weights[f][1], "another column changed at frame {f}");
        }
        assert!((out.weights[60][0] - p.weights[60][0] - 0.5).abs() < 1e-6, "plateau adds the full amount");
        assert_eq!(out.weights[40][0], p.weights[40][0], "ease starts from zero");
        assert_eq!(out.weights[80][0], p.weights[80][0], "ease ends at zero");
        // The added offset changes by at most the smoothstep's steepest step per frame: 1.5/ease.
        let max_step = (1..120)
            .map(|f| ((out.weights[f][0] - p.weights[f][0]) - (out.weights[f - 1][0] - p.weights[f - 1][0])).abs())
            .fold(0.0f32, f32::max);
        assert!(max_step <= 0.5 * 1.5 / 8.0 + 1e-6, "jump of {max_step} in the offset");
        assert!(max_step > 0.0);
    }

    #[test]
    fn clamps_to_the_hard_range_and_scales() {
        let p = ramp_performance(30);
        let up = Edit { expression: "smile".into(), op: EditOp::Add(5.0), start: 0, end: 29, ease: 0.0 }.apply(&p).unwrap();
        assert!(up.weights.iter().all(|r| r[0] == 2.0));
        let down = Edit { expression: "jaw_open".into(), op: EditOp::Add(-5.0), start: 5, end: 9, ease: 0.0 }.apply(&p).unwrap();
        assert!(down.weights[5..=9].iter().all(|r| r[1] == -1.0));
        assert_eq!(down.weights[10][1], 0.1);
        let scaled = Edit { expression: "jaw_open".into(), op: EditOp::Scale(3.0), start: 0, end: 29, ease: 4.0 }.apply(&p).unwrap();
        assert!((scaled.weights[15][1] - 0.3).abs() < 1e-6);
        let err = Edit { expression: "frown".into(), op: EditOp::Add(1.0), start: 0, end: 1, ease: 0.0 }.apply(&p).unwrap_err().to_string();
        assert!(err.contains("frown") && err.contains("smile"), "{err}");
        assert!(Edit { expression: "smile".into(), op: EditOp::Add(1.0), start: 5, end: 1, ease: 0.0 }.apply(&p).is_err());
    }
}
