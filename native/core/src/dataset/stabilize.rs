//! Rigid stabilisation (§3.2, after Beeler & Bradley 2014): every expression of a subject is
//! aligned to its neutral by a robust (trimmed) Procrustes fit on the vertices that move least
//! across the subject's expressions (or a user-given set), optionally with scale; the subjects'
//! neutrals are then aligned rigidly to one canonical space (generalised Procrustes).

use glam::{DMat3, DQuat, DVec3};
use serde::{Deserialize, Serialize};

/// `p ↦ scale · rotation · p + translation`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Similarity {
    pub rotation: DMat3,
    pub translation: DVec3,
    pub scale: f64,
}

impl Default for Similarity {
    fn default() -> Self {
        Similarity { rotation: DMat3::IDENTITY, translation: DVec3::ZERO, scale: 1.0 }
    }
}

impl Similarity {
    pub fn apply(&self, p: [f32; 3]) -> [f32; 3] {
        let q = self.rotation * DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64) * self.scale + self.translation;
        [q.x as f32, q.y as f32, q.z as f32]
    }
    pub fn apply_all(&self, points: &mut [[f32; 3]]) {
        for p in points {
            *p = self.apply(*p);
        }
    }
    /// `self` after `first`.
    pub fn after(&self, first: &Similarity) -> Similarity {
        Similarity {
            rotation: self.rotation * first.rotation,
            translation: self.rotation * first.translation * self.scale + self.translation,
            scale: self.scale * first.scale,
        }
    }
    pub fn inverse(&self) -> Similarity {
        let r = self.rotation.transpose();
        Similarity { rotation: r, translation: -(r * self.translation) / self.scale, scale: 1.0 / self.scale }
    }
    /// Rotation angle in radians.
    pub fn angle(&self) -> f64 {
        DQuat::from_mat3(&self.rotation).angle_between(DQuat::IDENTITY)
    }
}

