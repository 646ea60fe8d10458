//! 2D landmarks: the 68-point iBUG layout (jaw 0–16, brows 17–26, nose 27–35, eyes 36–47, mouth
//! 48–67) defined on template vertices, and a pinhole camera with a small random head pose and
//! pixel noise that projects them for every sample.
//!
//! Camera convention (the `camera` tensor): world→camera maps canonical space (+Y up, face toward
//! +Z) to OpenCV-style camera space (x right, y down, z forward), and a point projects to
//! (fx·x/z + cx, fy·y/z + cy) pixels with (0, 0) the top-left corner of the image.

use super::random::Rng;
use super::template::{Cut, Side, Template};
use crate::dataset::Camera;
use glam::{EulerRot, Mat3, Vec3};

pub const LAYOUT: &str = "ibug68";
pub const LANDMARK_COUNT: usize = 68;

/// Template vertex of each of the 68 landmarks.
pub fn landmark_vertices(t: &Template) -> Vec<u32> {
    let column_at = |s: f32| (((s + 1.0) * 0.5 * (t.columns - 1) as f32).round() as usize).min(t.columns - 1);
    let row_at = |tt: f32| ((tt * (t.rows - 1) as f32).round() as usize).min(t.rows - 1);
    let at = |s: f32, tt: f32| t.grid_vertex(column_at(s), row_at(tt));
    // A point on a cut at fraction f ∈ [0, 1] from its first to its last column.
    let on_cut = |cut: &Cut, f: f32, side: Side| {
        let c = cut.first_column as f32 + f * (cut.last_column - cut.first_column) as f32;
        cut.vertex(t, (c.round() as usize).clamp(cut.first_column, cut.last_column), side)
    };
    let mut v = Vec::with_capacity(LANDMARK_COUNT);
    // Jaw line 0–16: from the subject's right (−s) around the chin to the left.
    for k in 0..17 {
        let a = std::f32::consts::PI * k as f32 / 16.0;
        v.push(at(-0.55 * a.cos(), 0.46 - 0.35 * a.sin()));
    }
    // Brows 17–21 (right, outer → inner) and 22–26 (left, inner → outer).
    for k in 0..5 {
        v.push(at(-0.36 + 0.29 * k as f32 / 4.0, 0.655));
    }
    for k in 0..5 {
        v.push(at(0.07 + 0.29 * k as f32 / 4.0, 0.655));
    }
    // Nose bridge 27–30 from the nasion to the tip, nostril base 31–35.
    for tt in [t.eyes[0].t, 0.52, 0.47, 0.425] {
        v.push(at(0.0, tt));
    }
    for s in [-0.07, -0.035, 0.0, 0.035, 0.07] {
        v.push(at(s, 0.405));
    }
    // Right eye 36–41: outer corner, upper lid ×2, inner corner, lower lid ×2.
    let (re, le) = (&t.eyes[0], &t.eyes[1]);
    v.extend([on_cut(re, 0.0, Side::Upper), on_cut(re, 0.33, Side::Upper), on_cut(re, 0.66, Side::Upper), on_cut(re, 1.0, Side::Upper), on_cut(re, 0.66, Side::Lower), on_cut(re, 0.33, Side::Lower)]);
    // Left eye 42–47: inner corner, upper lid ×2, outer corner, lower lid ×2.
    v.extend([on_cut(le, 0.0, Side::Upper), on_cut(le, 0.33, Side::Upper), on_cut(le, 0.66, Side::Upper), on_cut(le, 1.0, Side::Upper), on_cut(le, 0.66, Side::Lower), on_cut(le, 0.33, Side::Lower)]);
    // Outer lips 48–59: right corner, upper lip border, left corner, lower lip border back.
    let m = &t.mouth;
    let ms = m.s1;
    v.push(on_cut(m, 0.0, Side::Upper));
    for f in [-0.66, -0.33, 0.0, 0.33, 0.66] {
        v.push(at(f * ms, m.t + 0.028));
    }
    v.push(on_cut(m, 1.0, Side::Upper));
    for f in [0.66, 0.33, 0.0, -0.33, -0.66] {
        v.push(at(f * ms, m.t - 0.035));
    }
    // Inner lips 60–67 on the lip rows themselves.
    v.push(on_cut(m, 0.08, Side::Upper));
    for f in [0.25, 0.5, 0.75] {
        v.push(on_cut(m, f, Side::Upper));
    }
    v.push(on_cut(m, 0.92, Side::Upper));
    for f in [0.75, 0.5, 0.25] {
        v.push(on_cut(m, f, Side::Lower));
    }
    debug_assert_eq!(v.len(), LANDMARK_COUNT);
    v
}

/// The intrinsics shared by every sample of a database: the face fills about 60% of the image.
pub fn intrinsics(image_size: [u32; 2], mm_per_unit: f32) -> [f32; 4] {
    let f = 0.6 * image_size[0].min(image_size[1]) as f32 * DISTANCE_MM / 250.0;
    let _ = mm_per_unit;
    [f, f, 0.5 * image_size[0] as f32, 0.5 * image_size[1] as f32]
}

