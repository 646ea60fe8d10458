//! `sdfm::progress::Progress` backed by an optional Python callable `(stage, done, total)`, called
//! with the GIL re-acquired; an exception in the callback cancels the work (`SdfmCancelled`).

use pyo3::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

pub struct PyProgress {
    callback: Option<Py<PyAny>>,
    state: Mutex<(String, u64, u64)>,
    cancelled: AtomicBool,
}

impl PyProgress {
    pub fn new(callback: Option<Py<PyAny>>) -> Self {
        PyProgress { callback, state: Mutex::new((String::new(), 0, 0)), cancelled: AtomicBool::new(false) }
    }

    fn report(&self, stage: &str, done: u64, total: u64) {
        if let Some(cb) = &self.callback {
            let failed = Python::attach(|py| cb.bind(py).call1((stage, done, total)).is_err());
            if failed {
                self.cancelled.store(true, Ordering::Relaxed);
            }
        }
    }
}

impl sdfm::progress::Progress for PyProgress {
    fn start(&self, stage: &str, total: u64) {
        *self.state.lock().unwrap() = (stage.to_string(), 0, total);
        self.report(stage, 0, total);
    }
    fn advance(&self, n: u64) {
        let (stage, done, total) = {
            let mut s = self.state.lock().unwrap();
            s.1 += n;
            s.clone()
        };
        self.report(&stage, done, total);
    }
    fn cancelled(&self) -> bool {
        self.cancelled.load(Ordering::Relaxed)
    }
}
