//! A blendweight animation (frames × named expression columns): the currency of retargeting,
//! fitting, editing and capture, read from and written to CSV and JSON.
//!
//! CSV: a header `frame,<expression names…>` then one row per frame. JSON:
//! `{"fps": 24.0, "expressions": [...], "frames": [...], "weights": [[...], ...]}`.
//! Columns are matched to a model's expressions by name ([`Performance::conform`]).

use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// Frames per second when a file does not say (CSV carries no rate).
pub const DEFAULT_FPS: f32 = 24.0;
/// The sliders' hard range (CONVENTIONS.md): every edit and fit clamps to it.
pub const HARD_RANGE: (f32, f32) = (-1.0, 2.0);

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Performance {
    #[serde(default = "default_fps")]
    pub fps: f32,
    /// Column names in order.
    pub expressions: Vec<String>,
    /// Frame number of each row (need not start at 0 or be contiguous).
    pub frames: Vec<i64>,
    /// One row of `expressions.len()` weights per frame.
    pub weights: Vec<Vec<f32>>,
}

fn default_fps() -> f32 {
    DEFAULT_FPS
}

impl Performance {
    /// Frames numbered 0.. with `weights` flattened (frames × E, row-major).
    pub fn from_flat(expressions: Vec<String>, weights: &[f32], fps: f32) -> Result<Self> {
        let e = expressions.len();
        if e == 0 || weights.len() % e != 0 {
            return Err(Error::invalid("weights", format!("{} values", weights.len()), format!("not a whole number of rows of {e} expressions")));
        }
        let rows: Vec<Vec<f32>> = weights.chunks(e).map(<[f32]>::to_vec).collect();
        let p = Performance { fps, expressions, frames: (0..rows.len() as i64).collect(), weights: rows };
        p.validate(Path::new("<memory>"))?;
        Ok(p)
    }

    pub fn frame_count(&self) -> usize {
        self.frames.len()
    }

    /// Weights flattened (frames × E, row-major).
    pub fn flat(&self) -> Vec<f32> {
        self.weights.concat()
    }

    /// The column of `name`, or an error listing the names there are.
    pub fn column(&self, name: &str) -> Result<usize> {
        self.expressions
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| Error::invalid("expression", name, format!("not a column of this performance (columns: {})", self.expressions.join(", "))))
    }

    fn validate(&self, path: &Path) -> Result<()> {
        let at = |loc: String, msg: String| Err(Error::format(path, Some(loc), msg));
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return at("fps".into(), format!("{} is not a positive frame rate", self.fps));
        }
        for (i, n) in self.expressions.iter().enumerate() {
            if n.is_empty() {
                return at(format!("column {}", i + 1), "empty expression name".into());
            }
            if self.expressions[..i].contains(n) {
                return at(format!("column '{n}'"), "appears twice".into());
            }
        }
        if self.frames.len() != self.weights.len() {
            return at("frames".into(), format!("{} frame numbers for {} weight rows", self.frames.len(), self.weights.len()));
        }
        check_frames_increase(path, &self.frames, |r| format!("frames[{r}]"))?;
        for (r, row) in self.weights.iter().enumerate() {
            if row.len() != self.expressions.len() {
                return at(format!("frame {}", self.frames[r]), format!("{} weights, expected {}", row.len(), self.expressions.len()));
            }
            if let Some(c) = row.iter().position(|w| !w.is_finite()) {
                return at(format!("frame {}, column '{}'", self.frames[r], self.expressions[c]), format!("weight {} is not finite", row[c]));
            }
        }
        Ok(())
    }

    /// Reads a `.csv` or `.json` performance (by extension).
    pub fn read(path: &Path) -> Result<Self> {
        let p = match extension(path).as_str() {
            "json" => {
                let text = crate::io::read_text_document(path, crate::io::MAX_TRACK_DOCUMENT_BYTES)?;
                serde_json::from_str::<Performance>(&text).map_err(|e| Error::format(path, Some(format!("line {}", e.line())), e.to_string()))?
            }
            "csv" => parse_csv(&crate::io::read_text_lines(path)?, path)?,
            other => return Err(Error::format(path, None, format!("unknown performance extension '{other}' (expected .csv or .json)"))),
        };
        p.validate(path)?;
        Ok(p)
    }

    /// Writes `.csv` or `.json` (by extension), atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        self.validate(path)?;
        let text = match extension(path).as_str() {
            "json" => serde_json::to_string(self).expect("performance serialises"),
            "csv" => self.to_csv(),
            other => return Err(Error::invalid("output", path.display(), format!("unknown performance extension '{other}' (expected .csv or .json)"))),
        };
        crate::io::write_atomic_bytes(path, text.as_bytes())
    }

    pub fn to_csv(&self) -> String {
        let mut s = String::from("frame");
        for n in &self.expressions {
            s.push(',');
            s.push_str(n);
        }
        s.push('\n');
        for (f, row) in self.frames.iter().zip(&self.weights) {
            write!(s, "{f}").unwrap();
            for w in row {
                // Shortest representation that reads back to the same f32.
                write!(s, ",{w}").unwrap();
            }
            s.push('\n');
        }
        s
    }

    /// The weights re-ordered into `expressions` (a model's list): a column the model lacks is
    /// an error naming `source` and the column; an expression the file lacks is 0 with a warning.
    pub fn conform(&self, expressions: &[String], source: &Path) -> Result<(Performance, Vec<String>)> {
        if let Some(unknown) = self.expressions.iter().find(|n| !expressions.contains(n)) {
            return Err(Error::format(
                source,
                Some(format!("column '{unknown}'")),
                format!("the model has no expression '{unknown}' (its expressions: {})", expressions.join(", ")),
            ));
        }
        let mut warnings = Vec::new();
        let map: Vec<Option<usize>> = expressions.iter().map(|n| self.expressions.iter().position(|m| m == n)).collect();
        let missing: Vec<&str> = expressions.iter().zip(&map).filter(|(_, m)| m.is_none()).map(|(n, _)| n.as_str()).collect();
        if !missing.is_empty() {
            warnings.push(format!("warning: {}: no column for {}; those weights are 0", source.display(), missing.join(", ")));
        }
        let weights = self.weights.iter().map(|row| map.iter().map(|m| m.map_or(0.0, |c| row[c])).collect()).collect();
        Ok((Performance { fps: self.fps, expressions: expressions.to_vec(), frames: self.frames.clone(), weights }, warnings))
    }
}

