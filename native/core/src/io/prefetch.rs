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
