//! Builds a dataset file from any importer (`source::ShapeSource`: folders, FaceWarehouse,
//! ICT-FaceKit; `presets` picks one for a folder): stabilise each
//! subject, R = the mean neutral, one-hot weights for static shapes, fitted weights for dynamic
//! frames, all streamed through `DatasetWriter` (one subject's static shapes in RAM at a time,
//! frames in parallel chunks), with reproducible subject splits. Static shapes are read in pass 1
//! (stabilisation) and used again in pass 2 (writing): kept from one pass to the next up to
//! `BuildOptions::static_cache_bytes`, read (and parsed) again past that.

use crate::dataset::blendweight_fit::BlendshapeBasis;
use crate::dataset::format::{DatasetHeader, DatasetMeta, DatasetWriter, Sample, Splits, Unit};
use crate::dataset::source::{LoadedShape, ShapeKey, ShapeSource};
use crate::dataset::stabilize::{align_subjects, check_stable_vertices, stabilize_frame, stabilize_subject, Similarity, StabilizeOptions};
use crate::io::prefetch::map_in_order;
use crate::progress::{check, Progress};
use crate::settings::{Key, Settings};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BuildOptions {
    /// Seeds the subject split (and is recorded in the file).
    pub seed: u64,
    /// Overrides the source's unit.
    pub unit: Option<Unit>,
    pub stabilize: StabilizeOptions,
    /// Bound fitted blendweights to [0, 1].
    pub bounded_fit: bool,
    /// Validation / test subject counts for a seeded split (default: 10 % each, at least one
    /// from three subjects on). Ignored when the source prescribes splits.
    pub validation: Option<usize>,
    pub test: Option<usize>,
    /// Dynamic frames loaded and fitted together (bounds RAM).
    pub frame_chunk: usize,
    /// Static shapes kept in RAM from pass 1 to pass 2, in bytes, so they are not read and
    /// parsed twice (subjects whose shapes do not fit are read again). The dataset file does not
    /// depend on it.
    pub static_cache_bytes: usize,
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions { seed: 0, unit: None, stabilize: StabilizeOptions::default(), bounded_fit: false, validation: None, test: None, frame_chunk: 64, static_cache_bytes: 1 << 30 }
    }
}

impl Settings for BuildOptions {
    const TITLE: &'static str = "Dataset build (`sdfm dataset build`)";
    const USED_BY: &'static str = "`sdfm dataset build` and `sdfm dataset import-ict` (flags: `--seed`, `--unit`, \
        `--stabilize` sets `stabilize.mode`, `--bounded` sets `bounded_fit`, `--validation`, `--test`), \
        `sdfm.dataset.build(…)` and `sdfm.dataset.import_ict(…)` in Python. The file records `seed`, the stabilisation options and \
        `bounded_fit` (its `source`).";
    /// Each key's meaning and the measured reason for its default (docs/config.md is rendered from it).
    const KEYS: &'static [Key] = &[
        Key {
            name: "seed",
            meaning: "Seeds the subject split (and is recorded in the file).",
            why: "",
        },
        Key {
            name: "unit",
            meaning: "Unit of the positions (`mm`, `cm`, `m`), overriding the source's; unset: the source's.",
            why: "",
        },
        Key {
            name: "stabilize",
            meaning: "How each subject's shapes are aligned to its neutral, and the neutrals to one canonical space.",
            why: "",
        },
        Key {
            name: "bounded_fit",
            meaning: "Bound the fitted blendweights of dynamic frames to [0, 1].",
            why: "",
        },
        Key {
            name: "validation",
            meaning: "Validation subjects of the seeded split; unset: 10 %, at least one from three subjects on. Ignored \
                      when the source prescribes splits (a manifest, a preset's protocol).",
            why: "",
        },
        Key {
            name: "test",
            meaning: "Test subjects of the seeded split; unset: as `validation`.",
            why: "",
        },
        Key {
            name: "frame_chunk",
            meaning: "Dynamic frames loaded and fitted together (bounds RAM; 0 reads as 1).",
            why: "",
        },
        Key {
            name: "static_cache_bytes",
            meaning: "Static shapes kept in RAM from the stabilisation pass to the writing pass, in bytes, so they are \
                      not read and parsed twice (subjects whose shapes do not fit are read again). The file does not \
                      depend on it.",
            why: "",
        },
    ];

    /// Every value the types allow builds (`frame_chunk` 0 reads as 1; the split's counts saturate
    /// at the subjects): only the stabilisation table is checked.
    fn validate(&self) -> Result<()> {
        self.stabilize.validate()
    }
}

