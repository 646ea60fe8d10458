//! Per-vertex linear RGB albedo: an identity's skin tone, lips and brows as smooth fields over the
//! face, tinted by expression-dependent blood flow (flushed cheeks in a smile, blanched pressed
//! lips, forehead creases when the brows rise).

use super::curve::{bump, compact, smoothstep};
use super::expressions::Drives;
use super::identity::{Anatomy, Identity};
use super::random::fbm;
use super::template::Template;

/// Mask of the red of the lips at face position (x, y).
pub fn vermilion(a: &Anatomy, x: f32, y: f32) -> f32 {
    let mw = a.mouth_half_width;
    let q = (x / (1.02 * mw)).powi(2);
    let across = (1.0 - q).max(0.0).powf(0.35);
    // The borders taper toward the corners; the upper one dips at the middle (Cupid's bow).
    let taper = 1.0 - 0.65 * q;
    let bow = 1.0 - 0.12 * (-(x / 4.0).powi(2)).exp() + 0.08 * (-((x.abs() - 6.0) / 4.0).powi(2)).exp();
    let top = a.mouth_y + (7.0 + 0.8 * a.lip_fullness) * taper * bow;
    let bottom = a.mouth_y - (9.5 + 0.9 * a.lip_fullness) * taper;
    across * smoothstep(top + 1.0, top - 1.0, y) * smoothstep(bottom - 1.0, bottom + 1.0, y)
}

/// Mask of the brow hair at (x, y), with a ragged, hair-like edge.
fn brow_hair(id: &Identity, a: &Anatomy, x: f32, y: f32) -> f32 {
    let ax = x.abs();
    let side = x.signum();
    let arch = a.brow_y - 3.0 + side * 0.5 * id.asymmetry.brow_height + 4.0 * (1.0 - ((ax - 36.0) / 26.0).powi(2)).max(0.0);
    let thickness = 4.5 - 2.0 * smoothstep(30.0, 60.0, ax);
    let along = smoothstep(10.0, 14.0, ax) * smoothstep(62.0, 55.0, ax);
    let edge = 0.8 * fbm(id.detail_seed ^ 0xb70, x / 2.0, y / 2.0, 2);
    along * smoothstep(thickness + edge, thickness - 1.0 + edge, (y - arch).abs())
}

/// The identity's smooth albedo at face position (x, y), linear RGB.
pub fn skin(id: &Identity, a: &Anatomy, x: f32, y: f32) -> [f32; 3] {
    let ap = &id.appearance;
    let light = [0.62f32, 0.44, 0.36];
    let dark = [0.10f32, 0.06, 0.045];
    let m = ap.melanin.clamp(0.0, 1.0);
    let mut c: [f32; 3] = std::array::from_fn(|k| (light[k].ln() * (1.0 - m) + dark[k].ln() * m).exp());
    let ax = x.abs();
    // Blood near the surface: cheeks, nose and ears redder, forehead a touch paler.
    let red = 0.05 * ap.redness + 0.10 * bump(ax - 38.0, y - 5.0, 22.0, 18.0) + 0.08 * bump(x, y - 10.0, 9.0, 12.0) - 0.03 * smoothstep(a.brow_y, a.top_y, y);
    c[0] *= 1.0 + red;
    c[1] *= 1.0 - 0.5 * red;
    c[2] *= 1.0 - 0.3 * red;
    // Low-frequency mottling.
    let mottle = 1.0 + 0.05 * fbm(id.detail_seed ^ 0x5e1, x / 25.0, y / 25.0, 3);
    c = c.map(|v| v * mottle);
    // Eyelids slightly darker and pinker.
    let lids = a.eyeball.iter().map(|e| compact(x - e[0], y - e[1], 16.0, 11.0)).sum::<f32>().min(1.0);
    c = [c[0] * (1.0 - 0.04 * lids), c[1] * (1.0 - 0.10 * lids), c[2] * (1.0 - 0.08 * lids)];
    // Lips.
    let lip = vermilion(a, x, y);
    let tint = 1.0 + 0.08 * ap.lip_tint;
    let lip_col = [c[0] * 1.12 * tint, c[1] * 0.60, c[2] * 0.66];
    c = std::array::from_fn(|k| c[k] + (lip_col[k] - c[k]) * lip);
    // Brows.
    let hair = brow_hair(id, a, x, y) * 0.9 * ap.brow_darkness;
    let hair_col = [0.035f32, 0.024, 0.018].map(|v| v * (1.0 + 2.0 * (1.0 - ap.brow_darkness)));
    std::array::from_fn(|k| (c[k] + (hair_col[k] - c[k]) * hair).clamp(0.0, 1.0))
}

