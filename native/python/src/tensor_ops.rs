use numpy::PyReadonlyArrayDyn;
use pyo3::prelude::*;

/// `points` (N, 3) float32 transformed by the row-major 4×4 `matrix` with libtorch on `device`.
#[pyfunction]
#[pyo3(signature = (points, matrix, *, device = "auto"))]
fn affine_transform<'py>(
    py: Python<'py>,
    points: PyReadonlyArrayDyn<'py, f32>,
    matrix: PyReadonlyArrayDyn<'py, f32>,
    device: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let p = super::arrays::rows(py, &points, "points", 3)?;
    let m = super::arrays::rows(py, &matrix, "matrix", 4)?;
    let out = super::bridge::guarded(py, || {
        let device = device.parse::<sdfm::device::DeviceChoice>()?.resolve()?;
        sdfm::tensor_ops::affine_transform(p, m, device)
    })?;
    super::arrays::to_rows(py, out, 3)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(affine_transform, m)?)?;
    Ok(())
}
