//! Bindings of `sdfm::model` and `sdfm::train`: `FaceModel` (load, encode, decode), the per-face
//! `FaceDecoder` (cached identity, the slider path), `train_model` and `compare_linear`.
//! Arrays arrive float32 C-contiguous (the wrapper in sdfm/model.py converts once); outputs are
//! new float32 arrays; all work runs without the GIL.

use numpy::{PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyReadwriteArrayDyn, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use sdfm::model::{Expression, FaceModel, IdentityCache};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use super::arrays::array;
use super::reports::Field;

fn bad(py: Python<'_>, field: &str, value: String, msg: String) -> PyErr {
    super::bridge::invalid(py, sdfm::Error::invalid(field, value, msg))
}

/// The values of a float32 array of shape (cols,) or (frames, cols), and its frame count.
fn frames<'a>(py: Python<'_>, a: &'a PyReadonlyArrayDyn<'_, f32>, name: &str, cols: usize, what: &str) -> PyResult<(&'a [f32], usize)> {
    let shape = a.shape();
    let ok = match shape.len() {
        1 => shape[0] == cols,
        2 => shape[1] == cols && shape[0] > 0,
        _ => false,
    };
    if !ok {
        return Err(bad(py, name, format!("shape {shape:?}"), format!("expected ({cols},) or (frames, {cols}): {what}")));
    }
    let n = if shape.len() == 1 { 1 } else { shape[0] };
    let s = super::arrays::contiguous(py, a, name)?;
    Ok((s, n))
}

/// A float32 array of exactly `shape`.
fn exact<'a>(py: Python<'_>, a: &'a PyReadonlyArrayDyn<'_, f32>, name: &str, shape: &[usize], what: &str) -> PyResult<&'a [f32]> {
    if a.shape() != shape {
        return Err(bad(py, name, format!("shape {:?}", a.shape()), format!("expected {shape:?}: {what}")));
    }
    super::arrays::contiguous(py, a, name)
}

/// A caller's output array for `name`: float32, exactly `shape`, C-contiguous and writeable
/// (and not overlapping another argument: numpy's borrow checking refuses a second borrow).
fn out_array<'py>(py: Python<'py>, a: &Bound<'py, PyAny>, name: &str, shape: &[usize]) -> PyResult<PyReadwriteArrayDyn<'py, f32>> {
    let untyped = a.cast::<PyUntypedArray>().map_err(|_| bad(py, name, a.get_type().to_string(), format!("expected a float32 numpy array of shape {shape:?}")))?;
    let typed = a.cast::<PyArrayDyn<f32>>().map_err(|_| bad(py, name, format!("dtype {}", untyped.dtype()), format!("expected float32 of shape {shape:?}")))?;
    if typed.shape() != shape {
        return Err(bad(py, name, format!("shape {:?}", typed.shape()), format!("expected {shape:?}")));
    }
    if !typed.is_c_contiguous() {
        return Err(bad(py, name, "non-contiguous array".into(), "expected C-contiguous".into()));
    }
    typed.try_readwrite().map_err(|e| bad(py, name, "not writable".into(), format!("expected a writeable array that no other argument shares ({e})")))
}

fn flat_u32<const K: usize>(rows: &[[u32; K]]) -> Vec<i32> {
    rows.iter().flatten().map(|&i| i as i32).collect()
}

fn flat_f32<const K: usize>(rows: &[[f32; K]]) -> Vec<f32> {
    rows.iter().flatten().copied().collect()
}

#[pyclass(module = "sdfm._native", name = "FaceModel", frozen)]
pub struct PyFaceModel {
    // Tensors are Send but not Sync: one lock serialises calls on a model (uncontended: ~ns).
    inner: Arc<Mutex<FaceModel>>,
    vertex_count: usize,
    expression_count: usize,
    n_id: usize,
    n_exp: usize,
}

impl PyFaceModel {
    fn with<T: Send>(&self, py: Python<'_>, work: impl FnOnce(&FaceModel) -> sdfm::Result<T> + Send) -> PyResult<T> {
        let inner = &self.inner;
        super::bridge::guarded(py, || work(&inner.lock().unwrap_or_else(|p| p.into_inner())))
    }
    fn decoded<'py>(&self, py: Python<'py>, d: sdfm::model::face_model::Decoded) -> PyResult<(Bound<'py, PyAny>, Option<Bound<'py, PyAny>>)> {
        let shape = [d.frames, self.vertex_count, 3];
        let albedo = d.albedo.map(|a| array(py, a, &shape)).transpose()?;
        Ok((array(py, d.vertices, &shape)?, albedo))
    }
}

