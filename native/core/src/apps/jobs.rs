//! The applications as file-in, file-out jobs (what `sdfm retarget|fit|edit|train-landmarks|
//! capture` run): load the model, read the inputs, call the array-level functions, write the
//! outputs atomically, and return a report with every warning.

use super::cache::{Cache, CacheMeta};
use super::capture::capture;
use super::edit::Edit;
use super::fit::{fit_meshes, retarget_fit_config, ActorShapes, FitConfig, FitResult};
use super::landmarks::{train_landmark_net, LandmarkModel, LandmarkNetConfig, LandmarkTrack, LandmarkTrainConfig};
use super::model_rig::ModelRig;
use super::performance::Performance;
use super::retarget::retarget;
use super::rig::FaceRig;
use crate::dataset::{Dataset, Split};
use crate::device::DeviceChoice;
use crate::io::mesh_sequence::{read_mesh_sequence, write_obj_sequence};
use crate::io::mesh_file::read_mesh;
use crate::mesh::Mesh;
use crate::progress::Progress;
use crate::tensor_ops::to_host_f32;
use crate::{Error, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};
use tch::Tensor;

/// What a job wrote and what it noticed.
#[derive(Clone, Debug, Default, Serialize)]
pub struct JobReport {
    pub files: Vec<PathBuf>,
    pub warnings: Vec<String>,
    /// One-line summary per result (residuals, counts).
    pub summary: Vec<String>,
}

/// The landmark network file that belongs to a model: `face.sdfm` → `face.landmarks.safetensors`.
pub fn landmark_companion(model: &Path) -> PathBuf {
    model.with_extension("landmarks.safetensors")
}

fn file_name(path: &Path) -> String {
    path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
}

fn flat(mesh: &Mesh) -> Vec<f32> {
    bytemuck::cast_slice(&mesh.positions).to_vec()
}

fn model_template(rig: &ModelRig) -> Mesh {
    let t = &rig.model.template;
    Mesh { positions: t.reference.clone(), triangles: t.triangles.clone(), uvs: t.uvs.clone(), triangle_uvs: t.triangle_uvs.clone(), colors: None }
}

/// Where a retarget's per-frame blendweights come from.
pub enum WeightsSource {
    /// A performance file (CSV/JSON).
    File(PathBuf),
    /// A mesh sequence in correspondence (one OBJ or a folder), fitted on the identity of
    /// `neutral` (the first frame when `None`).
    /// `actor`: a folder of the actor's scanned expressions for the fit's linear stage
    /// ([`ActorShapes::read`]).
    Meshes { path: PathBuf, neutral: Option<PathBuf>, actor: Option<PathBuf>, fit: FitConfig },
    /// An ARKit blendshape capture (Live Link Face CSV), mapped onto the model's expressions.
    Arkit { path: PathBuf, options: super::arkit::ArkitOptions },
}

fn write_outputs(rig: &ModelRig, model_path: &Path, out: &Path, template: &Mesh, performance: &Performance, positions: &[f32], z_id: &[f32], z_exp: Option<Vec<f32>>, source: &str, warnings: &[String], seed: Option<u64>, progress: &dyn Progress) -> Result<Vec<PathBuf>> {
    let mut files = write_obj_sequence(&out.join("obj"), template, &performance.frames, positions, progress)?;
    let perf_path = out.join("performance.csv");
    performance.write(&perf_path)?;
    files.push(perf_path);
    let cache = Cache {
        meta: CacheMeta {
            format: super::cache::FORMAT.into(),
            version: super::cache::FORMAT_VERSION,
            source: source.into(),
            model: file_name(model_path),
            fps: performance.fps,
            expressions: performance.expressions.clone(),
            unit: serde_json::to_value(rig.unit()).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default(),
            frames: performance.frames.clone(),
            warnings: warnings.to_vec(),
            seed,
        },
        vertex_count: rig.vertex_count(),
        positions: positions.to_vec(),
        triangles: template.triangles.clone(),
        weights: Some(performance.flat()),
        z_id: z_id.to_vec(),
        z_exp,
    };
    let cache_path = out.join("performance.sdfmcache");
    cache.write(&cache_path)?;
    files.push(cache_path);
    Ok(files)
}

