//! `sdfm train DATASET --out MODEL`: trains the identity/expression VAEs and the joint decoder.

use sdfm::device::DeviceChoice;
use sdfm::model::Config;
use sdfm::settings::{Overrides, Settings};
use sdfm::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// The dataset file (.sdfmdata).
    dataset: PathBuf,
    /// Where to write the model file.
    #[arg(long)]
    out: PathBuf,
    /// A TOML (or .json) file of settings (any key of docs/config.md's model section); flags override it.
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long)]
    epochs: Option<usize>,
    #[arg(long)]
    batch_size: Option<usize>,
    #[arg(long)]
    n_id: Option<usize>,
    #[arg(long)]
    n_exp: Option<usize>,
    #[arg(long)]
    seed: Option<u64>,
    /// auto, cpu or cuda.
    #[arg(long)]
    device: Option<String>,
    /// Write resumable checkpoints into this folder.
    #[arg(long)]
    checkpoint_dir: Option<PathBuf>,
    /// Checkpoint every N epochs (and after the last).
    #[arg(long)]
    checkpoint_every: Option<usize>,
    /// Continue from a checkpoint file (its architecture and seed are kept).
    #[arg(long)]
    resume: Option<PathBuf>,
    /// Train a geometry-only model even when the dataset has albedo (Config `albedo = false`).
    #[arg(long)]
    geometry_only: bool,
    /// Write the loss curve (loss.csv, loss.png, validation.png) into this folder instead of
    /// beside the model (MODEL.loss.csv, MODEL.loss.png, MODEL.validation.png).
    #[arg(long)]
    report_dir: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<()> {
    let (csv, loss_png, validation_png) = sdfm::eval::training_curve::paths_for(&args.out, args.report_dir.as_deref());
    sdfm::io::overwrite::refuse_overwriting_inputs(
        &[("dataset", Some(&args.dataset)), ("--config", args.config.as_deref()), ("--resume", args.resume.as_deref())],
        &[("--out", Some(&args.out)), ("--checkpoint-dir", args.checkpoint_dir.as_deref()), ("--report-dir", args.report_dir.as_deref()), ("loss curve", Some(&csv)), ("loss chart", Some(&loss_png)), ("validation chart", Some(&validation_png))],
    )?;
    let device: Option<DeviceChoice> = args.device.as_deref().map(str::parse).transpose()?;
    let flags = Overrides::new()
        .set("epochs", args.epochs)
        .set("batch_size", args.batch_size)
        .set("seed", args.seed)
        .set("checkpoint_every", args.checkpoint_every)
        .set("n_id", args.n_id)
        .set("n_exp", args.n_exp)
        .set("device", device)
        .set("albedo", args.geometry_only.then_some(false));
    let config = Config::load_validated(args.config.as_deref(), &flags.into_value())?;
    if let Some(checkpoint) = &args.resume {
        // The checkpoint's architecture and seed win (a bit-identical resume needs them): say so
        // rather than ignore the flags silently.
        let ignored: Vec<&str> = [("--seed", args.seed.is_some()), ("--n-id", args.n_id.is_some()), ("--n-exp", args.n_exp.is_some())].into_iter().filter(|f| f.1).map(|f| f.0).collect();
        if !ignored.is_empty() {
            eprintln!("warning: {} ignored with --resume: {} keeps its own architecture and seed", ignored.join(", "), checkpoint.display());
        }
    }
    let options = sdfm::train::TrainOptions { config, checkpoint_dir: args.checkpoint_dir, resume: args.resume };
    let report = sdfm::train::train_file(&args.dataset, &args.out, &options, &crate::progress_bar::Bar::new())?;
    let curve = sdfm::eval::training_curve::write(&report, &args.out, args.report_dir.as_deref())?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report).expect("report serialises"));
        return Ok(());
    }
    let last = report.history.last();
    println!("wrote {}", args.out.display());
    let charts = std::iter::once(&curve.loss_png).chain(curve.validation_png.as_ref());
    println!("loss curve: {} ({})", curve.csv.display(), charts.map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "));
    println!(
        "{} epochs, {} steps on {} in {:.1} s; final loss {:.5} (geometry L1 {:.5})",
        report.history.len(),
        report.steps,
        report.device,
        report.seconds,
        report.final_loss,
        last.map_or(f64::NAN, |h| h.geometry_l1)
    );
    println!("protocol: {}", report.protocol);
    match report.validation_error {
        Some(e) => println!("validation: mean vertex error {e:.4} {} on held-out subjects {:?}", report.unit, report.validation_subjects),
        None => println!("validation: no held-out subjects with a neutral in the dataset"),
    }
    Ok(())
}
