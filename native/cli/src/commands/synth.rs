//! `sdfm synth`: generate the built-in ground-truth face database into DIR/dataset.sdfmdata.

use crate::progress_bar::Bar;
use sdfm::synth::head_database::generate;
use sdfm::synth::SynthConfig;
use sdfm::{Error, Result};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Number of subjects (the paper: 224).
    #[arg(long, default_value_t = SynthConfig::default().subjects)]
    subjects: usize,
    /// Approximate template vertex count (the paper: 49,000).
    #[arg(long, default_value_t = SynthConfig::default().vertices)]
    vertices: usize,
    /// Side of the albedo textures in pixels, 0 for none (the paper: 1024).
    #[arg(long, default_value_t = SynthConfig::default().texture_size)]
    texture_size: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Subjects with dynamic performances (the paper: 17); by default one in five subjects.
    #[arg(long)]
    dynamic_subjects: Option<usize>,
    /// Frames per dynamic subject: a quarter speech, a quarter workout, half combinations of
    /// expressions (pairs, conflicting pairs, triples, intensities) with their true weights.
    #[arg(long, default_value_t = SynthConfig::default().frames_per_subject)]
    frames: usize,
    /// RMS in mm of each identity's surface-detail field, fine structure no identity code holds
    /// (the default keeps PCA-32's held-out neutral floor ≤ 0.1 mm; version 1 had 0.6).
    #[arg(long, value_name = "MM", default_value_t = SynthConfig::default().detail_rms)]
    detail_rms: f32,
    /// Number of random plane waves (wavelengths 25–90 mm) in the surface-detail field.
    #[arg(long, default_value_t = SynthConfig::default().detail_waves)]
    detail_waves: usize,
    /// The head: `procedural` (the procedural template and its nonlinear rig; --vertices sets its
    /// size), `ict` (ICT-FaceKit's scanned head, built in: 26,719 vertices, 100 identity modes,
    /// ICT's 57 ARKit-named expressions through its nonlinear rig, synth/head_rig.rs, each
    /// identity's albedo and texture, dynamic performances on ARKit's names) or a FaceXModel
    /// folder (the same, read at full precision).
    #[arg(long, default_value = "procedural", value_name = "procedural|ict|DIR")]
    head: String,
    /// Use the paper-scale preset (224 subjects, 49k vertices, 1024² textures, 17 × 430 frames);
    /// explicit flags are ignored.
    #[arg(long)]
    paper: bool,
    /// Output folder; the dataset is written to DIR/dataset.sdfmdata.
    #[arg(long)]
    out: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<()> {
    let config = if args.paper {
        SynthConfig { seed: args.seed, head: args.head, ..SynthConfig::paper() }
    } else {
        SynthConfig {
            subjects: args.subjects,
            vertices: args.vertices,
            texture_size: args.texture_size,
            seed: args.seed,
            dynamic_subjects: args.dynamic_subjects.unwrap_or_else(|| SynthConfig::dynamic_subjects_for(args.subjects)).min(args.subjects),
            frames_per_subject: args.frames,
            detail_rms: args.detail_rms,
            detail_waves: args.detail_waves,
            head: args.head,
            ..SynthConfig::default()
        }
    };
    std::fs::create_dir_all(&args.out).map_err(|e| Error::io(&args.out, e))?;
    let path = args.out.join("dataset.sdfmdata");
    let summary = {
        let bar = Bar::new();
        generate(&config, &path, &bar)?
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary).expect("summary serialises"));
        return Ok(());
    }
    println!("wrote {} ({:.1} MB)", summary.path.display(), summary.bytes as f64 / 1e6);
    println!(
        "{} subjects × {} shapes (neutral + {} expressions) = {} static samples, {} dynamic frames in {} sequences",
        summary.subjects,
        summary.expressions + 1,
        summary.expressions,
        summary.static_samples,
        summary.dynamic_frames,
        summary.sequences
    );
    println!("{} vertices, {} triangles, {} textures of {}²", summary.vertices, summary.triangles, summary.textures, summary.texture_size);
    println!("{:.2} s", summary.seconds);
    Ok(())
}