/// Fits a mesh sequence; the identity from `neutral`, else from the sequence's first frame; see
/// [`fit_actor`] for `actor` and `retarget`.
#[allow(clippy::too_many_arguments)]
fn fit_sequence(rig: &ModelRig, meshes: &Path, neutral: Option<&Path>, actor: Option<&Path>, retarget: bool, config: &FitConfig, progress: &dyn Progress) -> Result<(Vec<i64>, FitResult, Vec<String>)> {
    let seq = read_mesh_sequence(meshes, progress)?;
    let mut warnings = seq.warnings.clone();
    let neutral_positions = match neutral {
        Some(p) => flat(&read_mesh(p)?),
        None => {
            let first = seq.meshes.iter().position(|m| m.len() == rig.vertex_count() * 3).ok_or_else(|| Error::format(meshes, None, "no mesh with the model's vertex count"))?;
            warnings.push(format!("note: no identity neutral given; using {} as the actor's neutral", seq.paths[first].display()));
            seq.meshes[first].clone()
        }
    };
    let result = fit_actor(rig, &seq.meshes, &seq.frames, &neutral_positions, neutral.is_some(), actor, retarget, config, progress)?;
    warnings.extend(result.warnings.iter().cloned());
    Ok((seq.frames, result, warnings))
}

/// Fits `meshes` (numbered `frames`) of the actor whose neutral is `neutral` (`given`: the
/// caller's, not a frame standing in for it, which cannot be the scans' neutral): the linear stage
/// onto the scans in folder `actor` when given ([`ActorShapes::read`]) and, for a `retarget`, the
/// model's rule ([`retarget_fit_config`]). The notes on both come first in the result's warnings.
#[allow(clippy::too_many_arguments)]
pub fn fit_actor(rig: &ModelRig, meshes: &[Vec<f32>], frames: &[i64], neutral: &[f32], given: bool, actor: Option<&Path>, retarget: bool, config: &FitConfig, progress: &dyn Progress) -> Result<FitResult> {
    let z_id = tch::no_grad(|| rig.identity_code(neutral))?;
    let actor = actor.map(|dir| ActorShapes::read(dir, rig.expressions(), rig.vertex_count(), given.then_some(neutral))).transpose()?;
    let mut notes: Vec<String> = actor.iter().map(ActorShapes::note).collect();
    let (config, rule) = if retarget { retarget_fit_config(&rig.model.meta, actor.is_some(), config) } else { (config.clone(), None) };
    notes.extend(rule);
    let mut result = fit_meshes(rig, &z_id, actor.as_ref(), meshes, frames, &config, progress)?;
    notes.append(&mut result.warnings);
    result.warnings = notes;
    Ok(result)
}

/// `sdfm retarget`: the target's performance as an OBJ sequence (`out/obj/`), `performance.csv`
/// and `performance.sdfmcache`.
pub fn retarget_job(model_path: &Path, target_neutral: &Path, source: &WeightsSource, out: &Path, device: DeviceChoice, progress: &dyn Progress) -> Result<JobReport> {
    let rig = ModelRig::load(model_path, device.resolve()?)?;
    let target = read_mesh(target_neutral)?;
    let mut report = JobReport::default();
    let (performance, source_path) = match source {
        WeightsSource::File(p) => (Performance::read(p)?, p.clone()),
        WeightsSource::Meshes { path, neutral, actor, fit } => {
            let (frames, result, warnings) = fit_sequence(&rig, path, neutral.as_deref(), actor.as_deref(), true, fit, progress)?;
            report.warnings.extend(warnings);
            let (_, _, refined, _) = result.mean_rms();
            report.summary.push(format!("fitted {} source frames: mean RMS residual {refined:.3} {}", frames.len(), result.unit));
            (Performance { fps: super::performance::DEFAULT_FPS, expressions: rig.expressions().to_vec(), frames, weights: result.weights }, path.clone())
        }
        WeightsSource::Arkit { path, options } => {
            let (performance, warnings) = super::arkit::read(path, rig.expressions(), options)?;
            report.warnings.extend(warnings);
            (performance, path.clone())
        }
    };
    let r = retarget(&rig, &flat(&target), &performance, &source_path, progress)?;
    report.warnings.extend(r.warnings.iter().cloned());
    report.files = write_outputs(&rig, model_path, out, &target, &r.performance, &r.positions, &r.z_id, None, "retarget", &report.warnings, None, progress)?;
    report.summary.push(format!("retargeted {} frames onto {}", r.performance.frame_count(), target_neutral.display()));
    Ok(report)
}

