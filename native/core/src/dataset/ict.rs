//! ICT-FaceKit (Li et al. 2020) import: the `FaceXModel/` folder's generic neutral, identity shape
//! modes (`identityNNN.obj` − neutral) and expression shapes (`<name>.obj` − neutral) become a
//! database of N identities sampled with Gaussian coefficients from a seed, each with its own
//! expression shapes; optionally cropped to the face or face+head region and to a subset of
//! expressions.

use crate::dataset::source::{LoadedShape, ShapeKey, ShapeSource, SourcePlan, SubjectPlan};
use crate::dataset::format::Unit;
use crate::io::obj::{read_obj_template, read_obj_with_known_sections};
use crate::mesh::Mesh;
use crate::progress::Progress;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// The expression shapes of the ICT Face Model, in its own order.
pub const ICT_EXPRESSIONS: [&str; 53] = [
    "browDown_L", "browDown_R", "browInnerUp_L", "browInnerUp_R", "browOuterUp_L", "browOuterUp_R", "cheekPuff_L", "cheekPuff_R",
    "cheekSquint_L", "cheekSquint_R", "eyeBlink_L", "eyeBlink_R", "eyeLookDown_L", "eyeLookDown_R", "eyeLookIn_L", "eyeLookIn_R",
    "eyeLookOut_L", "eyeLookOut_R", "eyeLookUp_L", "eyeLookUp_R", "eyeSquint_L", "eyeSquint_R", "eyeWide_L", "eyeWide_R", "jawForward",
    "jawLeft", "jawOpen", "jawRight", "mouthClose", "mouthDimple_L", "mouthDimple_R", "mouthFrown_L", "mouthFrown_R", "mouthFunnel",
    "mouthLeft", "mouthLowerDown_L", "mouthLowerDown_R", "mouthPress_L", "mouthPress_R", "mouthPucker", "mouthRight", "mouthRollLower",
    "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthSmile_L", "mouthSmile_R", "mouthStretch_L", "mouthStretch_R",
    "mouthUpperUp_L", "mouthUpperUp_R", "noseSneer_L", "noseSneer_R",
];

pub const NEUTRAL_FILE: &str = "generic_neutral_mesh.obj";

/// Which part of the head to keep.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Crop {
    /// The whole model (face, head, neck, eyes, teeth, …).
    #[default]
    Full,
    Face,
    FaceHead,
}

impl std::str::FromStr for Crop {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "full" | "none" => Ok(Crop::Full),
            "face" => Ok(Crop::Face),
            "face+head" | "face-head" => Ok(Crop::FaceHead),
            _ => Err(Error::invalid("crop", s, "expected face, face+head or full")),
        }
    }
}

#[derive(Clone, Debug)]
pub struct IctOptions {
    pub subjects: usize,
    pub seed: u64,
    pub crop: Crop,
    /// A subset of expressions, in this order (default: all the folder has, in ICT order).
    pub expressions: Option<Vec<String>>,
    /// Vertices [0, face_end) are the face area; [0, face_head_end) face, head and neck.
    pub face_end: usize,
    pub face_head_end: usize,
    /// Standard deviation of the identity coefficients.
    pub identity_sigma: f32,
}

impl Default for IctOptions {
    fn default() -> Self {
        IctOptions { subjects: 10, seed: 0, crop: Crop::Full, expressions: None, face_end: 9409, face_head_end: 11248, identity_sigma: 1.0 }
    }
}

