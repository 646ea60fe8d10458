//! The CLI's `Progress`: an indicatif bar per stage, messages printed above it.

use indicatif::{ProgressBar, ProgressStyle};
use std::sync::Mutex;

pub struct Bar {
    bar: Mutex<Option<ProgressBar>>,
}

impl Bar {
    pub fn new() -> Self {
        Bar { bar: Mutex::new(None) }
    }
}

impl Drop for Bar {
    fn drop(&mut self) {
        if let Some(b) = self.bar.lock().unwrap().take() {
            b.finish();
        }
    }
}

impl sdfm::progress::Progress for Bar {
    fn start(&self, stage: &str, total: u64) {
        let mut slot = self.bar.lock().unwrap();
        if let Some(old) = slot.take() {
            old.finish();
        }
        let bar = if total > 0 { ProgressBar::new(total) } else { ProgressBar::new_spinner() };
        bar.set_style(
            ProgressStyle::with_template("{prefix:>12} [{bar:30}] {pos}/{len} {msg} ({elapsed}<{eta})")
                .unwrap()
                .progress_chars("=> "),
        );
        bar.set_prefix(stage.to_string());
        *slot = Some(bar);
    }
    fn advance(&self, n: u64) {
        if let Some(b) = self.bar.lock().unwrap().as_ref() {
            b.inc(n);
        }
    }
    fn message(&self, text: &str) {
        match self.bar.lock().unwrap().as_ref() {
            Some(b) => {
                b.set_message(text.to_string());
                if text.contains('\n') || text.starts_with("warning") {
                    b.println(text);
                }
            }
            None => eprintln!("{text}"),
        }
    }
}
