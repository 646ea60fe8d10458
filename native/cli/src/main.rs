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
    "; CUDA loaded at run time where installed)"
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
    /// Drive a target actor's identity with a source performance's blendweights (paper §4.3.1).
    Retarget(commands::apps::RetargetArgs),
    /// Fit blendweights (and optionally z_exp) to meshes in correspondence, with per-frame residuals.
    Fit(commands::apps::FitArgs),
    /// Add or scale an expression over a frame range of a performance, with ease in/out.
    Edit(commands::apps::EditArgs),
    /// Train the 2D-landmark → z_exp network of a model on a dataset with landmarks (paper §4.3.2).
    TrainLandmarks(commands::apps::TrainLandmarksArgs),
    /// Capture a 3D performance from per-frame 2D landmarks onto any identity (paper §4.3.2).
    Capture(commands::apps::CaptureArgs),
    /// Quality numbers of retargeting, landmark capture and fitting on a dataset's held-out subjects.
    EvaluateApps(commands::apps::EvaluateAppsArgs),
    /// Generate the built-in ground-truth face database (procedural nonlinear rig) as a dataset file.
    Synth(commands::synth::Args),
    /// Evaluate a model against linear baselines: report.md with figures.
    Eval(commands::eval::Args),
    /// Build, import, inspect and export dataset files.
    Dataset(commands::dataset::Args),
    /// Train the identity/expression VAEs and the joint decoder on a dataset file.
    Train(commands::train::Args),
    /// The configuration files' keys, defaults and the reason for each default.
    #[command(subcommand)]
    Config(commands::config::Command),
    /// Inspect a model file, compare it with the linear baseline, time its decode.
    #[command(subcommand)]
    Model(commands::model::Command),
    /// Decode one face (an identity from a seed or a neutral OBJ) in one expression to an OBJ.
    Decode(commands::decode::Args),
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
    guarded(move || run(cli.command))
}

/// A panic is a bug, never an answer to bad input (those are errors naming the file): Rust's hook
/// has printed where it happened; say what to do and exit with EX_SOFTWARE, apart from the codes
/// a script reads as "bad usage" or "failed run".
fn guarded(work: impl FnOnce() -> ExitCode + std::panic::UnwindSafe) -> ExitCode {
    match std::panic::catch_unwind(work) {
        Ok(code) => code,
        Err(payload) => {
            let what = payload.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| payload.downcast_ref::<String>().cloned()).unwrap_or_default();
            eprintln!("error: internal error in sdfm {} ({what}); this is a bug: please report it with the command line and its input files", env!("CARGO_PKG_VERSION"));
            ExitCode::from(INTERNAL_ERROR)
        }
    }
}

/// EX_SOFTWARE of sysexits.h: sdfm itself failed.
const INTERNAL_ERROR: u8 = 70;

fn run(command: Command) -> ExitCode {
    let result = match command {
        Command::Doctor(args) => commands::doctor::run(args),
        Command::Retarget(args) => commands::apps::retarget(args),
        Command::Fit(args) => commands::apps::fit(args),
        Command::Edit(args) => commands::apps::edit(args),
        Command::TrainLandmarks(args) => commands::apps::train_landmarks(args),
        Command::Capture(args) => commands::apps::capture(args),
        Command::EvaluateApps(args) => commands::apps::evaluate_apps(args),
        Command::Synth(args) => commands::synth::run(args),
        Command::Eval(args) => commands::eval::run(args),
        Command::Dataset(args) => commands::dataset::run(args),
        Command::Train(args) => commands::train::run(args),
        Command::Config(command) => commands::config::run(command),
        Command::Model(command) => commands::model::run(command),
        Command::Decode(args) => commands::decode::run(args),
        Command::TrainAlbedo(args) => commands::albedo::run_train(args),
        Command::AlbedoReport(args) => commands::albedo::run_report(args),
        Command::AlbedoTexture(args) => commands::albedo::run_texture(args),
        Command::BenchTexture(args) => commands::albedo::run_bench(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(exit_code(&e))
        }
    }
}

/// 2 for a usage error (a flag's value sdfm cannot use, as clap's own parse errors exit 2), 130
/// for a cancelled run (the shell's code for Ctrl-C), 1 for a run that failed (a file missing
/// or malformed, a libtorch error), so scripts can tell a mistyped command from a failed job;
/// 70 ([`INTERNAL_ERROR`]) is a bug.
fn exit_code(e: &sdfm::Error) -> u8 {
    match e {
        sdfm::Error::Invalid { .. } => 2,
        sdfm::Error::Cancelled => 130,
        sdfm::Error::Io { .. } | sdfm::Error::Format { .. } | sdfm::Error::Torch(_) => 1,
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_panic_exits_with_the_internal_error_code_not_a_crash() {
        assert_eq!(super::guarded(|| panic!("a bug")), std::process::ExitCode::from(super::INTERNAL_ERROR));
        assert_eq!(super::guarded(|| std::process::ExitCode::SUCCESS), std::process::ExitCode::SUCCESS);
    }
}
