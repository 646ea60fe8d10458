//! What the whole-file checksum costs: a tensor file opened with its check (`TensorFile::read`:
//! read into memory, each piece hashed while the next is read; `TensorFile::open`: mapped, then
//! every page hashed) against the plain read of the same bytes, alternated round by round in one
//! run so that the machine's load and the page cache treat both alike.

use super::timing::Timing;
use crate::io::tensor_file::TensorFile;
use crate::{Error, Result};
use std::path::Path;
use std::time::Instant;

#[derive(Clone, Debug, serde::Serialize)]
pub struct ChecksumCost {
    pub bytes: u64,
    /// The file into one buffer allocated as `TensorFile::read` allocates it (zeroed `u64`s),
    /// nothing parsed or checked: what `read` did before the checksum, less the header.
    pub plain_read: Timing,
    /// `TensorFile::read`: the same read, header parsed, whole-file CRC-32 checked.
    pub checked_read: Timing,
    /// A mapping of the file, one byte of every page touched: the least any full pass through
    /// the mapping costs (before the checksum, `open` itself touched no data at all).
    pub plain_map: Timing,
    /// `TensorFile::open`, then the same touch (the pages the check brought in).
    pub checked_map: Timing,
    /// checked ÷ plain, best of the rounds (the least disturbed by other processes).
    pub read_ratio: f64,
    pub map_ratio: f64,
}

/// `rounds` alternated rounds (after one warm-up of each, so the file is in the page cache).
pub fn checksum_cost(path: &Path, rounds: usize) -> Result<ChecksumCost> {
    let bytes = std::fs::metadata(path).map_err(|e| Error::io(path, e))?.len();
    let plain_read = || -> Result<usize> {
        let len = bytes as usize;
        let mut words: Vec<u64> = Vec::new();
        words.try_reserve_exact(len.div_ceil(8)).map_err(|e| Error::invalid("benchmark file", path.display(), e.to_string()))?;
        words.resize(len.div_ceil(8), 0);
        let buf = &mut bytemuck::cast_slice_mut::<u64, u8>(&mut words)[..len];
        let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        std::io::Read::read_exact(&mut f, buf).map_err(|e| Error::io(path, e))?;
        Ok(buf[len / 2] as usize)
    };
    let checked_read = || TensorFile::read(path).map(|f| f.names().count());
    let plain_map = || -> Result<usize> {
        let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        // SAFETY: read-only, and nothing rewrites the benchmark's file meanwhile.
        let map = unsafe { memmap2::Mmap::map(&f) }.map_err(|e| Error::io(path, e))?;
        Ok(touch_pages(&map))
    };
    let checked_map = || TensorFile::open(path).map(|f| f.names().count() + touch_pages(f.whole_file()));
    let mut samples = [Vec::new(), Vec::new(), Vec::new(), Vec::new()];
    for round in 0..=rounds {
        let runs: [&dyn Fn() -> Result<usize>; 4] = [&plain_read, &checked_read, &plain_map, &checked_map];
        for (k, run) in runs.iter().enumerate() {
            let t = Instant::now();
            std::hint::black_box(run()?);
            if round > 0 {
                samples[k].push(t.elapsed().as_secs_f64());
            }
        }
    }
    let [a, b, c, d] = samples.map(Timing::of);
    Ok(ChecksumCost { bytes, read_ratio: b.best_s / a.best_s, map_ratio: d.best_s / c.best_s, plain_read: a, checked_read: b, plain_map: c, checked_map: d })
}

fn touch_pages(bytes: &[u8]) -> usize {
    bytes.iter().step_by(4096).map(|&b| b as usize).sum()
}

#[cfg(test)]
mod tests {
    #[test]
    fn measures_positive_ratios_on_a_real_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.sdfmdata");
        crate::dataset::testing::write(&path, 4, 3, true);
        let c = super::checksum_cost(&path, 2).unwrap();
        assert!(c.bytes > 0 && c.read_ratio.is_finite() && c.read_ratio > 0.0 && c.map_ratio > 0.0, "{c:?}");
    }
}
