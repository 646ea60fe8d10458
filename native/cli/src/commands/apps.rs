//! `sdfm retarget | fit | edit | train-landmarks | capture`: the applications of §4.3 (flags →
//! `sdfm::apps::jobs`).

use crate::progress_bar::Bar;
use sdfm::apps::edit::{Edit, EditOp};
use sdfm::apps::fit::FitConfig;
use sdfm::apps::jobs::{self, IdentitySource, JobReport, WeightsSource};
use sdfm::apps::landmarks::LandmarkConfig;
use sdfm::device::DeviceChoice;
use sdfm::settings::{Overrides, Settings};
use sdfm::{Error, Result};
use std::path::PathBuf;

fn print(report: &JobReport) {
    for w in &report.warnings {
        eprintln!("{w}");
    }
    for s in &report.summary {
        println!("{s}");
    }
    for f in &report.files {
        if f.extension().is_some_and(|e| e != "obj") {
            println!("wrote {}", f.display());
        }
    }
    let objs = report.files.iter().filter(|f| f.extension().is_some_and(|e| e == "obj")).count();
    if objs > 0 {
        println!("wrote {objs} OBJ files");
    }
}

/// Fitting flags, laid over `--fit-config` (defaults and reasons: docs/config.md, "Fitting meshes").
#[derive(clap::Args)]
pub struct FitFlags {
    /// A fitting configuration (TOML, or .json); the flags below override its keys.
    #[arg(long)]
    fit_config: Option<PathBuf>,
    /// Gradient steps refining the blendweights through the network (0: linear fit only).
    #[arg(long)]
    refine_steps: Option<usize>,
    /// Also optimise z_exp directly through the frozen decoder.
    #[arg(long)]
    optimize_latent: bool,
    #[arg(long)]
    latent_steps: Option<usize>,
    /// Prior of the latent fit: `blendweights` (‖z − E_exp(b)‖²) or `zero` (‖z‖²).
    #[arg(long)]
    prior: Option<String>,
    #[arg(long)]
    prior_weight: Option<f64>,
}

impl FitFlags {
    fn config(&self) -> Result<FitConfig> {
        let flags = Overrides::new()
            .set("refine_steps", self.refine_steps)
            .set("optimize_latent", self.optimize_latent.then_some(true))
            .set("latent_steps", self.latent_steps)
            .set("prior", self.prior.as_deref())
            .set("prior_weight", self.prior_weight);
        FitConfig::load(self.fit_config.as_deref(), &flags.into_value())
    }
}

#[derive(clap::Args)]
pub struct RetargetArgs {
    /// The face model file.
    model: PathBuf,
    /// The target actor's neutral (OBJ in the model's correspondence); its topology is written.
    #[arg(long)]
    target_neutral: PathBuf,
    /// The source performance: blendweights with named columns (CSV or JSON).
    #[arg(long, conflicts_with_all = ["source_meshes", "arkit"], required_unless_present_any = ["source_meshes", "arkit"])]
    weights: Option<PathBuf>,
    /// The source performance as an ARKit capture: a Live Link Face CSV or any CSV with ARKit's
    /// 52 blendshape names as columns (docs/arkit.md), resampled to --fps.
    #[arg(long, conflicts_with = "source_meshes")]
    arkit: Option<PathBuf>,
    /// ARKit name → expression table (CSV lines `arkit_name,expression`) for models whose
    /// expressions are not named after ARKit's shapes.
    #[arg(long, requires = "arkit")]
    arkit_map: Option<PathBuf>,
    /// Frames per second of the retargeted animation (ARKit captures are resampled to it).
    #[arg(long, default_value_t = sdfm::apps::performance::DEFAULT_FPS, requires = "arkit")]
    fps: f32,
    /// Frames per second of the capture's timecode (Live Link Face records at 60).
    #[arg(long, default_value_t = sdfm::apps::arkit::LIVE_LINK_FACE_FPS, requires = "arkit")]
    timecode_fps: f32,
    /// The source performance as meshes in correspondence (a folder of OBJ/PLY frames in the order of the numbers ending their names, or one mesh), fitted first.
    #[arg(long)]
    source_meshes: Option<PathBuf>,
    /// The source actor's neutral (default: the sequence's first frame).
    #[arg(long, requires = "source_meshes")]
    source_neutral: Option<PathBuf>,
    /// A folder of the source actor's scanned expressions (`<expression>.obj|.ply`, `neutral.obj`
    /// optional): the fit's linear stage is onto them. A model trained on least-squares weights
    /// (protocol studio) then keys that fit unrefined, which retargets it best.
    #[arg(long, requires = "source_meshes")]
    actor_expressions: Option<PathBuf>,
    #[command(flatten)]
    fit: FitFlags,
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value = "auto")]
    device: DeviceChoice,
}

