//! ARKit blendshape captures: a Live Link Face (iPhone) CSV, or any CSV with columns named after
//! ARKit's 52 blendshapes, as a [`Performance`] on a model's expressions (docs/arkit.md).
//!
//! Names: each ARKit shape goes to the model expression of the same name (compared ignoring
//! case: Live Link Face writes `EyeBlinkLeft` for ARKit's `eyeBlinkLeft`, and in ICT-FaceKit's
//! spelling, `eyeBlink_L`), which is exact for models trained on ARKit-named data such as the
//! built-in ICT head's; a map file (CSV `arkit,expression`
//! lines) renames them for other models. Time: Live Link Face's `Timecode` column
//! (`HH:MM:SS:FF.fff`, frames at the capture rate), a `time` column in seconds, or a `frame`
//! column at the capture rate; the rows are resampled (linearly) to frames at the target rate,
//! numbered from 0. Columns that are not ARKit shapes (head and eye rotations,
//! `BlendShapeCount`) and shapes the model has no expression for are named in one warning.

use super::performance::{parse_number, read_csv_table, Performance};
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// ARKit's 52 blendshape locations (ARFaceAnchor.BlendShapeLocation), in Apple's order.
pub const NAMES: [&str; 52] = [
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft", "eyeSquintLeft", "eyeWideLeft",
    "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight", "eyeSquintRight", "eyeWideRight",
    "jawForward", "jawLeft", "jawRight", "jawOpen",
    "mouthClose", "mouthFunnel", "mouthPucker", "mouthLeft", "mouthRight", "mouthSmileLeft", "mouthSmileRight",
    "mouthFrownLeft", "mouthFrownRight", "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthPressLeft", "mouthPressRight",
    "mouthLowerDownLeft", "mouthLowerDownRight", "mouthUpperUpLeft", "mouthUpperUpRight",
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight", "noseSneerLeft", "noseSneerRight", "tongueOut",
];

/// Live Link Face records ARKit at 60 frames per second; its timecode counts those frames.
pub const LIVE_LINK_FACE_FPS: f32 = 60.0;

#[derive(Clone, Debug)]
pub struct ArkitOptions {
    /// Frames per second of the result (the scene's rate).
    pub fps: f32,
    /// Frames per second of the capture's timecode or frame column.
    pub timecode_fps: f32,
    /// A CSV of `arkit_name,expression` lines overriding the by-name match (empty expression:
    /// drop the shape).
    pub map: Option<PathBuf>,
}

impl Default for ArkitOptions {
    fn default() -> Self {
        ArkitOptions { fps: super::performance::DEFAULT_FPS, timecode_fps: LIVE_LINK_FACE_FPS, map: None }
    }
}

/// The ARKit name of a column (case-insensitive), or None.
pub fn arkit_name(column: &str) -> Option<&'static str> {
    NAMES.iter().copied().find(|n| n.eq_ignore_ascii_case(column))
}

/// The longest capture read (24 h): every frame of the span is resampled, so a wrong time
/// column (a time of 1e18 s) would otherwise size the result.
pub const MAX_CAPTURE_SECONDS: f64 = 86_400.0;

/// ARKit name → model expression (or "" to drop) from a map file.
pub fn read_map(path: &Path) -> Result<Vec<(&'static str, String)>> {
    let text = crate::io::read_text_lines(path)?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let (a, e) = line.split_once(',').ok_or_else(|| Error::format(path, Some(format!("line {}", i + 1)), format!("'{line}': expected arkit_name,expression")))?;
        let (a, e) = (a.trim().trim_matches('"'), e.trim().trim_matches('"'));
        if i == 0 && arkit_name(a).is_none() && a.eq_ignore_ascii_case("arkit") {
            continue; // a header line
        }
        let name = arkit_name(a).ok_or_else(|| Error::format(path, Some(format!("line {}", i + 1)), format!("'{a}' is not one of ARKit's 52 blendshape names")))?;
        out.push((name, e.to_string()));
    }
    Ok(out)
}