/// Per-frame residuals written beside a fitted performance.
#[derive(Serialize)]
struct FitReportFile<'a> {
    unit: &'a str,
    frames: &'a [i64],
    residuals: &'a [Option<super::fit::FrameResidual>],
    linear_weights: &'a [Vec<f32>],
    z_exp: Option<&'a Vec<Vec<f32>>>,
    warnings: &'a [String],
}

/// `sdfm fit`: blendweights of a mesh (sequence) → `out` (CSV/JSON) plus `out` with
/// `.fit.json` (per-frame residuals of every stage, the linear weights, z_exp when optimised).
#[allow(clippy::too_many_arguments)]
pub fn fit_job(model_path: &Path, meshes: &Path, identity_neutral: Option<&Path>, actor_expressions: Option<&Path>, config: &FitConfig, out: &Path, device: DeviceChoice, progress: &dyn Progress) -> Result<JobReport> {
    let rig = ModelRig::load(model_path, device.resolve()?)?;
    let (frames, result, warnings) = fit_sequence(&rig, meshes, identity_neutral, actor_expressions, false, config, progress)?;
    let performance = Performance { fps: super::performance::DEFAULT_FPS, expressions: rig.expressions().to_vec(), frames: frames.clone(), weights: result.weights.clone() };
    performance.write(out)?;
    let residual_path = out.with_extension("fit.json");
    let file = FitReportFile { unit: &result.unit, frames: &frames, residuals: &result.residuals, linear_weights: &result.linear_weights, z_exp: result.z_exp.as_ref(), warnings: &warnings };
    crate::io::write_atomic_bytes(&residual_path, serde_json::to_string_pretty(&file).expect("report serialises").as_bytes())?;
    let (linear, at_linear, refined, latent) = result.mean_rms();
    let mut summary = vec![format!(
        "{} frames; mean RMS residual ({}): linear blendshapes {linear:.3}, network at linear weights {at_linear:.3}, refined {refined:.3}{}",
        frames.len(),
        result.unit,
        latent.map(|l| format!(", latent {l:.3}")).unwrap_or_default()
    )];
    if let Some(l) = latent {
        summary.push(format!("latent fit vs linear fit: {:.1}% of the linear residual", 100.0 * l / linear.max(1e-12)));
    }
    Ok(JobReport { files: vec![out.to_path_buf(), residual_path], warnings, summary })
}

/// `sdfm edit`.
pub fn edit_job(input: &Path, edit: &Edit, out: &Path) -> Result<JobReport> {
    let p = Performance::read(input)?;
    // A missing column is a fact about the input file: name it.
    let edited = edit.apply(&p).map_err(|e| match e {
        Error::Invalid { field, value, message } if field == "expression" => Error::format(input, Some(format!("column '{value}'")), message),
        e => e,
    })?;
    edited.write(out)?;
    let changed = p.weights.iter().zip(&edited.weights).filter(|(a, b)| a != b).count();
    Ok(JobReport { files: vec![out.to_path_buf()], warnings: vec![], summary: vec![format!("{changed} of {} frames changed", p.frame_count())] })
}

