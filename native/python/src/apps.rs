//! Bindings of `sdfm::apps` (retarget, fit, edit, landmark training and capture, performance and
//! cache files). Models are named by path and loaded per call; arrays arrive float32 C-contiguous
//! (sdfm/apps.py converts once); dict results carry new float32 arrays; work runs without the GIL.

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sdfm::apps::edit::{Edit, EditOp};
use sdfm::apps::fit::FitConfig;
use sdfm::apps::jobs::fit_actor;
use sdfm::apps::landmarks::{LandmarkConfig, LandmarkModel, LandmarkTrack, IBUG68};
use sdfm::apps::{FaceRig, ModelRig, Performance};
use sdfm::settings::{Overrides, Settings};
use sdfm::Error;
use std::path::{Path, PathBuf};
use super::arrays::array;
use super::reports::Field;

fn bad(py: Python<'_>, field: &str, value: String, msg: String) -> PyErr {
    super::bridge::invalid(py, Error::invalid(field, value, msg))
}

/// The values of a float32 array whose trailing dimensions are `tail`; returns (values, rows).
fn rows_of<'a>(py: Python<'_>, a: &'a PyReadonlyArrayDyn<'_, f32>, name: &str, tail: &[usize], what: &str) -> PyResult<(&'a [f32], usize)> {
    let shape = a.shape();
    if shape.len() != tail.len() + 1 || &shape[1..] != tail {
        return Err(bad(py, name, format!("shape {shape:?}"), format!("expected (frames, {}): {what}", tail.iter().map(usize::to_string).collect::<Vec<_>>().join(", "))));
    }
    let s = super::arrays::contiguous(py, a, name)?;
    Ok((s, shape[0]))
}

fn load_rig(path: &Path, device: &str) -> sdfm::Result<ModelRig> {
    ModelRig::load(path, device.parse::<sdfm::device::DeviceChoice>()?.resolve()?)
}

/// The target's performance (frames, V, 3) for the identity of `target_neutral` (V, 3) driven by
/// `weights` (frames, E) in the model's expression order.
#[pyfunction]
#[pyo3(signature = (model_path, target_neutral, weights, *, device = "auto"))]
fn apps_retarget<'py>(py: Python<'py>, model_path: PathBuf, target_neutral: PyReadonlyArrayDyn<'py, f32>, weights: PyReadonlyArrayDyn<'py, f32>, device: &str) -> PyResult<Bound<'py, PyAny>> {
    let (neutral, _) = rows_of(py, &target_neutral, "target_neutral", &[3], "vertices")?;
    let shape = weights.shape().to_vec();
    let weights = super::arrays::contiguous(py, &weights, "weights")?;
    let (frames, v, positions) = super::bridge::guarded(py, || {
        let rig = load_rig(&model_path, device)?;
        let e = rig.expressions().len();
        if shape.len() != 2 || shape[1] != e {
            return Err(Error::invalid("weights", format!("shape {shape:?}"), format!("expected (frames, {e}): the model's expressions")));
        }
        let perf = Performance::from_flat(rig.expressions().to_vec(), weights, sdfm::apps::performance::DEFAULT_FPS)?;
        let r = sdfm::apps::retarget::retarget(&rig, neutral, &perf, Path::new("<weights array>"), &sdfm::progress::Silent)?;
        Ok((shape[0], rig.vertex_count(), r.positions))
    })?;
    array(py, positions, &[frames, v, 3])
}

