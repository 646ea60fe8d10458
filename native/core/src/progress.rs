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

thread_local! {
    /// The warnings of the work running under [`collecting_warnings`] on this thread, if any.
    static COLLECTED: std::cell::RefCell<Option<Vec<String>>> = const { std::cell::RefCell::new(None) };
}

/// A warning from code that has no [`Progress`] to hand (a file opened deep inside a load): kept
/// for whoever runs the work under [`collecting_warnings`] on this thread (the Python bridge makes
/// each a `warnings.warn`), printed to stderr otherwise (the CLI).
pub fn warn(text: String) {
    if let Some(text) = COLLECTED.with(|c| match c.borrow_mut().as_mut() {
        Some(kept) => {
            kept.push(text);
            None
        }
        None => Some(text),
    }) {
        eprintln!("{text}");
    }
}

/// Runs `work` and returns, beside its value, what it passed to [`warn`] on this thread. Nested
/// calls each get their own; the outer list comes back even when `work` panics.
pub fn collecting_warnings<T>(work: impl FnOnce() -> T) -> (T, Vec<String>) {
    struct Restore(Option<Vec<String>>);
    impl Drop for Restore {
        fn drop(&mut self) {
            let outer = self.0.take();
            COLLECTED.with(|c| *c.borrow_mut() = outer);
        }
    }
    let _restore = Restore(COLLECTED.with(|c| c.borrow_mut().replace(Vec::new())));
    let value = work();
    let kept = COLLECTED.with(|c| c.borrow_mut().replace(Vec::new())).unwrap_or_default();
    (value, kept)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warnings_are_collected_per_call_and_nested_calls_keep_their_own() {
        let (value, outer) = collecting_warnings(|| {
            warn("a".into());
            let ((), inner) = collecting_warnings(|| warn("b".into()));
            assert_eq!(inner, ["b"]);
            warn("c".into());
            7
        });
        assert_eq!((value, outer), (7, vec!["a".to_string(), "c".to_string()]));
        let caught = std::panic::catch_unwind(|| collecting_warnings(|| -> () { warn("lost".into()); panic!("boom") }));
        assert!(caught.is_err());
        let ((), after) = collecting_warnings(|| warn("d".into()));
        assert_eq!(after, ["d"], "a panic inside left no list behind");
    }
}