/// The files a retarget or capture writes into its --out folder (`jobs::write_outputs`): an input
/// there would be replaced.
fn performance_outputs(out: &std::path::Path) -> [PathBuf; 4] {
    [out.to_path_buf(), out.join("obj"), out.join("performance.csv"), out.join("performance.sdfmcache")]
}

fn named_out(files: &[PathBuf]) -> Vec<(&'static str, Option<&std::path::Path>)> {
    files.iter().map(|p| ("--out", Some(p.as_path()))).collect()
}

pub fn retarget(a: RetargetArgs) -> Result<()> {
    sdfm::io::overwrite::refuse_overwriting_inputs(
        &[
            ("model", Some(&a.model)),
            ("--target-neutral", Some(&a.target_neutral)),
            ("--weights", a.weights.as_deref()),
            ("--arkit", a.arkit.as_deref()),
            ("--arkit-map", a.arkit_map.as_deref()),
            ("--source-meshes", a.source_meshes.as_deref()),
            ("--source-neutral", a.source_neutral.as_deref()),
            ("--actor-expressions", a.actor_expressions.as_deref()),
        ],
        &named_out(&performance_outputs(&a.out)),
    )?;
    let source = match (a.weights, a.source_meshes, a.arkit) {
        (Some(w), _, _) => WeightsSource::File(w),
        (None, Some(path), _) => WeightsSource::Meshes { path, neutral: a.source_neutral, actor: a.actor_expressions, fit: a.fit.config()? },
        (None, None, Some(path)) => WeightsSource::Arkit {
            path,
            options: sdfm::apps::arkit::ArkitOptions { fps: a.fps, timecode_fps: a.timecode_fps, map: a.arkit_map },
        },
        (None, None, None) => return Err(Error::invalid("source", "none", "give --weights PERF.csv, --arkit CAPTURE.csv or --source-meshes DIR")),
    };
    print(&jobs::retarget_job(&a.model, &a.target_neutral, &source, &a.out, a.device, &Bar::new())?);
    Ok(())
}

#[derive(clap::Args)]
pub struct FitArgs {
    model: PathBuf,
    /// One mesh or a folder of OBJ/PLY frames (in the order of the numbers ending their names), in the model's correspondence.
    #[arg(long)]
    meshes: PathBuf,
    /// The actor's neutral (default: the first frame).
    #[arg(long)]
    identity_neutral: Option<PathBuf>,
    /// A folder of the actor's scanned expressions (`<expression>.obj|.ply`, `neutral.obj`
    /// optional): the linear stage fits onto them rather than the model's own shapes.
    #[arg(long)]
    actor_expressions: Option<PathBuf>,
    #[command(flatten)]
    fit: FitFlags,
    /// The fitted performance (.csv or .json); per-frame residuals go to <out>.fit.json.
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value = "auto")]
    device: DeviceChoice,
}