/// A mesh restricted to the vertices `keep` marks: triangles with all corners kept, vertices and
/// UVs reindexed in order. Returns the mesh and, per new vertex, its old index.
pub fn crop_mesh(mesh: &Mesh, keep: &[bool]) -> (Mesh, Vec<u32>) {
    let mut new_of = vec![u32::MAX; mesh.positions.len()];
    let mut old_of = Vec::new();
    for (i, &k) in keep.iter().enumerate() {
        if k {
            new_of[i] = old_of.len() as u32;
            old_of.push(i as u32);
        }
    }
    let mut uv_new = vec![u32::MAX; mesh.uvs.len()];
    let mut out = Mesh { positions: old_of.iter().map(|&i| mesh.positions[i as usize]).collect(), ..Mesh::default() };
    out.colors = mesh.colors.as_ref().map(|c| old_of.iter().map(|&i| c[i as usize]).collect());
    for (k, t) in mesh.triangles.iter().enumerate() {
        if t.iter().all(|&i| keep[i as usize]) {
            out.triangles.push(t.map(|i| new_of[i as usize]));
            if let Some(tu) = mesh.triangle_uvs.get(k) {
                out.triangle_uvs.push(tu.map(|u| {
                    if uv_new[u as usize] == u32::MAX {
                        uv_new[u as usize] = out.uvs.len() as u32;
                        out.uvs.push(mesh.uvs[u as usize]);
                    }
                    uv_new[u as usize]
                }));
            }
        }
    }
    (out, old_of)
}

/// splitmix64 → standard normals (Box–Muller): reproducible from the seed on every platform.
pub fn gaussians(seed: u64, n: usize) -> Vec<f32> {
    let mut state = seed;
    let mut next = || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n)
        .map(|_| {
            let u1 = next().max(1e-300);
            let u2 = next();
            ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
        })
        .collect()
}

/// The ICT-FaceKit model as an importer of sampled identities.
pub struct IctSource {
    plan: SourcePlan,
    /// The FaceXModel folder read (see `ShapeSource::inputs`).
    dir: PathBuf,
    neutral: Vec<[f32; 3]>,
    identity_modes: Vec<Vec<[f32; 3]>>,
    expression_offsets: Vec<Vec<[f32; 3]>>,
    coefficients: Vec<Vec<f32>>,
}

fn identity_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut found: Vec<(u32, PathBuf)> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter_map(|p| {
            let n: u32 = p.file_name()?.to_str()?.strip_prefix("identity")?.strip_suffix(".obj")?.parse().ok()?;
            Some((n, p))
        })
        .collect();
    found.sort();
    Ok(found.into_iter().map(|(_, p)| p).collect())
}

/// A FaceXModel folder as read, in its unit (cm): the neutral mesh (quads fan-triangulated), the
/// identity modes (`identityNNN.obj` − neutral, in file-number order) and the expression offsets
/// (`<name>.obj` − neutral).
pub struct IctModel {
    pub template: Mesh,
    pub identity_names: Vec<String>,
    pub identity_modes: Vec<Vec<[f32; 3]>>,
    pub expressions: Vec<String>,
    pub expression_offsets: Vec<Vec<[f32; 3]>>,
}

/// Reads the folder's neutral, every identity and the expressions `expressions` (default: ICT's
/// 53 that the folder has, in ICT's order); every mesh must have the neutral's vertex count and
/// faces.
pub fn read_model(dir: &Path, expressions: Option<&[String]>, progress: &dyn Progress) -> Result<IctModel> {
    let neutral_path = dir.join(NEUTRAL_FILE);
    if !neutral_path.is_file() {
        return Err(Error::format(&neutral_path, None, "missing: not an ICT-FaceKit FaceXModel folder"));
    }
    let identities = identity_files(dir)?;
    let names: Vec<String> = match expressions {
        Some(list) => {
            for (i, n) in list.iter().enumerate() {
                if list[..i].contains(n) {
                    return Err(Error::invalid("expressions", n, "duplicate expression name"));
                }
                if !dir.join(format!("{n}.obj")).is_file() {
                    return Err(Error::format(dir.join(format!("{n}.obj")), None, format!("missing: expression '{n}' is not in the model folder")));
                }
            }
            list.to_vec()
        }
        None => ICT_EXPRESSIONS.iter().filter(|n| dir.join(format!("{n}.obj")).is_file()).map(|n| n.to_string()).collect(),
    };
    let paths: Vec<PathBuf> = std::iter::once(neutral_path.clone()).chain(identities.iter().cloned()).chain(names.iter().map(|n| dir.join(format!("{n}.obj")))).collect();
    progress.start("read model", paths.len() as u64);
    // The neutral first: the other files repeat its face section, checked by a memcmp.
    let (neutral_obj, known_sections) = read_obj_template(&paths[0])?;
    progress.advance(1);
    crate::io::prefetch::read_ahead(paths[1..].iter().map(PathBuf::as_path));
    let rest: Vec<Mesh> = crate::io::prefetch::map_in_order(&paths[1..], |p| {
        let m = read_obj_with_known_sections(p, known_sections.as_ref());
        progress.advance(1);
        m
    })
    .into_iter()
    .collect::<Result<_>>()?;
    let template = neutral_obj.mesh;
    let v = template.positions.len();
    for (m, p) in rest.iter().zip(&paths[1..]) {
        if m.positions.len() != v {
            return Err(Error::format(p, None, format!("{} vertices, the neutral ({}) has {v}", m.positions.len(), neutral_path.display())));
        }
        if !m.triangles.is_empty() && m.triangles != template.triangles {
            return Err(Error::format(p, None, format!("face list differs from the neutral ({})", neutral_path.display())));
        }
    }
    let offset = |m: &Mesh| -> Vec<[f32; 3]> { m.positions.iter().zip(&template.positions).map(|(a, b)| [a[0] - b[0], a[1] - b[1], a[2] - b[2]]).collect() };
    let k = identities.len();
    let identity_modes = rest[..k].iter().map(offset).collect();
    let expression_offsets = rest[k..].iter().map(offset).collect();
    let identity_names = identities.iter().map(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()).collect();
    Ok(IctModel { template, identity_names, identity_modes, expressions: names, expression_offsets })
}