/// Blendweights of `meshes` (a (frames, V, 3) array or a list of (V_i, 3) arrays; frames with the
/// wrong vertex count are skipped with a warning) for the identity of `neutral` (default: the
/// first frame). Returns a dict: weights, linear_weights, residuals (per-frame RMS of each stage,
/// NaN for skipped frames), z_exp (with optimize_latent), unit, warnings.
#[pyfunction]
#[pyo3(signature = (model_path, meshes, *, neutral = None, actor_expressions = None, retarget = false, optimize_latent = false, refine_steps = None, latent_steps = None, prior_name = None, prior_weight = None, device = "auto"))]
#[allow(clippy::too_many_arguments)]
fn apps_fit<'py>(
    py: Python<'py>,
    model_path: PathBuf,
    meshes: Vec<PyReadonlyArrayDyn<'py, f32>>,
    neutral: Option<PyReadonlyArrayDyn<'py, f32>>,
    actor_expressions: Option<PathBuf>,
    retarget: bool,
    optimize_latent: bool,
    refine_steps: Option<usize>,
    latent_steps: Option<usize>,
    prior_name: Option<&str>,
    prior_weight: Option<f64>,
    device: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let frames: Vec<Vec<f32>> = meshes.iter().map(|m| super::arrays::contiguous(py, m, "meshes").map(<[f32]>::to_vec)).collect::<PyResult<_>>()?;
    let neutral: Option<Vec<f32>> = neutral.as_ref().map(|n| rows_of(py, n, "neutral", &[3], "vertices").map(|(s, _)| s.to_vec())).transpose()?;
    let (result, e, k) = super::bridge::guarded(py, || {
        let rig = load_rig(&model_path, device)?;
        let v3 = rig.vertex_count() * 3;
        let mut warnings = Vec::new();
        let given_neutral = neutral.is_some();
        let neutral = match neutral {
            Some(n) => n,
            None => {
                warnings.push("note: no neutral given; using the first frame as the actor's neutral".to_string());
                frames.iter().find(|m| m.len() == v3).cloned().ok_or_else(|| Error::invalid("meshes", frames.len(), "no frame with the model's vertex count"))?
            }
        };
        // Only what the caller gave: the rest are the fit configuration's defaults.
        let flags = Overrides::new().set("refine_steps", refine_steps).set("optimize_latent", Some(optimize_latent)).set("latent_steps", latent_steps).set("prior", prior_name).set("prior_weight", prior_weight);
        let config = FitConfig::load(None, &flags.into_value())?;
        let numbers: Vec<i64> = (0..frames.len() as i64).collect();
        let mut r = fit_actor(&rig, &frames, &numbers, &neutral, given_neutral, actor_expressions.as_deref(), retarget, &config, &sdfm::progress::Silent)?;
        warnings.append(&mut r.warnings);
        r.warnings = warnings;
        Ok((r, rig.expressions().len(), rig.expression_dim() as usize))
    })?;
    let n = result.weights.len();
    let d = PyDict::new(py);
    d.set_item("weights", array(py, result.weights.concat(), &[n, e])?)?;
    d.set_item("linear_weights", array(py, result.linear_weights.concat(), &[n, e])?)?;
    let stage = |f: &dyn Fn(&sdfm::apps::fit::FrameResidual) -> Option<f32>| -> Vec<f32> { result.residuals.iter().map(|r| r.as_ref().and_then(f).unwrap_or(f32::NAN)).collect() };
    let residuals = PyDict::new(py);
    residuals.set_item("linear", array(py, stage(&|r| Some(r.linear.rms)), &[n])?)?;
    residuals.set_item("network_at_linear", array(py, stage(&|r| Some(r.network_at_linear.rms)), &[n])?)?;
    residuals.set_item("refined", array(py, stage(&|r| Some(r.refined.rms)), &[n])?)?;
    if optimize_latent {
        residuals.set_item("latent", array(py, stage(&|r| r.latent.map(|l| l.rms)), &[n])?)?;
    }
    d.set_item("residuals", residuals)?;
    d.set_item("z_exp", result.z_exp.as_ref().map(|z| array(py, z.concat(), &[n, k])).transpose()?)?;
    d.set_item("unit", &result.unit)?;
    d.set_item("warnings", &result.warnings)?;
    Ok(d)
}

