//! `sdfm eval MODEL DATASET --out DIR`: the paper's claims as numbers and pictures, computed in
//! this run on the dataset's held-out subjects, written to DIR/report.md (+ report.json, PNGs).

use super::baselines::{Bilinear, LinearRig, PcaBlendshapes, Tucker};
use super::bootstrap::{self, Interval};
use super::compare::{self, GroundTruth, Network, OwnRig, Probe, ShapeModel};
use super::metrics::{self, ErrorStats};
use super::nonlinearity::{self, Candidate, NonlinearityReport};
use super::render::{self, View};
use super::shapes::{flat_positions, StaticShapes};
use crate::apps::fit::{fit_meshes, FitConfig};
use crate::apps::model_rig::ModelRig;
use crate::apps::rig::{decode_latents, FaceRig};
use crate::dataset::blendweight_fit::BlendshapeBasis;
use crate::dataset::Dataset;
use crate::model::FaceModel;
use crate::texture::quality::{self, QualityReport};
use crate::texture::sr_file::companion_of;
use crate::texture::pairs::{AlbedoPairs, DatasetPairs};
use crate::progress::{Progress, Silent};
use crate::{Error, Result};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use tch::Kind;

#[derive(Clone, Debug)]
pub struct EvalOptions {
    /// Identity latent sizes of the reconstruction sweep (paper Fig. 4 right).
    pub latent_sizes: Vec<usize>,
    /// Train a network for each latent size with this many epochs (None: no trained sweep).
    pub sweep_epochs: Option<usize>,
    /// Or read the sweep's networks from this folder (`*.sdfm` files; n_id from each file).
    pub sweep_models: Option<PathBuf>,
    /// The expression swept over [-1, 2]; default smile (or the first expression).
    pub expression: Option<String>,
    /// Conflicting pairs for superposition; default mouth_left+mouth_right when present.
    pub pairs: Vec<(String, String)>,
    pub render_size: u32,
    pub device: crate::device::DeviceChoice,
    /// Other models reported beside the model in sections 1 and 6 (e.g. the paper's architecture
    /// trained on the same data: `sdfm eval MODEL DATASET --beside PAPER.sdfm`).
    pub beside: Vec<PathBuf>,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            latent_sizes: vec![4, 8, 16, 32, 64, 128],
            sweep_epochs: None,
            sweep_models: None,
            expression: None,
            pairs: Vec::new(),
            render_size: 256,
            device: crate::device::DeviceChoice::Auto,
            beside: Vec::new(),
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct SweepRow {
    pub n_id: usize,
    pub network: Option<ErrorStats>,
    pub pca: ErrorStats,
    pub multilinear: ErrorStats,
    /// Each model's mean error with its bootstrap 95 % interval over the held-out subjects.
    pub network_mean: Option<Interval>,
    pub pca_mean: Interval,
    pub multilinear_mean: Interval,
    /// The network's mean error minus PCA's at the same size, paired on the same resamples:
    /// below 0 throughout, the network's lead exceeds the subject-to-subject spread.
    pub network_minus_pca: Option<Interval>,
}

#[derive(Clone, Debug, Serialize)]
pub struct DynamicFit {
    pub frames: usize,
    pub subjects: String,
    pub linear_fit: ErrorStats,
    pub network_with_fitted_weights: ErrorStats,
    /// The network after optimising z_exp directly through the frozen decoder (its best fit).
    pub network_latent_fit: ErrorStats,
}

#[derive(Clone, Debug, Serialize)]
pub struct EvalSummary {
    pub model: String,
    pub dataset: String,
    pub unit: String,
    pub held_out_subjects: Vec<String>,
    pub reconstruction: Vec<compare::ModelError>,
    pub latent_sweep: Vec<SweepRow>,
    pub dynamic: Option<DynamicFit>,
    /// Section 5, when the model names a super-resolution network and the dataset has textures.
    pub albedo: Option<QualityReport>,
    pub extrapolation: Vec<Probe>,
    pub superposition: Vec<Probe>,
    pub identity_swap: Vec<compare::ModelError>,
    /// Section 6, when the dataset has a rig or held-out dynamic frames.
    pub nonlinearity: Option<NonlinearityReport>,
    pub figures: Vec<String>,
}

fn one_hot(e: usize, k: usize, w: f32) -> Vec<f32> {
    let mut b = vec![0.0; e];
    b[k] = w;
    b
}

fn stats_cell(s: &ErrorStats) -> String {
    format!("{:.3} / {:.3}", s.mean, s.p95)
}

/// What every section reads: the dataset's held-out subjects, the training subjects' shapes, the
/// model and those reported beside it, and the baselines at the model's identity size.
struct Inputs<'a> {
    dataset: &'a Dataset,
    options: &'a EvalOptions,
    truth: Option<&'a dyn GroundTruth>,
    out_dir: &'a Path,
    device: tch::Device,
    unit: crate::dataset::Unit,
    /// Subjects whose shapes training never fitted.
    test: Vec<u32>,
    train_shapes: StaticShapes,
    rig: &'a ModelRig,
    network: Network<'a>,
    beside: Vec<Network<'a>>,
    pca: PcaBlendshapes,
    tucker: Tucker,
}

impl Inputs<'_> {
    fn model(&self) -> &FaceModel {
        &self.rig.model
    }

    fn expressions(&self) -> usize {
        self.dataset.expression_count()
    }

    fn names(&self) -> &[String] {
        &self.dataset.meta().expressions
    }
}

/// What report.md says beside report.json's numbers (not written to report.json).
struct Notes {
    expressions: usize,
    model_n_id: usize,
    /// Section 1: each reconstruction row's mean over subjects and its difference to PCA (None
    /// on PCA's own row).
    reconstruction_means: Vec<(Interval, Option<Interval>)>,
    /// Section 3: the swept expression and the probed subject; whether the rig is the truth.
    swept_expression: String,
    probe_subject: String,
    has_truth: bool,
    /// Section 4: whether two held-out identities were interpolated.
    interpolated: bool,
    /// Section 5: why there are no albedo numbers; the dataset's texture side.
    no_albedo_because: &'static str,
    texture_size: usize,
}