fn extension(path: &Path) -> String {
    path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase()
}

/// Comma-separated numbers with a header line; blank lines are skipped, `#` starts a comment line.
pub(crate) struct CsvTable {
    pub header: Vec<String>,
    /// (line number, fields)
    pub rows: Vec<(usize, Vec<String>)>,
}

pub(crate) fn read_csv_table(text: &str, path: &Path) -> Result<CsvTable> {
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
    let (_, head) = lines.next().ok_or_else(|| Error::format(path, Some("line 1".into()), "empty file: expected a header line"))?;
    let header: Vec<String> = head.trim_start_matches('\u{feff}').split(',').map(|s| s.trim().trim_matches('"').to_string()).collect();
    let mut rows = Vec::new();
    for (i, line) in lines {
        let fields: Vec<String> = line.split(',').map(|s| s.trim().to_string()).collect();
        if fields.len() != header.len() {
            return Err(Error::format(path, Some(format!("line {}", i + 1)), format!("{} fields, the header has {}", fields.len(), header.len())));
        }
        rows.push((i + 1, fields));
    }
    Ok(CsvTable { header, rows })
}

/// A number, where empty / `nan` fields are NaN (lost tracking) only if `allow_missing`.
pub(crate) fn parse_number(field: &str, path: &Path, line: usize, column: &str, allow_missing: bool) -> Result<f32> {
    let lower = field.to_ascii_lowercase();
    if allow_missing && (field.is_empty() || lower == "nan" || lower == "na") {
        return Ok(f32::NAN);
    }
    field
        .parse::<f32>()
        .map_err(|_| Error::format(path, Some(format!("line {line}, column '{column}'")), format!("'{field}' is not a number")))
}