fn v64(p: [f32; 3]) -> DVec3 {
    DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

/// Eigenvector of the largest eigenvalue of a symmetric 4×4 matrix (cyclic Jacobi).
#[allow(clippy::needless_range_loop)] // index arithmetic is the algorithm
fn dominant_eigenvector(mut a: [[f64; 4]; 4]) -> [f64; 4] {
    let mut v = [[0.0f64; 4]; 4];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _ in 0..64 {
        let off: f64 = (0..4).flat_map(|i| (0..4).filter(move |&j| j != i).map(move |j| (i, j))).map(|(i, j)| a[i][j] * a[i][j]).sum();
        if off < 1e-30 {
            break;
        }
        for p in 0..4 {
            for q in p + 1..4 {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..4 {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..4 {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let (vp, vq) = (row[p], row[q]);
                    row[p] = c * vp - s * vq;
                    row[q] = s * vp + c * vq;
                }
            }
        }
    }
    let best = (0..4).max_by(|&i, &j| a[i][i].total_cmp(&a[j][j])).unwrap();
    [v[0][best], v[1][best], v[2][best], v[3][best]]
}

/// The similarity (rigid when `with_scale` is false) that best maps `source` onto `target` in the
/// weighted least-squares sense over `indices` (Horn's quaternion solution: always a proper rotation).
pub fn procrustes(source: &[[f32; 3]], target: &[[f32; 3]], indices: &[u32], weights: Option<&[f64]>, with_scale: bool) -> Similarity {
    let w = |k: usize| weights.map_or(1.0, |w| w[k]);
    let mut total = 0.0;
    let (mut ca, mut cb) = (DVec3::ZERO, DVec3::ZERO);
    for (k, &i) in indices.iter().enumerate() {
        let wk = w(k);
        total += wk;
        ca += v64(source[i as usize]) * wk;
        cb += v64(target[i as usize]) * wk;
    }
    if total <= 0.0 {
        return Similarity::default();
    }
    ca /= total;
    cb /= total;
    let mut s = [[0.0f64; 3]; 3];
    let mut norm_a = 0.0;
    for (k, &i) in indices.iter().enumerate() {
        let wk = w(k);
        let a = v64(source[i as usize]) - ca;
        let b = v64(target[i as usize]) - cb;
        norm_a += wk * a.length_squared();
        for (r, ar) in [a.x, a.y, a.z].iter().enumerate() {
            for (c, bc) in [b.x, b.y, b.z].iter().enumerate() {
                s[r][c] += wk * ar * bc;
            }
        }
    }
    let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = s;
    let n = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let q = dominant_eigenvector(n);
    let rotation = DMat3::from_quat(DQuat::from_xyzw(q[1], q[2], q[3], q[0]).normalize());
    let scale = if with_scale && norm_a > 0.0 {
        let mut dot = 0.0;
        for (k, &i) in indices.iter().enumerate() {
            dot += w(k) * (v64(target[i as usize]) - cb).dot(rotation * (v64(source[i as usize]) - ca));
        }
        (dot / norm_a).max(1e-12)
    } else {
        1.0
    };
    Similarity { rotation, translation: cb - rotation * ca * scale, scale }
}

/// Procrustes that trims outliers: after each fit, vertices whose residual exceeds `trim` × the
/// median residual get no weight in the next fit.
pub fn robust_procrustes(source: &[[f32; 3]], target: &[[f32; 3]], indices: &[u32], with_scale: bool, trim: f64, rounds: usize) -> Similarity {
    let mut weights = vec![1.0f64; indices.len()];
    let mut t = procrustes(source, target, indices, None, with_scale);
    for _ in 0..rounds {
        let r: Vec<f64> = indices.iter().map(|&i| (v64(t.apply(source[i as usize])) - v64(target[i as usize])).length()).collect();
        let mut sorted = r.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted.get(sorted.len() / 2).copied().unwrap_or(0.0);
        let limit = (trim * median).max(1e-12);
        let next: Vec<f64> = r.iter().map(|&x| if x <= limit { 1.0 } else { 0.0 }).collect();
        if next == weights || next.iter().sum::<f64>() < 3.0 {
            break;
        }
        weights = next;
        t = procrustes(source, target, indices, Some(&weights), with_scale);
    }
    t
}

/// RMS distance between `a` and `b` over `indices` (all vertices when empty).
pub fn rms_distance(a: &[[f32; 3]], b: &[[f32; 3]], indices: &[u32]) -> f32 {
    let sum = |it: &mut dyn Iterator<Item = usize>| -> (f64, usize) {
        it.fold((0.0, 0), |(s, n), i| (s + (v64(a[i]) - v64(b[i])).length_squared(), n + 1))
    };
    let (s, n) = if indices.is_empty() { sum(&mut (0..a.len())) } else { sum(&mut indices.iter().map(|&i| i as usize)) };
    if n == 0 {
        0.0
    } else {
        (s / n as f64).sqrt() as f32
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Stabilization {
    /// Shapes are taken as they are (data already stabilised).
    Off,
    #[default]
    Rigid,
    /// Rigid plus a uniform scale per expression (not across subjects: that would erase head size).
    Similarity,
}

impl std::str::FromStr for Stabilization {
    type Err = crate::Error;
    fn from_str(s: &str) -> crate::Result<Self> {
        match s {
            "off" | "none" => Ok(Stabilization::Off),
            "rigid" => Ok(Stabilization::Rigid),
            "similarity" => Ok(Stabilization::Similarity),
            _ => Err(crate::Error::invalid("stabilization", s, "expected off, rigid or similarity")),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StabilizeOptions {
    pub mode: Stabilization,
    /// Vertices known to be rigid (e.g. forehead, nose bridge); found automatically when `None`.
    pub stable_vertices: Option<Vec<u32>>,
    /// Share of the vertices kept as stable when found automatically.
    pub stable_fraction: f32,
    /// Residual limit, in medians, past which a vertex is trimmed from a fit.
    pub trim: f32,
    /// Rounds of (select stable vertices, refit).
    pub iterations: usize,
    /// Align the subjects' neutrals to one canonical space as well.
    pub align_subjects: bool,
}

impl Default for StabilizeOptions {
    fn default() -> Self {
        StabilizeOptions { mode: Stabilization::Rigid, stable_vertices: None, stable_fraction: 0.25, trim: 2.5, iterations: 3, align_subjects: true }
    }
}

/// Why `stable` cannot anchor a rigid fit on `positions`, if it cannot: an index out of range,
/// fewer than three distinct vertices, or all on one line (a rotation about that line is then
/// free, and the fit can move a shape far while its residual over these vertices stays zero).
pub fn check_stable_vertices(positions: &[[f32; 3]], stable: &[u32]) -> std::result::Result<(), String> {
    if let Some(bad) = stable.iter().find(|&&i| i as usize >= positions.len()) {
        return Err(format!("vertex {bad} is out of range: the template has {} vertices", positions.len()));
    }
    let p = |i: u32| glam::DVec3::from(positions[i as usize].map(f64::from));
    let Some(&first) = stable.first() else { return Err("no vertices listed: a rigid fit needs at least three".into()) };
    // Farthest from the first, then farthest from the line through both: linear in the list.
    let far = stable.iter().copied().max_by(|&a, &b| p(a).distance_squared(p(first)).total_cmp(&p(b).distance_squared(p(first)))).unwrap_or(first);
    let axis = p(far) - p(first);
    let off_line = |i: u32| (p(i) - p(first)).cross(axis).length() / axis.length().max(f64::MIN_POSITIVE);
    let spread = stable.iter().map(|&i| off_line(i)).fold(0.0, f64::max);
    if axis.length() == 0.0 || spread <= 1e-6 * axis.length() {
        return Err("the vertices are one point or on one line: a rigid fit needs at least three distinct vertices not on a line".into());
    }
    Ok(())
}

/// How one subject's expressions were aligned to its neutral.
#[derive(Clone, Debug)]
pub struct SubjectStabilization {
    /// The vertices the fits used.
    pub stable_vertices: Vec<u32>,
    /// Per expression shape: the transform applied (shape space → neutral space).
    pub transforms: Vec<Similarity>,
    /// Per expression shape: RMS distance to the neutral over the stable vertices after alignment.
    pub residuals: Vec<f32>,
}

/// Aligns each of `shapes` (in place) to `neutral`; see the module doc.
pub fn stabilize_subject(neutral: &[[f32; 3]], shapes: &mut [Vec<[f32; 3]>], opts: &StabilizeOptions) -> SubjectStabilization {
    let v = neutral.len() as u32;
    let all: Vec<u32> = (0..v).collect();
    let with_scale = opts.mode == Stabilization::Similarity;
    let mut stable = opts.stable_vertices.clone().unwrap_or_else(|| all.clone());
    stable.retain(|&i| i < v);
    if opts.mode == Stabilization::Off || shapes.is_empty() || stable.len() < 3 {
        let residuals = shapes.iter().map(|s| rms_distance(s, neutral, &stable)).collect();
        return SubjectStabilization { stable_vertices: stable, transforms: vec![Similarity::default(); shapes.len()], residuals };
    }
    let (trim, rounds) = (opts.trim as f64, 4);
    let fit = |stable: &[u32]| -> Vec<Similarity> {
        use rayon::prelude::*;
        shapes.par_iter().map(|s| robust_procrustes(s, neutral, stable, with_scale, trim, rounds)).collect()
    };
    let mut transforms = fit(&stable);
    if opts.stable_vertices.is_none() {
        let keep = ((v as f32 * opts.stable_fraction).round() as usize).clamp(3.min(v as usize), v as usize);
        for _ in 0..opts.iterations {
            // How far each vertex still moves once each shape is aligned: rigid parts move least.
            let mut motion = vec![0.0f64; v as usize];
            for (s, t) in shapes.iter().zip(&transforms) {
                for (m, (p, n)) in motion.iter_mut().zip(s.iter().zip(neutral)) {
                    *m += (v64(t.apply(*p)) - v64(*n)).length();
                }
            }
            let mut order = all.clone();
            order.sort_by(|&a, &b| motion[a as usize].total_cmp(&motion[b as usize]).then(a.cmp(&b)));
            order.truncate(keep);
            order.sort_unstable();
            if order == stable {
                break;
            }
            stable = order;
            transforms = fit(&stable);
        }
    }
    for (s, t) in shapes.iter_mut().zip(&transforms) {
        t.apply_all(s);
    }
    let residuals = shapes.iter().map(|s| rms_distance(s, neutral, &stable)).collect();
    SubjectStabilization { stable_vertices: stable, transforms, residuals }
}

/// Aligns a dynamic frame (in place) to its subject's neutral on that subject's stable vertices;
/// returns the transform and the residual over them.
pub fn stabilize_frame(neutral: &[[f32; 3]], frame: &mut [[f32; 3]], stable: &[u32], opts: &StabilizeOptions) -> (Similarity, f32) {
    if opts.mode == Stabilization::Off || stable.len() < 3 {
        return (Similarity::default(), rms_distance(frame, neutral, stable));
    }
    let t = robust_procrustes(frame, neutral, stable, opts.mode == Stabilization::Similarity, opts.trim as f64, 4);
    t.apply_all(frame);
    (t, rms_distance(frame, neutral, stable))
}

/// Rigid transforms taking each subject's neutral into one canonical space: generalised Procrustes
/// towards the running mean, starting from the first subject (so the canonical space keeps its
/// orientation). `indices` selects the vertices used (all when empty).
pub fn align_subjects(neutrals: &[Vec<[f32; 3]>], indices: &[u32], opts: &StabilizeOptions) -> Vec<Similarity> {
    let n = neutrals.len();
    if n == 0 || opts.mode == Stabilization::Off || !opts.align_subjects {
        return vec![Similarity::default(); n];
    }
    let v = neutrals[0].len();
    let idx: Vec<u32> = if indices.is_empty() { (0..v as u32).collect() } else { indices.to_vec() };
    let mut target = neutrals[0].clone();
    let mut transforms = vec![Similarity::default(); n];
    for _ in 0..5 {
        transforms = neutrals.iter().map(|m| robust_procrustes(m, &target, &idx, false, opts.trim as f64, 4)).collect();
        let mut mean = vec![DVec3::ZERO; v];
        for (m, t) in neutrals.iter().zip(&transforms) {
            for (acc, p) in mean.iter_mut().zip(m) {
                *acc += v64(t.apply(*p));
            }
        }
        let next: Vec<[f32; 3]> = mean.iter().map(|p| (*p / n as f64).as_vec3().to_array()).collect();
        let moved = rms_distance(&next, &target, &[]);
        target = next;
        if moved < 1e-7 {
            break;
        }
    }
    // Keep the canonical space where the first subject's neutral was (no drift from the mean).
    let fix = robust_procrustes(&target, &neutrals[0], &idx, false, opts.trim as f64, 0);
    transforms.iter().map(|t| fix.after(t)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bumpy 20×20 sheet: rigid upper half, a "mouth" in the lower half that deforms.
    fn face(k: usize) -> (Vec<[f32; 3]>, Vec<Vec<[f32; 3]>>) {
        let mut neutral = Vec::new();
        for y in 0..20 {
            for x in 0..20 {
                let (fx, fy) = (x as f32 / 19.0, y as f32 / 19.0);
                neutral.push([fx * 100.0, fy * 120.0, 20.0 * ((fx * 3.0).sin() + (fy * 2.0).cos())]);
            }
        }
        let expressions = (0..k)
            .map(|e| {
                neutral
                    .iter()
                    .map(|p| {
                        let lower = (1.0 - p[1] / 60.0).max(0.0);
                        let amp = 8.0 * lower * lower * (1.0 + e as f32);
                        [p[0] + amp * (p[0] / 30.0 + e as f32).sin(), p[1] - amp, p[2] + amp * 0.5]
                    })
                    .collect()
            })
            .collect();
        (neutral, expressions)
    }

    fn random_motion(seed: u64) -> Similarity {
        let mut s = seed.wrapping_mul(0x9e3779b97f4a7c15) | 1;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let axis = DVec3::new(next(), next(), next()).normalize();
        Similarity { rotation: DMat3::from_axis_angle(axis, 0.4 * next()), translation: DVec3::new(next(), next(), next()) * 30.0, scale: 1.0 }
    }

    #[test]
    fn procrustes_recovers_an_exact_similarity() {
        let (neutral, _) = face(0);
        let mut t = random_motion(3);
        t.scale = 1.3;
        let moved: Vec<[f32; 3]> = neutral.iter().map(|p| t.apply(*p)).collect();
        let all: Vec<u32> = (0..neutral.len() as u32).collect();
        let back = procrustes(&moved, &neutral, &all, None, true);
        assert!((back.scale * t.scale - 1.0).abs() < 1e-5, "{}", back.scale);
        assert!(rms_distance(&moved.iter().map(|p| back.apply(*p)).collect::<Vec<_>>(), &neutral, &[]) < 1e-3);
    }

    #[test]
    fn stabilization_recovers_a_known_random_rigid_motion() {
        let (neutral, truth) = face(4);
        let motions: Vec<Similarity> = (0..4).map(|k| random_motion(10 + k)).collect();
        let mut shapes: Vec<Vec<[f32; 3]>> = truth.iter().zip(&motions).map(|(s, m)| s.iter().map(|p| m.apply(*p)).collect()).collect();
        let report = stabilize_subject(&neutral, &mut shapes, &StabilizeOptions::default());
        for k in 0..4 {
            let err = rms_distance(&shapes[k], &truth[k], &[]);
            assert!(err < 0.01, "shape {k}: {err} after alignment");
            let composed = report.transforms[k].after(&motions[k]);
            assert!(composed.angle() < 1e-4 && composed.translation.length() < 1e-2, "{composed:?}");
            assert!(report.residuals[k] < 0.01);
        }
        // Stable vertices come from the rigid upper half.
        assert!(report.stable_vertices.iter().all(|&i| neutral[i as usize][1] >= 60.0), "{:?}", report.stable_vertices);
        // A naive fit over all vertices does worse: the deformation pulls it.
        let all: Vec<u32> = (0..neutral.len() as u32).collect();
        let moved: Vec<[f32; 3]> = truth[3].iter().map(|p| motions[3].apply(*p)).collect();
        let naive = procrustes(&moved, &neutral, &all, None, false);
        assert!(rms_distance(&moved.iter().map(|p| naive.apply(*p)).collect::<Vec<_>>(), &truth[3], &[]) > 0.1);
    }

    #[test]
    fn frames_and_subjects_align() {
        let (neutral, truth) = face(2);
        let m = random_motion(99);
        let mut frame: Vec<[f32; 3]> = truth[1].iter().map(|p| m.apply(*p)).collect();
        let stable: Vec<u32> = (0..neutral.len() as u32).filter(|&i| neutral[i as usize][1] > 70.0).collect();
        let (_, r) = stabilize_frame(&neutral, &mut frame, &stable, &StabilizeOptions::default());
        assert!(r < 1e-3 && rms_distance(&frame, &truth[1], &[]) < 0.01);
        let second: Vec<[f32; 3]> = neutral.iter().map(|p| random_motion(5).apply(*p)).collect();
        let t = align_subjects(&[neutral.clone(), second.clone()], &[], &StabilizeOptions::default());
        let aligned: Vec<[f32; 3]> = second.iter().map(|p| t[1].apply(*p)).collect();
        assert!(rms_distance(&aligned, &neutral, &[]) < 0.01);
        assert!(t[0].angle() < 1e-5);
    }
}