/// `weights` (frames, E) with `expression` (a name in `expressions`) changed over rows
/// `start`..=`end`: `add` an amount or `scale` by a factor, with smoothstep ramps `ease` frames long;
/// edited values clamped to [-1, 2].
#[pyfunction]
#[pyo3(signature = (weights, expressions, expression, *, start, end, add = None, scale = None, ease = 8.0))]
#[allow(clippy::too_many_arguments)]
fn apps_edit<'py>(py: Python<'py>, weights: PyReadonlyArrayDyn<'py, f32>, expressions: Vec<String>, expression: String, start: i64, end: i64, add: Option<f32>, scale: Option<f32>, ease: f32) -> PyResult<Bound<'py, PyAny>> {
    let (values, n) = rows_of(py, &weights, "weights", &[expressions.len()], "one column per expression")?;
    let values = values.to_vec();
    let e = expressions.len();
    let out = super::bridge::guarded(py, || {
        let op = match (add, scale) {
            (Some(a), None) => EditOp::Add(a),
            (None, Some(s)) => EditOp::Scale(s),
            _ => return Err(Error::invalid("edit", "add/scale", "give exactly one of add= or scale=")),
        };
        let perf = Performance::from_flat(expressions, &values, sdfm::apps::performance::DEFAULT_FPS)?;
        Ok(Edit { expression, op, start, end, ease }.apply(&perf)?.flat())
    })?;
    array(py, out, &[n, e])
}

/// Landmarks (frames, 68, 2; NaN = lost) → z_exp per frame → the performance of identity `z_id`.
/// Returns a dict: vertices (frames, V, 3), z_exp (frames, n_exp), weights (frames, E) fitted to
/// the result (when fit_weights), warnings.
/// `frames` (default 0, 1, …) are the frame numbers that warnings name.
#[pyfunction]
#[pyo3(signature = (model_path, landmarks, z_id, *, landmark_model = None, fit_weights = true, device = "auto", frames = None))]
#[allow(clippy::too_many_arguments)]
fn apps_capture<'py>(py: Python<'py>, model_path: PathBuf, landmarks: PyReadonlyArrayDyn<'py, f32>, z_id: Vec<f32>, landmark_model: Option<PathBuf>, fit_weights: bool, device: &str, frames: Option<Vec<i64>>) -> PyResult<Bound<'py, PyDict>> {
    let (points, n) = rows_of(py, &landmarks, "landmarks", &[IBUG68, 2], "iBUG 68 points in pixels")?;
    let points = points.to_vec();
    if let Some(f) = &frames {
        if f.len() != n {
            return Err(bad(py, "frames", format!("{} frame numbers", f.len()), format!("expected one per landmark set ({n})")));
        }
    }
    let (c, v, e, k) = super::bridge::guarded(py, || {
        let rig = load_rig(&model_path, device)?;
        if z_id.len() != rig.identity_dim() as usize {
            return Err(Error::invalid("z_id", format!("{} values", z_id.len()), format!("this model's identity code has n_id = {}", rig.identity_dim())));
        }
        let net_path = landmark_model.unwrap_or_else(|| sdfm::apps::jobs::landmark_companion(&model_path));
        let net = LandmarkModel::load(&net_path, rig.device())?;
        let mut track = LandmarkTrack::from_flat(&points, None)?;
        if let Some(f) = frames {
            track.frames = f;
        }
        let z = tch::Tensor::from_slice(&z_id).to_device(rig.device());
        let cfg = FitConfig::default();
        let c = sdfm::apps::capture::capture(&rig, &net, &track, "landmarks", &z, fit_weights.then_some(&cfg), &sdfm::progress::Silent)?;
        Ok((c, rig.vertex_count(), rig.expressions().len(), rig.expression_dim() as usize))
    })?;
    let d = PyDict::new(py);
    d.set_item("vertices", array(py, c.positions, &[n, v, 3])?)?;
    d.set_item("z_exp", array(py, c.z_exp, &[n, k])?)?;
    d.set_item("weights", c.fit.map(|f| array(py, f.weights.concat(), &[n, e])).transpose()?)?;
    d.set_item("warnings", c.warnings)?;
    Ok(d)
}