impl Settings for StabilizeOptions {
    const TITLE: &'static str = "Dataset build: stabilisation (`[stabilize]`)";
    const USED_BY: &'static str = "The `stabilize` table of the dataset build's options (`--stabilize` sets `mode`).";
    const KEYS: &'static [Key] = &[
        Key {
            name: "mode",
            meaning: "`rigid` (each expression aligned to its neutral by a robust Procrustes fit), `similarity` \
                      (rigid plus a uniform scale per expression) or `off` (data already stabilised).",
            why: "",
        },
        Key {
            name: "stable_vertices",
            meaning: "Vertices known to be rigid (forehead, nose bridge); unset: found automatically.",
            why: "",
        },
        Key {
            name: "stable_fraction",
            meaning: "Share of the vertices kept as stable when found automatically.",
            why: "",
        },
        Key {
            name: "trim",
            meaning: "Residual limit, in medians, past which a vertex is trimmed from a fit.",
            why: "",
        },
        Key {
            name: "iterations",
            meaning: "Rounds of (select the stable vertices, refit).",
            why: "",
        },
        Key {
            name: "align_subjects",
            meaning: "Align the subjects' neutrals to one canonical space as well.",
            why: "",
        },
    ];

    /// Every value the types allow runs (a fraction outside (0, 1] keeps 3 to all vertices).
    fn validate(&self) -> Result<()> {
        Ok(())
    }
}

/// What a build did.
#[derive(Clone, Debug, Serialize)]
pub struct BuildReport {
    pub samples: usize,
    pub subjects: usize,
    pub expressions: usize,
    pub frames: usize,
    pub splits: Splits,
    /// Per static shape: subject, expression and RMS residual of its stabilisation.
    pub stabilization: Vec<ShapeResidual>,
    /// Largest and mean residual of the dynamic frames' stabilisation and linear fit.
    pub frame_stabilization_max: f32,
    pub fit_residual_mean: f32,
    pub fit_residual_max: f32,
}

#[derive(Clone, Debug, Serialize)]
pub struct ShapeResidual {
    pub subject: String,
    pub shape: String,
    pub rms: f32,
}

/// Per subject, what pass 1 found: transforms into canonical space and the stable set.
struct SubjectAlignment {
    stable: Vec<u32>,
    /// Per expression (by dataset index): shape → subject-neutral space.
    expression: Vec<Similarity>,
    /// Subject-neutral space → canonical space.
    canonical: Similarity,
}

fn default_split_count(n: usize) -> usize {
    if n >= 3 {
        ((n as f32 * 0.1).round() as usize).max(1)
    } else {
        0
    }
}

/// Loads a subject's static shapes (neutral first, missing expressions `None`) in parallel.
fn load_statics(source: &dyn ShapeSource, s: usize) -> Result<(LoadedShape, Vec<Option<LoadedShape>>)> {
    let plan = &source.plan().subjects[s];
    // Only the shapes the subject has are asked for (prefetched or loaded).
    let keys: Vec<ShapeKey> = std::iter::once(ShapeKey::Neutral).chain((0..plan.expressions.len()).filter(|&e| plan.expressions[e]).map(ShapeKey::Expression)).collect();
    source.prefetch(s, &keys);
    let mut loaded = map_in_order(&keys, |&k| source.load(s, k)).into_iter();
    let neutral = loaded.next().ok_or_else(|| Error::invalid("shape", "neutral", "not loaded"))??;
    let mut statics: Vec<Option<LoadedShape>> = (0..plan.expressions.len()).map(|_| None).collect();
    for (key, shape) in keys[1..].iter().zip(loaded) {
        if let ShapeKey::Expression(e) = key {
            statics[*e] = Some(shape?);
        }
    }
    Ok((neutral, statics))
}

/// RAM a loaded shape holds (its arrays).
fn shape_bytes(s: &LoadedShape) -> usize {
    s.positions.len() * 12 + s.albedo.as_ref().map_or(0, |a| a.len() * 12) + s.landmarks.as_ref().map_or(0, |l| l.len() * 8) + s.texture.as_ref().map_or(0, Vec::len)
}

