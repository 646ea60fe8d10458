//! `sdfm synth --head ict` (or a FaceXModel folder): the database on ICT-FaceKit's scanned head.
//! Each identity is the neutral plus the 100 identity modes times N(0, 1) coefficients — ICT's
//! modes are scaled to one standard deviation of its scans (their RMS falls from 3.7 mm for the
//! first to 0.06 mm for the last, and ICT's own `randomize_identity` draws N(0, 1)), so this is
//! the scans' spread; the coefficients are `dataset::ict::gaussians(seed)`, so `sdfm dataset
//! import-ict --seed S` samples the same identities. Its static samples are the neutral and each
//! of ICT's 57 expressions at weight 1 (the procedural database writes no combination statics
//! either: its combinations are in its dynamic frames).
//!
//! Their truth is the ICT head's rig (`head_rig.rs`): ICT's deltas as the linear part, with a
//! jaw turning about the identity's hinge, eyeballs turning for gaze, lids sliding over and
//! never into the eyeball, lips sealing without crossing and identity-dependent correctives
//! (docs/synth.md, "The ICT head's rig"). The dataset's `source` records the head (origin,
//! sha256, parts), the rig's version and each identity's coefficients, from which
//! `SynthDatabase::from_source` rebuilds the rig, so `sdfm model probe` and
//! `sdfm.synth.evaluate` work on these datasets.
//!
//! Each identity's appearance is `head_albedo.rs`'s: every sample carries its per-vertex albedo
//! (the same for all its expressions), and with `texture_size` > 0 its neutral sample carries its
//! face texture (tile 0 of ICT's UDIM layout; the header's UVs move the eyes' parts, which ICT
//! also puts on tile 0, onto tiles of their own), so `sdfm train-albedo` and the model's albedo
//! decoder train on it.
//!
//! Its dynamic performances are the procedural database's (`performance.rs`: a speech, a workout
//! and a combinations sequence per dynamic subject) on ICT's ARKit-named expressions, each
//! procedural gesture mapped onto ARKit's shapes, with saccades for the eyes; each frame stores
//! the least-squares fit of the subject's linear blendshape model and keeps its true weights.
//! What the procedural database has and this one has not yet: expression-dependent albedo
//! (blood flow).

use super::head::{Head, HeadSource};
use super::head_albedo::{dataset_albedo, HeadAlbedo};
use super::head_rig::{builtin_layout, HeadRig, RigLayout};
use super::performance::{LinearModel, Vocabulary};
use super::{Observer, PerformancePlan, SynthConfig, SynthSummary, GENERATOR, GENERATOR_VERSION};
use crate::dataset::ict::gaussians;
use crate::dataset::{DatasetHeader, DatasetMeta, DatasetWriter, Sample};
use crate::progress::{check, Progress};
use crate::{Error, Result};
use rayon::prelude::*;
use std::path::Path;
use std::sync::Arc;

/// ICT's identity modes are one standard deviation each: coefficients ~ N(0, IDENTITY_SIGMA²).
pub const IDENTITY_SIGMA: f32 = 1.0;
/// ICT-FaceKit's unit.
const MM_PER_CM: f32 = 10.0;

/// Generates the database `config` describes, on its head (`config.head`), into `out_path`:
/// what `sdfm synth` runs.
pub fn generate(config: &SynthConfig, out_path: &Path, progress: &dyn Progress) -> Result<SynthSummary> {
    config.validate()?;
    match HeadSource::parse(&config.head)? {
        HeadSource::Procedural => super::generate(config, out_path, progress),
        source => generate_on_ict(config, &source, out_path, progress),
    }
}