impl IctSource {
    pub fn open(dir: &Path, opts: &IctOptions, progress: &dyn Progress) -> Result<Self> {
        if opts.subjects == 0 {
            return Err(Error::invalid("subjects", 0, "sample at least one identity"));
        }
        let model = read_model(dir, opts.expressions.as_deref(), progress)?;
        let template = &model.template;
        let v = template.positions.len();
        let end = match opts.crop {
            Crop::Full => v,
            Crop::Face => opts.face_end,
            Crop::FaceHead => opts.face_head_end,
        };
        if end > v || end == 0 {
            return Err(Error::invalid("crop", format!("{:?} (vertices 0..{end})", opts.crop), format!("the model has {v} vertices")));
        }
        let keep: Vec<bool> = (0..v).map(|i| i < end).collect();
        let (cropped, old_of) = crop_mesh(template, &keep);
        let pick = |m: &[[f32; 3]]| -> Vec<[f32; 3]> { old_of.iter().map(|&i| m[i as usize]).collect() };
        let neutral = pick(&template.positions);
        let k = model.identity_modes.len();
        let identity_modes: Vec<Vec<[f32; 3]>> = model.identity_modes.iter().map(|m| pick(m)).collect();
        let expression_offsets: Vec<Vec<[f32; 3]>> = model.expression_offsets.iter().map(|m| pick(m)).collect();
        let names = model.expressions;
        let all = gaussians(opts.seed, opts.subjects * k);
        let coefficients: Vec<Vec<f32>> = (0..opts.subjects).map(|s| all[s * k..(s + 1) * k].iter().map(|c| c * opts.identity_sigma).collect()).collect();
        let subjects = (0..opts.subjects)
            .map(|s| SubjectPlan { name: format!("ict_{s:03}"), expressions: vec![true; names.len()], frames: vec![] })
            .collect();
        let plan = SourcePlan {
            importer: "ict-facekit".into(),
            expressions: names,
            subjects,
            sequences: vec![],
            unit: Unit::Cm,
            template: Mesh { positions: neutral.clone(), ..cropped },
            splits: None,
            landmark_layout: None,
            landmark_vertices: None,
            image_size: None,
            texture_count: 0,
            texture_size: 0,
            stable_vertices: None,
            source: serde_json::json!({
                "folder": dir.display().to_string(),
                "identity_modes": k,
                "seed": opts.seed,
                "identity_sigma": opts.identity_sigma,
                "crop": format!("{:?}", opts.crop),
                "kept_vertices": end,
                "coefficients": coefficients,
            }),
        };
        Ok(IctSource { plan, dir: dir.to_path_buf(), neutral, identity_modes, expression_offsets, coefficients })
    }