fn check_vertex_count(shape: &LoadedShape, v: usize) -> Result<()> {
    if shape.positions.len() != v {
        return Err(Error::format(&shape.origin, None, format!("{} vertices, the template has {v}", shape.positions.len())));
    }
    Ok(())
}

/// Imports `source` into the dataset file `out`; nothing appears at `out` unless all succeeds.
/// The steps: stabilise every subject (pass 1), plan the file's header, then per subject write
/// its static shapes and fit and write its frames (pass 2).
pub fn build(source: &dyn ShapeSource, out: &Path, opts: &BuildOptions, progress: &dyn Progress) -> Result<BuildReport> {
    let read = source.inputs();
    let inputs: Vec<(&str, Option<&Path>)> = read.iter().map(|p| ("input", Some(p.as_path()))).collect();
    crate::io::overwrite::refuse_overwriting_inputs(&inputs, &[("output", Some(out))])?;
    let plan = source.plan();
    let (n_subjects, e) = (plan.subjects.len(), plan.expressions.len());
    if n_subjects == 0 {
        return Err(Error::invalid("subjects", 0, "the source has no subjects"));
    }
    let Stabilised { alignments, reference, mean_albedo, residuals, mut cached } = stabilise(source, opts, progress)?;
    let header = plan_header(source, opts, reference, mean_albedo, &residuals);
    let (splits, sample_count) = (header.meta.splits.clone(), header.sample_count);
    let mut writer = DatasetWriter::create(out, header)?;

    // Pass 2: reload, transform into canonical space, write.
    progress.start("write", sample_count as u64);
    let mut totals = FrameTotals::default();
    for (s, a) in alignments.iter().enumerate() {
        check(progress)?;
        let shapes = match cached[s].take() {
            Some(c) => c,
            None => load_statics(source, s)?,
        };
        write_subject(source, opts, s, a, shapes, &mut writer, &mut totals, progress)?;
    }
    writer.finish()?;
    let frames_total: usize = plan.subjects.iter().map(|s| s.frames.len()).sum();
    Ok(BuildReport {
        samples: sample_count,
        subjects: n_subjects,
        expressions: e,
        frames: frames_total,
        splits,
        stabilization: residuals,
        frame_stabilization_max: totals.stabilization_max,
        fit_residual_mean: if frames_total > 0 { (totals.fit_sum / frames_total as f64) as f32 } else { 0.0 },
        fit_residual_max: totals.fit_max,
    })
}

/// What pass 1 leaves for pass 2: each subject's alignment, R (the mean canonical neutral) and the
/// mean albedo, the static shapes' stabilisation residuals, and per subject its shapes (neutral,
/// expressions) when they were kept in RAM.
struct Stabilised {
    alignments: Vec<SubjectAlignment>,
    reference: Vec<[f32; 3]>,
    mean_albedo: Option<Vec<[f32; 3]>>,
    residuals: Vec<ShapeResidual>,
    cached: Vec<Option<(LoadedShape, Vec<Option<LoadedShape>>)>>,
}

/// Pass 1: stabilises each subject against its own neutral, then aligns the neutrals into one
/// canonical space and averages them.
fn stabilise(source: &dyn ShapeSource, opts: &BuildOptions, progress: &dyn Progress) -> Result<Stabilised> {
    let plan = source.plan();
    let n_subjects = plan.subjects.len();
    progress.start("stabilize", n_subjects as u64);
    let mut alignments = Vec::with_capacity(n_subjects);
    let mut neutrals = Vec::with_capacity(n_subjects);
    let mut residuals = Vec::new();
    // Per subject, its expression shapes as loaded, while they fit `static_cache_bytes` (the
    // neutrals stay in RAM through pass 1 in any case).
    let mut cached: Vec<Option<Vec<Option<LoadedShape>>>> = Vec::with_capacity(n_subjects);
    let mut cached_bytes = 0usize;
    for s in 0..n_subjects {
        check(progress)?;
        let (neutral, statics, alignment, mut subject_residuals) = stabilise_subject_statics(source, opts, s)?;
        let bytes = shape_bytes(&neutral) + statics.iter().flatten().map(shape_bytes).sum::<usize>();
        let keep = cached_bytes + bytes <= opts.static_cache_bytes;
        cached_bytes += if keep { bytes } else { 0 };
        cached.push(keep.then_some(statics));
        residuals.append(&mut subject_residuals);
        alignments.push(alignment);
        neutrals.push(neutral);
        progress.advance(1);
    }
    // Albedo is all or nothing across neutrals.
    let with_albedo = neutrals[0].albedo.is_some();
    if let Some(odd) = neutrals.iter().find(|n| n.albedo.is_some() != with_albedo) {
        return Err(Error::format(&odd.origin, None, format!("{} per-vertex colour while {} {}", if with_albedo { "has no" } else { "has" }, neutrals[0].origin, if with_albedo { "has" } else { "has none" })));
    }
    let neutral_positions: Vec<Vec<[f32; 3]>> = neutrals.iter().map(|n| n.positions.clone()).collect();
    let stable_all: Vec<u32> = opts.stabilize.stable_vertices.clone().or_else(|| plan.stable_vertices.clone()).unwrap_or_default();
    let canonical = align_subjects(&neutral_positions, &stable_all, &opts.stabilize);
    drop(neutral_positions);
    for (a, c) in alignments.iter_mut().zip(&canonical) {
        a.canonical = *c;
    }
    let reference = mean_canonical_neutral(&neutrals, &alignments);
    let mean_albedo = with_albedo.then(|| mean_albedo(&neutrals));
    // The neutrals of cached subjects go on to pass 2 with their expressions.
    let cached = neutrals.into_iter().zip(cached).map(|(n, c)| c.map(|c| (n, c))).collect();
    Ok(Stabilised { alignments, reference, mean_albedo, residuals, cached })
}