/// Generates `config`'s database on the ICT head `source` into `out_path`.
fn generate_on_ict(config: &SynthConfig, source: &HeadSource, out_path: &Path, progress: &dyn Progress) -> Result<SynthSummary> {
    let start = std::time::Instant::now();
    let layout = match source {
        HeadSource::Builtin => builtin_layout()?,
        other => Arc::new(RigLayout::new(Arc::new(Head::open(other, progress)?.ok_or_else(|| Error::invalid("head", "procedural", "not an ICT-FaceKit head"))?))),
    };
    let head = &layout.head;
    if let Some(why) = &layout.linear_because {
        crate::progress::warn(format!("the head {}: {why}, so its truth is its expression shapes added linearly (no jaw, gaze, lid, lip or corrective mechanisms)", config.head));
    }
    let (subjects, k, e) = (config.subjects, head.identity_modes.len(), head.expressions.len());
    let (scale, per_mm) = (MM_PER_CM / config.mm_per_unit(), 1.0 / config.mm_per_unit());
    let all = gaussians(config.seed, subjects * k);
    let coefficients: Vec<Vec<f32>> = all.chunks(k.max(1)).take(subjects).map(|c| c.iter().map(|x| x * IDENTITY_SIGMA).collect()).collect();
    // R, the mean neutral, is the head at the mean coefficients (identities are linear in them).
    let mean: Vec<f32> = (0..k).map(|j| coefficients.iter().map(|c| c[j] as f64).sum::<f64>() as f32 / subjects as f32).collect();
    // Appearance (head_albedo.rs): each identity's per-vertex albedo and its face texture, one
    // texture per identity (on its neutral sample: the albedo does not change with expression).
    let appearance = HeadAlbedo::new(head);
    progress.start("albedo", subjects as u64);
    let mut albedos = Vec::with_capacity(subjects);
    for s in 0..subjects {
        check(progress)?;
        albedos.push(dataset_albedo(&appearance, config.seed, s, &head.identity(&coefficients[s]), config.texture_size)?);
        progress.advance(1);
    }
    let mean_albedo: Vec<[f32; 3]> = (0..head.vertex_count()).map(|i| std::array::from_fn(|c| (albedos.iter().map(|a| a.0[i][c] as f64).sum::<f64>() / subjects as f64) as f32)).collect();
    let scaled = |p: Vec<[f32; 3]>| -> Vec<[f32; 3]> { p.into_iter().map(|q| q.map(|x| x * scale)).collect() };
    let has_landmarks = head.landmarks.len() == super::landmarks::LANDMARK_COUNT;
    let static_count = subjects * (e + 1);
    // Dynamic performances: the procedural database's speech, workout and combinations on ICT's
    // ARKit-named expressions (performance.rs), with saccades for the eyes.
    let plan = PerformancePlan::new(config, static_count, &Vocabulary::Arkit(&head.expressions));
    let dynamic_count: usize = plan.trajectories.iter().map(|(_, t)| t.len()).sum();
    let mut meta = metadata(config, head, layout.linear_because.as_deref(), &coefficients, has_landmarks);
    meta.sequences = plan.names.clone();
    meta.source["sequences"] = serde_json::Value::Array(plan.sequences.clone());
    let header = DatasetHeader {
        meta,
        reference: scaled(head.identity(&mean)),
        mean_albedo: Some(mean_albedo),
        triangles: head.mesh.triangles.clone(),
        uvs: appearance.tiled_uvs().to_vec(),
        triangle_uvs: head.mesh.triangle_uvs.clone(),
        landmark_vertices: has_landmarks.then(|| head.landmarks.clone()),
        sample_count: static_count + dynamic_count,
        texture_count: if config.texture_size > 0 { subjects } else { 0 },
        texture_size: config.texture_size,
    };
    let mut writer = DatasetWriter::create_with_true_blendweights(out_path, header)?;
    let observer = Observer { config, landmark_vertices: head.landmarks.clone() };
    let chunk = rayon::current_num_threads().max(1);
    progress.start("expressions", subjects as u64);
    for first in (0..subjects).step_by(chunk) {
        check(progress)?;
        let part: Vec<Vec<(Vec<f32>, Vec<[f32; 3]>, Option<(crate::dataset::Camera, Vec<[f32; 2]>)>)>> = (first..(first + chunk).min(subjects))
            .into_par_iter()
            .map(|s| -> Result<Vec<_>> {
                let rig = HeadRig::new(layout.clone(), &coefficients[s]);
                (0..=e)
                    .map(|x| {
                        let b = one_hot(e, x);
                        let p: Vec<[f32; 3]> = rig.positions(&b)?.into_iter().map(|q| q.map(|v| v * per_mm)).collect();
                        let seen = has_landmarks.then(|| observer.observe(s * (e + 1) + x, &p));
                        Ok((b, p, seen))
                    })
                    .collect()
            })
            .collect::<Result<_>>()?;
        for (offset, shapes) in part.iter().enumerate() {
            for (b, p, seen) in shapes {
                writer.push(&Sample {
                    subject: (first + offset) as u32,
                    sequence: -1,
                    frame: -1,
                    blendweights: b,
                    positions: p,
                    albedo: Some(&albedos[first + offset].0),
                    linear_fit_residual: 0.0,
                    landmarks: seen.as_ref().map(|(_, lm)| lm.as_slice()),
                    camera: seen.as_ref().map(|(c, _)| *c),
                    texture: if b.iter().all(|&w| w == 0.0) { albedos[first + offset].1.as_deref() } else { None },
                })?;
            }
        }
        progress.advance(part.len() as u64);
    }
    let shapes = IctShapes { layout: &layout, coefficients: &coefficients, albedos: &albedos, observer: has_landmarks.then_some(&observer), per_mm };
    write_performances(&shapes, &plan.trajectories, static_count, &mut writer, progress)?;
    writer.finish()?;
    let bytes = std::fs::metadata(out_path).map_err(|e| Error::io(out_path, e))?.len();
    Ok(SynthSummary {
        path: out_path.to_path_buf(),
        subjects,
        expressions: e,
        static_samples: static_count,
        dynamic_frames: dynamic_count,
        sequences: plan.trajectories.len(),
        vertices: head.vertex_count(),
        triangles: head.mesh.triangles.len(),
        textures: if config.texture_size > 0 { subjects } else { 0 },
        texture_size: config.texture_size,
        seconds: start.elapsed().as_secs_f64(),
        bytes,
    })
}