/// Runs every section and writes the report into `out_dir`.
pub fn evaluate(
    model_path: &Path,
    dataset: &Dataset,
    out_dir: &Path,
    options: &EvalOptions,
    truth: Option<&dyn GroundTruth>,
    progress: &dyn Progress,
) -> Result<EvalSummary> {
    std::fs::create_dir_all(out_dir).map_err(|e| Error::io(out_dir, e))?;
    let device = options.device.resolve()?;
    // One load: the rig view (weights frozen, differentiable codes) serves the latent fit, the
    // model itself everything else.
    let rig = ModelRig::new(FaceModel::load(model_path, device)?);
    super::check_model_matches(&rig.model, model_path, dataset)?;
    let test = held_out_subjects(dataset)?;
    let beside_models = options.beside.iter().map(|p| FaceModel::load(p, device).and_then(|m| super::check_model_matches(&m, p, dataset).map(|_| m))).collect::<Result<Vec<_>>>()?;
    let inputs = Inputs::new(dataset, options, truth, out_dir, device, &rig, test, &beside_models)?;
    let mut figures = Vec::new();
    let (reconstruction, latent_sweep, reconstruction_means) = reconstruction_section(&inputs, &mut figures, progress)?;
    progress.start("dynamic", 1);
    let dynamic = dynamic_fit(dataset, &rig, &inputs.test, out_dir, options.render_size, &mut figures)?;
    progress.advance(1);
    let probes = probe_section(&inputs, &mut figures, progress)?;
    progress.start("disentanglement", 1);
    let identity_swap = identity_swap(dataset, &inputs.network, &inputs.test, truth, inputs.unit)?;
    let interpolated = identity_interpolation(&inputs, probes.expression, &mut figures)?;
    progress.advance(1);
    let albedo = albedo_quality(model_path, inputs.model(), dataset, device, out_dir, &mut figures)?;
    let nonlinearity = nonlinearity_section(&inputs, progress)?;
    let notes = Notes {
        expressions: inputs.expressions(),
        model_n_id: inputs.model().n_id(),
        reconstruction_means,
        swept_expression: inputs.names()[probes.expression].clone(),
        probe_subject: dataset.meta().subjects[probes.subject as usize].clone(),
        has_truth: truth.is_some(),
        interpolated,
        no_albedo_because: no_albedo_because(inputs.model()),
        texture_size: dataset.texture_size().unwrap_or(0),
    };
    let summary = EvalSummary {
        model: model_path.display().to_string(),
        dataset: dataset.path().display().to_string(),
        unit: inputs.unit.report_name().to_string(),
        held_out_subjects: inputs.test.iter().map(|&s| dataset.meta().subjects[s as usize].clone()).collect(),
        reconstruction,
        latent_sweep,
        dynamic,
        albedo,
        extrapolation: probes.extrapolation,
        superposition: probes.superposition,
        identity_swap,
        nonlinearity,
        figures,
    };
    crate::io::write_atomic_bytes(&out_dir.join("report.json"), serde_json::to_string_pretty(&summary).expect("serialises").as_bytes())?;
    crate::io::write_atomic_bytes(&out_dir.join("report.md"), markdown(&summary, &notes).as_bytes())?;
    Ok(summary)
}

impl<'a> Inputs<'a> {
    #[allow(clippy::too_many_arguments)]
    fn new(dataset: &'a Dataset, options: &'a EvalOptions, truth: Option<&'a dyn GroundTruth>, out_dir: &'a Path, device: tch::Device, rig: &'a ModelRig, test: Vec<u32>, beside_models: &'a [FaceModel]) -> Result<Self> {
        let model = &rig.model;
        let train_shapes = StaticShapes::from_dataset(dataset, &dataset.meta().splits.train)?;
        let network = Network { model, label: format!("network (n_id {})", model.n_id()) };
        let beside = beside_models.iter().zip(&options.beside).map(|(m, p)| Network { model: m, label: p.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned()) }).collect();
        let pca = PcaBlendshapes::fit(&train_shapes.data, model.n_id())?;
        let tucker = Tucker::fit(&train_shapes.data, model.n_id(), dataset.expression_count() + 1)?;
        Ok(Inputs { dataset, options, truth, out_dir, device, unit: dataset.meta().unit, test, train_shapes, rig, network, beside, pca, tucker })
    }
}

/// Subjects whose shapes training never fitted (test and validation); an error unless there are
/// some, and at least two training subjects for the baselines.
fn held_out_subjects(dataset: &Dataset) -> Result<Vec<u32>> {
    let test = nonlinearity::split_subjects(dataset, "held-out")?;
    if test.is_empty() || dataset.meta().splits.train.len() < 2 {
        return Err(Error::format(dataset.path(), Some("metadata 'splits'".into()), "needs held-out (test or validation) subjects and at least two training subjects"));
    }
    Ok(test)
}

/// Section 1: reconstruction of held-out static expressions by every model, the latent-size
/// sweep (paper Fig. 4 right) and its chart; with each row's mean over subjects for report.md.
#[allow(clippy::type_complexity)]
fn reconstruction_section(inputs: &Inputs, figures: &mut Vec<String>, progress: &dyn Progress) -> Result<(Vec<compare::ModelError>, Vec<SweepRow>, Vec<(Interval, Option<Interval>)>)> {
    let (dataset, test, options) = (inputs.dataset, &inputs.test, inputs.options);
    progress.start("reconstruction", options.latent_sizes.len() as u64 + 1);
    let mut compared: Vec<&dyn ShapeModel> = vec![&inputs.network];
    compared.extend(inputs.beside.iter().map(|n| n as &dyn ShapeModel));
    compared.extend([&inputs.pca as &dyn ShapeModel, &inputs.tucker]);
    let reconstruction = compare::static_reconstruction(dataset, test, &compared)?;
    progress.advance(1);
    let sweep_networks = sweep_networks(dataset, inputs.model(), options, inputs.device, progress)?;
    // One set of subject resamples for every row and model, so differences pair.
    let resamples = bootstrap::resamples(test.len(), bootstrap::BOOTSTRAP, 0);
    let mut latent_sweep = Vec::new();
    for &k in &options.latent_sizes {
        latent_sweep.push(sweep_row(inputs, k, &sweep_networks, &resamples)?);
        progress.advance(1);
    }
    let means: Vec<&[f32]> = reconstruction.iter().map(|r| r.subject_means.as_slice()).collect();
    let pca_row = compared.len() - 2;
    let row_means = (0..reconstruction.len()).map(|i| (bootstrap::mean_interval(&resamples, &means, i, None), (i != pca_row).then(|| bootstrap::mean_interval(&resamples, &means, i, Some(pca_row))))).collect();
    latent_size_chart(inputs, &latent_sweep, &reconstruction)?;
    figures.push("latent_size.png".to_string());
    Ok((reconstruction, latent_sweep, row_means))
}

