//! Read-ahead hints: tell the kernel which files are about to be read, so that on a cold cache
//! the disk works while the cores parse the files before them. Without it every worker alternates
//! between waiting for its file and parsing it, and on 2 cores cold read + parse ran at about half
//! the cold read rate (`bench_obj_parse`).

use std::path::Path;

/// Asks the kernel to start reading `path` into the page cache (`posix_fadvise` WILLNEED). Only a
/// hint: a file that cannot be opened is reported by the read that follows, not here.
pub fn will_need(path: &Path) {
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        if let Ok(file) = std::fs::File::open(path) {
            // SAFETY: a valid open descriptor; the call only schedules read-ahead.
            unsafe {
                libc::posix_fadvise(file.as_raw_fd(), 0, 0, libc::POSIX_FADV_WILLNEED);
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = path;
}

/// [`will_need`] for every path, from a background thread: the hint itself can block while the
/// kernel queues the reads, and the caller should be parsing meanwhile.
pub fn read_ahead<'a>(paths: impl IntoIterator<Item = &'a Path>) {
    let paths: Vec<std::path::PathBuf> = paths.into_iter().map(Path::to_path_buf).collect();
    // Detached: a hint needs no answer, and a failed spawn only loses the hint.
    let _ = std::thread::Builder::new().name("sdfm-read-ahead".into()).spawn(move || paths.iter().for_each(|p| will_need(p)));
}

/// `f` over `items` on the thread pool, results in `items`' order. Items start in that order too
/// (rayon's `par_iter` starts each half of the slice at once), so workers read the files in the
/// order [`read_ahead`] hinted them: cold read + parse on 2 cores went from 1,041–1,125 MB/s to
/// 1,295–1,373 MB/s (`bench_obj_parse`, alternating runs). Every item runs, so the error a caller
/// collecting `Result`s reports is the first in order, not whichever thread failed first.
pub fn map_in_order<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync + Send) -> Vec<R> {
    use rayon::prelude::*;
    let mut out: Vec<(usize, R)> = items.iter().enumerate().par_bridge().map(|(i, t)| (i, f(t))).collect();
    out.sort_unstable_by_key(|(i, _)| *i);
    out.into_iter().map(|(_, r)| r).collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn map_in_order_keeps_the_order() {
        let items: Vec<usize> = (0..1000).collect();
        let out = super::map_in_order(&items, |&i| i * 2);
        assert_eq!(out, items.iter().map(|i| i * 2).collect::<Vec<_>>());
    }
}