const DISTANCE_MM: f32 = 650.0;

/// A random camera for one sample: head yaw/pitch/roll within a few degrees, small offsets.
/// `mm_per_unit` converts the camera's translation to the dataset's unit.
pub fn random_camera(rng: &mut Rng, image_size: [u32; 2], mm_per_unit: f32) -> Camera {
    let deg = std::f32::consts::PI / 180.0;
    let yaw = rng.clipped_normal(2.0) * 8.0 * deg;
    let pitch = rng.clipped_normal(2.0) * 5.0 * deg;
    let roll = rng.clipped_normal(2.0) * 3.0 * deg;
    let offset = Vec3::new(rng.clipped_normal(2.0) * 8.0, rng.clipped_normal(2.0) * 8.0, DISTANCE_MM + rng.clipped_normal(2.0) * 30.0) / mm_per_unit;
    let r = Mat3::from_euler(EulerRot::YXZ, yaw, pitch, roll);
    // Canonical (y up, looking +z) → OpenCV camera (y down, z forward, camera in front of the face).
    let flip = Mat3::from_diagonal(Vec3::new(1.0, -1.0, -1.0));
    let m = flip * r;
    let t = flip * Vec3::new(offset.x, offset.y, -offset.z);
    let mut w = [0.0f32; 16];
    for row in 0..3 {
        for col in 0..3 {
            w[row * 4 + col] = m.col(col)[row];
        }
        w[row * 4 + 3] = t[row];
    }
    w[15] = 1.0;
    Camera { intrinsics: intrinsics(image_size, mm_per_unit), world_to_camera: w }
}

/// Projects `points` through `camera`, adding Gaussian pixel noise of `sigma` pixels.
pub fn project(camera: &Camera, points: impl Iterator<Item = [f32; 3]>, rng: &mut Rng, sigma: f32) -> Vec<[f32; 2]> {
    let w = &camera.world_to_camera;
    let [fx, fy, cx, cy] = camera.intrinsics;
    points
        .map(|p| {
            let c: [f32; 3] = std::array::from_fn(|r| w[r * 4] * p[0] + w[r * 4 + 1] * p[1] + w[r * 4 + 2] * p[2] + w[r * 4 + 3]);
            [fx * c[0] / c[2] + cx + sigma * rng.normal(), fy * c[1] / c[2] + cy + sigma * rng.normal()]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::expressions::{one_hot, EXPRESSIONS};
    use super::super::identity::Identity;
    use super::super::rig::Rig;
    use super::*;
    use std::sync::Arc;

    #[test]
    fn layout_is_ibug_shaped() {
        let t = Arc::new(Template::new(2_000).unwrap());
        let lv = landmark_vertices(&t);
        assert_eq!(lv.len(), 68);
        let r = Rig::new(t.clone(), Identity::random(1, 0));
        let p = |k: usize| r.neutral[lv[k] as usize];
        // Jaw runs from the subject's right (−x) to left, chin lowest; eyes above nose above mouth.
        assert!(p(0)[0] < -40.0 && p(16)[0] > 40.0 && p(8)[1] < p(0)[1] && p(8)[1] < p(57)[1]);
        assert!(p(36)[0] < p(39)[0] && p(39)[0] < p(42)[0] && p(42)[0] < p(45)[0]);
        assert!(p(37)[1] > p(41)[1], "upper lid above lower lid");
        assert!(p(19)[1] > p(37)[1] && p(37)[1] > p(30)[1] && p(30)[1] > p(51)[1] && p(51)[1] > p(57)[1]);
        assert!(p(30)[2] > p(27)[2], "nose tip in front of the bridge");
        assert!(p(48)[0] < p(54)[0]);
    }

    #[test]
    fn landmarks_project_inside_the_image_for_every_expression_and_pose() {
        let t = Arc::new(Template::new(2_000).unwrap());
        let lv = landmark_vertices(&t);
        let size = [320, 240];
        let mut rng = Rng::new(5);
        for subject in 0..4 {
            let r = Rig::new(t.clone(), Identity::random(77, subject));
            for name in EXPRESSIONS {
                let pos = r.positions(&one_hot(name, 1.0)).unwrap();
                for _ in 0..5 {
                    let cam = random_camera(&mut rng, size, 1.0);
                    let pts = project(&cam, lv.iter().map(|&v| pos[v as usize]), &mut rng, 1.0);
                    for q in &pts {
                        assert!(q[0] > 0.0 && q[1] > 0.0 && q[0] < size[0] as f32 && q[1] < size[1] as f32, "{name}: {q:?} outside");
                    }
                    // Image y points down: the chin is below the brows.
                    assert!(pts[8][1] > pts[19][1]);
                    // The subject's right appears on the image's left.
                    assert!(pts[0][0] < pts[16][0]);
                }
            }
        }
    }
}