/// One row of the latent-size sweep: PCA and the multilinear model with `k` identity
/// components, and the sweep's network of that size when there is one.
fn sweep_row(inputs: &Inputs, k: usize, sweep_networks: &[FaceModel], resamples: &[Vec<usize>]) -> Result<SweepRow> {
    let (dataset, test) = (inputs.dataset, &inputs.test);
    let pca_k = PcaBlendshapes::fit(&inputs.train_shapes.data, k)?;
    let tucker_k = Tucker::fit(&inputs.train_shapes.data, k, inputs.expressions() + 1)?;
    let r = compare::static_reconstruction(dataset, test, &[&pca_k, &tucker_k])?;
    let net = match sweep_networks.iter().find(|m| m.n_id() == k) {
        Some(m) => compare::static_reconstruction(dataset, test, &[&Network { model: m, label: String::new() }])?.pop(),
        None => None,
    };
    let means: Vec<&[f32]> = [&r[0], &r[1]].into_iter().chain(&net).map(|m| m.subject_means.as_slice()).collect();
    Ok(SweepRow {
        n_id: k,
        network: net.as_ref().map(|n| n.error),
        pca: r[0].error,
        multilinear: r[1].error,
        network_mean: net.as_ref().map(|_| bootstrap::mean_interval(resamples, &means, 2, None)),
        pca_mean: bootstrap::mean_interval(resamples, &means, 0, None),
        multilinear_mean: bootstrap::mean_interval(resamples, &means, 1, None),
        network_minus_pca: net.as_ref().map(|_| bootstrap::mean_interval(resamples, &means, 2, Some(0))),
    })
}

/// latent_size.png: the baselines against identity latent size, with the sweep's networks or,
/// without a sweep, the model itself as one point.
fn latent_size_chart(inputs: &Inputs, latent_sweep: &[SweepRow], reconstruction: &[compare::ModelError]) -> Result<()> {
    let mut series = vec![
        super::plot::Series { name: "PCA + delta blendshapes".into(), points: latent_sweep.iter().map(|r| (r.n_id as f32, r.pca.mean)).collect() },
        super::plot::Series { name: "multilinear".into(), points: latent_sweep.iter().map(|r| (r.n_id as f32, r.multilinear.mean)).collect() },
    ];
    let net_points: Vec<(f32, f32)> = latent_sweep.iter().filter_map(|r| r.network.map(|n| (r.n_id as f32, n.mean))).collect();
    if net_points.is_empty() {
        series.push(super::plot::Series { name: "network (this model)".into(), points: vec![(inputs.model().n_id() as f32, reconstruction[0].error.mean)] });
    } else {
        series.insert(0, super::plot::Series { name: "network".into(), points: net_points });
    }
    super::plot::line_chart(&inputs.out_dir.join("latent_size.png"), "Held-out reconstruction vs identity latent size", "n_id", &format!("mean error ({})", inputs.unit.report_name()), &series, true)
}

/// Section 3's results: the sweep of one expression and the conflicting pairs on one held-out
/// subject, and which expression and subject they were.
struct ProbeSection {
    extrapolation: Vec<Probe>,
    superposition: Vec<Probe>,
    expression: usize,
    subject: u32,
}

/// Section 3: extrapolation (one expression swept over [-1, 2]) and superposition (conflicting
/// pairs at full weight) on the first held-out subject, with their render sheets.
fn probe_section(inputs: &Inputs, figures: &mut Vec<String>, progress: &dyn Progress) -> Result<ProbeSection> {
    let (dataset, options, names, e) = (inputs.dataset, inputs.options, inputs.names(), inputs.expressions());
    progress.start("extrapolation", 2);
    let subject = inputs.test[0];
    let own_rig = OwnRig { rig: LinearRig::from_static_shapes(&StaticShapes::from_dataset(dataset, &[subject])?.data.get(0))? };
    let models: [&dyn ShapeModel; 3] = [&inputs.network, &own_rig, &inputs.pca];
    let k = swept_expression(names, options.expression.as_deref())?;
    let sweep: Vec<(String, Vec<f32>)> = [-1.0f32, -0.5, 0.0, 0.5, 1.0, 1.5, 2.0].iter().map(|&w| (format!("{} {w:+.1}", names[k]), one_hot(e, k, w))).collect();
    let (extrapolation, shapes) = compare::probe(dataset, subject, &sweep, &models, inputs.truth, inputs.unit)?;
    let view = subject_view(dataset, subject);
    save_sheet(inputs, "extrapolation.png", &shapes, sweep.len(), view, figures)?;
    progress.advance(1);
    let combos = conflicting_pairs(names, &options.pairs)?;
    let (superposition, combo_shapes) = if combos.is_empty() { (Vec::new(), Vec::new()) } else { compare::probe(dataset, subject, &combos, &models, inputs.truth, inputs.unit)? };
    if !combo_shapes.is_empty() {
        save_sheet(inputs, "superposition.png", &combo_shapes, combos.len(), view, figures)?;
    }
    progress.advance(1);
    Ok(ProbeSection { extrapolation, superposition, expression: k, subject })
}

/// The expression sections 3 and 4 sweep: the one asked for, else smile, else the first.
fn swept_expression(names: &[String], asked: Option<&str>) -> Result<usize> {
    Ok(asked
        .map(|x| names.iter().position(|n| n == x).ok_or_else(|| Error::invalid("expression", x, format!("not among {names:?}"))))
        .transpose()?
        .or_else(|| names.iter().position(|n| n == "smile"))
        .unwrap_or(0))
}

/// The superposition probes: the pairs asked for, else the built-in database's conflicting
/// pairs present in `names`, else the first two expressions; each at full weight together.
fn conflicting_pairs(names: &[String], asked: &[(String, String)]) -> Result<Vec<(String, Vec<f32>)>> {
    let mut pairs = asked.to_vec();
    if pairs.is_empty() {
        for (a, b) in [("mouth_left", "mouth_right"), ("smile", "frown"), ("jaw_open", "lips_press")] {
            if names.iter().any(|n| n == a) && names.iter().any(|n| n == b) {
                pairs.push((a.into(), b.into()));
            }
        }
        if pairs.is_empty() && names.len() >= 2 {
            pairs.push((names[0].clone(), names[1].clone()));
        }
    }
    let mut combos = Vec::new();
    for (a, b) in &pairs {
        let ia = names.iter().position(|n| n == a).ok_or_else(|| Error::invalid("pair", a, "unknown expression"))?;
        let ib = names.iter().position(|n| n == b).ok_or_else(|| Error::invalid("pair", b, "unknown expression"))?;
        let mut w = vec![0.0; names.len()];
        w[ia] = 1.0;
        w[ib] = 1.0;
        combos.push((format!("{a} + {b}"), w));
    }
    Ok(combos)
}

/// The camera every render of `subject` shares: framed on its neutral.
fn subject_view(dataset: &Dataset, subject: u32) -> View {
    View::fit(&flat_positions(dataset, dataset.neutral_of(subject).unwrap_or(0)))
}

