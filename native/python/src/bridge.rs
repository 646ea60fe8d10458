//! The one error bridge between Rust and Python.

use pyo3::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// Runs `work` without the GIL, catching panics; errors become `sdfm.errors` exceptions, and
/// what the core warned about meanwhile (`sdfm::progress::warn`: an unverified file) becomes a
/// `warnings.warn` of `sdfm.errors.SdfmWarning` each.
pub fn guarded<T, F>(py: Python<'_>, work: F) -> PyResult<T>
where
    F: FnOnce() -> sdfm::Result<T> + Send,
    T: Send,
{
    let (outcome, warnings) = py.detach(|| sdfm::progress::collecting_warnings(|| catch_unwind(AssertUnwindSafe(work))));
    for text in warnings {
        warn(py, &text)?;
    }
    match outcome {
        Ok(Ok(value)) => Ok(value),
        Ok(Err(error)) => Err(to_py_err(py, python_class(&error), &error.to_string())),
        Err(payload) => {
            let text = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(to_py_err(py, "SdfmInternalError", &format!("internal error (a bug in sdfm, please report it): {text}")))
        }
    }
}

/// `warnings.warn(text, sdfm.errors.SdfmWarning)` (UserWarning if that cannot be imported); an
/// error only where warnings are made errors (`-W error`).
fn warn(py: Python<'_>, text: &str) -> PyResult<()> {
    let text = text.strip_prefix("warning: ").unwrap_or(text);
    let category = py
        .import("sdfm.errors")
        .and_then(|m| m.getattr("SdfmWarning"))
        .unwrap_or_else(|_| py.get_type::<pyo3::exceptions::PyUserWarning>().into_any());
    let message = std::ffi::CString::new(text.replace('\0', " ")).expect("NULs replaced");
    PyErr::warn(py, &category, &message, 1)
}

/// An instance of `sdfm.errors.<class>`; RuntimeError if that module cannot be imported.
pub fn to_py_err(py: Python<'_>, class: &str, message: &str) -> PyErr {
    let made = py
        .import("sdfm.errors")
        .and_then(|m| m.getattr(class))
        .and_then(|cls| cls.call1((message,)));
    match made {
        Ok(instance) => PyErr::from_value(instance),
        Err(_) => pyo3::exceptions::PyRuntimeError::new_err(message.to_string()),
    }
}

/// For arguments checked on the Python side of the call.
pub fn invalid(py: Python<'_>, error: sdfm::Error) -> PyErr {
    to_py_err(py, python_class(&error), &error.to_string())
}

/// The `sdfm.errors` class each kind of core error becomes: the core knows nothing of Python.
fn python_class(error: &sdfm::Error) -> &'static str {
    match error {
        sdfm::Error::Io { .. } => "SdfmIOError",
        sdfm::Error::Format { .. } => "SdfmFormatError",
        sdfm::Error::Invalid { .. } => "SdfmValueError",
        sdfm::Error::Torch(_) => "SdfmTorchError",
        sdfm::Error::Cancelled => "SdfmCancelled",
    }
}

/// A configuration from a Python dict sent as JSON (`None`: the defaults): the dict's keys laid on
/// the defaults and validated once (`sdfm::settings`).
pub fn settings_from_json<T: sdfm::settings::Settings>(config_json: Option<&str>) -> sdfm::Result<T> {
    validated_settings_from_json(config_json).map(sdfm::settings::Validated::into_inner)
}

/// [`settings_from_json`], keeping the proof of its check for what takes a validated config.
pub fn validated_settings_from_json<T: sdfm::settings::Settings>(config_json: Option<&str>) -> sdfm::Result<sdfm::settings::Validated<T>> {
    let overrides: serde_json::Value = match config_json {
        Some(text) => serde_json::from_str(text).map_err(|e| sdfm::Error::invalid("config", text, e.to_string()))?,
        None => serde_json::json!({}),
    };
    T::load_validated(None, &overrides)
}
