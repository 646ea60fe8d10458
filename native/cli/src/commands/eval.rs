use sdfm::eval::report::{evaluate, EvalOptions};
use std::path::PathBuf;

/// Compare a model with linear baselines on a dataset's held-out subjects; writes report.md,
/// report.json and PNG figures.
#[derive(clap::Args)]
pub struct Args {
    model: PathBuf,
    dataset: PathBuf,
    #[arg(long)]
    out: PathBuf,
    /// Identity latent sizes of the reconstruction sweep.
    #[arg(long, value_delimiter = ',', default_value = "4,8,16,32,64,128")]
    latent_sizes: Vec<usize>,
    /// Train one network per latent size with this many epochs.
    #[arg(long)]
    sweep_epochs: Option<usize>,
    /// Or read the sweep's networks (*.sdfm) from this folder.
    #[arg(long, conflicts_with = "sweep_epochs")]
    sweep_models: Option<PathBuf>,
    /// Expression swept over [-1, 2] (default: smile, else the first).
    #[arg(long)]
    expression: Option<String>,
    /// Conflicting pairs to superimpose, e.g. mouth_left+mouth_right (repeatable).
    #[arg(long = "pair")]
    pairs: Vec<String>,
    #[arg(long, default_value = "auto")]
    device: sdfm::device::DeviceChoice,
    /// Another model to report beside MODEL in the reconstruction and nonlinearity sections,
    /// e.g. the paper's architecture trained on the same data (repeatable).
    #[arg(long)]
    beside: Vec<PathBuf>,
}

pub fn run(args: Args) -> sdfm::Result<()> {
    let mut inputs = vec![("model", Some(args.model.as_path())), ("dataset", Some(args.dataset.as_path())), ("--sweep-models", args.sweep_models.as_deref())];
    inputs.extend(args.beside.iter().map(|p| ("--beside", Some(p.as_path()))));
    sdfm::io::overwrite::refuse_overwriting_inputs(&inputs, &[("--out", Some(&args.out))])?;
    let dataset = sdfm::dataset::Dataset::open_in_memory(&args.dataset)?;
    let pairs = args
        .pairs
        .iter()
        .map(|p| p.split_once('+').map(|(a, b)| (a.to_string(), b.to_string())).ok_or_else(|| sdfm::Error::invalid("--pair", p, "expected a+b")))
        .collect::<sdfm::Result<Vec<_>>>()?;
    let options = EvalOptions {
        latent_sizes: args.latent_sizes,
        sweep_epochs: args.sweep_epochs,
        sweep_models: args.sweep_models,
        expression: args.expression,
        pairs,
        device: args.device,
        beside: args.beside,
        ..EvalOptions::default()
    };
    let truth = sdfm::eval::ground_truth_for(&dataset)?;
    let bar = crate::progress_bar::Bar::new();
    let summary = evaluate(&args.model, &dataset, &args.out, &options, truth.as_deref(), &bar)?;
    drop(bar);
    for r in &summary.reconstruction {
        println!("held-out reconstruction, {}: mean {:.3} {} (p95 {:.3})", r.model, r.error.mean, summary.unit, r.error.p95);
    }
    println!("report: {}", args.out.join("report.md").display());
    Ok(())
}