/// A render sheet of the first two models' shapes (network above, linear rig below), `columns`
/// wide, saved as `name` in the report folder.
fn save_sheet(inputs: &Inputs, name: &str, shapes: &[Vec<Vec<f32>>], columns: usize, view: View, figures: &mut Vec<String>) -> Result<()> {
    let tiles: Vec<_> = shapes.iter().take(2).flat_map(|m| m.iter().map(|s| render::render(s, inputs.dataset.triangles(), None, view, inputs.options.render_size / 2))).collect();
    render::save_png(&inputs.out_dir.join(name), &render::sheet(&tiles, columns))?;
    figures.push(name.to_string());
    Ok(())
}

/// Section 4's figure: the identity code interpolated between the first two held-out subjects,
/// at neutral and at the swept expression; false when there are fewer than two.
fn identity_interpolation(inputs: &Inputs, expression: usize, figures: &mut Vec<String>) -> Result<bool> {
    let (dataset, test, model, e) = (inputs.dataset, &inputs.test, inputs.model(), inputs.expressions());
    if test.len() < 2 {
        return Ok(false);
    }
    let a = model.encode_identity(&flat_positions(dataset, dataset.neutral_of(test[0]).unwrap_or(0)), None)?;
    let b = model.encode_identity(&flat_positions(dataset, dataset.neutral_of(test[1]).unwrap_or(0)), None)?;
    let view = subject_view(dataset, test[0]);
    let steps = 5;
    let mut tiles = Vec::new();
    for weights in [vec![0.0; e], one_hot(e, expression, 1.0)] {
        for s in 0..steps {
            let t = s as f32 / (steps - 1) as f32;
            let z: Vec<f32> = a.iter().zip(&b).map(|(x, y)| x * (1.0 - t) + y * t).collect();
            let v = model.decode_blendweights(&z, &weights)?.vertices;
            tiles.push(render::render(&v, dataset.triangles(), None, view, inputs.options.render_size / 2));
        }
    }
    render::save_png(&inputs.out_dir.join("identity_interpolation.png"), &render::sheet(&tiles, steps))?;
    figures.push("identity_interpolation.png".to_string());
    Ok(true)
}

/// Why section 5 has no numbers, when it has none.
fn no_albedo_because(model: &FaceModel) -> &'static str {
    if !model.has_albedo() {
        "The model has no albedo."
    } else if model.meta.super_resolution.is_none() {
        "The model decodes per-vertex albedo but names no super-resolution network: run `sdfm train-albedo DATASET --model MODEL --out SR`, then evaluate again for PSNR and high-frequency energy against bilinear upsampling."
    } else {
        "The dataset has no textures to compare the super-resolved albedo with."
    }
}

/// Section 6: expression deltas and the non-additive part on the held-out subjects, for the
/// model, those beside it, its closed-form start and the linear baselines; None when nothing
/// has a known answer beyond the static shapes (no rig, no held-out dynamic frames).
fn nonlinearity_section(inputs: &Inputs, progress: &dyn Progress) -> Result<Option<NonlinearityReport>> {
    let (dataset, test, model) = (inputs.dataset, &inputs.test, inputs.model());
    let has_frames = (0..dataset.sample_count()).any(|i| !dataset.is_static(i) && test.contains(&dataset.subject(i)));
    if inputs.truth.is_none() && !has_frames {
        return Ok(None);
    }
    let start = nonlinearity::closed_form_start(model, dataset)?;
    let start_network = start.as_ref().map(|m| Network { model: m, label: "its closed-form start".into() });
    let bilinear = Bilinear::fit(&inputs.train_shapes.data, model.n_id())?;
    let mut candidates = vec![Candidate::Model(&inputs.network)];
    candidates.extend(inputs.beside.iter().map(|n| Candidate::Model(n as &dyn ShapeModel)));
    candidates.extend(start_network.as_ref().map(|n| Candidate::Model(n as &dyn ShapeModel)));
    candidates.extend([Candidate::Model(&inputs.pca), Candidate::Model(&bilinear), Candidate::OwnRig]);
    Ok(Some(nonlinearity::measure(dataset, "held-out", test, &candidates, inputs.truth, &nonlinearity::ProbeOptions::default(), progress)?))
}

/// report.md: every section's tables, text and figure links, from the summary and the notes.
fn markdown(summary: &EvalSummary, notes: &Notes) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# sdfm evaluation\n\nModel `{}` on dataset `{}`; errors are per-vertex Euclidean distances in {} (mean / 95th percentile) on {} held-out subjects never seen in training; every number was computed by this run of `sdfm eval`.\n", summary.model, summary.dataset, summary.unit, summary.held_out_subjects.len());
    reconstruction_markdown(&mut md, summary, notes);
    dynamic_markdown(&mut md, summary, notes);
    probes_markdown(&mut md, summary, notes);
    disentanglement_markdown(&mut md, summary, notes);
    albedo_markdown(&mut md, summary, notes);
    let _ = writeln!(md, "## 6. Nonlinearity\n");
    match &summary.nonlinearity {
        Some(report) => {
            let _ = writeln!(md, "{}", nonlinearity::markdown(report));
        }
        None => {
            let _ = writeln!(md, "The dataset has no ground-truth rig and its held-out subjects have no dynamic frames, so no expression has a known answer beyond the static shapes.\n");
        }
    }
    md
}

fn reconstruction_markdown(md: &mut String, summary: &EvalSummary, notes: &Notes) {
    let (e, u) = (notes.expressions, &summary.unit);
    let _ = writeln!(
        md,
        "## 1. Reconstruction of held-out identities\n\nIdentity from each held-out subject's neutral alone; all {e} static expressions. Mean over subjects: value [bootstrap 95 % interval over the {} subjects, {} resamples, seed 0; the same resamples for every model and size, so the difference to PCA is paired].\n\n| model | mean / p95 ({u}) | mean over subjects | minus PCA + delta blendshapes |\n|---|---|---|---|",
        summary.held_out_subjects.len(),
        bootstrap::BOOTSTRAP,
    );
    for (r, (mean, minus)) in summary.reconstruction.iter().zip(&notes.reconstruction_means) {
        let minus = minus.map_or("–".to_string(), |i| i.cell(4));
        let _ = writeln!(md, "| {} | {} | {} | {minus} |", r.model, stats_cell(&r.error), mean.cell(4));
    }
    let _ = writeln!(md, "\n### Against latent size (paper Fig. 4 right)\n\nMean / p95 ({u}); then the mean over subjects with its interval, and the network minus PCA at the same size (below 0: the network is better).\n\n| n_id | network | PCA + delta blendshapes | multilinear | network, mean over subjects | PCA, mean over subjects | network minus PCA |\n|---|---|---|---|---|---|---|");
    for r in &summary.latent_sweep {
        let net = r.network.as_ref().map_or("–".to_string(), stats_cell);
        let net_mean = r.network_mean.map_or("–".to_string(), |i| i.cell(4));
        let minus = r.network_minus_pca.map_or("–".to_string(), |i| i.cell(4));
        let _ = writeln!(md, "| {} | {} | {} | {} | {net_mean} | {} | {minus} |", r.n_id, net, stats_cell(&r.pca), stats_cell(&r.multilinear), r.pca_mean.cell(4));
    }
    if summary.latent_sweep.iter().all(|r| r.network.is_none()) {
        let _ = writeln!(md, "\nNo network sweep in this run (`--sweep-epochs N` trains one per size, `--sweep-models DIR` reads them); the model itself: n_id {} → {:.3}.", notes.model_n_id, summary.reconstruction[0].error.mean);
    }
    let _ = writeln!(md, "\n![reconstruction vs latent size](latent_size.png)\n");
}