/// `sdfm train-landmarks`: trains on the dataset's training split, reports the validation (or
/// test) split's latent error, saves to `out` (default: the model's companion file).
pub fn train_landmarks_job(dataset: &Path, model_path: &Path, out: Option<&Path>, net: &LandmarkNetConfig, train: &LandmarkTrainConfig, device: DeviceChoice, progress: &dyn Progress) -> Result<JobReport> {
    let out = out.map(Path::to_path_buf).unwrap_or_else(|| landmark_companion(model_path));
    crate::io::overwrite::refuse_overwriting_inputs(&[("dataset", Some(dataset)), ("model", Some(model_path))], &[("output", Some(&out))])?;
    let rig = ModelRig::load(model_path, device.resolve()?)?;
    let data = Dataset::open(dataset)?;
    let mut model = train_landmark_net(&rig, &data, Split::Train, net, train, progress)?;
    model.meta.model = file_name(model_path);
    model.save(&out)?;
    let r = model.meta.report.clone().unwrap_or_default();
    Ok(JobReport {
        files: vec![out],
        summary: vec![format!("{} training samples ({} skipped); final latent MSE {:.5}, geometry L1 (relative) {:.5}", r.samples, r.skipped, r.final_latent_loss, r.final_geometry_loss)],
        warnings: r.warnings,
    })
}

/// Which identity a capture drives.
pub enum IdentitySource {
    /// z_id ~ N(0, I) from the seed.
    Seed(u64),
    /// The identity of a neutral mesh (the actor's own, or anyone's).
    Neutral(PathBuf),
}

/// `sdfm capture`: landmarks → z_exp → the performance of the chosen identity, written like a
/// retarget (OBJ sequence, fitted `performance.csv`, `performance.sdfmcache` with z_exp).
pub fn capture_job(model_path: &Path, landmarks: &Path, landmark_model: Option<&Path>, identity: &IdentitySource, fit: Option<&FitConfig>, out: &Path, device: DeviceChoice, progress: &dyn Progress) -> Result<JobReport> {
    let device = device.resolve()?;
    let rig = ModelRig::load(model_path, device)?;
    let net_path = landmark_model.map(Path::to_path_buf).unwrap_or_else(|| landmark_companion(model_path));
    if !net_path.exists() {
        return Err(Error::invalid("landmark model", net_path.display(), "not found; train one with `sdfm train-landmarks DATASET --model MODEL`"));
    }
    let net = LandmarkModel::load(&net_path, device)?;
    let track = LandmarkTrack::read(landmarks)?;
    let (z_id, template, seed) = match identity {
        IdentitySource::Seed(s) => (rig.model.sample_identity(*s), model_template(&rig), Some(*s)),
        IdentitySource::Neutral(p) => {
            let m = read_mesh(p)?;
            (to_host_f32(&tch::no_grad(|| rig.identity_code(&flat(&m)))?)?, m, None)
        }
    };
    let z = Tensor::from_slice(&z_id).to_device(device);
    let c = capture(&rig, &net, &track, &landmarks.display().to_string(), &z, fit, progress)?;
    let e = rig.expressions().len();
    let weights = match &c.fit {
        Some(f) => f.weights.clone(),
        None => vec![vec![0.0; e]; c.frames.len()],
    };
    let performance = Performance { fps: track.fps.unwrap_or(super::performance::DEFAULT_FPS), expressions: rig.expressions().to_vec(), frames: c.frames.clone(), weights };
    let files = write_outputs(&rig, model_path, out, &template, &performance, &c.positions, &z_id, Some(c.z_exp.clone()), "capture", &c.warnings, seed, progress)?;
    let mut summary = vec![format!("captured {} frames from {}", c.frames.len(), landmarks.display())];
    if let Some(f) = &c.fit {
        summary.push(format!("blendweights fitted to the captured frames: mean RMS residual {:.3} {}", f.mean_rms().2, f.unit));
    }
    Ok(JobReport { files, warnings: c.warnings, summary })
}