/// What a dynamic frame of an ICT subject needs: the rig's layout, each identity's coefficients
/// and albedo, and the cameras and landmarks (where the head has iBUG-68's).
struct IctShapes<'a> {
    layout: &'a Arc<RigLayout>,
    coefficients: &'a [Vec<f32>],
    albedos: &'a [(Vec<[f32; 3]>, Option<Vec<u8>>)],
    observer: Option<&'a Observer<'a>>,
    /// The dataset's units per mm.
    per_mm: f32,
}

/// The dynamic frames after the static samples: each frame at its true weights through the
/// subject's rig, stored with the least-squares fit of the subject's linear blendshape model
/// (its static shapes) as its blendweights, as the procedural database does.
fn write_performances(shapes: &IctShapes, trajectories: &[(usize, Vec<Vec<f32>>)], static_count: usize, writer: &mut DatasetWriter, progress: &dyn Progress) -> Result<()> {
    let per_mm = shapes.per_mm;
    let e = shapes.layout.head.expressions.len();
    progress.start("performances", trajectories.iter().map(|(_, t)| t.len() as u64).sum());
    let mut index = static_count;
    for (q, (s, truth)) in trajectories.iter().enumerate() {
        let rig = HeadRig::new(shapes.layout.clone(), &shapes.coefficients[*s]);
        let statics: Vec<Vec<[f32; 3]>> = (0..=e).into_par_iter().map(|x| rig.positions(&one_hot(e, x))).collect::<Result<_>>()?;
        let model = LinearModel::new(&statics[0], &statics[1..]);
        drop(statics);
        const CHUNK: usize = 32;
        for first in (0..truth.len()).step_by(CHUNK) {
            check(progress)?;
            let part: Vec<(Vec<f32>, f32, Vec<[f32; 3]>)> = (first..(first + CHUNK).min(truth.len()))
                .into_par_iter()
                .map(|f| -> Result<_> {
                    let p = rig.positions(&truth[f])?;
                    let (fitted, residual_mm) = model.fit(&p);
                    Ok((fitted, residual_mm * per_mm, p.into_iter().map(|v| v.map(|x| x * per_mm)).collect()))
                })
                .collect::<Result<_>>()?;
            for (offset, (fitted, residual, p)) in part.iter().enumerate() {
                let f = first + offset;
                let seen = shapes.observer.map(|o| o.observe(index + f, p));
                writer.push_with_true_blendweights(
                    &Sample {
                        subject: *s as u32,
                        sequence: q as i32,
                        frame: f as i32,
                        blendweights: fitted,
                        positions: p,
                        albedo: Some(&shapes.albedos[*s].0),
                        linear_fit_residual: *residual,
                        landmarks: seen.as_ref().map(|(_, lm)| lm.as_slice()),
                        camera: seen.as_ref().map(|(c, _)| *c),
                        texture: None,
                    },
                    Some(&truth[f]),
                )?;
            }
            progress.advance(part.len() as u64);
        }
        index += truth.len();
    }
    Ok(())
}