fn dynamic_markdown(md: &mut String, summary: &EvalSummary, notes: &Notes) {
    let _ = writeln!(md, "## 2. Fitting dynamic performances (paper Fig. 5c)\n");
    match &summary.dynamic {
        Some(d) => {
            let _ = writeln!(md, "{} dynamic frames of {}. The linear fit uses each subject's own {} static shapes (least squares, weights bounded to [0, 1] like the sliders); the network gets those fitted blendweights and the identity from the neutral; then z_exp is optimised directly through the frozen decoder, starting from E_exp of those weights (`apps::fit`).\n\n| method | mean / p95 ({}) |\n|---|---|\n| linear blendshape fit | {} |\n| network, fitted blendweights | {} |\n| network, z_exp optimised | {} |\n\n![error heat maps on one frame: linear fit, network at the fitted weights, network with z_exp optimised; 0 = blue, the largest 95th percentile = red](dynamic_heatmap.png)\n", d.frames, d.subjects, notes.expressions, summary.unit, stats_cell(&d.linear_fit), stats_cell(&d.network_with_fitted_weights), stats_cell(&d.network_latent_fit));
        }
        None => {
            let _ = writeln!(md, "The dataset has no dynamic frames.\n");
        }
    }
}

fn probes_markdown(md: &mut String, summary: &EvalSummary, notes: &Notes) {
    let _ = writeln!(md, "## 3. Extrapolation and superposition (paper Fig. 5a/b)\n\nHeld-out subject `{}`. Error against the ground-truth rig {}; mesh quality relative to the subject's neutral: edge strain (mean |l/l₀ − 1|), flipped triangles, self-intersecting triangle pairs.\n", notes.probe_subject, if notes.has_truth { "(the built-in database's rig evaluates any blendweights)" } else { "is not available for this dataset (no rig), so only quality is reported" });
    write_probe_table(md, &summary.extrapolation, &summary.unit);
    let _ = writeln!(md, "\n![sweep of {} over [-1, 2]: network (top), linear rig (bottom)](extrapolation.png)\n", notes.swept_expression);
    if !summary.superposition.is_empty() {
        write_probe_table(md, &summary.superposition, &summary.unit);
        let _ = writeln!(md, "\n![superposition: network (top), linear rig (bottom)](superposition.png)\n");
    }
}

fn disentanglement_markdown(md: &mut String, summary: &EvalSummary, notes: &Notes) {
    let swap_text = if notes.has_truth {
        "With blendweights fixed, each held-out identity's code (from its neutral; at most 16 identities) is decoded with every distinct blendweight vector of the held-out samples, its own and the other subjects'; error against that identity's ground truth from the rig."
    } else {
        "Without a ground-truth rig only each identity's own samples have a known answer: each held-out identity's code (from its neutral) decoded with the blendweights of its own static and dynamic samples."
    };
    let _ = writeln!(md, "## 4. Disentanglement and retargeting\n\n{swap_text}\n\n| model | mean / p95 ({}) |\n|---|---|", summary.unit);
    for r in &summary.identity_swap {
        let _ = writeln!(md, "| {} | {} |", r.model, stats_cell(&r.error));
    }
    if notes.interpolated {
        let _ = writeln!(md, "\n![identity interpolation between two held-out subjects, neutral (top) and {} (bottom)](identity_interpolation.png)\n", notes.swept_expression);
    }
}

fn albedo_markdown(md: &mut String, summary: &EvalSummary, notes: &Notes) {
    let _ = writeln!(md, "## 5. Albedo\n");
    match &summary.albedo {
        Some(q) => {
            let _ = writeln!(
                md,
                "The super-resolution network named by the model, on {} held-out textured samples (their low-resolution per-vertex albedo in, the dataset's {t}² texture as the answer; over the texels the UV layout covers):\n\n| | super-resolved | bilinear | ground truth |\n|---|---|---|---|\n| PSNR (dB) | {:.2} | {:.2} | |\n| high-frequency energy | {:.3e} | {:.3e} | {:.3e} |\n\n{}\n",
                q.samples.len(),
                q.psnr_sr,
                q.psnr_bilinear,
                q.hf_sr,
                q.hf_bilinear,
                q.hf_truth,
                q.crops.iter().map(|c| format!("![bilinear | super-resolved | ground truth]({})", c.display())).collect::<Vec<_>>().join("\n"),
                t = notes.texture_size,
            );
        }
        None => {
            let _ = writeln!(md, "{}\n", notes.no_albedo_because);
        }
    }
}

fn write_probe_table(md: &mut String, probes: &[Probe], unit: &str) {
    let _ = writeln!(md, "| weights | model | error mean / p95 ({unit}) | edge strain | flipped | self-intersections |\n|---|---|---|---|---|---|");
    for p in probes {
        let err = p.error.as_ref().map_or("–".to_string(), stats_cell);
        let _ = writeln!(md, "| {} | {} | {} | {:.4} | {} | {} |", p.label, p.model, err, p.quality.edge_strain, p.quality.flipped, p.quality.self_intersections);
    }
}

fn sweep_networks(dataset: &Dataset, model: &FaceModel, options: &EvalOptions, device: tch::Device, progress: &dyn Progress) -> Result<Vec<FaceModel>> {
    let mut out = Vec::new();
    if let Some(dir) = &options.sweep_models {
        let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
        let mut paths: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "sdfm")).collect();
        paths.sort();
        for p in paths {
            out.push(FaceModel::load(&p, device)?);
        }
    } else if let Some(epochs) = options.sweep_epochs {
        for &k in &options.latent_sizes {
            progress.message(&format!("training the n_id = {k} network of the sweep ({epochs} epochs)"));
            let mut config = model.meta.config();
            config.architecture.n_id = k;
            (config.training.epochs, config.training.device) = (epochs, options.device);
            let opts = crate::train::geometry::TrainOptions::new(config)?;
            out.push(crate::train::geometry::train(dataset, &opts, &crate::progress::Silent)?.0);
        }
    }
    Ok(out)
}