/// Refuses a frame number that repeats (naming both rows) or goes back (naming it and the row
/// before), rows named by `row` (a CSV line, a JSON index). Rows play in order, so a repeat is
/// two poses for one frame and a decrease is rows out of order or two takes pasted together:
/// refused rather than sorted, since sorting would merge either without a word.
pub(crate) fn check_frames_increase(path: &Path, frames: &[i64], row: impl Fn(usize) -> String) -> Result<()> {
    let mut first_row = std::collections::HashMap::with_capacity(frames.len());
    for (r, &f) in frames.iter().enumerate() {
        if let Some(&earlier) = first_row.get(&f) {
            return Err(Error::format(path, Some(row(r)), format!("frame {f} appears twice, first at {}", row(earlier))));
        }
        first_row.insert(f, r);
    }
    match (1..frames.len()).find(|&r| frames[r] < frames[r - 1]) {
        None => Ok(()),
        Some(r) => Err(Error::format(path, Some(row(r)), format!("frame {} comes after frame {} at {}: frame numbers must increase (sort the rows)", frames[r], frames[r - 1], row(r - 1)))),
    }
}

fn parse_csv(text: &str, path: &Path) -> Result<Performance> {
    let table = read_csv_table(text, path)?;
    if table.header.first().map(String::as_str) != Some("frame") {
        return Err(Error::format(path, Some("line 1".into()), format!("the header must start with 'frame', found '{}'", table.header.first().cloned().unwrap_or_default())));
    }
    let expressions = table.header[1..].to_vec();
    let mut frames = Vec::with_capacity(table.rows.len());
    let mut weights = Vec::with_capacity(table.rows.len());
    for (line, fields) in &table.rows {
        let f = fields[0]
            .parse::<i64>()
            .map_err(|_| Error::format(path, Some(format!("line {line}, column 'frame'")), format!("'{}' is not a frame number", fields[0])))?;
        let row = fields[1..]
            .iter()
            .zip(&expressions)
            .map(|(v, name)| parse_number(v, path, *line, name, false))
            .collect::<Result<Vec<f32>>>()?;
        frames.push(f);
        weights.push(row);
    }
    check_frames_increase(path, &frames, |r| format!("line {}", table.rows[r].0))?;
    Ok(Performance { fps: DEFAULT_FPS, expressions, frames, weights })
}