/// Multiplicative tint of blood flow and creases for `d` at (x, y) (1 = unchanged).
pub fn expression_tint(a: &Anatomy, d: &Drives, x: f32, y: f32) -> [f32; 3] {
    let ax = x.abs();
    let mut t = [1.0f32; 3];
    let cheeks = bump(ax - 40.0, y - 2.0, 22.0, 18.0);
    if d.flush != 0.0 {
        let f = d.flush * cheeks;
        t = [t[0] * (1.0 + 0.14 * f), t[1] * (1.0 - 0.09 * f), t[2] * (1.0 - 0.06 * f)];
    }
    if d.blanch > 0.0 {
        let b = d.blanch * vermilion(a, x, y);
        t = [t[0] * (1.0 - 0.10 * b), t[1] * (1.0 + 0.25 * b), t[2] * (1.0 + 0.18 * b)];
    }
    if d.puff > 0.0 {
        let s = 1.0 + 0.05 * d.puff * compact(ax - 0.9 * a.mouth_half_width - 18.0, y - a.mouth_y - 6.0, 26.0, 26.0);
        t = t.map(|v| v * s);
    }
    if d.brow_up > 0.0 {
        let crease = compact(x, y - (a.brow_y + 28.0), 50.0, 22.0) * (std::f32::consts::TAU * (y - a.brow_y) / 11.0).sin().max(0.0).powi(4);
        let k = 1.0 - 0.08 * d.brow_up.powf(1.5) * crease;
        t = t.map(|v| v * k);
    }
    t
}

/// Face positions (x, y) and identity albedo of every vertex: the part of the albedo that does
/// not depend on the expression, computed once per subject.
pub fn identity_albedo(template: &Template, id: &Identity, a: &Anatomy) -> (Vec<[f32; 2]>, Vec<[f32; 3]>) {
    let xy: Vec<[f32; 2]> = template.params.iter().map(|p| a.face_xy(p[0], p[1])).collect();
    let albedo = xy.iter().map(|q| skin(id, a, q[0], q[1])).collect();
    (xy, albedo)
}

/// Per-vertex albedo under drives `d`, from each vertex's face position and identity albedo
/// (`identity_albedo`'s output).
pub fn vertex_albedo(face_xy: &[[f32; 2]], identity_albedo: &[[f32; 3]], anatomy: &Anatomy, d: &Drives) -> Vec<[f32; 3]> {
    face_xy
        .iter()
        .zip(identity_albedo)
        .map(|(q, c)| {
            let t = expression_tint(anatomy, d, q[0], q[1]);
            std::array::from_fn(|k| (c[k] * t[k]).clamp(0.0, 1.0))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::expressions::{one_hot, EXPRESSIONS};
    use super::super::rig::Rig;
    use super::*;
    use std::sync::Arc;

    #[test]
    fn lips_are_redder_than_skin_and_blood_flow_follows_expressions() {
        let template = Arc::new(Template::new(2_000).unwrap());
        let rig = Rig::new(template.clone(), Identity::random(2, 0));
        let a = &rig.anatomy;
        let n = rig.evaluate(&[0.0; 23]).unwrap().albedo;
        assert!(n.iter().flatten().all(|v| (0.0..=1.0).contains(v)));
        let lip = template.mouth.upper[template.mouth.upper.len() / 2] as usize;
        let ratio = |c: [f32; 3]| c[0] / c[1];
        let cheek = (0..n.len()).min_by(|&i, &j| {
            let d = |k: usize| (rig.face_xy[k][0] - 40.0).abs() + (rig.face_xy[k][1] - 2.0).abs();
            d(i).total_cmp(&d(j))
        });
        let cheek = cheek.unwrap();
        assert!(ratio(n[lip]) > 1.2 * ratio(n[cheek]), "lips {:?} cheek {:?}", n[lip], n[cheek]);
        let smile = rig.evaluate(&one_hot("smile", 1.0)).unwrap().albedo;
        assert!(ratio(smile[cheek]) > 1.05 * ratio(n[cheek]), "no flush in a smile");
        let press = rig.evaluate(&one_hot("lips_press", 1.0)).unwrap().albedo;
        assert!(ratio(press[lip]) < 0.9 * ratio(n[lip]), "pressed lips not blanched");
        let _ = (a, EXPRESSIONS);
    }

    #[test]
    fn skin_tone_follows_melanin() {
        let template = Template::new(2_000).unwrap();
        let mut id = Identity::random(2, 0);
        let a = Anatomy::new(&id, &template);
        id.appearance.melanin = 0.1;
        let light = skin(&id, &a, 30.0, 60.0);
        id.appearance.melanin = 0.9;
        let dark = skin(&id, &a, 30.0, 60.0);
        assert!(light.iter().zip(&dark).all(|(l, d)| l > &(2.0 * d)));
    }
}