/// Frames of dynamic sequences (held-out subjects when they have some, else all subjects):
/// the subject's own linear rig fitted by least squares vs the network on the fitted weights.
fn dynamic_fit(dataset: &Dataset, rig: &ModelRig, test: &[u32], out_dir: &Path, size: u32, figures: &mut Vec<String>) -> Result<Option<DynamicFit>> {
    let dynamic_of = |subjects: &[u32]| -> Vec<usize> { (0..dataset.sample_count()).filter(|&i| !dataset.is_static(i) && subjects.contains(&dataset.subject(i))).collect() };
    let mut frames = dynamic_of(test);
    let mut label = format!("{} held-out subjects", test.len());
    if frames.is_empty() {
        let all: Vec<u32> = (0..dataset.meta().subjects.len() as u32).collect();
        frames = dynamic_of(&all);
        label = "the subjects that have performances (not held out: the dataset has none held out)".into();
    }
    if frames.is_empty() {
        return Ok(None);
    }
    let e = dataset.expression_count();
    let (mut linear, mut net, mut latent) = (Vec::new(), Vec::new(), Vec::new());
    let mut first: Option<(Vec<f32>, [Vec<f32>; 3])> = None;
    let latent_config = FitConfig { refine_steps: 0, optimize_latent: true, ..FitConfig::default() };
    let mut subjects: Vec<u32> = frames.iter().map(|&i| dataset.subject(i)).collect();
    subjects.dedup();
    for s in subjects {
        let shapes = StaticShapes::from_dataset(dataset, &[s])?;
        let flat: Vec<f32> = Vec::<f32>::try_from(shapes.data.get(0).to_kind(Kind::Float).view([-1]))?;
        let d = dataset.vertex_count() * 3;
        let neutral: &[[f32; 3]] = bytemuck::cast_slice(&flat[..d]);
        let deltas: Vec<Vec<[f32; 3]>> = (1..=e).map(|k| flat[k * d..(k + 1) * d].chunks_exact(3).zip(neutral).map(|(p, n)| [p[0] - n[0], p[1] - n[1], p[2] - n[2]]).collect()).collect();
        let delta_refs: Vec<&[[f32; 3]]> = deltas.iter().map(Vec::as_slice).collect();
        let basis = BlendshapeBasis::new(neutral, &delta_refs)?;
        let model = &rig.model;
        let z_id = model.encode_identity(&flat[..d], None)?;
        let own: Vec<usize> = frames.iter().copied().filter(|&i| dataset.subject(i) == s).collect();
        let truths: Vec<Vec<f32>> = own.iter().map(|&i| dataset.positions(i).iter().flatten().copied().collect()).collect();
        let frame_numbers: Vec<i64> = own.iter().map(|&i| dataset.frame(i).map_or(i as i64, i64::from)).collect();
        let z_id_rig = tch::Tensor::from_slice(&z_id).to_device(rig.device());
        let latent_fit = fit_meshes(rig, &z_id_rig, None, &truths, &frame_numbers, &latent_config, &Silent)?;
        let z_exp: Vec<f32> = latent_fit.z_exp.unwrap_or_default().concat();
        let latent_vertices = decode_latents(rig, &z_id_rig, &z_exp)?;
        for (k, truth) in truths.iter().enumerate() {
            let frame: &[[f32; 3]] = bytemuck::cast_slice(truth);
            // Bounded like an animator's sliders (and the dataset's own fit): unbounded least
            // squares buys its residual with weights far outside what the network ever saw.
            let (w, _) = basis.fit(frame, true)?;
            let lin: Vec<f32> = (0..d).map(|c| flat[c] + (0..e).map(|j| w[j] * delta_refs[j][c / 3][c % 3]).sum::<f32>()).collect();
            let le = metrics::vertex_errors(&lin, truth);
            let nv = model.decode_blendweights(&z_id, &w)?.vertices;
            let ne = metrics::vertex_errors(&nv, truth);
            let ze = metrics::vertex_errors(&latent_vertices[k * d..(k + 1) * d], truth);
            if first.is_none() {
                first = Some((truth.clone(), [le.clone(), ne.clone(), ze.clone()]));
            }
            linear.extend(le);
            net.extend(ne);
            latent.extend(ze);
        }
    }
    let unit = dataset.meta().unit;
    let linear_fit = ErrorStats::of(&linear, unit);
    if let Some((truth, maps)) = first {
        // One scale for every map (0 = blue, the largest 95th percentile = red), as in the paper.
        let p95 = |e: &[f32]| ErrorStats::of(e, crate::dataset::Unit::Unknown).p95;
        let max = maps.iter().map(|m| p95(m)).fold(1e-9, f32::max);
        let view = View::fit(&truth);
        let tiles: Vec<_> = maps.iter().map(|m| render::render(&truth, dataset.triangles(), Some(&render::heat_colors(m, max)), view, size)).collect();
        render::save_png(&out_dir.join("dynamic_heatmap.png"), &render::sheet(&tiles, 3))?;
        figures.push("dynamic_heatmap.png".to_string());
    }
    Ok(Some(DynamicFit { frames: frames.len(), subjects: label, linear_fit, network_with_fitted_weights: ErrorStats::of(&net, unit), network_latent_fit: ErrorStats::of(&latent, unit) }))
}

/// How many held-out textures section 5 evaluates (each is a full-size super-resolution pass).
const ALBEDO_PAIRS: usize = 8;

/// Section 5: the model's super-resolution companion against bilinear upsampling on held-out
/// textures, with side-by-side crops; `None` when there is nothing to compare.
fn albedo_quality(model_path: &Path, model: &FaceModel, dataset: &Dataset, device: tch::Device, out_dir: &Path, figures: &mut Vec<String>) -> Result<Option<QualityReport>> {
    if !model.has_albedo() || model.meta.super_resolution.is_none() || dataset.texture_size().is_none() || !dataset.has_albedo() {
        return Ok(None);
    }
    let sr = companion_of(model_path, device)?;
    let pairs = DatasetPairs::test_else_validation(dataset)?;
    let indices: Vec<usize> = (0..pairs.len().min(ALBEDO_PAIRS)).collect();
    if indices.is_empty() {
        return Ok(None);
    }
    let crops = out_dir.join("albedo_crops");
    std::fs::create_dir_all(&crops).map_err(|e| Error::io(&crops, e))?;
    let mut q = quality::evaluate(&sr, &pairs, &indices, &pairs.layout()?, Some(&crops), 128, &Silent)?;
    // Paths in the report are relative to it.
    for c in &mut q.crops {
        if let Ok(rel) = c.strip_prefix(out_dir) {
            *c = rel.to_path_buf();
        }
    }
    figures.extend(q.crops.iter().map(|c| c.display().to_string()));
    Ok(Some(q))
}

