//! Bindings of `sdfm::dataset` (build, ICT import, info, export) and of the mesh readers.

use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use sdfm::dataset::build::{build, BuildOptions};
use sdfm::dataset::presets::{build_folder, FolderImport};
use sdfm::dataset::ict::{IctOptions, IctSource};
use sdfm::dataset::stabilize::{Stabilization, StabilizeOptions};
use std::path::{Path, PathBuf};
use super::reports::{BuildReport, DatasetInfo, ExportReport, Field};

fn i32_rows<'py>(py: Python<'py>, values: Vec<[u32; 3]>) -> PyResult<Bound<'py, PyAny>> {
    let n = values.len();
    let flat: Vec<i32> = values.into_iter().flatten().map(|i| i as i32).collect();
    Ok(PyArray1::from_vec(py, flat).reshape([n, 3])?.into_any())
}

fn parse<T: std::str::FromStr<Err = sdfm::Error>>(py: Python<'_>, s: &str) -> PyResult<T> {
    s.parse().map_err(|e| super::bridge::invalid(py, e))
}

/// Imports a folder (generic layout or preset) into `out_file`; returns the build report.
#[pyfunction]
#[pyo3(signature = (in_dir, out_file, *, manifest = None, preset = "generic", seed = 0, unit = None, stabilize = "rigid", bounded = false, validation = None, test = None, paper_split = false, store_textures = true, follow_links = false, progress = None))]
#[allow(clippy::too_many_arguments)]
fn dataset_build(
    py: Python<'_>,
    in_dir: PathBuf,
    out_file: PathBuf,
    manifest: Option<PathBuf>,
    preset: &str,
    seed: u64,
    unit: Option<&str>,
    stabilize: &str,
    bounded: bool,
    validation: Option<usize>,
    test: Option<usize>,
    paper_split: bool,
    store_textures: bool,
    follow_links: bool,
    progress: Option<Py<PyAny>>,
) -> PyResult<BuildReport> {
    let sink = super::progress::PyProgress::new(progress);
    let import = FolderImport { preset: parse(py, preset)?, manifest, protocol_test: paper_split.then_some(10), store_textures, follow_links };
    let unit = unit.map(|u| parse(py, u)).transpose()?;
    let mode: Stabilization = parse(py, stabilize)?;
    let opts = BuildOptions { seed, unit, stabilize: StabilizeOptions { mode, ..Default::default() }, bounded_fit: bounded, validation, test, ..Default::default() };
    super::bridge::guarded(py, || Ok(build_folder(&in_dir, &out_file, &import, &opts, &sink)?.field()))
}

/// Samples `subjects` identities from an ICT-FaceKit FaceXModel folder into `out_file`.
#[pyfunction]
#[pyo3(signature = (model_dir, out_file, *, subjects, crop = "full", expressions = None, seed = 0, validation = None, test = None, progress = None))]
#[allow(clippy::too_many_arguments)]
fn dataset_import_ict(
    py: Python<'_>,
    model_dir: PathBuf,
    out_file: PathBuf,
    subjects: usize,
    crop: &str,
    expressions: Option<Vec<String>>,
    seed: u64,
    validation: Option<usize>,
    test: Option<usize>,
    progress: Option<Py<PyAny>>,
) -> PyResult<BuildReport> {
    let sink = super::progress::PyProgress::new(progress);
    let opts = IctOptions { subjects, seed, crop: parse(py, crop)?, expressions, ..Default::default() };
    let build_opts = BuildOptions { seed, stabilize: StabilizeOptions { mode: Stabilization::Off, ..Default::default() }, validation, test, ..Default::default() };
    super::bridge::guarded(py, || {
        sdfm::io::overwrite::refuse_overwriting_inputs(&[("model_dir", Some(&model_dir))], &[("out_file", Some(&out_file))])?;
        let src = IctSource::open(&model_dir, &opts, &sink)?;
        Ok(build(&src, &out_file, &build_opts, &sink)?.field())
    })
}

/// `sdfm dataset info`.
#[pyfunction]
fn dataset_info(py: Python<'_>, path: PathBuf) -> PyResult<DatasetInfo> {
    super::bridge::guarded(py, || Ok(sdfm::dataset::summary::info(&path)?.field()))
}

/// Writes a dataset file out as folders in the generic layout; returns the counts written.
#[pyfunction]
#[pyo3(signature = (path, out_dir, *, progress = None))]
fn dataset_export(py: Python<'_>, path: PathBuf, out_dir: PathBuf, progress: Option<Py<PyAny>>) -> PyResult<ExportReport> {
    let sink = super::progress::PyProgress::new(progress);
    super::bridge::guarded(py, || Ok(sdfm::dataset::export::export_dataset(&path, &out_dir, &sink)?.field()))
}

/// Reads an OBJ or PLY mesh: (vertices (V,3) f32, triangles (F,3) i32, uvs (U,2) f32,
/// triangle_uvs (F,3) i32, colors (V,3) f32 linear or None).
#[pyfunction]
#[allow(clippy::type_complexity)]
fn read_mesh<'py>(py: Python<'py>, path: PathBuf) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>, Option<Bound<'py, PyAny>>)> {
    let mesh = super::bridge::guarded(py, || sdfm::io::mesh_file::read_mesh(Path::new(&path)))?;
    let rows = |v: Vec<[f32; 3]>| super::arrays::to_rows(py, v.into_iter().flatten().collect(), 3);
    let uvs: Vec<f32> = mesh.uvs.into_iter().flatten().collect();
    Ok((
        rows(mesh.positions)?,
        i32_rows(py, mesh.triangles)?,
        super::arrays::to_rows(py, uvs, 2)?,
        i32_rows(py, mesh.triangle_uvs)?,
        mesh.colors.map(rows).transpose()?,
    ))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(dataset_build, m)?)?;
    m.add_function(wrap_pyfunction!(dataset_import_ict, m)?)?;
    m.add_function(wrap_pyfunction!(dataset_info, m)?)?;
    m.add_function(wrap_pyfunction!(dataset_export, m)?)?;
    m.add_function(wrap_pyfunction!(read_mesh, m)?)?;
    Ok(())
}