pub fn fit(a: FitArgs) -> Result<()> {
    let residuals = a.out.with_extension("fit.json");
    sdfm::io::overwrite::refuse_overwriting_inputs(
        &[("model", Some(&a.model)), ("--meshes", Some(&a.meshes)), ("--identity-neutral", a.identity_neutral.as_deref()), ("--actor-expressions", a.actor_expressions.as_deref())],
        &[("--out", Some(&a.out)), ("residuals", Some(&residuals))],
    )?;
    print(&jobs::fit_job(&a.model, &a.meshes, a.identity_neutral.as_deref(), a.actor_expressions.as_deref(), &a.fit.config()?, &a.out, a.device, &Bar::new())?);
    Ok(())
}

#[derive(clap::Args)]
pub struct EditArgs {
    /// The performance to edit (.csv or .json).
    input: PathBuf,
    #[arg(long)]
    expression: String,
    /// Add this amount (at the plateau of the ramp).
    #[arg(long, conflicts_with = "scale", required_unless_present = "scale", allow_hyphen_values = true)]
    add: Option<f32>,
    /// Multiply by this factor (at the plateau).
    #[arg(long, allow_hyphen_values = true)]
    scale: Option<f32>,
    /// Inclusive frame range, e.g. 40-80.
    #[arg(long)]
    frames: String,
    /// Length of the ease-in and ease-out ramps in frames.
    #[arg(long, default_value_t = 8.0)]
    ease: f32,
    #[arg(long)]
    out: PathBuf,
}

fn parse_range(s: &str) -> Result<(i64, i64)> {
    let bad = || Error::invalid("frames", s, "expected START-END, e.g. 40-80");
    let (a, b) = s.split_once('-').ok_or_else(bad)?;
    Ok((a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?))
}

pub fn edit(a: EditArgs) -> Result<()> {
    sdfm::io::overwrite::refuse_overwriting_inputs(&[("input", Some(&a.input))], &[("--out", Some(&a.out))])?;
    let (start, end) = parse_range(&a.frames)?;
    let op = match (a.add, a.scale) {
        (Some(v), _) => EditOp::Add(v),
        (None, Some(s)) => EditOp::Scale(s),
        (None, None) => return Err(Error::invalid("edit", "none", "give --add or --scale")),
    };
    print(&jobs::edit_job(&a.input, &Edit { expression: a.expression, op, start, end, ease: a.ease }, &a.out)?);
    Ok(())
}

#[derive(clap::Args)]
pub struct TrainLandmarksArgs {
    /// A dataset with 2D landmarks (the built-in database has them).
    dataset: PathBuf,
    #[arg(long)]
    model: PathBuf,
    /// Where to write the landmark network (default: MODEL's companion, <model>.landmarks.safetensors).
    #[arg(long)]
    out: Option<PathBuf>,
    /// A landmark configuration (TOML with `[network]` and `[training]` tables, or .json); the
    /// flags below override its keys (defaults and reasons: docs/config.md, "Landmark network").
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long)]
    epochs: Option<usize>,
    #[arg(long)]
    learning_rate: Option<f64>,
    #[arg(long)]
    batch_size: Option<usize>,
    #[arg(long)]
    geometry_weight: Option<f64>,
    #[arg(long)]
    hidden: Option<i64>,
    #[arg(long)]
    layers: Option<usize>,
    /// Origin of the normalised landmarks: centroid or nose-tip.
    #[arg(long)]
    center: Option<String>,
    #[arg(long)]
    seed: Option<u64>,
    #[arg(long, default_value = "auto")]
    device: DeviceChoice,
}

pub fn train_landmarks(a: TrainLandmarksArgs) -> Result<()> {
    let flags = Overrides::new()
        .set("network.hidden", a.hidden)
        .set("network.layers", a.layers)
        .set("network.center", a.center.as_deref())
        .set("training.epochs", a.epochs)
        .set("training.learning_rate", a.learning_rate)
        .set("training.batch_size", a.batch_size)
        .set("training.geometry_weight", a.geometry_weight)
        .set("training.seed", a.seed);
    let config = LandmarkConfig::load(a.config.as_deref(), &flags.into_value())?;
    print(&jobs::train_landmarks_job(&a.dataset, &a.model, a.out.as_deref(), &config.network, &config.training, a.device, &Bar::new())?);
    Ok(())
}

