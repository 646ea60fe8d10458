//! The CLI's `Progress`: an indicatif bar per stage on a terminal, messages printed above it. When
//! stderr is not a terminal (a log file, a render farm's job output) indicatif draws nothing, so
//! the same events become plain lines instead: each stage's start, its position every
//! `LOG_EVERY` (and at the end), warnings and notes outside a stage's steps always, other
//! messages at most that often.

use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

const LOG_EVERY: Duration = Duration::from_secs(10);

pub struct Bar {
    bar: Mutex<Option<ProgressBar>>,
    /// Set when stderr is not a terminal.
    log: Option<Mutex<LogState>>,
}

#[derive(Default)]
struct LogState {
    stage: String,
    total: u64,
    position: u64,
    started: Option<Instant>,
    last_line: Option<Instant>,
    last_message: String,
    /// `last_message` has not been on a line yet.
    unprinted: bool,
}

impl LogState {
    fn line(&mut self, now: Instant) {
        let elapsed = self.started.map_or(0.0, |s| now.duration_since(s).as_secs_f64());
        let eta = if self.position > 0 && self.total > self.position { format!(", ~{:.0} s left", elapsed / self.position as f64 * (self.total - self.position) as f64) } else { String::new() };
        let message = if self.last_message.is_empty() { String::new() } else { format!(" {}", self.last_message) };
        eprintln!("{}: {}/{}{message} ({elapsed:.0} s{eta})", self.stage, self.position, self.total);
        self.last_line = Some(now);
        self.unprinted = false;
    }
    fn due(&self, now: Instant) -> bool {
        self.last_line.is_none_or(|t| now.duration_since(t) >= LOG_EVERY)
    }
}

impl Bar {
    pub fn new() -> Self {
        let log = (!std::io::stderr().is_terminal()).then(|| Mutex::new(LogState::default()));
        Bar { bar: Mutex::new(None), log }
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
        if let Some(log) = &self.log {
            let mut s = log.lock().unwrap();
            // A note that came between two lines (a set-up step's) is not lost with its stage.
            if s.unprinted {
                s.line(Instant::now());
            }
            *s = LogState { stage: stage.to_string(), total, started: Some(Instant::now()), ..LogState::default() };
            eprintln!("{stage}: started ({total} steps)");
            return;
        }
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
        if let Some(log) = &self.log {
            let mut s = log.lock().unwrap();
            s.position += n;
            let now = Instant::now();
            if s.due(now) || s.position == s.total {
                s.line(now);
            }
            return;
        }
        if let Some(b) = self.bar.lock().unwrap().as_ref() {
            b.inc(n);
        }
    }
    fn message(&self, text: &str) {
        if let Some(log) = &self.log {
            let mut s = log.lock().unwrap();
            if text.contains('\n') || text.starts_with("warning") {
                eprintln!("{text}");
            } else {
                s.last_message = text.to_string();
                s.unprinted = true;
                let now = Instant::now();
                // A note before a stage's first step or after its last (a set-up step's) is
                // printed at once, so the next one cannot overwrite it.
                if s.due(now) || s.position == 0 || s.position == s.total {
                    s.line(now);
                }
            }
            return;
        }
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