/// Every held-out identity decoded with the blendweights of every held-out sample (static and
/// dynamic) of all held-out subjects; ground truth from the rig when known, else only the
/// subject's own samples count.
/// Target identities of the identity swap.
const SWAP_IDENTITIES: usize = 16;

fn identity_swap(dataset: &Dataset, network: &Network, test: &[u32], truth: Option<&dyn GroundTruth>, unit: crate::dataset::Unit) -> Result<Vec<compare::ModelError>> {
    let mut errors = Vec::new();
    let samples: Vec<usize> = (0..dataset.sample_count()).filter(|&i| test.contains(&dataset.subject(i))).collect();
    // The static expressions repeat for every subject: each distinct vector once, and a bounded
    // number of target identities, so the cost does not grow with the square of the subjects.
    let mut distinct: Vec<&[f32]> = Vec::new();
    for &i in &samples {
        let b = dataset.blendweights(i);
        if !distinct.iter().any(|d| d == &b) {
            distinct.push(b);
        }
    }
    for &target in test.iter().take(SWAP_IDENTITIES) {
        let neutral = flat_positions(dataset, dataset.neutral_of(target).unwrap_or(0));
        let z = network.model.encode_identity(&neutral, None)?;
        match truth {
            Some(t) => {
                let b: Vec<f32> = distinct.concat();
                let pred = network.model.decode_blendweights(&z, &b)?.vertices;
                errors.extend(metrics::vertex_errors(&pred, &t.shapes(target, &b)?));
            }
            None => {
                for &i in samples.iter().filter(|&&i| dataset.subject(i) == target) {
                    let pred = network.model.decode_blendweights(&z, dataset.blendweights(i))?.vertices;
                    errors.extend(metrics::vertex_errors(&pred, &flat_positions(dataset, i)));
                }
            }
        }
    }
    Ok(vec![compare::ModelError { model: network.name(), error: ErrorStats::of(&errors, unit), subject_means: Vec::new() }])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The built-in database as small as it goes (8 subjects of 500 vertices, two with
    /// performances; `seed` picks them) and a tiny model trained on it, saved as `dir/tiny.sdfm`.
    fn tiny_database_and_model(dir: &Path, seed: u64) -> (Dataset, PathBuf, crate::train::geometry::TrainOptions) {
        let data = dir.join("tiny.sdfmdata");
        let synth = crate::synth::SynthConfig { subjects: 8, vertices: 500, texture_size: 0, seed, dynamic_subjects: 2, frames_per_subject: 6, ..Default::default() };
        crate::synth::generate(&synth, &data, &crate::progress::Silent).unwrap();
        let dataset = Dataset::open(&data).unwrap();
        let config = crate::model::Config { architecture: crate::model::Architecture { n_id: 4, n_exp: 8, decoder_widths: vec![32, 32], ..Default::default() }, training: crate::model::Training { epochs: 3, batch_size: 8, device: crate::device::DeviceChoice::Cpu, ..Default::default() } };
        let opts = crate::train::geometry::TrainOptions::new(config).unwrap();
        let (model, _) = crate::train::geometry::train(&dataset, &opts, &crate::progress::Silent).unwrap();
        let model_path = dir.join("tiny.sdfm");
        model.save(&model_path).unwrap();
        (dataset, model_path, opts)
    }

    #[test]
    fn report_builds_on_a_tiny_dataset_with_every_section_and_figure() {
        let dir = tempfile::tempdir().unwrap();
        // The built-in database (its rig is the truth of section 6).
        let (dataset, model_path, opts) = tiny_database_and_model(dir.path(), 0);
        // The paper's architecture beside it (`--beside`): a row in sections 1 and 6.
        let paper = { let mut c = opts.config.clone().into_inner(); c.architecture.linear_shortcuts = false; c.architecture.bilinear_rank = 0; c.training.learning_rate_schedule = crate::model::LearningRateSchedule::Constant; c };
        let (paper_model, _) = crate::train::geometry::train(&dataset, &crate::train::geometry::TrainOptions::new(paper).unwrap(), &crate::progress::Silent).unwrap();
        let paper_path = dir.path().join("paper.sdfm");
        paper_model.save(&paper_path).unwrap();
        let out = dir.path().join("report");
        let options = EvalOptions { latent_sizes: vec![2, 4], sweep_epochs: Some(1), render_size: 64, device: crate::device::DeviceChoice::Cpu, beside: vec![paper_path], ..EvalOptions::default() };
        let summary = evaluate(&model_path, &dataset, &out, &options, None, &crate::progress::Silent).unwrap();
        assert_eq!(summary.reconstruction[1].model, "paper.sdfm");
        let six = summary.nonlinearity.as_ref().unwrap();
        assert!(six.families.iter().all(|f| f.models[1].model == "paper.sdfm"));
        let md = std::fs::read_to_string(out.join("report.md")).unwrap();
        for section in ["## 1. Reconstruction", "### Against latent size", "## 2. Fitting dynamic", "## 3. Extrapolation", "## 4. Disentanglement", "## 5. Albedo", "## 6. Nonlinearity"] {
            assert!(md.contains(section), "missing {section}");
        }
        for f in &summary.figures {
            assert!(md.contains(f.as_str()), "figure {f} not linked");
            assert!(image::open(out.join(f)).is_ok(), "figure {f} unreadable");
        }
        assert!(summary.figures.len() >= 5, "{:?}", summary.figures);
        assert_eq!(summary.latent_sweep.len(), 2);
        assert!(summary.latent_sweep.iter().all(|r| r.network.is_some()));
        // Every sweep row carries intervals over the held-out subjects; the difference is paired.
        for r in &summary.latent_sweep {
            let (net, minus) = (r.network_mean.unwrap(), r.network_minus_pca.unwrap());
            assert!(r.pca_mean.low <= r.pca_mean.value && r.pca_mean.value <= r.pca_mean.high, "{r:?}");
            assert!((net.value - r.network.unwrap().mean as f64).abs() < 1e-4, "the mean over subjects is the pooled mean: {r:?}");
            assert!((minus.value - (net.value - r.pca_mean.value)).abs() < 1e-6, "{r:?}");
        }
        assert!(summary.reconstruction.iter().all(|r| r.subject_means.len() == summary.held_out_subjects.len()));
        assert!(md.contains("| network minus PCA |") && md.contains("minus PCA + delta blendshapes"));
        let dynamic = summary.dynamic.as_ref().unwrap();
        assert!(dynamic.frames > 0 && dynamic.network_latent_fit.mean.is_finite());
        assert!(md.contains("| network, z_exp optimised |"));
        assert!(md.contains("names no super-resolution network") || md.contains("has no albedo"), "section 5 must say why it has no numbers");
        assert!(summary.albedo.is_none());
        assert_eq!(summary.extrapolation.len(), 7 * 3);
        assert!(summary.reconstruction.iter().all(|r| r.error.mean.is_finite()));
        assert!(out.join("report.json").exists());
    }

    /// Where the tiny report's JSON is kept: `SDFM_BLESS_REPORT=1` rewrites it (only on purpose,
    /// when the report's content changes; a refactor must leave it as it is).
    const REPORT_GOLDEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/eval_report_tiny.json");

    /// `value` with every string that names `dir` made relative to it (temporary paths differ per run).
    fn without_temp_paths(value: serde_json::Value, dir: &str) -> serde_json::Value {
        use serde_json::Value;
        match value {
            Value::String(s) => Value::String(s.replace(dir, "<tmp>")),
            Value::Array(a) => Value::Array(a.into_iter().map(|v| without_temp_paths(v, dir)).collect()),
            Value::Object(o) => Value::Object(o.into_iter().map(|(k, v)| (k, without_temp_paths(v, dir))).collect()),
            other => other,
        }
    }

    /// The first place `got` and `want` differ: structure and strings exactly, numbers to 1e-6
    /// relative (libtorch on another CPU may round a last bit differently; on one machine the
    /// two are byte-identical).
    fn first_difference(got: &serde_json::Value, want: &serde_json::Value, at: &str) -> Option<String> {
        use serde_json::Value;
        match (got, want) {
            (Value::Number(a), Value::Number(b)) => {
                let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
                ((a - b).abs() > 1e-6 * a.abs().max(b.abs()).max(1e-3)).then(|| format!("{at}: {a} against {b}"))
            }
            (Value::Array(a), Value::Array(b)) if a.len() == b.len() => a.iter().zip(b).enumerate().find_map(|(i, (x, y))| first_difference(x, y, &format!("{at}[{i}]"))),
            (Value::Object(a), Value::Object(b)) if a.keys().eq(b.keys()) => a.iter().find_map(|(k, x)| first_difference(x, &b[k], &format!("{at}.{k}"))),
            _ => (got != want).then(|| format!("{at}: {got} against {want}")),
        }
    }

    #[test]
    fn report_json_on_a_fixed_dataset_is_unchanged() {
        // Fixed seeds throughout (the database, the training, the sweep, the bootstrap) and one
        // thread, so the numbers repeat; the built-in rig is the truth of sections 3, 4 and 6.
        tch::set_num_threads(1);
        let dir = tempfile::tempdir().unwrap();
        let (dataset, model_path, _) = tiny_database_and_model(dir.path(), 3);
        let truth = crate::eval::ground_truth_for(&dataset).unwrap();
        let out = dir.path().join("report");
        let options = EvalOptions { latent_sizes: vec![2, 4], sweep_epochs: Some(1), render_size: 32, device: crate::device::DeviceChoice::Cpu, beside: vec![model_path.clone()], ..EvalOptions::default() };
        evaluate(&model_path, &dataset, &out, &options, truth.as_deref(), &crate::progress::Silent).unwrap();
        let written: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
        let got = without_temp_paths(written, &dir.path().display().to_string());
        if std::env::var_os("SDFM_BLESS_REPORT").is_some() {
            std::fs::create_dir_all(Path::new(REPORT_GOLDEN).parent().unwrap()).unwrap();
            std::fs::write(REPORT_GOLDEN, serde_json::to_string_pretty(&got).unwrap() + "\n").unwrap();
        }
        let want: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(REPORT_GOLDEN).expect("the golden report (SDFM_BLESS_REPORT=1 writes it)")).unwrap();
        assert_eq!(first_difference(&got, &want, "report"), None, "report.json differs from {REPORT_GOLDEN}");
        // report.md's text and layout; its numbers are report.json's, checked above.
        let md = std::fs::read_to_string(out.join("report.md")).unwrap().replace(&dir.path().display().to_string(), "<tmp>");
        let digits_masked = |text: &str| text.split(|c: char| c.is_ascii_digit()).filter(|s| !s.is_empty()).collect::<Vec<_>>().join("#");
        let md_golden = REPORT_GOLDEN.replace(".json", ".md");
        if std::env::var_os("SDFM_BLESS_REPORT").is_some() {
            std::fs::write(&md_golden, &md).unwrap();
        }
        let want_md = std::fs::read_to_string(&md_golden).unwrap();
        assert_eq!(digits_masked(&md), digits_masked(&want_md), "report.md differs from {md_golden} beyond its numbers");
    }

    #[test]
    fn albedo_section_compares_the_models_super_resolution_with_bilinear() {
        // The built-in database has textures; an untrained generator is enough to exercise the
        // section (its numbers are only checked to exist).
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("db.sdfmdata");
        let synth = crate::synth::SynthConfig { subjects: 10, vertices: 600, texture_size: 32, dynamic_subjects: 1, frames_per_subject: 6, ..crate::synth::SynthConfig::default() };
        crate::synth::generate(&synth, &data, &crate::progress::Silent).unwrap();
        let dataset = Dataset::open(&data).unwrap();
        let config = crate::model::Config { architecture: crate::model::Architecture { n_id: 4, n_exp: 8, decoder_widths: vec![16], ..Default::default() }, training: crate::model::Training { epochs: 1, batch_size: 16, device: crate::device::DeviceChoice::Cpu, ..Default::default() } };
        let opts = crate::train::geometry::TrainOptions::new(config).unwrap();
        let (model, _) = crate::train::geometry::train(&dataset, &opts, &crate::progress::Silent).unwrap();
        let model_path = dir.path().join("face.sdfm");
        model.save(&model_path).unwrap();
        let sr_path = dir.path().join("face.sr");
        let sr = crate::texture::SuperResolver::new(crate::texture::sr_file::SrMeta::untrained(crate::model::super_resolution::Config::tiny(), 16, 32), tch::Device::Cpu).unwrap();
        sr.save(&sr_path).unwrap();
        crate::texture::sr_file::link_to_model(&model_path, &sr_path).unwrap();
        let out = dir.path().join("report");
        let options = EvalOptions { latent_sizes: vec![4], render_size: 32, device: crate::device::DeviceChoice::Cpu, ..EvalOptions::default() };
        let summary = evaluate(&model_path, &dataset, &out, &options, None, &crate::progress::Silent).unwrap();
        let q = summary.albedo.as_ref().expect("albedo section evaluated");
        assert!(!q.samples.is_empty() && q.psnr_sr.is_finite() && q.psnr_bilinear.is_finite() && q.hf_truth > 0.0);
        let md = std::fs::read_to_string(out.join("report.md")).unwrap();
        assert!(md.contains("| PSNR (dB) |"), "{md}");
        for c in &q.crops {
            assert!(md.contains(&c.display().to_string()) && image::open(out.join(c)).is_ok(), "crop {c:?}");
        }
    }
}
