//! Training: the geometry VAEs and joint decoder end to end (`geometry`), Adam with exportable
//! state (`optimizer`), exact-resume checkpoints and the epoch history they keep (`checkpoint`),
//! the linear start of the shortcuts (`linear_start`), poses drawn from the built-in database's rig
//! (`rig_poses`), the dynamic frames' weights re-estimated through the network (`reestimate`); the albedo super-resolution (`albedo`)
//! and its linear-filter start (`linear_fit`). The quality bar the model must pass is
//! `eval::quality_bar`.

pub mod checkpoint;
pub mod contact;
pub mod geometry;
pub mod linear_start;
pub mod optimizer;
pub mod reestimate;
pub mod rig_poses;

pub use checkpoint::EpochStats;
pub use geometry::{train, TrainOptions, TrainReport};

use crate::dataset::Dataset;
use crate::progress::Progress;
use crate::Result;
use std::path::Path;

/// `sdfm train` and `sdfm.model.train`: opens `dataset` (read into memory, so a long run cannot
/// die of the file being rewritten under it), trains, writes the model to `out`; the report.
pub fn train_file(dataset: &Path, out: &Path, options: &TrainOptions, progress: &dyn Progress) -> Result<TrainReport> {
    crate::io::overwrite::refuse_overwriting_inputs(
        &[("dataset", Some(dataset)), ("resume", options.resume.as_deref())],
        &[("output", Some(out)), ("checkpoint folder", options.checkpoint_dir.as_deref())],
    )?;
    check_run_options(options)?;
    let dataset = Dataset::open_in_memory(dataset)?;
    let (model, report) = train(&dataset, options, progress)?;
    model.save(out)?;
    Ok(report)
}

/// What a run would otherwise find out late or say unclearly: zero epochs wrote an untrained
/// model ("final loss NaN"); a checkpoint folder that is a file failed at the first checkpoint
/// with "File exists".
fn check_run_options(options: &TrainOptions) -> Result<()> {
    if options.config.training.epochs == 0 {
        return Err(crate::Error::invalid("epochs", 0, "train at least one epoch (0 would write an untrained model)"));
    }
    if let Some(dir) = &options.checkpoint_dir {
        if dir.exists() && !dir.is_dir() {
            return Err(crate::Error::invalid("checkpoint folder", dir.display(), "is a file, not a folder: name a folder (it is created if missing)"));
        }
    }
    Ok(())
}

pub mod albedo;
pub mod linear_fit;
