//! Small smooth 1D functions the generator's shapes are built from: monotone cubic interpolation
//! through knots (so parameter → position maps never fold), smoothsteps and bumps.

/// A piecewise cubic through knots (x increasing). `monotone` applies Fritsch–Carlson slope
/// limiting so monotone data gives a monotone curve; otherwise Catmull-Rom-like slopes.
#[derive(Clone, Debug)]
pub struct Spline {
    x: Vec<f32>,
    y: Vec<f32>,
    m: Vec<f32>,
}

impl Spline {
    pub fn new(x: &[f32], y: &[f32], monotone: bool) -> Self {
        let n = x.len();
        assert!(n >= 2 && y.len() == n, "a spline needs matching knots");
        let d: Vec<f32> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / (x[i + 1] - x[i])).collect();
        let mut m = vec![0.0; n];
        m[0] = d[0];
        m[n - 1] = d[n - 2];
        for i in 1..n - 1 {
            m[i] = if monotone && d[i - 1] * d[i] <= 0.0 { 0.0 } else { 0.5 * (d[i - 1] + d[i]) };
        }
        if monotone {
            for i in 0..n - 1 {
                if d[i] == 0.0 {
                    m[i] = 0.0;
                    m[i + 1] = 0.0;
                    continue;
                }
                let (a, b) = (m[i] / d[i], m[i + 1] / d[i]);
                let s = a * a + b * b;
                if s > 9.0 {
                    let k = 3.0 / s.sqrt();
                    m[i] = k * a * d[i];
                    m[i + 1] = k * b * d[i];
                }
            }
        }
        Spline { x: x.to_vec(), y: y.to_vec(), m }
    }

    /// The value at `t`, extrapolated linearly outside the knots.
    pub fn at(&self, t: f32) -> f32 {
        let n = self.x.len();
        if t <= self.x[0] {
            return self.y[0] + self.m[0] * (t - self.x[0]);
        }
        if t >= self.x[n - 1] {
            return self.y[n - 1] + self.m[n - 1] * (t - self.x[n - 1]);
        }
        let i = self.x.partition_point(|&k| k <= t).saturating_sub(1).min(n - 2);
        let h = self.x[i + 1] - self.x[i];
        let u = (t - self.x[i]) / h;
        let (u2, u3) = (u * u, u * u * u);
        (2.0 * u3 - 3.0 * u2 + 1.0) * self.y[i] + (u3 - 2.0 * u2 + u) * h * self.m[i] + (-2.0 * u3 + 3.0 * u2) * self.y[i + 1] + (u3 - u2) * h * self.m[i + 1]
    }
}

pub fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// A Gaussian bump of radii `rx`, `ry` at offset (dx, dy).
pub fn bump(dx: f32, dy: f32, rx: f32, ry: f32) -> f32 {
    (-(dx / rx).powi(2) - (dy / ry).powi(2)).exp()
}

/// A compact bump: (1 − r²)² inside the unit ellipse, 0 outside (no influence far away).
pub fn compact(dx: f32, dy: f32, rx: f32, ry: f32) -> f32 {
    let r2 = (dx / rx).powi(2) + (dy / ry).powi(2);
    if r2 >= 1.0 {
        0.0
    } else {
        (1.0 - r2).powi(2)
    }
}

/// Saturating response: ≈ x for small x, approaching ±`limit` (separate limits for each sign).
pub fn saturate(x: f32, positive_limit: f32, negative_limit: f32) -> f32 {
    if x >= 0.0 {
        positive_limit * (x / positive_limit).tanh()
    } else {
        negative_limit * (x / negative_limit).tanh()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotone_spline_interpolates_without_overshoot() {
        let s = Spline::new(&[0.0, 0.1, 0.3, 0.4, 1.0], &[-100.0, -60.0, -59.0, 0.0, 120.0], true);
        assert!((s.at(0.3) + 59.0).abs() < 1e-4);
        let mut prev = s.at(0.0);
        for i in 1..=1000 {
            let v = s.at(i as f32 / 1000.0);
            assert!(v >= prev, "not monotone at {i}");
            prev = v;
        }
    }

    #[test]
    fn saturation_is_bounded_and_linear_near_zero() {
        assert!((saturate(0.01, 1.5, 0.5) - 0.01).abs() < 1e-4);
        assert!(saturate(3.0, 1.5, 0.5) < 1.5 && saturate(-3.0, 1.5, 0.5) > -0.5 && saturate(3.0, 1.5, 0.5) > 1.4);
    }
}