/// Loads subject `s`'s static shapes and stabilises its expressions against its neutral: the
/// shapes as loaded, its alignment (canonical: identity until the subjects are aligned) and each
/// expression's residual.
#[allow(clippy::type_complexity)]
fn stabilise_subject_statics(source: &dyn ShapeSource, opts: &BuildOptions, s: usize) -> Result<(LoadedShape, Vec<Option<LoadedShape>>, SubjectAlignment, Vec<ShapeResidual>)> {
    let plan = source.plan();
    let (v, e) = (plan.template.positions.len(), plan.expressions.len());
    let (neutral, statics) = load_statics(source, s)?;
    check_vertex_count(&neutral, v)?;
    if let (0, Some(stable)) = (s, &opts.stabilize.stable_vertices) {
        check_stable_vertices(&neutral.positions, stable).map_err(|why| Error::invalid("stable_vertices", format!("{stable:?}"), format!("{why} (on {})", neutral.origin)))?;
    }
    let mut shapes: Vec<Vec<[f32; 3]>> = Vec::new();
    let mut which = Vec::new();
    for (k, shape) in statics.iter().enumerate() {
        if let Some(shape) = shape {
            check_vertex_count(shape, v)?;
            // A copy: stabilisation aligns these in place; pass 2 starts from the loaded shape.
            shapes.push(shape.positions.clone());
            which.push(k);
        }
    }
    let mut sopts = opts.stabilize.clone();
    if sopts.stable_vertices.is_none() {
        sopts.stable_vertices = plan.stable_vertices.clone();
    }
    let report = stabilize_subject(&neutral.positions, &mut shapes, &sopts);
    let mut expression = vec![Similarity::default(); e];
    let mut residuals = Vec::with_capacity(which.len());
    for ((k, t), r) in which.iter().zip(&report.transforms).zip(&report.residuals) {
        expression[*k] = *t;
        residuals.push(ShapeResidual { subject: plan.subjects[s].name.clone(), shape: plan.expressions[*k].clone(), rms: *r });
    }
    let alignment = SubjectAlignment { stable: report.stable_vertices, expression, canonical: Similarity::default() };
    Ok((neutral, statics, alignment, residuals))
}

/// R: the mean of the neutrals in canonical space (accumulated in f64).
fn mean_canonical_neutral(neutrals: &[LoadedShape], alignments: &[SubjectAlignment]) -> Vec<[f32; 3]> {
    let mut reference = vec![[0.0f64; 3]; neutrals[0].positions.len()];
    for (n, a) in neutrals.iter().zip(alignments) {
        for (acc, p) in reference.iter_mut().zip(&n.positions) {
            let q = a.canonical.apply(*p);
            for k in 0..3 {
                acc[k] += q[k] as f64;
            }
        }
    }
    reference.iter().map(|p| p.map(|x| (x / neutrals.len() as f64) as f32)).collect()
}

