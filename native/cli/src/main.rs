//! `sdfm`: the command-line face of the core library. Each subcommand lives in `commands/`,
//! parses its flags with clap and calls one library function; no logic lives here.

mod commands;
mod progress_bar;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

const LONG_VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (libtorch ",
    env!("SDFM_BUILT_TORCH_VERSION"),
    ", CUDA linked: ",
    env!("SDFM_BUILT_WITH_CUDA"),
    ")"
);

#[derive(Parser)]
#[command(name = "sdfm", version = LONG_VERSION, about = "Semantic Deep Face Models: synthesize, import, train, evaluate and apply")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Report the libtorch in use, device, threads, and what is missing with the command that fixes it.
    Doctor(commands::doctor::Args),
    /// Evaluate a model against linear baselines: report.md with figures.
    Eval(commands::eval::Args),
    /// Build, import, inspect and export dataset files.
    Dataset(commands::dataset::Args),
    /// Train the identity/expression VAEs and the joint decoder on a dataset file.
    Train(commands::train::Args),
    /// Inspect a model file, compare it with the linear baseline, time its decode.
    #[command(subcommand)]
    Model(commands::model::Command),
    /// Train the albedo super-resolution network (G_Res vs multi-scale WGAN-GP patch critics).
    TrainAlbedo(commands::albedo::TrainArgs),
    /// PSNR and high-frequency energy of super-resolution vs bilinear on held-out subjects.
    AlbedoReport(commands::albedo::ReportArgs),
    /// Super-resolved texture of a dataset sample's per-vertex albedo, as PNG (sRGB) / EXR (linear).
    AlbedoTexture(commands::albedo::TextureArgs),
    /// Seconds per super-resolved texture and G_Res's parameter count.
    BenchTexture(commands::albedo::BenchArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Doctor(args) => commands::doctor::run(args),
        Command::Eval(args) => commands::eval::run(args),
        Command::Dataset(args) => commands::dataset::run(args),
        Command::Train(args) => commands::train::run(args),
        Command::Model(command) => commands::model::run(command),
        Command::TrainAlbedo(args) => commands::albedo::run_train(args),
        Command::AlbedoReport(args) => commands::albedo::run_report(args),
        Command::AlbedoTexture(args) => commands::albedo::run_texture(args),
        Command::BenchTexture(args) => commands::albedo::run_bench(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