#[pymethods]
impl PyFaceModel {
    /// Loads a model file onto `device` ("auto", "cpu" or "cuda").
    #[staticmethod]
    #[pyo3(signature = (path, *, device = "auto"))]
    fn load(py: Python<'_>, path: PathBuf, device: &str) -> PyResult<Self> {
        let model = super::bridge::guarded(py, || {
            let device = device.parse::<sdfm::device::DeviceChoice>()?.resolve()?;
            FaceModel::load(&path, device)
        })?;
        Ok(PyFaceModel {
            vertex_count: model.vertex_count(),
            expression_count: model.expression_count(),
            n_id: model.n_id(),
            n_exp: model.n_exp(),
            inner: Arc::new(Mutex::new(model)),
        })
    }

    #[getter]
    fn expressions(&self, py: Python<'_>) -> PyResult<Vec<String>> {
        self.with(py, |m| Ok(m.expressions().to_vec()))
    }
    #[getter]
    fn vertex_count(&self) -> usize {
        self.vertex_count
    }
    #[getter]
    fn n_id(&self) -> usize {
        self.n_id
    }
    #[getter]
    fn n_exp(&self) -> usize {
        self.n_exp
    }
    #[getter]
    fn unit(&self, py: Python<'_>) -> PyResult<String> {
        self.with(py, |m| Ok(serde_json::to_value(m.meta.unit).expect("unit serialises").as_str().unwrap_or("unknown").to_string()))
    }
    #[getter]
    fn has_albedo(&self, py: Python<'_>) -> PyResult<bool> {
        self.with(py, |m| Ok(m.has_albedo()))
    }
    /// Whether one-frame CPU decodes (the slider path) read the heads in half precision
    /// (`FaceModel::set_half_precision_one_frame`); batches always read f32.
    #[getter]
    fn half_precision_one_frame(&self, py: Python<'_>) -> PyResult<bool> {
        self.with(py, |m| Ok(m.half_precision_one_frame()))
    }
    #[setter]
    fn set_half_precision_one_frame(&self, py: Python<'_>, on: bool) -> PyResult<()> {
        self.with(py, |m| Ok(m.set_half_precision_one_frame(on)))
    }
    /// The model file's metadata as JSON.
    fn metadata_json(&self, py: Python<'_>) -> PyResult<String> {
        self.with(py, |m| Ok(serde_json::to_string(&m.meta).expect("meta serialises")))
    }
    /// The head's parts as JSON (name and vertex, polygon, triangle ranges); one skin part for a
    /// model that records none.
    fn parts_json(&self, py: Python<'_>) -> PyResult<String> {
        self.with(py, |m| Ok(serde_json::to_string(&m.parts()).expect("parts serialise")))
    }
    #[getter]
    fn reference<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let v = self.with(py, |m| Ok(flat_f32(&m.template.reference)))?;
        array(py, v, &[self.vertex_count, 3])
    }
    #[getter]
    fn mean_albedo<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let v = self.with(py, |m| Ok(m.template.mean_albedo.as_deref().map(flat_f32)))?;
        v.map(|v| array(py, v, &[self.vertex_count, 3])).transpose()
    }
    #[getter]
    fn triangles<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let v = self.with(py, |m| Ok(flat_u32(&m.template.triangles)))?;
        let n = v.len() / 3;
        array(py, v, &[n, 3])
    }
    #[getter]
    fn uvs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let v = self.with(py, |m| Ok(flat_f32(&m.template.uvs)))?;
        let n = v.len() / 2;
        array(py, v, &[n, 2])
    }
    #[getter]
    fn triangle_uvs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let v = self.with(py, |m| Ok(flat_u32(&m.template.triangle_uvs)))?;
        let n = v.len() / 3;
        array(py, v, &[n, 3])
    }

    /// A new identity from `seed`: (n_id,) (`FaceModel::sample_identity`).
    fn sample_identity<'py>(&self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyAny>> {
        let z = self.with(py, |m| Ok(m.sample_identity(seed)))?;
        array(py, z, &[self.n_id])
    }

    /// μ_id of a neutral mesh (V, 3) with optional albedo (V, 3): (n_id,).
    #[pyo3(signature = (vertices, *, albedo = None))]
    fn encode_identity<'py>(&self, py: Python<'py>, vertices: PyReadonlyArrayDyn<'py, f32>, albedo: Option<PyReadonlyArrayDyn<'py, f32>>) -> PyResult<Bound<'py, PyAny>> {
        let shape = vertices.shape();
        if shape.len() != 2 || shape[1] != 3 || shape[0] != self.vertex_count {
            return Err(bad(
                py,
                "vertices",
                format!("shape {shape:?}"),
                format!("expected ({}, 3): the model has {} vertices, the mesh has {}", self.vertex_count, self.vertex_count, if shape.len() == 2 { shape[0] } else { 0 }),
            ));
        }
        let v = exact(py, &vertices, "vertices", &[self.vertex_count, 3], "")?;
        let a = match &albedo {
            Some(a) => Some(exact(py, a, "albedo", &[self.vertex_count, 3], "linear RGB per vertex")?),
            None => None,
        };
        let z = self.with(py, |m| m.encode_identity(v, a))?;
        array(py, z, &[self.n_id])
    }

    /// μ_exp of blendweights (frames, E) or (E,): (frames, n_exp).
    fn encode_expression<'py>(&self, py: Python<'py>, blendweights: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyAny>> {
        let e = self.expression_count;
        let (b, n) = frames(py, &blendweights, "blendweights", e, &format!("the model has {e} expressions"))?;
        let z = self.with(py, |m| m.encode_expression(b))?;
        array(py, z, &[n, self.n_exp])
    }

    /// (vertices (frames, V, 3), albedo (frames, V, 3) or None) for z_id (n_id,) and blendweights;
    /// with `out` = (vertices, albedo or None), written into those arrays and returned.
    #[pyo3(signature = (z_id, blendweights, *, out = None))]
    fn decode_blendweights<'py>(
        &self,
        py: Python<'py>,
        z_id: PyReadonlyArrayDyn<'py, f32>,
        blendweights: PyReadonlyArrayDyn<'py, f32>,
        out: Option<(Bound<'py, PyAny>, Option<Bound<'py, PyAny>>)>,
    ) -> PyResult<(Bound<'py, PyAny>, Option<Bound<'py, PyAny>>)> {
        let z = exact(py, &z_id, "z_id", &[self.n_id], "one identity code")?;
        let e = self.expression_count;
        let (b, n) = frames(py, &blendweights, "blendweights", e, &format!("the model has {e} expressions"))?;
        let Some((vertices, albedo)) = out else {
            let d = self.with(py, |m| m.decode_blendweights(z, b))?;
            return self.decoded(py, d);
        };
        let shape = [n, self.vertex_count, 3];
        let mut vw = out_array(py, &vertices, "out vertices", &shape)?;
        let mut aw = albedo.as_ref().map(|a| out_array(py, a, "out albedo", &shape)).transpose()?;
        // `out` mirrors what this method returns: an albedo array exactly when the model has albedo.
        if aw.is_none() && self.with(py, |m| Ok(m.has_albedo()))? {
            return Err(bad(py, "out albedo", "None".into(), format!("this model has albedo: expected an array of shape {shape:?}")));
        }
        let vs = vw.as_slice_mut().expect("checked C-contiguous");
        let as_ = aw.as_mut().map(|a| a.as_slice_mut().expect("checked C-contiguous"));
        self.with(py, |m| m.decode_into(&m.identity_cache(z)?, Expression::Blendweights(b), Some(vs), as_))?;
        drop((vw, aw));
        Ok((vertices, albedo))
    }

    /// Like `decode_blendweights`, from expression codes z_exp (frames, n_exp) or (n_exp,).
    fn decode_latent<'py>(&self, py: Python<'py>, z_id: PyReadonlyArrayDyn<'py, f32>, z_exp: PyReadonlyArrayDyn<'py, f32>) -> PyResult<(Bound<'py, PyAny>, Option<Bound<'py, PyAny>>)> {
        let z = exact(py, &z_id, "z_id", &[self.n_id], "one identity code")?;
        let (ze, _) = frames(py, &z_exp, "z_exp", self.n_exp, "expression codes")?;
        let d = self.with(py, |m| m.decode(&m.identity_cache(z)?, Expression::Code(ze)))?;
        self.decoded(py, d)
    }

    /// A face with its identity part cached.
    fn face(&self, py: Python<'_>, z_id: PyReadonlyArrayDyn<'_, f32>) -> PyResult<PyFaceDecoder> {
        let z = exact(py, &z_id, "z_id", &[self.n_id], "one identity code")?;
        let cache = self.with(py, |m| m.identity_cache(z))?;
        Ok(PyFaceDecoder { model: self.inner.clone(), cache: Mutex::new(cache), vertex_count: self.vertex_count, expression_count: self.expression_count })
    }
}