    /// The identity coefficients of each sampled subject.
    pub fn coefficients(&self) -> &[Vec<f32>] {
        &self.coefficients
    }

    fn identity(&self, s: usize) -> Vec<[f32; 3]> {
        let mut p = self.neutral.clone();
        for (mode, &c) in self.identity_modes.iter().zip(&self.coefficients[s]) {
            for (q, d) in p.iter_mut().zip(mode) {
                for j in 0..3 {
                    q[j] += c * d[j];
                }
            }
        }
        p
    }
}

impl ShapeSource for IctSource {
    fn plan(&self) -> &SourcePlan {
        &self.plan
    }

    fn inputs(&self) -> Vec<PathBuf> {
        vec![self.dir.clone()]
    }

    fn load(&self, subject: usize, key: ShapeKey) -> Result<LoadedShape> {
        let mut positions = self.identity(subject);
        let origin = match key {
            ShapeKey::Neutral => format!("ICT identity {subject}, neutral"),
            ShapeKey::Expression(e) => {
                for (q, d) in positions.iter_mut().zip(&self.expression_offsets[e]) {
                    for j in 0..3 {
                        q[j] += d[j];
                    }
                }
                format!("ICT identity {subject}, {}", self.plan.expressions[e])
            }
            ShapeKey::Frame(_) => return Err(Error::invalid("frame", subject, "the ICT model has no dynamic frames")),
        };
        Ok(LoadedShape { positions, origin, ..LoadedShape::default() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::build::{build, BuildOptions};
    use crate::dataset::format::Dataset;
    use crate::dataset::stabilize::{Stabilization, StabilizeOptions};
    use crate::dataset::testing::{grid, write_shape};
    use crate::io::obj::write_obj_to;
    use crate::progress::Silent;

    /// A 6×5 quad grid written with quads (as the ICT model is), UVs, identity modes and four
    /// expressions; vertices 0–11 are "the face", 0–19 "face and head".
    fn model(dir: &Path) -> Mesh {
        let base = grid(6, 5);
        let mut text = Vec::new();
        write_obj_to(&mut text, &Mesh { triangles: vec![], triangle_uvs: vec![], ..base.clone() }).unwrap();
        let mut text = String::from_utf8(text).unwrap();
        for y in 0..4u32 {
            for x in 0..5u32 {
                let i = y * 6 + x + 1;
                text.push_str(&format!("f {i}/{i} {}/{} {}/{} {}/{}\n", i + 1, i + 1, i + 7, i + 7, i + 6, i + 6));
            }
        }
        std::fs::write(dir.join(NEUTRAL_FILE), &text).unwrap();
        let shape = |f: &dyn Fn(usize, [f32; 3]) -> [f32; 3]| -> String {
            let mut lines: Vec<String> = text.lines().map(String::from).collect();
            for (i, p) in base.positions.iter().enumerate() {
                let q = f(i, *p);
                lines[i + 1] = format!("v {} {} {}", q[0], q[1], q[2]);
            }
            lines.join("\n")
        };
        for k in 0..3 {
            std::fs::write(dir.join(format!("identity{k:03}.obj")), shape(&|i, p| [p[0] + (k + 1) as f32 * 0.1 * i as f32, p[1], p[2] - k as f32])).unwrap();
        }
        for (k, name) in ["browDown_L", "jawOpen", "mouthSmile_L", "noseSneer_R"].iter().enumerate() {
            std::fs::write(dir.join(format!("{name}.obj")), shape(&|i, p| [p[0], p[1] - (k + 1) as f32 * (i % 5) as f32, p[2]])).unwrap();
        }
        let mut quads = base;
        quads.triangles = (0..4u32).flat_map(|y| (0..5u32).flat_map(move |x| {
            let i = y * 6 + x;
            [[i, i + 1, i + 7], [i, i + 7, i + 6]]
        })).collect();
        quads.triangle_uvs = quads.triangles.clone();
        quads
    }

    #[test]
    fn samples_identities_crops_and_subsets() {
        let dir = tempfile::tempdir().unwrap();
        let full = model(dir.path());
        let opts = IctOptions { subjects: 4, seed: 9, face_end: 12, face_head_end: 20, ..Default::default() };
        let src = IctSource::open(dir.path(), &opts, &Silent).unwrap();
        assert_eq!(src.plan().expressions, ["browDown_L", "jawOpen", "mouthSmile_L", "noseSneer_R"]);
        assert_eq!(src.plan().template.triangles, full.triangles, "quads fan-triangulated");
        assert_eq!(src.coefficients().len(), 4);
        assert_eq!(src.coefficients()[0].len(), 3);
        assert_eq!(IctSource::open(dir.path(), &opts, &Silent).unwrap().coefficients(), src.coefficients());
        assert_ne!(IctSource::open(dir.path(), &IctOptions { seed: 10, ..opts.clone() }, &Silent).unwrap().coefficients(), src.coefficients());
        // Identity = neutral + Σ c_k mode_k; expression = identity + offset.
        let c = &src.coefficients()[2];
        let id = src.load(2, ShapeKey::Neutral).unwrap().positions;
        let jaw = src.load(2, ShapeKey::Expression(1)).unwrap().positions;
        for i in 0..30 {
            let want_x = full.positions[i][0] + (0..3).map(|k| c[k] * (k + 1) as f32 * 0.1 * i as f32).sum::<f32>();
            assert!((id[i][0] - want_x).abs() < 1e-3, "vertex {i}");
            assert!((jaw[i][1] - (id[i][1] - 2.0 * (i % 5) as f32)).abs() < 1e-3);
        }
        // Cropped to the face, with a subset of expressions in the given order.
        let crop = IctOptions { crop: Crop::Face, expressions: Some(vec!["noseSneer_R".into(), "browDown_L".into()]), ..opts.clone() };
        let src = IctSource::open(dir.path(), &crop, &Silent).unwrap();
        let t = &src.plan().template;
        assert_eq!(t.positions.len(), 12);
        assert_eq!(t.triangles.len(), 2 * 5, "only the quads within vertices 0–11");
        assert!(t.triangles.iter().flatten().all(|&i| i < 12));
        let mut used: Vec<u32> = t.triangle_uvs.iter().flatten().copied().collect();
        used.sort();
        used.dedup();
        assert_eq!(used, (0..t.uvs.len() as u32).collect::<Vec<_>>(), "UVs reindexed compactly");
        for (tri, tuv) in t.triangles.iter().zip(&t.triangle_uvs) {
            for k in 0..3 {
                assert_eq!(t.uvs[tuv[k] as usize], full.uvs[tri[k] as usize], "UV follows its vertex");
            }
        }
        let outs = tempfile::tempdir().unwrap(); // builds refuse outputs inside their input folder
        let out = outs.path().join("ict.sdfmdata");
        let no_stab = BuildOptions { stabilize: StabilizeOptions { mode: Stabilization::Off, ..Default::default() }, ..Default::default() };
        build(&src, &out, &no_stab, &Silent).unwrap();
        let d = Dataset::open(&out).unwrap();
        assert_eq!(d.meta().expressions, ["noseSneer_R", "browDown_L"]);
        assert_eq!((d.vertex_count(), d.sample_count(), d.meta().unit), (12, 4 * 3, Unit::Cm));
        assert_eq!(d.meta().source["input"]["seed"], 9);
        // Bad requests name what is wrong.
        let e = IctSource::open(dir.path(), &IctOptions { expressions: Some(vec!["jawOpen".into(), "smile".into()]), ..opts.clone() }, &Silent).err().unwrap().to_string();
        assert!(e.contains("smile.obj") && e.contains("missing"), "{e}");
        let e = IctSource::open(dir.path(), &IctOptions { face_head_end: 99, crop: Crop::FaceHead, ..opts.clone() }, &Silent).err().unwrap().to_string();
        assert!(e.contains("crop") && e.contains("30 vertices"), "{e}");
        write_shape(&dir.path().join("identity001.obj"), &grid(4, 4), grid(4, 4).positions, None);
        let e = IctSource::open(dir.path(), &opts, &Silent).err().unwrap().to_string();
        assert!(e.contains("identity001.obj") && e.contains("16 vertices") && e.contains("30"), "{e}");
    }
}
