//! Progress reporting for long work, so the same core code drives a CLI progress bar, a Python
//! callback and Blender's progress/status bar. Implementations must be cheap: callers report at
//! most a few hundred times a second.

pub trait Progress: Send + Sync {
    /// A new stage begins with `total` steps (0 when unknown).
    fn start(&self, _stage: &str, _total: u64) {}
    /// `n` more steps of the current stage are done.
    fn advance(&self, _n: u64) {}
    /// A line for the log (loss values, warnings).
    fn message(&self, _text: &str) {}
    /// Polled between steps; returning true makes the work stop with `Error::Cancelled`.
    fn cancelled(&self) -> bool {
        false
    }
}

/// Reports nothing.
pub struct Silent;
impl Progress for Silent {}

/// Returns `Error::Cancelled` when the progress sink asks to stop.
pub fn check(progress: &dyn Progress) -> crate::Result<()> {
    if progress.cancelled() {
        Err(crate::Error::Cancelled)
    } else {
        Ok(())
    }
}
