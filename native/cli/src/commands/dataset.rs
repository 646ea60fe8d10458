//! `sdfm dataset build | import-ict | info | export`: registered meshes in, one dataset file out.

use crate::progress_bar::Bar;
use sdfm::dataset::build::{build, BuildOptions, BuildReport};
use sdfm::dataset::presets::{build_folder, FolderImport, Preset};
use sdfm::dataset::ict::{Crop, IctOptions, IctSource};
use sdfm::dataset::stabilize::{Stabilization, StabilizeOptions};
use sdfm::dataset::Unit;
use sdfm::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Import a folder of registered meshes (one folder per subject) into a dataset file.
    Build(BuildArgs),
    /// Sample identities from the ICT-FaceKit model (its FaceXModel folder) into a dataset file.
    ImportIct(IctArgs),
    /// Print a dataset file's counts, expressions, splits, units and size.
    Info(InfoArgs),
    /// Write a dataset file out as folders in the generic layout (OBJ, PNG, manifest.json).
    Export(ExportArgs),
    /// The vertex pairs the contact loss keeps apart (lips and lids that touch in the training
    /// shapes): their count, and a picture of where they are.
    Contacts(ContactsArgs),
}

#[derive(clap::Args)]
struct ContactsArgs {
    file: PathBuf,
    /// Write a picture of the pairs (PNG: the reference face, touching vertices red).
    #[arg(long)]
    png: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct Common {
    /// Seed of the subject split (recorded in the file).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Validation subjects of the seeded split (default: 10 %).
    #[arg(long)]
    validation: Option<usize>,
    /// Test subjects of the seeded split (default: 10 %).
    #[arg(long)]
    test: Option<usize>,
    /// Unit of the positions (mm, cm, m), overriding the source's.
    #[arg(long)]
    unit: Option<Unit>,
}

#[derive(clap::Args)]
struct BuildArgs {
    /// Input folder.
    input: PathBuf,
    #[arg(long)]
    out: PathBuf,
    /// Manifest (TOML or JSON) naming expressions, their order, units and splits.
    #[arg(long)]
    manifest: Option<PathBuf>,
    /// Folder layout: generic or facewarehouse.
    #[arg(long, default_value = "generic")]
    preset: Preset,
    /// FaceWarehouse: the paper's protocol (first subjects train, last 10 test).
    #[arg(long)]
    paper_split: bool,
    /// Rigid stabilisation: off, rigid or similarity.
    #[arg(long, default_value = "rigid")]
    stabilize: Stabilization,
    /// Bound fitted blendweights of dynamic frames to [0, 1].
    #[arg(long)]
    bounded: bool,
    /// Do not store textures found beside the meshes (they still give albedo).
    #[arg(long)]
    no_textures: bool,
    /// Read meshes, textures and subject folders that symbolic links in the input folder point
    /// at outside it (refused by default, naming the link).
    #[arg(long)]
    follow_links: bool,
    #[command(flatten)]
    common: Common,
}

#[derive(clap::Args)]
struct IctArgs {
    /// The ICT-FaceKit FaceXModel folder.
    input: PathBuf,
    /// Identities to sample.
    #[arg(long)]
    subjects: usize,
    #[arg(long)]
    out: PathBuf,
    /// Keep only the face, or face+head, region.
    #[arg(long, default_value = "full")]
    crop: Crop,
    /// Comma-separated subset of expressions, in this order.
    #[arg(long, value_delimiter = ',')]
    expressions: Option<Vec<String>>,
    /// Standard deviation of the identity coefficients.
    #[arg(long, default_value_t = 1.0)]
    identity_sigma: f32,
    #[command(flatten)]
    common: Common,
}

#[derive(clap::Args)]
struct InfoArgs {
    file: PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Say what the whole-file checksum check found (every open checks it: a mismatch always
    /// exits 1; this prints "verified" or "unverified" for a file from before checksums).
    #[arg(long)]
    verify: bool,
}

#[derive(clap::Args)]
struct ExportArgs {
    file: PathBuf,
    #[arg(long)]
    out: PathBuf,
}

fn options(c: &Common, stabilize: Stabilization, bounded: bool) -> BuildOptions {
    BuildOptions {
        seed: c.seed,
        unit: c.unit,
        stabilize: StabilizeOptions { mode: stabilize, ..Default::default() },
        bounded_fit: bounded,
        validation: c.validation,
        test: c.test,
        ..Default::default()
    }
}

fn print_report(out: &std::path::Path, r: &BuildReport) {
    let worst = r.stabilization.iter().max_by(|a, b| a.rms.total_cmp(&b.rms));
    println!("wrote {}: {} samples ({} subjects, {} expressions, {} dynamic frames)", out.display(), r.samples, r.subjects, r.expressions, r.frames);
    println!("splits: {} train, {} validation, {} test subjects", r.splits.train.len(), r.splits.validation.len(), r.splits.test.len());
    if let Some(w) = worst {
        println!("stabilisation: largest residual {:.4} ({} {})", w.rms, w.subject, w.shape);
    }
    if r.frames > 0 {
        println!("linear fit of frames: mean residual {:.4}, max {:.4}", r.fit_residual_mean, r.fit_residual_max);
    }
}

/// A dataset of unknown unit trains, but a model of it cannot be placed in a scene until someone
/// says what one unit is (Blender asks): say so now, with the fix, rather than at Add Face.
fn warn_if_unit_unknown(out: &std::path::Path) -> Result<()> {
    if sdfm::dataset::Dataset::open(out)?.meta().unit == Unit::Unknown {
        eprintln!(
            "warning: {}'s unit is unknown (no `unit` in the manifest and no --unit): rebuild with --unit mm|cm|m or add `unit = \"mm\"` to manifest.toml; Blender asks for it when a model of it is added",
            out.display()
        );
    }
    Ok(())
}

pub fn run(args: Args) -> Result<()> {
    match args.command {
        Command::Build(a) => {
            let import = FolderImport { preset: a.preset, manifest: a.manifest, protocol_test: a.paper_split.then_some(10), store_textures: !a.no_textures, follow_links: a.follow_links };
            let report = build_folder(&a.input, &a.out, &import, &options(&a.common, a.stabilize, a.bounded), &Bar::new())?;
            print_report(&a.out, &report);
            warn_if_unit_unknown(&a.out)?;
        }
        Command::ImportIct(a) => {
            // Before the model is read (build checks again with everything the source read).
            sdfm::io::overwrite::refuse_overwriting_inputs(&[("input folder", Some(&a.input))], &[("--out", Some(&a.out))])?;
            let bar = Bar::new();
            let opts = IctOptions { subjects: a.subjects, seed: a.common.seed, crop: a.crop, expressions: a.expressions, identity_sigma: a.identity_sigma, ..Default::default() };
            let src = IctSource::open(&a.input, &opts, &bar)?;
            // The model is registered and aligned already: no stabilisation.
            let report = build(&src, &a.out, &options(&a.common, Stabilization::Off, false), &bar)?;
            drop(bar);
            print_report(&a.out, &report);
        }
        Command::Info(a) => {
            let i = sdfm::dataset::summary::info(&a.file)?;
            if a.verify {
                // The open inside `info` checked the whole file already; this only says so.
                eprintln!("{}: {}", a.file.display(), i.checksum);
            }
            if a.json {
                println!("{}", serde_json::to_string_pretty(&i).expect("info serialises"));
                return Ok(());
            }
            println!("{} ({:.1} MB, format version {})", i.path, i.size_bytes as f64 / 1e6, i.version);
            println!("unit: {:?}", i.unit);
            println!("template: {} vertices, {} triangles, {} UVs", i.vertices, i.triangles, i.uvs);
            println!("samples: {} ({} static, {} dynamic frames)", i.samples, i.static_shapes, i.dynamic_frames);
            println!("subjects: {}", i.subjects.len());
            println!("expressions ({}): {}", i.expressions.len(), i.expressions.join(", "));
            if !i.sequences.is_empty() {
                println!("sequences: {}", i.sequences.join(", "));
                println!("linear blendweight fit of the dynamic frames: RMS residual mean {:.4}, max {:.4} {}", i.mean_linear_fit_residual, i.max_linear_fit_residual, i.unit.report_name());
            }
            println!("splits: {} train, {} validation, {} test", i.splits.train.len(), i.splits.validation.len(), i.splits.test.len());
            println!("albedo: {}; landmarks: {}; textures: {}", if i.has_albedo { "yes" } else { "no" }, i.landmarks, i.textures);
            if let Some(head) = &i.head {
                println!("head: {head}");
            }
            if let Some(importer) = &i.importer {
                println!("importer: {importer}; seed: {}", i.seed.map_or("none".into(), |s| s.to_string()));
            }
        }
        Command::Contacts(a) => {
            let d = sdfm::dataset::Dataset::open(&a.file)?;
            let pairs = sdfm::train::contact::dataset_contact_pairs(&d, &d.samples_in(sdfm::dataset::Split::Train));
            if let Some(png) = &a.png {
                sdfm::io::overwrite::refuse_overwriting_inputs(&[("dataset", Some(&a.file))], &[("--png", Some(png))])?;
                sdfm::eval::contact_map::contact_picture(&d, &pairs, png, 512)?;
            }
            let vertices: std::collections::BTreeSet<u32> = pairs.first.iter().chain(&pairs.second).copied().collect();
            if a.json {
                let json = serde_json::json!({"pairs": pairs.len(), "vertices_in_pairs": vertices.len(), "vertices": d.vertex_count()});
                println!("{}", serde_json::to_string_pretty(&json).expect("json"));
            } else {
                println!("{}: {} touching vertex pairs ({} of {} vertices) in the training shapes", a.file.display(), pairs.len(), vertices.len(), d.vertex_count());
            }
        }
        Command::Export(a) => {
            let r = sdfm::dataset::export::export_dataset(&a.file, &a.out, &Bar::new())?;
            println!("wrote {}: {} subjects, {} meshes, {} textures", a.out.display(), r.subjects, r.meshes, r.textures);
        }
    }
    Ok(())
}
