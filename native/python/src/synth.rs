//! Bindings of `sdfm::synth`: generate the built-in database, inspect its template, and evaluate
//! the ground-truth rig of a generated dataset for arbitrary blendweights.

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use sdfm::synth::{self, SynthConfig, SynthDatabase};
use std::path::PathBuf;
use super::reports::Field;

/// Generates the database into `out_dir`/dataset.sdfmdata; returns its summary.
#[pyfunction]
#[pyo3(signature = (out_dir, *, subjects, vertices, texture_size, seed, dynamic_subjects, frames_per_subject, head = None, progress = None))]
#[allow(clippy::too_many_arguments)]
fn synth_generate(
    py: Python<'_>,
    out_dir: PathBuf,
    subjects: usize,
    vertices: usize,
    texture_size: usize,
    seed: u64,
    dynamic_subjects: usize,
    frames_per_subject: usize,
    head: Option<String>,
    progress: Option<Py<PyAny>>,
) -> PyResult<super::reports::SynthSummary> {
    let defaults = SynthConfig::default();
    let head = head.unwrap_or(defaults.head.clone());
    let config = SynthConfig { subjects, vertices, texture_size, seed, dynamic_subjects, frames_per_subject, head, ..defaults };
    let sink = super::progress::PyProgress::new(progress);
    super::bridge::guarded(py, move || {
        std::fs::create_dir_all(&out_dir).map_err(|e| sdfm::Error::io(&out_dir, e))?;
        let summary = synth::head_database::generate(&config, &out_dir.join("dataset.sdfmdata"), &sink)?;
        Ok(summary.field())
    })
}

fn flat3(v: Vec<[f32; 3]>) -> Vec<f32> {
    v.into_iter().flatten().collect()
}

/// The template at about `vertices` vertices: the average face's neutral (V, 3), UVs (V, 2),
/// triangles (F, 3), landmark vertices (68,) and the expression names.
#[pyfunction]
#[allow(clippy::type_complexity)]
fn synth_template<'py>(py: Python<'py>, vertices: usize) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>, Vec<String>)> {
    let (p, uv, tri, lm) = super::bridge::guarded(py, || {
        let t = std::sync::Arc::new(synth::Template::new(vertices)?);
        let rig = synth::Rig::new(t.clone(), synth::Identity::average());
        let tri: Vec<i32> = t.triangles.iter().flatten().map(|&i| i as i32).collect();
        let lm: Vec<i32> = synth::landmarks::landmark_vertices(&t).iter().map(|&i| i as i32).collect();
        Ok((flat3(rig.neutral), t.uvs.iter().flatten().copied().collect::<Vec<f32>>(), tri, lm))
    })?;
    let f = tri.len() / 3;
    let tri = PyArray1::from_vec(py, tri);
    Ok((
        super::arrays::to_rows(py, p, 3)?,
        super::arrays::to_rows(py, uv, 2)?,
        tri.reshape([f, 3])?.into_any(),
        PyArray1::from_vec(py, lm).into_any(),
        synth::EXPRESSIONS.iter().map(|s| s.to_string()).collect(),
    ))
}

/// Ground truth of `subject` of the generated dataset at `dataset_path` for each row of
/// `blendweights` (N, E: the rig's expressions, 23 procedural or ICT's 57): positions (N, V, 3)
/// in the dataset's unit and linear albedo (N, V, 3; (N, 0, 3) on the ICT head, which has none
/// per vertex).
#[pyfunction]
fn synth_evaluate<'py>(py: Python<'py>, dataset_path: PathBuf, subject: usize, blendweights: PyReadonlyArrayDyn<'py, f32>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let db = super::bridge::guarded(py, || SynthDatabase::from_dataset(&sdfm::dataset::Dataset::open(&dataset_path)?))?;
    let e = db.expression_names().len();
    let b = super::arrays::rows(py, &blendweights, "blendweights", e)?;
    let (p, a, v) = super::bridge::guarded(py, || {
        let (p, a) = db.shapes_of(subject, b, true)?;
        Ok((p, a.unwrap_or_default(), db.vertex_count()))
    })?;
    let n = b.len() / e;
    let albedo_v = if a.is_empty() { 0 } else { v };
    Ok((PyArray1::from_vec(py, p).reshape([n, v, 3])?.into_any(), PyArray1::from_vec(py, a).reshape([n, albedo_v, 3])?.into_any()))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(synth_generate, m)?)?;
    m.add_function(wrap_pyfunction!(synth_template, m)?)?;
    m.add_function(wrap_pyfunction!(synth_evaluate, m)?)?;
    Ok(())
}