/// `sdfm evaluate-apps`: the applications' quality numbers on `split` (JSON to `out` if given).
/// Ground truth for arbitrary blendweights comes from the built-in database when the dataset was
/// made by `sdfm synth`; the landmark network defaults to the model's companion file if present.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_apps_job(dataset: &Path, model_path: &Path, landmark_model: Option<&Path>, split: Split, fit: &FitConfig, actor_statics: bool, out: Option<&Path>, device: DeviceChoice, progress: &dyn Progress) -> Result<(super::evaluate::AppsEvaluation, JobReport)> {
    let device = device.resolve()?;
    let rig = ModelRig::load(model_path, device)?;
    let data = Dataset::open(dataset)?;
    let mut report = JobReport::default();
    let net_path = landmark_model.map(Path::to_path_buf).unwrap_or_else(|| landmark_companion(model_path));
    let net = if net_path.exists() {
        Some(LandmarkModel::load(&net_path, device)?)
    } else {
        report.warnings.push(format!("note: no landmark network at {}; capture not evaluated", net_path.display()));
        None
    };
    let synth = crate::synth::SynthDatabase::from_dataset(&data).ok();
    let truth = |s: u32, b: &[f32]| -> Result<Vec<f32>> { Ok(flat(&Mesh { positions: synth.as_ref().expect("checked").evaluate(s as usize, b)?.positions, ..Mesh::default() })) };
    let eval = super::evaluate::evaluate_apps(&rig, &data, split, net.as_ref(), synth.as_ref().map(|_| &truth as super::evaluate::GroundTruthFn), fit, actor_statics, progress)?;
    if let Some(o) = out {
        crate::io::write_atomic_bytes(o, serde_json::to_string_pretty(&eval).expect("evaluation serialises").as_bytes())?;
        report.files.push(o.to_path_buf());
    }
    let u = &eval.unit;
    report.summary.push(format!("subjects {:?} ({split:?} split)", eval.subjects));
    report.summary.push(format!("retarget ({}): {} frames, mean per-frame RMS {:.3} {u}, mean vertex error {:.3} {u}", eval.retarget_source, eval.retarget.frames, eval.retarget.rms, eval.retarget.mean));
    if let (Some(c), Some(b), Some(w)) = (&eval.capture_vertices, &eval.capture_neutral_baseline, eval.capture_blendweight_rms) {
        report.summary.push(format!("landmark capture: {} frames, blendweight RMS {w:.4}, vertex RMS {:.3} {u} (mean {:.3}); neutral-only baseline RMS {:.3} {u}", c.frames, c.rms, c.mean, b.rms));
    }
    report.summary.push(format!(
        "fit {} frames onto {}, mean RMS {u}: linear blendshapes {:.3}, network at linear weights {:.3}, refined weights {:.3}, latent {:.3}; latent < linear on {}/{} frames",
        eval.fit_frames, eval.fit_onto, eval.fit_linear, eval.fit_network_at_linear, eval.fit_refined, eval.fit_latent, eval.latent_beats_linear, eval.fit_frames
    ));
    if let Some(w) = &eval.fit_weights {
        report.summary.push(format!(
            "fit weights against the true ones, {} frames, RMS: the dataset's least-squares fit {:.4}, the fit's linear stage {:.4}, refined through the network {:.4} (what the Apps key), every weight 0 {:.4}; refined closer than the dataset's fit on {}/{} subjects",
            w.all.frames, w.all.dataset_fit, w.all.linear, w.all.refined, w.all.zero, w.refined_closer(), w.per_subject.len()
        ));
        if let Some(r) = &w.all.retargeted {
            report.summary.push(format!(
                "those weights retargeted onto the next subject of the split, mean per-frame RMS {u} against its ground truth: the dataset's fit {:.3}, linear stage {:.3}, refined {:.3}, the neutral (every weight 0) {:.3}, the true weights {:.3}",
                r.dataset_fit, r.linear, r.refined, r.zero, r.true_weights
            ));
        }
    }
    Ok((eval, report))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn editing_a_missing_column_names_the_performance_file() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("take.csv");
        Performance { fps: 30.0, expressions: vec!["jaw_open".into()], frames: vec![0, 1], weights: vec![vec![0.0], vec![0.5]] }.write(&input).unwrap();
        let edit = Edit { expression: "smile".into(), op: super::super::edit::EditOp::Add(0.5), start: 0, end: 1, ease: 0.0 };
        let e = edit_job(&input, &edit, &dir.path().join("out.csv")).unwrap_err().to_string();
        assert!(e.contains("take.csv") && e.contains("column 'smile'") && e.contains("jaw_open"), "{e}");
    }
}