/// A landmark file (CSV/JSON, docs/landmarks.md) as a dict: frames (int64 list), fps (or None),
/// landmarks (frames, 68, 2) in pixels with NaN for lost points.
#[pyfunction]
fn apps_read_landmarks<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let t = super::bridge::guarded(py, || LandmarkTrack::read(&path))?;
    let n = t.points.len();
    let d = PyDict::new(py);
    d.set_item("landmarks", array(py, t.points.iter().flatten().flatten().copied().collect(), &[n, IBUG68, 2])?)?;
    d.set_item("frames", t.frames)?;
    d.set_item("fps", t.fps)?;
    Ok(d)
}

/// The files of a mesh sequence (a mesh file, or a folder of OBJ/PLY meshes) in frame order and
/// their frame numbers: `sdfm::io::mesh_sequence::sequence_files`, the CLI's rule.
#[pyfunction]
fn apps_mesh_sequence_files(py: Python<'_>, path: PathBuf) -> PyResult<(Vec<String>, Vec<i64>)> {
    let (paths, frames) = super::bridge::guarded(py, || sdfm::io::mesh_sequence::sequence_files(&path))?;
    Ok((paths.iter().map(|p| p.display().to_string()).collect(), frames))
}

/// A mesh sequence as a dict: paths, frames (int64 list), meshes (a list of (V, 3) float32
/// arrays, (0, 3) where a file could not be read), warnings.
#[pyfunction]
fn apps_read_mesh_sequence<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let seq = super::bridge::guarded(py, || sdfm::io::mesh_sequence::read_mesh_sequence(&path, &sdfm::progress::Silent))?;
    let d = PyDict::new(py);
    let meshes = seq.meshes.into_iter().map(|m| {
        let rows = m.len() / 3;
        array(py, m, &[rows, 3])
    });
    d.set_item("meshes", meshes.collect::<PyResult<Vec<_>>>()?)?;
    d.set_item("paths", seq.paths.iter().map(|p| p.display().to_string()).collect::<Vec<_>>())?;
    d.set_item("frames", seq.frames)?;
    d.set_item("warnings", seq.warnings)?;
    Ok(d)
}

/// Trains the landmark network of `model_path` on `dataset_path`'s training split; writes it to
/// `out_path` (default: the model's companion file) and returns the job's report.
#[pyfunction]
#[pyo3(signature = (dataset_path, model_path, *, out_path = None, config_json = None, progress = None, device = "auto"))]
fn apps_train_landmarks(py: Python<'_>, dataset_path: PathBuf, model_path: PathBuf, out_path: Option<PathBuf>, config_json: Option<&str>, progress: Option<Py<PyAny>>, device: &str) -> PyResult<super::reports::JobReport> {
    let sink = super::progress::PyProgress::new(progress);
    super::bridge::guarded(py, || {
        let config = super::bridge::settings_from_json::<LandmarkConfig>(config_json)?;
        let report = sdfm::apps::jobs::train_landmarks_job(&dataset_path, &model_path, out_path.as_deref(), &config.network, &config.training, device.parse()?, &sink)?;
        Ok(report.field())
    })
}

/// A performance file (CSV/JSON) as a dict: fps, expressions, frames (int64 list), weights (frames, E).
#[pyfunction]
fn apps_read_performance<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let p = super::bridge::guarded(py, || Performance::read(&path))?;
    performance_dict(py, p)
}

fn performance_dict(py: Python<'_>, p: Performance) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    let (n, e) = (p.frame_count(), p.expressions.len());
    d.set_item("fps", p.fps)?;
    d.set_item("weights", array(py, p.flat(), &[n, e])?)?;
    d.set_item("expressions", p.expressions)?;
    d.set_item("frames", p.frames)?;
    Ok(d)
}