/// The mean of the neutrals' per-vertex albedo (every neutral has one).
fn mean_albedo(neutrals: &[LoadedShape]) -> Vec<[f32; 3]> {
    let mut m = vec![[0.0f64; 3]; neutrals[0].positions.len()];
    for n in neutrals {
        for (acc, c) in m.iter_mut().zip(n.albedo.as_ref().unwrap()) {
            for k in 0..3 {
                acc[k] += c[k] as f64;
            }
        }
    }
    m.iter().map(|c| c.map(|x| (x / neutrals.len() as f64) as f32)).collect()
}

/// The file's header: metadata (splits, seed, provenance with the statics' stabilisation
/// residuals, written up front as the frames' totals are only known later), R, the template.
fn plan_header(source: &dyn ShapeSource, opts: &BuildOptions, reference: Vec<[f32; 3]>, mean_albedo: Option<Vec<[f32; 3]>>, residuals: &[ShapeResidual]) -> DatasetHeader {
    let plan = source.plan();
    let n_subjects = plan.subjects.len();
    let splits = match &plan.splits {
        Some(s) => s.clone(),
        None => Splits::by_seed(n_subjects, opts.validation.unwrap_or(default_split_count(n_subjects)), opts.test.unwrap_or(default_split_count(n_subjects)), opts.seed),
    };
    let sample_count: usize = plan.subjects.iter().map(|s| 1 + s.expressions.iter().filter(|&&x| x).count() + s.frames.len()).sum();
    let mut meta = DatasetMeta::new(opts.unit.unwrap_or(plan.unit), plan.expressions.clone(), plan.subjects.iter().map(|s| s.name.clone()).collect(), splits);
    meta.sequences = plan.sequences.clone();
    meta.seed = Some(opts.seed);
    meta.landmark_layout = plan.landmark_layout.clone();
    meta.image_size = plan.image_size;
    meta.source = serde_json::json!({
        "importer": plan.importer,
        "input": plan.source,
        "stabilization": { "options": opts.stabilize, "static_residuals": residuals.iter().map(|r| serde_json::json!([r.subject, r.shape, r.rms])).collect::<Vec<_>>() },
        "blendweight_fit": { "bounded": opts.bounded_fit },
        "sdfm_version": crate::VERSION,
    });
    DatasetHeader {
        meta,
        reference,
        mean_albedo,
        triangles: plan.template.triangles.clone(),
        uvs: plan.template.uvs.clone(),
        triangle_uvs: plan.template.triangle_uvs.clone(),
        landmark_vertices: plan.landmark_vertices.clone(),
        sample_count,
        texture_count: plan.texture_count,
        texture_size: plan.texture_size,
    }
}

/// The dynamic frames' largest stabilisation residual and their fit residuals' sum and maximum.
#[derive(Default)]
struct FrameTotals {
    stabilization_max: f32,
    fit_sum: f64,
    fit_max: f32,
}