/// The model expressions ARKit shape `name` drives, by name unless `map` says otherwise (none:
/// the model lacks it). By name means ignoring case and also in ICT-FaceKit's spelling, which the
/// built-in head's models carry: the sides as `_L`/`_R` suffixes (`eyeBlink_L` for
/// `eyeBlinkLeft`), and the two shapes ARKit does not side (`browInnerUp`, `cheekPuff`) split
/// into a left and a right one, which the one column then drives together.
fn expressions_for(name: &str, expressions: &[String], map: &[(&'static str, String)]) -> Vec<String> {
    if let Some((_, e)) = map.iter().find(|(a, _)| *a == name) {
        return if e.is_empty() { Vec::new() } else { vec![e.clone()] };
    }
    let find = |wanted: &str| expressions.iter().find(|e| e.eq_ignore_ascii_case(wanted)).cloned();
    if let Some(e) = find(name) {
        return vec![e];
    }
    for (side, suffix) in [("Left", "_L"), ("Right", "_R")] {
        if let Some(stem) = name.strip_suffix(side) {
            return find(&format!("{stem}{suffix}")).into_iter().collect();
        }
    }
    match (find(&format!("{name}_L")), find(&format!("{name}_R"))) {
        (Some(l), Some(r)) => vec![l, r],
        _ => Vec::new(),
    }
}

/// Seconds of a `HH:MM:SS:FF(.fff)` timecode whose frames are at `fps`.
pub fn timecode_seconds(tc: &str, fps: f32) -> Option<f64> {
    let parts: Vec<&str> = tc.trim().split(':').collect();
    if parts.len() != 4 {
        return None;
    }
    let h: f64 = parts[0].parse().ok()?;
    let m: f64 = parts[1].parse().ok()?;
    let s: f64 = parts[2].parse().ok()?;
    let f: f64 = parts[3].parse().ok()?;
    (f >= 0.0 && s >= 0.0 && m >= 0.0 && h >= 0.0).then(|| h * 3600.0 + m * 60.0 + s + f / fps as f64)
}

/// Reads an ARKit capture as a performance on `expressions` (a model's list, only the columns
/// it has); returns it with the warnings (at most one: the columns left out).
pub fn read(path: &Path, expressions: &[String], opts: &ArkitOptions) -> Result<(Performance, Vec<String>)> {
    if !(opts.fps.is_finite() && opts.fps > 0.0) {
        return Err(Error::invalid("fps", opts.fps, "not a positive frame rate"));
    }
    if !(opts.timecode_fps.is_finite() && opts.timecode_fps > 0.0) {
        return Err(Error::invalid("timecode_fps", opts.timecode_fps, "not a positive frame rate"));
    }
    let map = match &opts.map {
        Some(m) => read_map(m)?,
        None => Vec::new(),
    };
    for (a, e) in &map {
        if !e.is_empty() && !expressions.contains(e) {
            let at = opts.map.as_deref().unwrap_or(path);
            return Err(Error::format(at, Some(format!("'{a}'")), format!("the model has no expression '{e}' (its expressions: {})", expressions.join(", "))));
        }
    }
    let text = crate::io::read_text_lines(path)?;
    let table = read_csv_table(&text, path)?;
    let time_col = table.header.iter().position(|h| ["timecode", "time", "frame"].iter().any(|t| h.eq_ignore_ascii_case(t)));
    let mut used: Vec<(usize, String)> = Vec::new(); // (column, expression)
    let mut not_arkit = Vec::new();
    let mut no_expression = Vec::new();
    for (c, h) in table.header.iter().enumerate() {
        if Some(c) == time_col {
            continue;
        }
        match arkit_name(h) {
            None => not_arkit.push(h.clone()),
            Some(name) => {
                let targets = expressions_for(name, expressions, &map);
                if targets.is_empty() {
                    no_expression.push(name.to_string());
                }
                for e in targets {
                    if used.iter().any(|(_, u)| *u == e) {
                        return Err(Error::format(path, Some(format!("column '{h}'")), format!("a second column for expression '{e}'")));
                    }
                    used.push((c, e));
                }
            }
        }
    }
    if used.is_empty() {
        return Err(Error::format(path, Some("line 1".into()), format!(
            "no column is an ARKit blendshape the model has (the model's expressions: {}); give a name map", expressions.join(", "))));
    }
    let mut times: Vec<f64> = Vec::with_capacity(table.rows.len());
    let mut rows = Vec::with_capacity(table.rows.len());
    // The first row whose time repeats the row's before it, and how many do.
    let mut repeats: Option<(usize, usize, f64)> = None;
    let mut repeat_count = 0;
    for (k, (line, fields)) in table.rows.iter().enumerate() {
        let t = match time_col {
            None => k as f64 / opts.timecode_fps as f64,
            Some(c) => {
                let (h, v) = (&table.header[c], fields[c].as_str());
                let bad = || Error::format(path, Some(format!("line {line}, column '{h}'")), format!("'{v}' is not a {}", h.to_ascii_lowercase()));
                match h.to_ascii_lowercase().as_str() {
                    "timecode" => timecode_seconds(v, opts.timecode_fps).ok_or_else(bad)?,
                    "time" => v.parse::<f64>().map_err(|_| bad())?,
                    _ => v.parse::<f64>().map_err(|_| bad())? / opts.timecode_fps as f64,
                }
            }
        };
        if !t.is_finite() {
            return Err(Error::format(path, Some(format!("line {line}")), format!("time {t} is not finite")));
        }
        if let Some(&prev) = times.last() {
            let prev_line = table.rows[k - 1].0;
            if t < prev {
                return Err(Error::format(path, Some(format!("line {line}")), format!("time {t:.4} s goes back from {prev:.4} s at line {prev_line}")));
            }
            if t - times[0] > MAX_CAPTURE_SECONDS {
                return Err(Error::format(path, Some(format!("line {line}")), format!("time {t:.4} s is more than {MAX_CAPTURE_SECONDS} s (24 h) after the first row's")));
            }
            // A real capture can repeat a timecode (a dropped frame re-sent): warned, and the
            // resampling takes the later row.
            if t == prev {
                repeats.get_or_insert((*line, prev_line, t));
                repeat_count += 1;
            }
        }
        times.push(t);
        rows.push(used.iter().map(|(c, _)| parse_number(&fields[*c], path, *line, &table.header[*c], false)).collect::<Result<Vec<f32>>>()?);
    }
    if rows.is_empty() {
        return Err(Error::format(path, None, "no rows after the header"));
    }
    let (frames, weights) = resample(&times, &rows, opts.fps as f64);
    let mut warnings = Vec::new();
    if let Some((line, prev_line, t)) = repeats {
        let more = if repeat_count > 1 { format!(" (and {} more rows repeat the time of the row before them)", repeat_count - 1) } else { String::new() };
        warnings.push(format!("warning: {} line {line}: repeats the time of line {prev_line} ({t:.4} s){more}; the later row of each is used", path.display()));
    }
    if !not_arkit.is_empty() || !no_expression.is_empty() {
        let mut parts = Vec::new();
        if !not_arkit.is_empty() {
            parts.push(format!("not ARKit blendshapes: {}", not_arkit.join(", ")));
        }
        if !no_expression.is_empty() {
            parts.push(format!("no expression of the model (add them to a name map): {}", no_expression.join(", ")));
        }
        warnings.push(format!("warning: {}: columns ignored ({})", path.display(), parts.join("; ")));
    }
    let performance = Performance { fps: opts.fps, expressions: used.into_iter().map(|(_, e)| e).collect(), frames, weights };
    Ok((performance, warnings))
}

/// Rows at `times` (seconds, non-decreasing) → frames 0, 1, … at `fps`, linearly interpolated.
fn resample(times: &[f64], rows: &[Vec<f32>], fps: f64) -> (Vec<i64>, Vec<Vec<f32>>) {
    let t0 = times[0];
    let last = ((times[times.len() - 1] - t0) * fps).round() as i64;
    let mut frames = Vec::with_capacity(last as usize + 1);
    let mut out = Vec::with_capacity(last as usize + 1);
    let mut j = 0;
    for f in 0..=last {
        let t = t0 + f as f64 / fps;
        while j + 1 < times.len() && times[j + 1] <= t {
            j += 1;
        }
        let row = if j + 1 < times.len() && times[j + 1] > times[j] {
            let a = ((t - times[j]) / (times[j + 1] - times[j])).clamp(0.0, 1.0) as f32;
            rows[j].iter().zip(&rows[j + 1]).map(|(x, y)| x + a * (y - x)).collect()
        } else {
            rows[j].clone()
        };
        frames.push(f);
        out.push(row);
    }
    (frames, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn llf_csv(rows: usize) -> String {
        let mut s = String::from("Timecode,BlendShapeCount");
        for n in NAMES {
            let mut c = n.chars();
            let first = c.next().unwrap().to_ascii_uppercase();
            s.push_str(&format!(",{first}{}", c.as_str()));
        }
        s.push_str(",HeadYaw,HeadPitch,HeadRoll\n");
        for r in 0..rows {
            s.push_str(&format!("10:00:01:{:02}.000,61", r));
            for k in 0..52 {
                s.push_str(&format!(",{}", if k == 17 { r as f32 / 10.0 } else { 0.0 }));
            }
            s.push_str(",0.1,0.2,0.3\n");
        }
        s
    }

    fn write(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("sdfm-arkit-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn timecodes_are_seconds_at_the_capture_rate() {
        assert_eq!(timecode_seconds("01:00:00:30.000", 60.0), Some(3600.5));
        assert_eq!(timecode_seconds("00:00:01:15.5", 30.0), Some(1.0 + 15.5 / 30.0));
        assert_eq!(timecode_seconds("1:2:3", 60.0), None);
    }

    #[test]
    fn live_link_face_columns_resample_to_the_target_rate_and_warn_once() {
        let p = write("llf.csv", &llf_csv(31)); // 31 rows at 60 fps = 0.5 s
        let exprs: Vec<String> = ["jawOpen", "eyeBlinkLeft", "other"].iter().map(|s| s.to_string()).collect();
        let (perf, warnings) = read(&p, &exprs, &ArkitOptions { fps: 24.0, ..Default::default() }).unwrap();
        assert_eq!(perf.expressions, vec!["eyeBlinkLeft".to_string(), "jawOpen".to_string()]);
        assert_eq!(perf.frames, (0..=12).collect::<Vec<i64>>());
        // jawOpen = row/10 at 60 fps: frame f at 24 fps is row 2.5 f
        for (f, row) in perf.weights.iter().enumerate() {
            assert!((row[1] - 2.5 * f as f32 / 10.0).abs() < 1e-5, "frame {f}: {}", row[1]);
        }
        assert_eq!(warnings.len(), 1);
        assert!(warnings[0].contains("BlendShapeCount") && warnings[0].contains("HeadYaw") && warnings[0].contains("mouthClose"), "{}", warnings[0]);
    }

    /// Issue 34: a Live Link Face take drives a model with ICT-FaceKit's names (the built-in
    /// head's) with no map: `_L`/`_R` for Left/Right, one `browInnerUp` column for both sides.
    #[test]
    fn ict_spelled_expressions_need_no_map() {
        let p = write("ict.csv", &llf_csv(4));
        let exprs: Vec<String> = ["eyeBlink_L", "jawOpen", "browInnerUp_L", "browInnerUp_R", "mouthSmile_R", "PupilDilate_L"].iter().map(|s| s.to_string()).collect();
        let (perf, warnings) = read(&p, &exprs, &ArkitOptions { fps: 60.0, ..Default::default() }).unwrap();
        assert_eq!(perf.expressions, ["eyeBlink_L", "jawOpen", "mouthSmile_R", "browInnerUp_L", "browInnerUp_R"]);
        assert!(perf.weights.iter().all(|row| row.len() == 5 && row[3] == row[4]));
        assert!((perf.weights[3][1] - 0.3).abs() < 1e-6, "jawOpen at row 3: {:?}", perf.weights[3]);
        assert_eq!(warnings.len(), 1);
        assert!(warnings[0].contains("tongueOut") && warnings[0].contains("cheekPuff") && !warnings[0].contains("browInnerUp"), "{}", warnings[0]);
    }

    #[test]
    fn a_name_map_renames_and_drops_and_names_bad_entries() {
        let p = write("map-capture.csv", &llf_csv(3));
        let map = write("map.csv", "arkit,expression\njawOpen,jaw_open\neyeBlinkLeft,\n");
        let exprs: Vec<String> = ["jaw_open", "eyeBlinkLeft"].iter().map(|s| s.to_string()).collect();
        let (perf, _) = read(&p, &exprs, &ArkitOptions { map: Some(map), ..Default::default() }).unwrap();
        assert_eq!(perf.expressions, vec!["jaw_open".to_string()]);
        let bad = write("bad-map.csv", "jawOpen,grin\n");
        let e = read(&p, &exprs, &ArkitOptions { map: Some(bad), ..Default::default() }).unwrap_err().to_string();
        assert!(e.contains("bad-map.csv") && e.contains("grin"), "{e}");
        let typo = write("typo-map.csv", "jawOpn,jaw_open\n");
        let e = read(&p, &exprs, &ArkitOptions { map: Some(typo), ..Default::default() }).unwrap_err().to_string();
        assert!(e.contains("jawOpn") && e.contains("line 1"), "{e}");
    }

    #[test]
    fn bad_values_name_the_line_and_column() {
        let mut text = llf_csv(2);
        text = text.replacen("10:00:01:01.000,61,0", "10:00:01:01.000,61,x", 1);
        let p = write("bad.csv", &text);
        let exprs = vec!["eyeBlinkLeft".to_string()];
        let e = read(&p, &exprs, &ArkitOptions::default()).unwrap_err().to_string();
        assert!(e.contains("bad.csv") && e.contains("EyeBlinkLeft") && e.contains("'x'"), "{e}");
        let none = read(&p, &["nothing".to_string()], &ArkitOptions::default()).unwrap_err().to_string();
        assert!(none.contains("name map"), "{none}");
    }

    /// Issue 37: times that go back or span more than a day are refused naming the lines; a
    /// repeated time (a real capture can hold one) is warned about with both lines.
    #[test]
    fn repeated_times_warn_and_decreasing_or_absurd_times_are_refused() {
        let exprs = vec!["jawOpen".to_string()];
        let csv = |times: &[&str]| {
            let rows: String = times.iter().enumerate().map(|(i, t)| format!("{t},{}\n", i as f32 / 10.0)).collect();
            format!("time,jawOpen\n{rows}")
        };
        let p = write("repeat.csv", &csv(&["0", "0.5", "0.5", "1", "1"]));
        let (perf, warnings) = read(&p, &exprs, &ArkitOptions::default()).unwrap();
        assert_eq!(perf.frames.len(), 25);
        assert_eq!(warnings.len(), 1, "{warnings:?}");
        assert!(warnings[0].contains("repeat.csv line 4: repeats the time of line 3") && warnings[0].contains("1 more"), "{}", warnings[0]);
        for (times, says) in [
            (&["0", "1", "0.5"][..], "repeat.csv (line 4): time 0.5000 s goes back from 1.0000 s at line 3"),
            (&["0", "1e18"][..], "(line 3): time 1000000000000000000.0000 s is more than 86400 s"),
            (&["0", "nan"][..], "(line 3): time NaN is not finite"),
        ] {
            std::fs::write(&p, csv(times)).unwrap();
            let e = read(&p, &exprs, &ArkitOptions::default()).unwrap_err().to_string();
            assert!(e.contains(says), "{times:?}: {e}");
        }
    }
}