#[derive(clap::Args)]
pub struct CaptureArgs {
    model: PathBuf,
    /// Landmarks per frame: CSV `frame,x0,y0,…,x67,y67` or JSON (docs/landmarks.md).
    #[arg(long)]
    landmarks: PathBuf,
    /// The landmark network (default: MODEL's companion file).
    #[arg(long)]
    landmark_model: Option<PathBuf>,
    /// Drive a sampled identity from this seed (a blend of training faces; z_id ~ N(0, I) for older models).
    #[arg(long, conflicts_with = "target_neutral")]
    identity_seed: Option<u64>,
    /// Drive the identity of this neutral (the actor's own, or anyone's).
    #[arg(long)]
    target_neutral: Option<PathBuf>,
    /// Skip fitting blendweights to the captured frames (performance.csv then holds zeros).
    #[arg(long)]
    no_weights: bool,
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value = "auto")]
    device: DeviceChoice,
}

pub fn capture(a: CaptureArgs) -> Result<()> {
    let companion = jobs::landmark_companion(&a.model);
    sdfm::io::overwrite::refuse_overwriting_inputs(
        &[("model", Some(&a.model)), ("--landmarks", Some(&a.landmarks)), ("--landmark-model", Some(a.landmark_model.as_deref().unwrap_or(&companion))), ("--target-neutral", a.target_neutral.as_deref())],
        &named_out(&performance_outputs(&a.out)),
    )?;
    let identity = match (a.target_neutral, a.identity_seed) {
        (Some(p), _) => IdentitySource::Neutral(p),
        (None, s) => IdentitySource::Seed(s.unwrap_or(0)),
    };
    let fit = FitConfig::default();
    print(&jobs::capture_job(&a.model, &a.landmarks, a.landmark_model.as_deref(), &identity, (!a.no_weights).then_some(&fit), &a.out, a.device, &Bar::new())?);
    Ok(())
}

#[derive(clap::Args)]
pub struct EvaluateAppsArgs {
    /// A dataset in the model's correspondence (ground truth from the built-in database if made by `sdfm synth`).
    dataset: PathBuf,
    #[arg(long)]
    model: PathBuf,
    /// The landmark network (default: MODEL's companion file, when it exists).
    #[arg(long)]
    landmark_model: Option<PathBuf>,
    /// Which subjects: test or validation.
    #[arg(long, default_value = "test")]
    split: String,
    /// A fitting configuration (TOML, or .json) for the fits it measures (default: the defaults,
    /// docs/config.md, "Fitting meshes").
    #[arg(long)]
    fit_config: Option<PathBuf>,
    /// Fit each subject's frames onto its own static expressions in the dataset (what a studio
    /// that scanned its actor has) rather than the model's blendshapes of that subject.
    #[arg(long)]
    actor_statics: bool,
    /// Also write the numbers as JSON.
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long, default_value = "auto")]
    device: DeviceChoice,
}

pub fn evaluate_apps(a: EvaluateAppsArgs) -> Result<()> {
    let split = match a.split.as_str() {
        "test" => sdfm::dataset::Split::Test,
        "validation" => sdfm::dataset::Split::Validation,
        "train" => sdfm::dataset::Split::Train,
        other => return Err(Error::invalid("split", other, "expected test, validation or train")),
    };
    sdfm::io::overwrite::refuse_overwriting_inputs(&[("dataset", Some(&a.dataset)), ("--model", Some(&a.model)), ("--landmark-model", a.landmark_model.as_deref()), ("--fit-config", a.fit_config.as_deref())], &[("--out", a.out.as_deref())])?;
    let fit = FitConfig::load(a.fit_config.as_deref(), &Overrides::new().into_value())?;
    let (_, report) = jobs::evaluate_apps_job(&a.dataset, &a.model, a.landmark_model.as_deref(), split, &fit, a.actor_statics, a.out.as_deref(), a.device, &Bar::new())?;
    print(&report);
    Ok(())
}
