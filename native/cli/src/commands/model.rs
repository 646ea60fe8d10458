//! `sdfm model info|compare-linear|probe|bench`: inspect a model file, compare it with the linear
//! baseline on held-out subjects, measure its nonlinearity, time the slider decode path.

use sdfm::model::FaceModel;
use sdfm::Result;
use std::path::PathBuf;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Architecture, expressions, unit, normalisation and training provenance of a model file.
    Info {
        model: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Rewrites a model (and its super-resolution companion) with its network weights at another
    /// precision: f16 halves the file (what the extension ships); it loads wherever f32 does.
    Pack {
        model: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// f16 or f32.
        #[arg(long, default_value = "f16")]
        precision: String,
        #[arg(long)]
        json: bool,
    },
    /// Mean vertex error of the model vs a PCA-identity + mean-delta-blendshape model of the same
    /// latent size, on the dataset's held-out subjects (identity encoded from their neutral).
    CompareLinear {
        model: PathBuf,
        dataset: PathBuf,
        #[arg(long, default_value = "auto")]
        device: String,
        #[arg(long)]
        json: bool,
    },
    /// The nonlinearity yardstick on held-out subjects: expression-delta error and non-additive
    /// R² (and its identity-specific part) per probe family, with bootstrap intervals, for each
    /// model beside its closed-form start, PCA + mean deltas, a bilinear model and each subject's
    /// own linear rig (see docs/yardstick.md).
    Probe {
        /// Model files (none: the closed-form baselines alone, PCA-32), then the dataset.
        #[arg(required = true, num_args = 1..)]
        files: Vec<PathBuf>,
        /// Subjects probed: test, validation or held-out (both).
        #[arg(long, default_value = "test")]
        split: String,
        /// Bootstrap resamples behind each interval.
        #[arg(long, default_value_t = sdfm::eval::bootstrap::BOOTSTRAP)]
        bootstrap: usize,
        /// Seeds the random probes and the bootstrap.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Only these probe families (comma-separated names, as the report heads them: e.g.
        /// "pairs,three or more"); default: all.
        #[arg(long, value_delimiter = ',')]
        families: Option<Vec<String>>,
        /// Count only the vertices of this part of the first model (e.g. face: the skin without
        /// eyeballs, teeth, tongue and lashes; `sdfm model info` lists the parts).
        #[arg(long)]
        region: Option<String>,
        /// Leave out the slider sweeps' mesh-quality table (it decodes every sweep of every model).
        #[arg(long)]
        no_sweeps: bool,
        #[arg(long, default_value = "auto")]
        device: String,
        #[arg(long)]
        json: bool,
    },
    /// Times the geometry-only slider decode (cached identity, one frame) for several widths of
    /// the decoder's last layer at a given vertex count, against this machine's read bandwidth.
    Bench {
        #[arg(long, default_value_t = 49_000)]
        vertices: usize,
        #[arg(long, default_value_t = 24)]
        expressions: usize,
        /// Widths of the last decoder layer to time (the geometry head's input).
        #[arg(long, value_delimiter = ',', default_values_t = vec![64, 128, 256])]
        widths: Vec<usize>,
        #[arg(long, default_value_t = 30)]
        runs: usize,
        #[arg(long, default_value = "cpu")]
        device: String,
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: Command) -> Result<()> {
    match command {
        Command::Info { model, json } => {
            let file = sdfm::io::tensor_file::TensorFile::open(&model)?;
            let meta = FaceModel::read_meta_of(&file)?;
            eprintln!("{}: {}", model.display(), file.seal().describe());
            if json {
                println!("{}", serde_json::to_string_pretty(&meta).expect("meta serialises"));
                return Ok(());
            }
            let c = &meta.architecture;
            println!("{} ({} version {})", model.display(), meta.format, meta.version);
            let unit = serde_json::to_value(meta.unit).expect("unit serialises");
            println!("vertices {}, unit {}, albedo {}", meta.vertex_count, unit.as_str().unwrap_or("unknown"), if meta.has_albedo { "yes" } else { "no" });
            println!("n_id {}, n_exp {}, encoder residual layers {}, decoder widths {:?}", c.n_id, c.n_exp, c.encoder_residual_layers, c.decoder_widths);
            println!("expressions ({}): {}", meta.expressions.len(), meta.expressions.join(", "));
            println!("normalisation: geometry scale {}, albedo scale {}", meta.normalisation.geometry_scale, meta.normalisation.albedo_scale);
            let p = &meta.provenance;
            println!(
                "trained on {} ({} samples), seed {}, {} epochs / {} steps on {} in {:.1} s",
                p.dataset.as_deref().unwrap_or("?"),
                p.dataset_samples,
                p.seed,
                p.epochs,
                p.steps,
                p.device.as_deref().unwrap_or("?"),
                p.seconds
            );
            println!("protocol: {}", meta.protocol());
            if let Some(e) = p.validation_error {
                println!("validation error {e:.4} {} on subjects {:?}", p.validation_unit.as_deref().unwrap_or(""), p.validation_subjects);
            }
            match &meta.identity_prior {
                Some(prior) => println!("sampled identities: blends of {} training subjects' codes", prior.codes.len()),
                None => println!("sampled identities: z_id ~ N(0, I) (the file keeps no training codes)"),
            }
            match meta.parts.len() {
                0 => println!("parts: none recorded (one skin part, the whole mesh)"),
                n => println!("parts ({n}): {}", meta.parts.iter().map(|p| format!("{} (vertices {}..{}, triangles {}..{})", p.name, p.vertices[0], p.vertices[1], p.triangles[0], p.triangles[1])).collect::<Vec<_>>().join(", ")),
            }
            if let Some(sr) = &meta.super_resolution {
                println!("super-resolution companion: {sr}");
            }
            let half = file.names().filter(|n| n.starts_with(sdfm::model::file::WEIGHTS_PREFIX)).any(|n| file.dtype(n) == Some(sdfm::io::tensor_file::DType::F16));
            println!("weights stored as {} ({:.1} MB)", if half { "f16 (packed: `sdfm model pack`)" } else { "f32" }, file.whole_file().len() as f64 / 1e6);
            Ok(())
        }
        Command::Pack { model, out, precision, json } => {
            sdfm::io::overwrite::refuse_overwriting_inputs(&[("model", Some(&model))], &[("--out", Some(&out))])?;
            let r = sdfm::model::pack::pack(&model, &out, precision.parse()?)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&r).expect("report serialises"));
                return Ok(());
            }
            let mb = |b: u64| b as f64 / 1e6;
            println!("{}: weights as {:?}, {:.1} MB → {:.1} MB ({} tensors converted)", r.path.display(), r.precision, mb(r.model.bytes_before), mb(r.model.bytes_after), r.model.tensors_converted);
            if let Some((path, sr)) = &r.super_resolution {
                println!("{}: super-resolution, {:.1} MB → {:.1} MB", path.display(), mb(sr.bytes_before), mb(sr.bytes_after));
            }
            Ok(())
        }
        Command::CompareLinear { model, dataset, device, json } => {
            let device = device.parse::<sdfm::device::DeviceChoice>()?.resolve()?;
            let m = FaceModel::load(&model, device)?;
            let d = sdfm::dataset::Dataset::open(&dataset)?;
            let c = sdfm::eval::quality_bar::compare_linear(&m, &d)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&c).expect("serialises"));
                return Ok(());
            }
            println!("validation subjects {:?}: {} frames (identity from each neutral)", c.held_out_subjects, c.frames);
            println!("model (n_id {}, n_exp {}): mean vertex error {:.4} {}", m.n_id(), m.n_exp(), c.model_error, c.unit);
            println!("linear (PCA-{} identity + mean delta blendshapes, {} training subjects): {:.4} {}", c.identity_components, c.train_subjects, c.linear_error, c.unit);
            println!("ratio model / linear: {:.3}", c.model_error / c.linear_error);
            Ok(())
        }
        Command::Probe { mut files, split, bootstrap, seed, families, region, no_sweeps, device, json } => {
            let dataset_path = files.pop().expect("clap requires the dataset");
            let device = device.parse::<sdfm::device::DeviceChoice>()?.resolve()?;
            let dataset = sdfm::dataset::Dataset::open_in_memory(&dataset_path)?;
            let models = files.into_iter().map(|p| FaceModel::load(&p, device).map(|m| (p, m))).collect::<Result<Vec<_>>>()?;
            let truth = sdfm::eval::ground_truth_for(&dataset)?;
            let region = match (region, models.first()) {
                (Some(name), Some((path, m))) => Some(sdfm::eval::nonlinearity::Region::part(m, path, &name)?),
                (Some(name), None) => return Err(sdfm::Error::invalid("--region", name, "needs a model file: the region is one of its parts")),
                (None, _) => None,
            };
            let options = sdfm::eval::nonlinearity::ProbeOptions { bootstrap, seed, families, region };
            let report = {
                let bar = crate::progress_bar::Bar::new();
                sdfm::eval::nonlinearity::probe_models(&dataset, &models, &split, truth.as_deref(), &options, &bar)?
            };
            // Beside the figures: what each model does to the mesh over [−1, 2] slider sweeps.
            let subjects = sdfm::eval::nonlinearity::split_subjects(&dataset, &split)?;
            let sweeps = if no_sweeps { None } else { Some(sdfm::eval::sweep_quality::sweep_quality(&dataset, &models, &subjects, truth.as_deref())?) };
            if json {
                let mut value = serde_json::to_value(&report).expect("serialises");
                if let Some(sweeps) = &sweeps {
                    value["sweep_quality"] = serde_json::to_value(sweeps).expect("serialises");
                }
                println!("{}", serde_json::to_string_pretty(&value).expect("serialises"));
            } else {
                print!("{}", sdfm::eval::nonlinearity::markdown(&report));
                if let Some(sweeps) = &sweeps {
                    print!("{}", sdfm::eval::sweep_quality::markdown(sweeps));
                }
            }
            Ok(())
        }
        Command::Bench { vertices, expressions, widths, runs, device, json } => {
            let device = device.parse::<sdfm::device::DeviceChoice>()?.resolve()?;
            let report = sdfm::bench::model_decode::slider_decode(vertices, expressions, &widths, runs, device)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report).expect("serialises"));
                return Ok(());
            }
            println!("{} vertices, {} expressions, {}; read bandwidth {:.1} GB/s", vertices, expressions, report.device, report.read_bandwidth / 1e9);
            for r in &report.rows {
                println!(
                    "last width {:>4}: head {:>6.1} MB, floor {:>6.2} ms, geometry-only decode median {:>6.2} ms (best {:.2}), full decode with albedo {:>6.2} ms, ratio to floor {:.2}",
                    r.width,
                    r.head_bytes as f64 / 1e6,
                    r.floor_s * 1e3,
                    r.geometry.median_s * 1e3,
                    r.geometry.best_s * 1e3,
                    r.full.median_s * 1e3,
                    r.geometry.median_s / r.floor_s
                );
            }
            Ok(())
        }
    }
}
