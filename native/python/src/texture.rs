//! Bindings of `sdfm::texture` and `sdfm::io::image`: per-vertex albedo → UV texture,
//! super-resolution with a trained file, PNG (sRGB) / EXR (linear) files. Images are float32
//! (H, W, 3) linear RGB, top row first.

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use sdfm::io::image::{ExrPrecision, Rgb32Image};
use sdfm::texture::{SuperResolver, UvLayout};
use std::path::PathBuf;
use std::sync::Mutex;
use super::reports::Field;

fn image_in(py: Python<'_>, array: &PyReadonlyArrayDyn<'_, f32>, name: &str) -> PyResult<Rgb32Image> {
    let shape = array.shape().to_vec();
    if shape.len() != 3 || shape[2] != 3 {
        return Err(super::bridge::invalid(py, sdfm::Error::invalid(name, format!("shape {shape:?}"), "expected (H, W, 3)")));
    }
    let data = super::arrays::contiguous(py, array, name)?;
    Rgb32Image::from_data(shape[1], shape[0], data.to_vec()).map_err(|e| super::bridge::invalid(py, e))
}

fn image_out<'py>(py: Python<'py>, image: Rgb32Image) -> PyResult<Bound<'py, PyAny>> {
    let (h, w) = (image.height, image.width);
    Ok(PyArray1::from_vec(py, image.data).reshape([h, w, 3])?.into_any())
}

fn layout(py: Python<'_>, uvs: &PyReadonlyArrayDyn<'_, f32>, triangle_uvs: &PyReadonlyArrayDyn<'_, i32>, triangles: &PyReadonlyArrayDyn<'_, i32>) -> PyResult<UvLayout> {
    let u = super::arrays::rows(py, uvs, "uvs", 2)?;
    let tu = super::arrays::rows(py, triangle_uvs, "triangle_uvs", 3)?;
    let t = super::arrays::rows(py, triangles, "triangles", 3)?;
    UvLayout::from_flat(u, tu, t).map_err(|e| super::bridge::invalid(py, e))
}

/// Rasterises per-vertex linear `albedo` (V, 3) into the UV layout at `size`²; gutters dilated
/// by `gutter` texels (negative: fill the whole image). Returns (image (size, size, 3),
/// coverage (size, size) uint8 before dilation).
#[pyfunction]
#[pyo3(signature = (albedo, uvs, triangle_uvs, triangles, *, size, gutter = -1))]
fn rasterize_albedo<'py>(
    py: Python<'py>,
    albedo: PyReadonlyArrayDyn<'py, f32>,
    uvs: PyReadonlyArrayDyn<'py, f32>,
    triangle_uvs: PyReadonlyArrayDyn<'py, i32>,
    triangles: PyReadonlyArrayDyn<'py, i32>,
    size: usize,
    gutter: i64,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let a = super::arrays::rows(py, &albedo, "albedo", 3)?;
    let layout = layout(py, &uvs, &triangle_uvs, &triangles)?;
    let (image, coverage) = super::bridge::guarded(py, || {
        let mut r = sdfm::texture::rasterize(&layout, a, size, size)?;
        let passes = if gutter < 0 { usize::MAX } else { gutter as usize };
        sdfm::texture::dilate(&mut r.image, &r.coverage, passes);
        Ok((r.image, r.coverage))
    })?;
    let mask: Vec<u8> = coverage.into_iter().map(u8::from).collect();
    Ok((image_out(py, image)?, PyArray1::from_vec(py, mask).reshape([size, size])?.into_any()))
}

/// A trained super-resolution file, loaded once.
#[pyclass(name = "SuperResolver", module = "sdfm._native")]
struct PySuperResolver {
    inner: Mutex<SuperResolver>,
}

#[pymethods]
impl PySuperResolver {
    #[new]
    #[pyo3(signature = (path, *, device = "auto"))]
    fn new(py: Python<'_>, path: PathBuf, device: &str) -> PyResult<Self> {
        let sr = super::bridge::guarded(py, || SuperResolver::load(&path, device.parse::<sdfm::device::DeviceChoice>()?.resolve()?))?;
        Ok(PySuperResolver { inner: Mutex::new(sr) })
    }

    /// The file's metadata as a JSON string.
    fn metadata_json(&self) -> String {
        serde_json::to_string(&self.inner.lock().expect("not poisoned").meta).expect("serialises")
    }

    /// A' for a low-resolution linear texture (h, w, 3): bilinear to the target size, then G_Res.
    fn upscale<'py>(&self, py: Python<'py>, low: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyAny>> {
        let low = image_in(py, &low, "low")?;
        let out = super::bridge::guarded(py, || self.inner.lock().expect("not poisoned").upscale(&low))?;
        image_out(py, out)
    }

    /// The super-resolved texture of per-vertex linear `albedo` (V, 3) in the UV layout.
    fn texture<'py>(
        &self,
        py: Python<'py>,
        albedo: PyReadonlyArrayDyn<'py, f32>,
        uvs: PyReadonlyArrayDyn<'py, f32>,
        triangle_uvs: PyReadonlyArrayDyn<'py, i32>,
        triangles: PyReadonlyArrayDyn<'py, i32>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let a = super::arrays::rows(py, &albedo, "albedo", 3)?;
        let layout = layout(py, &uvs, &triangle_uvs, &triangles)?;
        let out = super::bridge::guarded(py, || self.inner.lock().expect("not poisoned").texture(&layout, a))?;
        image_out(py, out)
    }
}