/// An ARKit capture (Live Link Face CSV) on a model's `expressions` as a dict: fps, expressions
/// (the ones it has), frames (from 0 at `fps`), weights (frames, E), warnings.
#[pyfunction]
#[pyo3(signature = (path, expressions, *, fps, map_path = None, timecode_fps = sdfm::apps::arkit::LIVE_LINK_FACE_FPS))]
fn apps_read_arkit<'py>(py: Python<'py>, path: PathBuf, expressions: Vec<String>, fps: f32, map_path: Option<PathBuf>, timecode_fps: f32) -> PyResult<Bound<'py, PyDict>> {
    let options = sdfm::apps::arkit::ArkitOptions { fps, timecode_fps, map: map_path };
    let (p, warnings) = super::bridge::guarded(py, || sdfm::apps::arkit::read(&path, &expressions, &options))?;
    let d = performance_dict(py, p)?;
    d.set_item("warnings", warnings)?;
    Ok(d)
}

/// Writes a performance file (CSV or JSON by extension), atomically.
#[pyfunction]
#[pyo3(signature = (path, weights, expressions, *, frames = None, fps = 24.0))]
fn apps_write_performance(py: Python<'_>, path: PathBuf, weights: PyReadonlyArrayDyn<'_, f32>, expressions: Vec<String>, frames: Option<Vec<i64>>, fps: f32) -> PyResult<()> {
    let (values, _) = rows_of(py, &weights, "weights", &[expressions.len()], "one column per expression")?;
    let values = values.to_vec();
    super::bridge::guarded(py, || {
        let mut p = Performance::from_flat(expressions, &values, fps)?;
        if let Some(f) = frames {
            if f.len() != p.frame_count() {
                return Err(Error::invalid("frames", f.len(), format!("{} weight rows", p.frame_count())));
            }
            p.frames = f;
        }
        p.write(&path)
    })
}

/// An animation cache (docs/cache-format.md) as a dict: positions (frames, V, 3), triangles
/// (T, 3) int32, weights, z_id, z_exp (or None) and the metadata fields.
#[pyfunction]
fn apps_read_cache<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let c = super::bridge::guarded(py, || sdfm::apps::cache::Cache::read(&path))?;
    let (f, v, e) = (c.meta.frames.len(), c.vertex_count, c.meta.expressions.len());
    let d = PyDict::new(py);
    d.set_item("positions", array(py, c.positions, &[f, v, 3])?)?;
    let tri: Vec<i32> = c.triangles.iter().flatten().map(|&i| i as i32).collect();
    d.set_item("triangles", PyArray1::from_vec(py, tri).reshape([c.triangles.len(), 3])?)?;
    d.set_item("weights", c.weights.map(|w| array(py, w, &[f, e])).transpose()?)?;
    let nid = c.z_id.len();
    d.set_item("z_id", array(py, c.z_id, &[nid])?)?;
    d.set_item("z_exp", c.z_exp.map(|z| { let k = z.len() / f.max(1); array(py, z, &[f, k]) }).transpose()?)?;
    d.set_item("meta", serde_json::to_string(&c.meta).expect("meta serialises"))?;
    Ok(d)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(apps_retarget, m)?)?;
    m.add_function(wrap_pyfunction!(apps_fit, m)?)?;
    m.add_function(wrap_pyfunction!(apps_edit, m)?)?;
    m.add_function(wrap_pyfunction!(apps_capture, m)?)?;
    m.add_function(wrap_pyfunction!(apps_train_landmarks, m)?)?;
    m.add_function(wrap_pyfunction!(apps_read_landmarks, m)?)?;
    m.add_function(wrap_pyfunction!(apps_mesh_sequence_files, m)?)?;
    m.add_function(wrap_pyfunction!(apps_read_mesh_sequence, m)?)?;
    m.add_function(wrap_pyfunction!(apps_read_performance, m)?)?;
    m.add_function(wrap_pyfunction!(apps_read_arkit, m)?)?;
    m.add_function(wrap_pyfunction!(apps_write_performance, m)?)?;
    m.add_function(wrap_pyfunction!(apps_read_cache, m)?)?;
    Ok(())
}