#[pyclass(module = "sdfm._native", name = "FaceDecoder", frozen)]
pub struct PyFaceDecoder {
    model: Arc<Mutex<FaceModel>>,
    cache: Mutex<IdentityCache>,
    vertex_count: usize,
    expression_count: usize,
}

impl PyFaceDecoder {
    fn locked<T: Send>(&self, py: Python<'_>, work: impl FnOnce(&FaceModel, &IdentityCache) -> sdfm::Result<T> + Send) -> PyResult<T> {
        let (model, cache) = (&self.model, &self.cache);
        super::bridge::guarded(py, || {
            let m = model.lock().unwrap_or_else(|p| p.into_inner());
            let c = cache.lock().unwrap_or_else(|p| p.into_inner());
            work(&m, &c)
        })
    }

    fn run<'py>(&self, py: Python<'py>, blendweights: PyReadonlyArrayDyn<'py, f32>, albedo: bool) -> PyResult<Bound<'py, PyAny>> {
        let e = self.expression_count;
        let (b, n) = frames(py, &blendweights, "blendweights", e, &format!("the model has {e} expressions"))?;
        let out = self.locked(py, |m, c| {
            let mut out = vec![0.0f32; n * m.vertex_count() * 3];
            let (vertices, albedo_out) = if albedo { (None, Some(out.as_mut_slice())) } else { (Some(out.as_mut_slice()), None) };
            m.decode_into(c, Expression::Blendweights(b), vertices, albedo_out).map(|_| out)
        })?;
        array(py, out, &[n, self.vertex_count, 3])
    }
}