/// Expression `x` of `e` at weight 1 (`x` = 0: the neutral, all zero).
fn one_hot(e: usize, x: usize) -> Vec<f32> {
    let mut b = vec![0.0; e];
    if x > 0 {
        b[x - 1] = 1.0;
    }
    b
}

/// The dataset's metadata: ICT's expression names, the subjects, splits, seed, landmark layout,
/// and the `source` that records the head (origin, sha256, parts) and each identity.
fn metadata(config: &SynthConfig, head: &Head, head_linear_because: Option<&str>, coefficients: &[Vec<f32>], has_landmarks: bool) -> DatasetMeta {
    let (subjects, k) = (config.subjects, head.identity_modes.len());
    let names: Vec<String> = head.expressions.clone();
    let mut meta = DatasetMeta::new(config.unit, names, (0..subjects).map(|s| format!("s{s:03}")).collect(), config.splits());
    meta.seed = Some(config.seed);
    if has_landmarks {
        meta.landmark_layout = Some(super::landmarks::LAYOUT.into());
        meta.image_size = Some(config.image_size);
    }
    meta.source = serde_json::json!({
        "generator": GENERATOR,
        "generator_version": GENERATOR_VERSION,
        "sdfm_version": crate::VERSION,
        "config": config,
        "head": {
            "name": "ICT-FaceKit",
            "licence": "MIT, © 2020 USC Institute for Creative Technologies",
            "origin": head.origin,
            "sha256": head.checksum,
            "vertices": head.vertex_count(),
            "identity_modes": k,
            "identity_sigma": IDENTITY_SIGMA,
            "parts": head.parts,
        },
        "identity_coefficients": coefficients,
        "rig": super::HEAD_RIG,
        "rig_linear_because": head_linear_because,
        "ground_truth": "identity = neutral + Σ c_k mode_k; expressions by the ICT head's rig (synth/head_rig.rs): ICT's deltas plus the jaw's hinge, gaze, lids over the eyeball, the lip seal and identity-dependent correctives",
        "static_order": "subject-major; the neutral (all-zero blendweights) then each expression at weight 1",
        "camera": "world→camera to OpenCV camera space (x right, y down, z forward); pixel = (fx·x/z + cx, fy·y/z + cy), origin top-left",
    });
    meta
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Dataset;
    use crate::progress::Silent;
    use crate::synth::SynthDatabase;

    #[test]
    fn ict_head_database_records_its_head_and_rig_and_rebuilds_its_truth() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ict.sdfmdata");
        let config = SynthConfig { subjects: 3, seed: 7, dynamic_subjects: 0, head: "ict".into(), ..SynthConfig::default() };
        let summary = generate(&config, &path, &Silent).unwrap();
        assert_eq!((summary.vertices, summary.expressions, summary.static_samples, summary.dynamic_frames), (26_719, 57, 3 * 58, 0));
        let d = Dataset::open(&path).unwrap();
        assert_eq!((d.vertex_count(), d.sample_count()), (26_719, 174));
        for name in ["jawOpen", "eyeBlink_L", "mouthSmile_R", "browInnerUp_L", "PupilDilate_L"] {
            assert!(d.meta().expressions.iter().any(|n| n == name), "{name}");
        }
        let source = &d.meta().source;
        assert_eq!(source["head"]["origin"], "ict");
        assert_eq!(source["head"]["sha256"], super::super::head::BUILTIN_PAYLOAD_SHA256);
        assert_eq!(source["config"]["head"], "ict");
        assert_eq!(d.meta().landmark_layout.as_deref(), Some("ibug68"));
        // Appearance: every sample has its identity's per-vertex albedo, each neutral a texture.
        assert!(d.has_albedo() && d.texture_size() == Some(256) && summary.textures == 3);
        assert!(d.texture(d.neutral_of(2).unwrap()).is_some() && d.texture(d.neutral_of(2).unwrap() + 1).is_none());
        assert_eq!(d.albedo(d.neutral_of(1).unwrap()), d.albedo(d.neutral_of(1).unwrap() + 5));
        assert_ne!(d.albedo(d.neutral_of(0).unwrap()), d.albedo(d.neutral_of(1).unwrap()));
        // Subject 1's neutral is the head at its coefficients, in mm; its jawOpen is the rig's,
        // which the rebuilt database reproduces (and whose chin lands on ICT's delta).
        let head = Head::builtin().unwrap();
        let c: Vec<f32> = serde_json::from_value(source["identity_coefficients"][1].clone()).unwrap();
        assert_eq!(c, gaussians(7, 300)[100..200]);
        let jaw_index = head.expression_index("jawOpen").unwrap();
        let (neutral, jaw) = (d.neutral_of(1).unwrap(), 58 + 1 + jaw_index);
        assert_eq!(d.blendweights(jaw)[jaw_index], 1.0);
        let want = head.identity(&c);
        let delta = &head.expression_deltas[jaw_index];
        for i in (0..26_719).step_by(97) {
            for j in 0..3 {
                assert!((d.positions(neutral)[i][j] - 10.0 * want[i][j]).abs() < 1e-2, "vertex {i}");
            }
        }
        let chin = head.landmarks[8] as usize;
        assert!((0..3).all(|j| (d.positions(jaw)[chin][j] - 10.0 * (want[chin][j] + delta[chin][j])).abs() < 1e-2));
        let db = SynthDatabase::from_dataset(&d).unwrap();
        assert_eq!(db.expression_names(), d.meta().expressions);
        for k in [neutral, jaw, 2 * 58 + 5] {
            let truth = db.evaluate(d.subject(k) as usize, d.blendweights(k)).unwrap().positions;
            assert!(truth.iter().zip(d.positions(k)).all(|(a, b)| (0..3).all(|j| (a[j] - b[j]).abs() < 1e-3)), "sample {k}");
        }
        let lower_teeth = db.head_rig(1).unwrap().layout.lower_teeth()[0] as usize;
        let off = (0..3).map(|j| (d.positions(jaw)[lower_teeth][j] - 10.0 * (want[lower_teeth][j] + delta[lower_teeth][j])).powi(2)).sum::<f32>().sqrt();
        assert!(off > 0.05, "the lower teeth turn rigidly instead of taking ICT's straight delta ({off} mm)");
        // Identities differ by the scans' spread (millimetres), landmarks fall inside the image.
        let spread = (0..26_719).map(|i| (d.positions(d.neutral_of(0).unwrap())[i][2] - d.positions(neutral)[i][2]).abs()).fold(0.0f32, f32::max);
        assert!((1.0..40.0).contains(&spread), "{spread} mm");
        for i in 0..d.sample_count() {
            assert!(d.landmarks(i).unwrap().iter().all(|q| q[0] > 0.0 && q[1] > 0.0 && q[0] < 640.0 && q[1] < 480.0), "sample {i}");
        }
        // A dataset written before the rig (a linear truth) or on another head is refused.
        let mut old = source.clone();
        old.as_object_mut().unwrap().remove("rig");
        let e = SynthDatabase::from_source(&old).unwrap_err().to_string();
        assert!(e.contains("source.rig") && e.contains("regenerate"), "{e}");
        let mut other = source.clone();
        other["head"]["sha256"] = serde_json::json!("00");
        let e = SynthDatabase::from_source(&other).unwrap_err().to_string();
        assert!(e.contains("sha256") && e.contains("00"), "{e}");
        // Deterministic: the same seed gives the same file.
        let again = dir.path().join("again.sdfmdata");
        generate(&config, &again, &Silent).unwrap();
        assert!(std::fs::read(&path).unwrap() == std::fs::read(&again).unwrap());
    }

    #[test]
    fn a_bad_head_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let config = SynthConfig { subjects: 2, dynamic_subjects: 0, head: dir.path().join("FaceXModel").display().to_string(), ..SynthConfig::default() };
        let e = generate(&config, &dir.path().join("x.sdfmdata"), &Silent).unwrap_err().to_string();
        assert!(e.contains("head") && e.contains("FaceXModel") && e.contains("generic_neutral_mesh.obj"), "{e}");
        assert!(!dir.path().join("x.sdfmdata").exists());
    }

    #[test]
    fn ict_performances_are_the_rigs_frames_at_their_true_weights_with_fitted_ones_stored() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ict.sdfmdata");
        let config = SynthConfig { subjects: 2, seed: 3, texture_size: 0, dynamic_subjects: 1, frames_per_subject: 40, head: "ict".into(), ..SynthConfig::default() };
        let summary = generate(&config, &path, &Silent).unwrap();
        assert_eq!((summary.static_samples, summary.dynamic_frames, summary.sequences), (2 * 58, 40, 3));
        let d = Dataset::open(&path).unwrap();
        assert_eq!(d.meta().sequences, vec!["s000/speech", "s000/workout", "s000/combinations"]);
        let db = SynthDatabase::from_dataset(&d).unwrap();
        let names = &d.meta().expressions;
        let index = |n: &str| names.iter().position(|x| x == n).unwrap();
        let first = 2 * 58;
        let mut looked = 0;
        for f in 0..40 {
            let i = first + f;
            assert!(!d.is_static(i) && d.subject(i) == 0);
            let truth = d.true_blendweights(i).unwrap();
            let stored = d.positions(i);
            let rebuilt = db.evaluate(0, truth).unwrap().positions;
            assert!(stored.iter().zip(&rebuilt).all(|(p, q)| (0..3).all(|c| (p[c] - q[c]).abs() < 1e-3)), "frame {f}");
            assert!(d.blendweights(i).iter().all(|&w| (0.0..=2.0).contains(&w)));
            assert_eq!(d.albedo(i), d.albedo(d.neutral_of(0).unwrap()), "the identity's albedo in every frame");
            looked += ["eyeLookOut_L", "eyeLookIn_L", "eyeLookUp_L", "eyeLookDown_L"].iter().any(|n| truth[index(n)] > 0.2) as usize;
        }
        assert!(looked > 0, "the eyes look around (performance.rs's tests count how much)");
        // The rig is nonlinear, so the stored least-squares weights are not the true ones and
        // leave a residual.
        assert!((0..40).any(|f| d.linear_fit_residual(first + f) > 0.01));
        assert!((0..40).any(|f| d.blendweights(first + f) != d.true_blendweights(first + f).unwrap()));
    }
}