/// Pass 2 for subject `s`: its static shapes in canonical space (neutral first, one-hot weights),
/// then its frames in chunks, each stabilised and fitted to the subject's blendshapes.
#[allow(clippy::too_many_arguments)]
fn write_subject(source: &dyn ShapeSource, opts: &BuildOptions, s: usize, a: &SubjectAlignment, shapes: (LoadedShape, Vec<Option<LoadedShape>>), writer: &mut DatasetWriter, totals: &mut FrameTotals, progress: &dyn Progress) -> Result<()> {
    let plan = source.plan();
    let (v, e) = (plan.template.positions.len(), plan.expressions.len());
    let subject_plan = &plan.subjects[s];
    let (mut neutral, statics) = shapes;
    let neutral_colour = neutral.albedo.clone();
    let albedo_or_neutral = |x: &Option<Vec<[f32; 3]>>| x.clone().or_else(|| neutral_colour.clone());
    // Canonical neutral (subject space → canonical); frames align to the subject-space one.
    let subject_neutral = neutral.positions.clone();
    a.canonical.apply_all(&mut neutral.positions);
    push_static(writer, s, &vec![0.0; e], &neutral, albedo_or_neutral(&neutral.albedo))?;
    progress.advance(1);
    let mut deltas: Vec<Vec<[f32; 3]>> = vec![Vec::new(); e];
    for (k, shape) in statics.into_iter().enumerate() {
        let Some(mut shape) = shape else {
            deltas[k] = vec![[0.0; 3]; v];
            continue;
        };
        let t = a.canonical.after(&a.expression[k]);
        t.apply_all(&mut shape.positions);
        let mut onehot = vec![0.0; e];
        onehot[k] = 1.0;
        push_static(writer, s, &onehot, &shape, albedo_or_neutral(&shape.albedo))?;
        deltas[k] = shape.positions.iter().zip(&neutral.positions).map(|(p, n)| [p[0] - n[0], p[1] - n[1], p[2] - n[2]]).collect();
        progress.advance(1);
    }
    if subject_plan.frames.is_empty() {
        return Ok(());
    }
    let refs: Vec<&[[f32; 3]]> = deltas.iter().map(Vec::as_slice).collect();
    let basis = BlendshapeBasis::new(&neutral.positions, &refs)?;
    drop(deltas);
    for chunk in (0..subject_plan.frames.len()).collect::<Vec<_>>().chunks(opts.frame_chunk.max(1)) {
        check(progress)?;
        source.prefetch(s, &chunk.iter().map(|&f| ShapeKey::Frame(f)).collect::<Vec<_>>());
        let done: Vec<(LoadedShape, Vec<f32>, f32, f32)> = map_in_order(chunk, |&f| fit_frame(source, opts, s, f, a, &subject_neutral, &basis)).into_iter().collect::<Result<_>>()?;
        for ((shape, weights, fit, stab), &f) in done.into_iter().zip(chunk) {
            let fp = &subject_plan.frames[f];
            totals.stabilization_max = totals.stabilization_max.max(stab);
            totals.fit_sum += fit as f64;
            totals.fit_max = totals.fit_max.max(fit);
            let albedo = albedo_or_neutral(&shape.albedo);
            writer
                .push(&Sample {
                    subject: s as u32,
                    sequence: fp.sequence as i32,
                    frame: fp.frame as i32,
                    blendweights: &weights,
                    positions: &shape.positions,
                    albedo: albedo.as_deref(),
                    linear_fit_residual: fit,
                    landmarks: shape.landmarks.as_deref(),
                    camera: shape.camera,
                    texture: shape.texture.as_deref(),
                })
                .map_err(|err| with_origin(err, &shape.origin))?;
            progress.advance(1);
        }
    }
    Ok(())
}

/// Frame `f` of subject `s`, loaded, stabilised against the subject's neutral, put in canonical
/// space and fitted (or its own blendweights checked): the shape, weights, fit and stabilisation
/// residuals.
fn fit_frame(source: &dyn ShapeSource, opts: &BuildOptions, s: usize, f: usize, a: &SubjectAlignment, subject_neutral: &[[f32; 3]], basis: &BlendshapeBasis) -> Result<(LoadedShape, Vec<f32>, f32, f32)> {
    let plan = source.plan();
    let (v, e) = (plan.template.positions.len(), plan.expressions.len());
    let mut shape = source.load(s, ShapeKey::Frame(f))?;
    check_vertex_count(&shape, v)?;
    let (_, stab) = stabilize_frame(subject_neutral, &mut shape.positions, &a.stable, &opts.stabilize);
    a.canonical.apply_all(&mut shape.positions);
    let (weights, fit) = match shape.weights.take() {
        Some(w) => {
            if w.len() != e {
                return Err(Error::format(&shape.origin, Some("blendweights".into()), format!("{} weights, the dataset has {e} expressions", w.len())));
            }
            let r = basis.residual(&shape.positions, &w);
            (w, r)
        }
        None => basis.fit(&shape.positions, opts.bounded_fit)?,
    };
    Ok((shape, weights, fit, stab))
}

fn push_static(writer: &mut DatasetWriter, s: usize, weights: &[f32], shape: &LoadedShape, albedo: Option<Vec<[f32; 3]>>) -> Result<()> {
    writer
        .push(&Sample {
            subject: s as u32,
            sequence: -1,
            frame: -1,
            blendweights: weights,
            positions: &shape.positions,
            albedo: albedo.as_deref(),
            linear_fit_residual: 0.0,
            landmarks: shape.landmarks.as_deref(),
            camera: shape.camera,
            texture: shape.texture.as_deref(),
        })
        .map(|_| ())
        .map_err(|err| with_origin(err, &shape.origin))
}