#[pymethods]
impl PyFaceDecoder {
    /// Geometry only: (frames, V, 3) absolute positions for blendweights (frames, E) or (E,).
    fn vertices<'py>(&self, py: Python<'py>, blendweights: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyAny>> {
        self.run(py, blendweights, false)
    }
    /// Geometry only, as offsets (frames, V, 3) from `rest` (V, 3): the decoded positions minus
    /// `rest` (the slider path: a live mesh stores offsets from its rest positions).
    fn offsets<'py>(&self, py: Python<'py>, blendweights: PyReadonlyArrayDyn<'py, f32>, rest: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyAny>> {
        let e = self.expression_count;
        let (b, n) = frames(py, &blendweights, "blendweights", e, &format!("the model has {e} expressions"))?;
        let rest = exact(py, &rest, "rest", &[self.vertex_count, 3], "the mesh's rest positions, one row per model vertex")?;
        let out = self.locked(py, |m, c| m.decode_offsets(c, b, rest))?;
        array(py, out, &[n, self.vertex_count, 3])
    }
    /// Albedo only: (frames, V, 3) linear RGB.
    fn albedo<'py>(&self, py: Python<'py>, blendweights: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyAny>> {
        self.run(py, blendweights, true)
    }
    #[getter]
    fn z_id<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let z = self.cache.lock().unwrap_or_else(|p| p.into_inner()).z_id.clone();
        let n = z.len();
        array(py, z, &[n])
    }
}

/// Trains a model on a dataset file and writes it to `out_path`; returns its report.
#[pyfunction]
#[pyo3(signature = (dataset_path, out_path, *, config_json = None, progress = None, checkpoint_dir = None, resume = None))]
fn train_model(
    py: Python<'_>,
    dataset_path: PathBuf,
    out_path: PathBuf,
    config_json: Option<&str>,
    progress: Option<Py<PyAny>>,
    checkpoint_dir: Option<PathBuf>,
    resume: Option<PathBuf>,
) -> PyResult<super::reports::TrainReport> {
    let sink = super::progress::PyProgress::new(progress);
    super::bridge::guarded(py, || {
        let config = super::bridge::validated_settings_from_json::<sdfm::model::Config>(config_json)?;
        let options = sdfm::train::TrainOptions { config, checkpoint_dir, resume };
        let report = sdfm::train::train_file(&dataset_path, &out_path, &options, &sink)?;
        Ok(report.field())
    })
}

/// The model against the PCA + mean-delta linear baseline on the dataset's held-out subjects.
#[pyfunction]
#[pyo3(signature = (model_path, dataset_path, *, device = "auto"))]
fn compare_linear(py: Python<'_>, model_path: PathBuf, dataset_path: PathBuf, device: &str) -> PyResult<super::reports::LinearComparison> {
    super::bridge::guarded(py, || {
        let device = device.parse::<sdfm::device::DeviceChoice>()?.resolve()?;
        let model = FaceModel::load(&model_path, device)?;
        let dataset = sdfm::dataset::Dataset::open(&dataset_path)?;
        let c = sdfm::eval::quality_bar::compare_linear(&model, &dataset)?;
        Ok(c.field())
    })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyFaceModel>()?;
    m.add_class::<PyFaceDecoder>()?;
    m.add_function(wrap_pyfunction!(train_model, m)?)?;
    m.add_function(wrap_pyfunction!(compare_linear, m)?)?;
    Ok(())
}