/// Writes a linear (H, W, 3) image: `.png` as sRGB 8-bit, `.exr` linear (`half` or `float`).
#[pyfunction]
#[pyo3(signature = (path, image, *, exr_precision = "half"))]
fn write_image(py: Python<'_>, path: PathBuf, image: PyReadonlyArrayDyn<'_, f32>, exr_precision: &str) -> PyResult<()> {
    let img = image_in(py, &image, "image")?;
    super::bridge::guarded(py, || sdfm::io::image::write_image(&path, &img, exr_precision.parse::<ExrPrecision>()?))
}

/// Reads a `.png` (sRGB, decoded to linear) or `.exr` (linear) as float32 (H, W, 3).
#[pyfunction]
fn read_image<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let img = super::bridge::guarded(py, || sdfm::io::image::read_image(&path))?;
    image_out(py, img)
}

/// Trains G_Res on in-memory pairs: per-vertex linear `albedos` (N, V, 3) and linear
/// ground-truth `textures` (N, T, T, 3) in the UV layout; writes the super-resolution file to
/// `out`. `config_json`: a training configuration (missing fields take defaults). Returns the
/// per-step losses.
#[pyfunction]
#[pyo3(signature = (albedos, textures, uvs, triangle_uvs, triangles, *, out, config_json = "{}", vgg = None, device = "auto"))]
#[allow(clippy::too_many_arguments)]
fn train_albedo<'py>(
    py: Python<'py>,
    albedos: PyReadonlyArrayDyn<'py, f32>,
    textures: PyReadonlyArrayDyn<'py, f32>,
    uvs: PyReadonlyArrayDyn<'py, f32>,
    triangle_uvs: PyReadonlyArrayDyn<'py, i32>,
    triangles: PyReadonlyArrayDyn<'py, i32>,
    out: PathBuf,
    config_json: &str,
    vgg: Option<PathBuf>,
    device: &str,
) -> PyResult<Vec<super::reports::StepLosses>> {
    let bad = |name: &str, shape: &[usize], want: &str| super::bridge::invalid(py, sdfm::Error::invalid(name, format!("shape {shape:?}"), format!("expected {want}")));
    let (ash, tsh) = (albedos.shape().to_vec(), textures.shape().to_vec());
    if ash.len() != 3 || ash[2] != 3 {
        return Err(bad("albedos", &ash, "(N, V, 3)"));
    }
    if tsh.len() != 4 || tsh[3] != 3 || tsh[0] != ash[0] || tsh[1] != tsh[2] {
        return Err(bad("textures", &tsh, "(N, T, T, 3) with N as in albedos"));
    }
    let a = super::arrays::contiguous(py, &albedos, "albedos")?;
    let t = super::arrays::contiguous(py, &textures, "textures")?;
    let layout = layout(py, &uvs, &triangle_uvs, &triangles)?;
    let (n, per_a, k) = (ash[0], ash[1] * 3, tsh[1]);
    super::bridge::guarded(py, || {
        sdfm::io::overwrite::refuse_overwriting_inputs(&[("vgg", vgg.as_deref())], &[("out", Some(&out))])?;
        let cfg = super::bridge::settings_from_json::<sdfm::train::albedo::TrainConfig>(Some(config_json))?;
        let mut pairs = Vec::with_capacity(n);
        for i in 0..n {
            pairs.push((a[i * per_a..(i + 1) * per_a].to_vec(), Rgb32Image::from_data(k, k, t[i * k * k * 3..(i + 1) * k * k * 3].to_vec())?));
        }
        let pairs = sdfm::texture::pairs::InMemoryPairs { pairs };
        let indices: Vec<usize> = (0..n).collect();
        let dev = device.parse::<sdfm::device::DeviceChoice>()?.resolve()?;
        let outcome = sdfm::train::albedo::train(&pairs, &indices, &layout, &cfg, vgg.as_deref(), "Python train_albedo (in-memory pairs)", dev, &sdfm::progress::Silent)?;
        outcome.resolver.save(&out)?;
        Ok(outcome.losses.field())
    })
}

/// Raises SdfmValueError, naming both, when an output path is one of the inputs (the same file
/// by any path) or lies inside an input folder: what every writer checks before any work
/// (`sdfm::io::overwrite`). `inputs`, `outputs`: (what, path) pairs, e.g. ("model", "m.sdfm").
#[pyfunction]
fn refuse_overwriting_inputs(py: Python<'_>, inputs: Vec<(String, PathBuf)>, outputs: Vec<(String, PathBuf)>) -> PyResult<()> {
    fn named(list: &[(String, PathBuf)]) -> Vec<(&str, Option<&std::path::Path>)> {
        list.iter().map(|(w, p)| (w.as_str(), Some(p.as_path()))).collect()
    }
    let (inputs, outputs) = (named(&inputs), named(&outputs));
    super::bridge::guarded(py, || sdfm::io::overwrite::refuse_overwriting_inputs(&inputs, &outputs))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(refuse_overwriting_inputs, m)?)?;
    m.add_function(wrap_pyfunction!(rasterize_albedo, m)?)?;
    m.add_function(wrap_pyfunction!(write_image, m)?)?;
    m.add_function(wrap_pyfunction!(read_image, m)?)?;
    m.add_function(wrap_pyfunction!(train_albedo, m)?)?;
    m.add_class::<PySuperResolver>()?;
    Ok(())
}
