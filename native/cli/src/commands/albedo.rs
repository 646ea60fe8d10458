//! `train-albedo`, `albedo-report`, `albedo-texture`, `bench-texture`: the albedo
//! super-resolution (§3.4–3.5) from the command line.

use crate::progress_bar::Bar;
use sdfm::dataset::{Dataset, Split};
use sdfm::device::DeviceChoice;
use sdfm::io::image::{write_image, ExrPrecision};
use sdfm::texture::quality::{evaluate, QualityReport};
use sdfm::texture::sr_file::{companion_of, link_to_model, model_texture};
use sdfm::texture::SuperResolver;
use sdfm::texture::pairs::{dataset_layout, AlbedoPairs, DatasetPairs};
use sdfm::settings::{Overrides, Settings};
use sdfm::train::albedo::{train, TrainConfig};
use sdfm::{Error, Result};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct TrainArgs {
    /// Dataset file with per-vertex albedo and ground-truth textures.
    dataset: PathBuf,
    /// Where to write the super-resolution weights (safetensors with JSON metadata).
    #[arg(long)]
    out: PathBuf,
    /// Training configuration (.toml or .json; missing fields take their defaults).
    #[arg(long)]
    config: Option<PathBuf>,
    /// VGG-19 weights (safetensors, docs/vgg19.md) for the perceptual loss; without, it is off.
    #[arg(long)]
    vgg: Option<PathBuf>,
    #[arg(long)]
    steps: Option<usize>,
    #[arg(long)]
    seed: Option<u64>,
    #[arg(long, default_value = "auto")]
    device: DeviceChoice,
    /// Model file to name the new super-resolution file as its companion.
    #[arg(long)]
    model: Option<PathBuf>,
    /// After training, evaluate on the held-out subjects and write side-by-side crops here.
    #[arg(long)]
    report_dir: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct ReportArgs {
    dataset: PathBuf,
    /// Super-resolution file written by train-albedo.
    #[arg(long)]
    sr: PathBuf,
    /// Folder for the side-by-side crops (bilinear | super-resolved | ground truth).
    #[arg(long)]
    crops: Option<PathBuf>,
    /// Crop side in texels.
    #[arg(long, default_value_t = 256)]
    crop_size: usize,
    #[arg(long, default_value = "auto")]
    device: DeviceChoice,
    /// Subjects to evaluate on (default: the test split, else the validation split); choose
    /// training settings on `validation`, report `test`.
    #[arg(long)]
    split: Option<HeldOut>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
pub struct TextureArgs {
    /// Super-resolution file; default: the companion the model file names.
    #[arg(long)]
    sr: Option<PathBuf>,
    /// Texture a face of this model: identity from --identity-seed, expression from --blendweights.
    #[arg(long, conflicts_with = "dataset")]
    model: Option<PathBuf>,
    /// Seed of the identity code z_id sampled from the prior.
    #[arg(long, default_value_t = 0)]
    identity_seed: u64,
    /// Comma-separated blendweights, one per model expression (default: neutral, all zero).
    #[arg(long, value_delimiter = ',')]
    blendweights: Vec<f32>,
    /// Texture a dataset sample's per-vertex albedo instead.
    #[arg(long, requires = "sample")]
    dataset: Option<PathBuf>,
    #[arg(long)]
    sample: Option<usize>,
    /// Output files: .png (sRGB 8-bit) and/or .exr (linear).
    #[arg(long, required = true)]
    out: Vec<PathBuf>,
    #[arg(long, default_value = "half")]
    exr_precision: ExrPrecision,
    #[arg(long, default_value = "auto")]
    device: DeviceChoice,
}

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Output texture side.
    #[arg(long, default_value_t = 1024)]
    size: usize,
    #[arg(long, default_value_t = 64)]
    low_res: usize,
    #[arg(long, default_value_t = 3)]
    reps: usize,
    /// Generator configuration (the `generator` table of a training configuration file).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Threads for libtorch (default: its own choice).
    #[arg(long)]
    threads: Option<i32>,
    #[arg(long, default_value = "cpu")]
    device: DeviceChoice,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum HeldOut {
    Validation,
    Test,
}

fn print_report(r: &QualityReport, json: bool) {
    if json {
        println!("{}", serde_json::to_string_pretty(r).expect("report serialises"));
    } else {
        println!("{}", r.summary());
        for c in &r.crops {
            println!("crop: {}", c.display());
        }
    }
}

fn report(sr: &SuperResolver, ds: &Dataset, split: Option<HeldOut>, crops: Option<&Path>, crop_size: usize, bar: &Bar) -> Result<QualityReport> {
    let pairs = match split {
        None => DatasetPairs::test_else_validation(ds)?,
        Some(HeldOut::Validation) => DatasetPairs::new(ds, Split::Validation)?,
        Some(HeldOut::Test) => DatasetPairs::new(ds, Split::Test)?,
    };
    if pairs.len() == 0 {
        return Err(Error::invalid("held-out subjects", ds.path().display(), "no textured sample in the evaluated split"));
    }
    let all: Vec<usize> = (0..pairs.len()).collect();
    evaluate(sr, &pairs, &all, &pairs.layout()?, crops, crop_size, bar)
}

pub fn run_train(args: TrainArgs) -> Result<()> {
    // --model is rewritten on purpose (it names the new companion), so it is only an input here.
    sdfm::io::overwrite::refuse_overwriting_inputs(
        &[("dataset", Some(&args.dataset)), ("--config", args.config.as_deref()), ("--vgg", args.vgg.as_deref()), ("--model", args.model.as_deref())],
        &[("--out", Some(&args.out)), ("--report-dir", args.report_dir.as_deref())],
    )?;
    let cfg = TrainConfig::load(args.config.as_deref(), &Overrides::new().set("steps", args.steps).set("seed", args.seed).into_value())?;
    let device = args.device.resolve()?;
    let ds = Dataset::open_in_memory(&args.dataset)?;
    let pairs = DatasetPairs::new(&ds, Split::Train)?;
    let indices: Vec<usize> = (0..pairs.len()).collect();
    let bar = Bar::new();
    let provenance = format!("dataset {}", args.dataset.display());
    let out = train(&pairs, &indices, &pairs.layout()?, &cfg, args.vgg.as_deref(), &provenance, device, &bar)?;
    out.resolver.save(&args.out)?;
    println!("wrote {} ({} parameters, perceptual loss {})", args.out.display(), out.resolver.parameter_count(), if out.resolver.meta.perceptual_loss { "on" } else { "off" });
    if let Some(model) = &args.model {
        link_to_model(model, &args.out)?;
        println!("{} now names {} as its super-resolution companion", model.display(), args.out.display());
    }
    if let Some(dir) = &args.report_dir {
        let r = report(&out.resolver, &ds, None, Some(dir), 256, &bar)?;
        drop(bar);
        print_report(&r, false);
    }
    Ok(())
}

pub fn run_report(args: ReportArgs) -> Result<()> {
    sdfm::io::overwrite::refuse_overwriting_inputs(&[("dataset", Some(&args.dataset)), ("--sr", Some(&args.sr))], &[("--crops", args.crops.as_deref())])?;
    let sr = SuperResolver::load(&args.sr, args.device.resolve()?)?;
    let ds = Dataset::open(&args.dataset)?;
    let bar = Bar::new();
    let r = report(&sr, &ds, args.split, args.crops.as_deref(), args.crop_size, &bar)?;
    drop(bar);
    print_report(&r, args.json);
    Ok(())
}

pub fn run_texture(args: TextureArgs) -> Result<()> {
    let outputs: Vec<_> = args.out.iter().map(|p| ("--out", Some(p.as_path()))).collect();
    sdfm::io::overwrite::refuse_overwriting_inputs(&[("--sr", args.sr.as_deref()), ("--model", args.model.as_deref()), ("--dataset", args.dataset.as_deref())], &outputs)?;
    let device = args.device.resolve()?;
    let texture = match (&args.model, &args.dataset, args.sample) {
        (Some(model_path), _, _) => {
            let model = sdfm::model::FaceModel::load(model_path, device)?;
            let sr = match &args.sr {
                Some(p) => SuperResolver::load(p, device)?,
                None => companion_of(model_path, device)?,
            };
            let bw = if args.blendweights.is_empty() { vec![0.0; model.expression_count()] } else { args.blendweights.clone() };
            model_texture(&model, &sr, &model.sample_identity(args.identity_seed), &bw)?
        }
        (None, Some(dataset), Some(sample)) => {
            let sr_path = args.sr.as_ref().ok_or_else(|| Error::invalid("--sr", "missing", "needed with --dataset"))?;
            let sr = SuperResolver::load(sr_path, device)?;
            let ds = Dataset::open(dataset)?;
            if sample >= ds.sample_count() {
                return Err(Error::invalid("sample", sample, format!("{} has {} samples", dataset.display(), ds.sample_count())));
            }
            let albedo: Vec<f32> =
                ds.albedo(sample).ok_or_else(|| Error::format(dataset, None, "dataset has no per-vertex albedo"))?.into_iter().flatten().collect();
            sr.texture(&dataset_layout(&ds)?, &albedo)?
        }
        _ => return Err(Error::invalid("albedo-texture", "no source", "give --model MODEL, or --dataset DATASET --sample N with --sr SR")),
    };
    for path in &args.out {
        write_image(path, &texture, args.exr_precision)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

pub fn run_bench(args: BenchArgs) -> Result<()> {
    if let Some(t) = args.threads {
        tch::set_num_threads(t);
    }
    let cfg = TrainConfig::load(args.config.as_deref(), &Overrides::new().into_value())?.generator;
    let r = sdfm::bench::texture::bench(&cfg, args.low_res, args.size, args.reps, args.device.resolve()?)?;
    println!(
        "G_Res {} parameters; {}² from {}² on {} ({} threads): {:.3} s per texture (bilinear alone {:.4} s, ratio {:.0}×)",
        r.parameters,
        r.size,
        r.low_res,
        args.device,
        r.threads,
        r.seconds_per_texture,
        r.seconds_bilinear,
        r.seconds_per_texture / r.seconds_bilinear.max(1e-9)
    );
    Ok(())
}
