//! The loss curve of a training run, so a user can see it converge or overfit: a CSV of every
//! epoch's losses and two PNG charts (the training losses; the vertex error on the validation
//! subjects, `train::geometry::validation_subjects`, at the epochs where it was measured).

use super::plot::{line_chart, Series};
use crate::io::atomic::write_atomic;
use crate::train::geometry::TrainReport;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// The files [`write`] made.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CurveFiles {
    pub csv: PathBuf,
    pub loss_png: PathBuf,
    /// `None` when no epoch measured the validation error (no validation or test subjects).
    pub validation_png: Option<PathBuf>,
}

/// Where the curve of the model file `model` goes: `face.sdfm` → `face.loss.csv`,
/// `face.loss.png`, `face.validation.png`; with a report folder, `loss.csv`, `loss.png`,
/// `validation.png` in it.
pub fn paths_for(model: &Path, report_dir: Option<&Path>) -> (PathBuf, PathBuf, PathBuf) {
    match report_dir {
        Some(dir) => (dir.join("loss.csv"), dir.join("loss.png"), dir.join("validation.png")),
        None => {
            let stem = model.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "model".into());
            let at = |suffix: &str| model.with_file_name(format!("{stem}.{suffix}"));
            (at("loss.csv"), at("loss.png"), at("validation.png"))
        }
    }
}

/// Writes the CSV and the charts of `report` (each file to a temporary name, then renamed).
pub fn write(report: &TrainReport, model: &Path, report_dir: Option<&Path>) -> Result<CurveFiles> {
    if let Some(dir) = report_dir {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let (csv, loss_png, validation_png) = paths_for(model, report_dir);
    write_atomic(&csv, |w| {
        let io = |e| Error::io(&csv, e);
        writeln!(w, "epoch,loss,geometry_l1,albedo_l1,kl_id,kl_exp,validation_error_{}", report.unit.replace(' ', "_")).map_err(io)?;
        for h in &report.history {
            let v = h.validation_error.map(|v| format!("{v}")).unwrap_or_default();
            writeln!(w, "{},{},{},{},{},{},{}", h.epoch, h.loss, h.geometry_l1, h.albedo_l1, h.kl_id, h.kl_exp, v).map_err(io)?;
        }
        Ok(())
    })?;
    let series = |name: &str, value: &dyn Fn(&crate::train::EpochStats) -> Option<f64>| Series {
        name: name.into(),
        points: report.history.iter().filter_map(|h| value(h).map(|v| (h.epoch as f32, v as f32))).collect(),
    };
    let mut losses = vec![series("loss (L1 + weighted KL)", &|h| Some(h.loss)), series("geometry L1", &|h| Some(h.geometry_l1))];
    if report.history.iter().any(|h| h.albedo_l1 > 0.0) {
        losses.push(series("albedo L1", &|h| Some(h.albedo_l1)));
    }
    line_chart(&loss_png, "Training loss (normalised data)", "epoch", "mean per element", &losses, false)?;
    let validation = series("validation subjects", &|h| h.validation_error);
    let validation_png = if validation.points.is_empty() {
        None
    } else {
        let y = format!("mean vertex error ({})", report.unit);
        line_chart(&validation_png, "Validation vertex error during training", "epoch", &y, &[validation], false)?;
        Some(validation_png)
    };
    Ok(CurveFiles { csv, loss_png, validation_png })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::EpochStats;

    fn report(validated: bool) -> TrainReport {
        let history = (0..4)
            .map(|e| EpochStats {
                epoch: e,
                loss: 1.0 / (e + 1) as f64,
                geometry_l1: 0.5 / (e + 1) as f64,
                validation_error: (validated && e % 2 == 1).then_some(0.4 - 0.01 * e as f64),
                ..Default::default()
            })
            .collect();
        TrainReport { history, final_loss: 0.25, validation_error: None, unit: "mm".into(), validation_subjects: vec![], seconds: 1.0, steps: 4, device: "cpu".into(), protocol: crate::model::Protocol::Studio }
    }

    #[test]
    fn the_csv_has_a_row_per_epoch_and_the_charts_are_pngs_beside_the_model() {
        let dir = tempfile::tempdir().unwrap();
        let files = write(&report(true), &dir.path().join("face.sdfm"), None).unwrap();
        assert_eq!(files.csv, dir.path().join("face.loss.csv"));
        let text = std::fs::read_to_string(&files.csv).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "epoch,loss,geometry_l1,albedo_l1,kl_id,kl_exp,validation_error_mm");
        assert_eq!(lines.len(), 5);
        assert!(lines[1].ends_with(',') && lines[2].ends_with(",0.39"), "{lines:?}");
        assert!(image::open(&files.loss_png).is_ok());
        assert!(image::open(files.validation_png.unwrap()).is_ok());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 3, "no temporary files are left");
    }

    #[test]
    fn a_report_folder_takes_the_files_and_no_held_out_error_means_no_validation_chart() {
        let dir = tempfile::tempdir().unwrap();
        let reports = dir.path().join("run/report");
        let files = write(&report(false), &dir.path().join("face.sdfm"), Some(&reports)).unwrap();
        assert_eq!(files.csv, reports.join("loss.csv"));
        assert!(files.validation_png.is_none() && !reports.join("validation.png").exists());
    }
}