/// A writer error about a sample, re-attributed to the input file it came from.
fn with_origin(err: Error, origin: &str) -> Error {
    match err {
        Error::Format { location, message, .. } => Error::format(origin, location, message),
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::format::Dataset;
    use crate::dataset::generic::{FolderOptions, FolderSource};
    use crate::dataset::source::SourcePlan;
    use crate::mesh::Mesh;
    use crate::dataset::stabilize::Stabilization;
    use crate::dataset::testing::{add, expression_delta, grid, neutral, write_shape};
    use crate::progress::Silent;
    use glam::{DMat3, DVec3};

    fn motion(k: usize) -> Similarity {
        let axis = DVec3::new(0.3 + k as f64, 1.0, -0.5 * k as f64).normalize();
        Similarity { rotation: DMat3::from_axis_angle(axis, 0.05 + 0.07 * k as f64), translation: DVec3::new(2.0 * k as f64, -1.0, 3.0), scale: 1.0 }
    }

    fn moved(p: &[[f32; 3]], m: &Similarity) -> Vec<[f32; 3]> {
        p.iter().map(|q| m.apply(*q)).collect()
    }

    fn write_ply(path: &Path, base: &Mesh, positions: &[[f32; 3]]) {
        let mut t = format!("ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n", positions.len(), base.triangles.len());
        for p in positions {
            t.push_str(&format!("{} {} {}\n", p[0], p[1], p[2]));
        }
        for f in &base.triangles {
            t.push_str(&format!("3 {} {} {}\n", f[0], f[1], f[2]));
        }
        std::fs::write(path, t).unwrap();
    }

    #[test]
    fn stabilizes_fits_frames_and_follows_the_manifest() {
        let outs = tempfile::tempdir().unwrap(); // builds refuse outputs inside their input folder
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("in");
        let base = grid(8, 8);
        let mut truth = Vec::new();
        for s in 0..3 {
            let sd = root.join(format!("subject_{s}"));
            let n = neutral(&base, s);
            write_shape(&sd.join("neutral.obj"), &base, moved(&n, &motion(s + 5)), None);
            let deltas: Vec<Vec<[f32; 3]>> = (0..3).map(|k| expression_delta(&n, k)).collect();
            for (k, d) in deltas.iter().enumerate() {
                let p = moved(&add(&n, d, 1.0), &motion(k + s));
                if s == 1 && k == 2 {
                    write_ply(&sd.join("e2.ply"), &base, &p);
                } else {
                    write_shape(&sd.join(format!("e{k}.obj")), &base, p, None);
                }
            }
            truth.push(deltas);
        }
        // Subject 0 talks: three linear frames with known weights, one nonlinear, all moved.
        let known = [[0.2f32, 0.7, 0.0], [1.0, 0.0, 0.4], [0.5, 0.5, 0.5]];
        let n0 = neutral(&base, 0);
        for (f, w) in known.iter().enumerate() {
            let mut p = n0.clone();
            for k in 0..3 {
                p = add(&p, &truth[0][k], w[k]);
            }
            write_shape(&root.join(format!("subject_0/dynamic/talk/{f}.obj")), &base, moved(&p, &motion(f + 1)), None);
        }
        let mut odd = add(&n0, &truth[0][0], 0.5);
        for p in odd.iter_mut().filter(|p| p[1] < 50.0) {
            p[2] += 4.0 * (p[0] / 10.0).sin();
        }
        write_shape(&root.join("subject_0/dynamic/talk/3.obj"), &base, odd, None);
        std::fs::write(root.join("manifest.toml"), "unit = \"mm\"\nexpressions = [\"e2\", \"e0\", \"e1\"]\n[splits]\ntest = [\"subject_2\"]\n").unwrap();

        let out = outs.path().join("d.sdfmdata");
        let src = FolderSource::open(&root, None, &FolderOptions::default()).unwrap();
        let report = build(&src, &out, &BuildOptions { seed: 3, ..BuildOptions::default() }, &Silent).unwrap();
        let d = Dataset::open(&out).unwrap();
        assert_eq!(d.meta().expressions, ["e2", "e0", "e1"]);
        assert_eq!(d.meta().unit, Unit::Mm);
        assert_eq!((d.meta().splits.train.clone(), d.meta().splits.test.clone()), (vec![0, 1], vec![2]));
        assert_eq!((d.sample_count(), report.frames), (3 * 4 + 4, 4));
        assert_eq!(report.stabilization.len(), 9);
        assert!(report.stabilization.iter().all(|r| r.rms < 0.01), "{:?}", report.stabilization);
        let order = [2usize, 0, 1]; // dataset index → truth index
        for s in 0..3u32 {
            let n = d.neutral_of(s).unwrap();
            let neutral_pos = d.positions(n);
            for (e, &k) in order.iter().enumerate() {
                let i = d.samples_of(s).into_iter().find(|&i| d.is_static(i) && d.blendweights(i)[e] == 1.0).unwrap();
                let p = d.positions(i);
                for (v, ((a, b), t)) in p.iter().zip(&neutral_pos).zip(&truth[s as usize][k]).enumerate() {
                    let delta = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
                    let want = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
                    assert!((delta - want).abs() < 0.02, "subject {s} e{k} vertex {v}: {delta} vs {want}");
                }
            }
        }
        let frames: Vec<usize> = (0..d.sample_count()).filter(|&i| !d.is_static(i)).collect();
        assert_eq!(d.meta().sequences, ["talk"]);
        for (f, w) in known.iter().enumerate() {
            let i = frames[f];
            assert_eq!(d.frame(i), Some(f as u32));
            let got = d.blendweights(i);
            for k in 0..3 {
                assert!((got[order.iter().position(|&o| o == k).unwrap()] - w[k]).abs() < 2e-3, "frame {f}: {got:?} vs {w:?}");
            }
            assert!(d.linear_fit_residual(i) < 0.01);
        }
        assert!(d.linear_fit_residual(frames[3]) > 0.1, "nonlinear frame residual {}", d.linear_fit_residual(frames[3]));
        // R is the mean neutral.
        let mut mean = vec![[0.0f32; 3]; 64];
        for s in 0..3 {
            for (m, p) in mean.iter_mut().zip(d.positions(d.neutral_of(s).unwrap())) {
                for c in 0..3 {
                    m[c] += p[c] / 3.0;
                }
            }
        }
        for (a, b) in mean.iter().zip(d.reference()) {
            assert!((0..3).all(|c| (a[c] - b[c]).abs() < 1e-3));
        }
        // Without a manifest splits come from the seed, reproducibly.
        std::fs::remove_file(root.join("manifest.toml")).unwrap();
        let src = FolderSource::open(&root, None, &FolderOptions::default()).unwrap();
        let opts = BuildOptions { seed: 11, bounded_fit: true, stabilize: StabilizeOptions { mode: Stabilization::Off, ..Default::default() }, ..BuildOptions::default() };
        let a = build(&src, &outs.path().join("a.sdfmdata"), &opts, &Silent).unwrap();
        let b = build(&src, &outs.path().join("b.sdfmdata"), &opts, &Silent).unwrap();
        assert_eq!(a.splits, b.splits);
        assert_eq!(a.splits, Splits::by_seed(3, 1, 1, 11));
        let d = Dataset::open(&outs.path().join("a.sdfmdata")).unwrap();
        assert_eq!(d.meta().expressions, ["e0", "e1", "e2"]);
        assert!(d.all_blendweights().iter().all(|w| (0.0..=1.0).contains(w)));
    }

    /// A source that counts its loads.
    struct Counting<'a>(&'a dyn ShapeSource, std::sync::atomic::AtomicUsize);

    impl ShapeSource for Counting<'_> {
        fn plan(&self) -> &SourcePlan {
            self.0.plan()
        }
        fn load(&self, subject: usize, key: ShapeKey) -> Result<LoadedShape> {
            self.1.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            self.0.load(subject, key)
        }
    }

    #[test]
    fn statics_cached_between_passes_load_once_and_give_the_same_file() {
        let outs = tempfile::tempdir().unwrap(); // builds refuse outputs inside their input folder
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("in");
        let base = grid(6, 5);
        crate::dataset::testing::generic_folder(&root, &base, 3, 2);
        let src = FolderSource::open(&root, None, &FolderOptions::default()).unwrap();
        let shape = 6 * 5 * 12; // bytes of one shape's positions
        let mut files = Vec::new();
        // No cache, room for one subject (3 shapes) and a half, everything.
        for (budget, loads) in [(0, 18), (shape * 4, 15), (usize::MAX, 9)] {
            let counting = Counting(&src, Default::default());
            let out = outs.path().join(format!("{budget}.sdfmdata"));
            build(&counting, &out, &BuildOptions { static_cache_bytes: budget, ..BuildOptions::default() }, &Silent).unwrap();
            assert_eq!(counting.1.into_inner(), loads, "budget {budget}");
            files.push(std::fs::read(&out).unwrap());
        }
        assert!(files.iter().all(|f| *f == files[0]), "the cache changed the dataset file");
    }
}