/// Linear interpolation over rows flagged bad (`good[i] == false`) from the nearest good rows
/// (held at the ends). Returns `None` when no row is good.
pub fn interpolate_rows(rows: &mut [Vec<f32>], good: &[bool]) -> Option<()> {
    let good_idx: Vec<usize> = (0..rows.len()).filter(|&i| good[i]).collect();
    let (&first, &last) = (good_idx.first()?, good_idx.last()?);
    for i in 0..rows.len() {
        if good[i] {
            continue;
        }
        let row = if i < first {
            rows[first].clone()
        } else if i > last {
            rows[last].clone()
        } else {
            let k = good_idx.partition_point(|&g| g < i);
            let (a, b) = (good_idx[k - 1], good_idx[k]);
            let t = (i - a) as f32 / (b - a) as f32;
            rows[a].iter().zip(&rows[b]).map(|(x, y)| x + t * (y - x)).collect()
        };
        rows[i] = row;
    }
    Some(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Performance {
        Performance {
            fps: 30.0,
            expressions: vec!["smile".into(), "jaw_open".into()],
            frames: vec![10, 11, 12],
            weights: vec![vec![0.0, 0.1], vec![0.5, 1.0 / 3.0], vec![-1.0, 2.0]],
        }
    }

    #[test]
    fn csv_and_json_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = sample();
        let json = dir.path().join("p.json");
        p.write(&json).unwrap();
        assert_eq!(Performance::read(&json).unwrap(), p);
        let csv = dir.path().join("p.csv");
        p.write(&csv).unwrap();
        let back = Performance::read(&csv).unwrap();
        assert_eq!(back.weights, p.weights, "f32 values must survive the text round trip exactly");
        assert_eq!(back.frames, p.frames);
        assert_eq!(back.expressions, p.expressions);
        assert!(std::fs::read_to_string(&csv).unwrap().starts_with("frame,smile,jaw_open\n"));
    }

    #[test]
    fn errors_name_file_line_and_column() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.csv");
        std::fs::write(&path, "frame,smile,jaw_open\n0,0.1,0.2\n1,0.1,oops\n").unwrap();
        let err = Performance::read(&path).unwrap_err().to_string();
        assert!(err.contains("bad.csv") && err.contains("line 3") && err.contains("'jaw_open'") && err.contains("oops"), "{err}");
        std::fs::write(&path, "frame,smile\n0,0.1,0.2\n").unwrap();
        let err = Performance::read(&path).unwrap_err().to_string();
        assert!(err.contains("line 2") && err.contains("3 fields"), "{err}");
        std::fs::write(&path, "time,smile\n0,0.1\n").unwrap();
        assert!(Performance::read(&path).unwrap_err().to_string().contains("'frame'"));
        let json = dir.path().join("bad.json");
        std::fs::write(&json, r#"{"expressions":["a"],"frames":[0],"weights":[[0.1, 0.2]]}"#).unwrap();
        let err = Performance::read(&json).unwrap_err().to_string();
        assert!(err.contains("bad.json") && err.contains("frame 0") && err.contains("2 weights"), "{err}");
    }

    /// Issue 37: a repeated frame names both of its lines (CSV) or rows (JSON); a frame number
    /// that goes back names it and the one before; neither is read, nor written.
    #[test]
    fn repeated_and_decreasing_frames_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("frames.csv");
        for (text, says) in [
            ("frame,smile\n0,0.1\n1,0.2\n# a comment\n0,0.3\n", "frames.csv (line 5): frame 0 appears twice, first at line 2"),
            ("frame,smile\n0,0.1\n2,0.2\n1,0.3\n", "frames.csv (line 4): frame 1 comes after frame 2 at line 3"),
        ] {
            std::fs::write(&csv, text).unwrap();
            let e = Performance::read(&csv).unwrap_err().to_string();
            assert!(e.contains(says), "{text:?}: {e}");
        }
        let json = dir.path().join("frames.json");
        std::fs::write(&json, r#"{"expressions":["a"],"frames":[3,4,3],"weights":[[0.1],[0.2],[0.3]]}"#).unwrap();
        let e = Performance::read(&json).unwrap_err().to_string();
        assert!(e.contains("frames.json") && e.contains("frames[2]") && e.contains("frame 3 appears twice, first at frames[0]"), "{e}");
        let mut p = sample();
        p.frames = vec![12, 11, 13];
        let e = p.write(&csv).unwrap_err().to_string();
        assert!(e.contains("frame 11 comes after frame 12"), "{e}");
        // Gaps and a start other than 0 are fine.
        std::fs::write(&csv, "frame,smile\n-5,0.1\n7,0.2\n100,0.3\n").unwrap();
        assert_eq!(Performance::read(&csv).unwrap().frames, [-5, 7, 100]);
    }

    /// Issue 37: a 2 GB one-line CSV is refused at its first line, a 2 GB JSON by its size.
    #[test]
    fn huge_one_line_files_are_refused_without_reading_them() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("sparse.csv");
        let f = std::fs::File::create(&csv).unwrap();
        std::io::Write::write_all(&mut &f, b"frame,smile\n").unwrap();
        f.set_len(2 << 30).unwrap();
        let e = Performance::read(&csv).unwrap_err().to_string();
        assert!(e.contains("sparse.csv (line 2)") && e.contains("longer than 1048576 bytes"), "{e}");
        let json = dir.path().join("sparse.json");
        std::fs::File::create(&json).unwrap().set_len(2 << 30).unwrap();
        let e = Performance::read(&json).unwrap_err().to_string();
        assert!(e.contains("sparse.json") && e.contains("at most 1073741824 bytes"), "{e}");
    }

    #[test]
    fn conform_matches_by_name() {
        let p = sample();
        let model: Vec<String> = vec!["jaw_open".into(), "brow_up".into(), "smile".into()];
        let (c, warnings) = p.conform(&model, Path::new("perf.csv")).unwrap();
        assert_eq!(c.weights[1], vec![1.0 / 3.0, 0.0, 0.5]);
        assert_eq!(warnings.len(), 1);
        assert!(warnings[0].contains("brow_up") && warnings[0].contains("perf.csv"));
        let err = p.conform(&["smile".to_string()], Path::new("perf.csv")).unwrap_err().to_string();
        assert!(err.contains("perf.csv") && err.contains("'jaw_open'"), "{err}");
    }

    #[test]
    fn interpolation_fills_gaps_and_ends() {
        let mut rows = vec![vec![9.0], vec![0.0], vec![9.0], vec![9.0], vec![3.0], vec![9.0]];
        interpolate_rows(&mut rows, &[false, true, false, false, true, false]).unwrap();
        assert_eq!(rows, vec![vec![0.0], vec![0.0], vec![1.0], vec![2.0], vec![3.0], vec![3.0]]);
        assert!(interpolate_rows(&mut rows, &[false; 6]).is_none());
    }
}
