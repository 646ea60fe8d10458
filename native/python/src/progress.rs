//! `sdfm::progress::Progress` for Python callers: forwards to an optional callable
//! `callback(stage: str, done: int, total: int, message: str | None) -> bool | None`; returning
//! True asks the work to stop (Blender's Esc). Calls are throttled so Rust loops stay fast.

use pyo3::prelude::*;
use std::sync::Mutex;
use std::time::{Duration, Instant};

pub struct PyProgress {
    callback: Option<Py<PyAny>>,
    state: Mutex<State>,
}

struct State {
    stage: String,
    done: u64,
    total: u64,
    last_call: Option<Instant>,
    cancelled: bool,
}

const MIN_INTERVAL: Duration = Duration::from_millis(50);

impl PyProgress {
    pub fn new(callback: Option<Py<PyAny>>) -> Self {
        PyProgress {
            callback,
            state: Mutex::new(State { stage: String::new(), done: 0, total: 0, last_call: None, cancelled: false }),
        }
    }

    fn call(&self, state: &mut State, message: Option<&str>, force: bool) {
        let Some(cb) = &self.callback else { return };
        let now = Instant::now();
        if !force && state.last_call.is_some_and(|t| now - t < MIN_INTERVAL) {
            return;
        }
        state.last_call = Some(now);
        let stop = Python::attach(|py| match cb.call1(py, (state.stage.as_str(), state.done, state.total, message)) {
            Ok(ret) => ret.extract::<bool>(py).unwrap_or(false),
            Err(err) => {
                // A failing callback must not abort the work: report it once and carry on.
                err.print(py);
                false
            }
        });
        state.cancelled |= stop;
    }
}

impl sdfm::progress::Progress for PyProgress {
    fn start(&self, stage: &str, total: u64) {
        let mut s = self.state.lock().unwrap();
        s.stage = stage.to_string();
        s.done = 0;
        s.total = total;
        self.call(&mut s, None, true);
    }
    fn advance(&self, n: u64) {
        let mut s = self.state.lock().unwrap();
        s.done += n;
        let finished = s.total > 0 && s.done >= s.total;
        self.call(&mut s, None, finished);
    }
    fn message(&self, text: &str) {
        let mut s = self.state.lock().unwrap();
        self.call(&mut s, Some(text), true);
    }
    fn cancelled(&self) -> bool {
        self.state.lock().unwrap().cancelled
    }
}
