//! 2D landmarks → z_exp (§4.3.2, Fig. 7 left): iBUG-68 landmark normalisation (translation and
//! inter-ocular scale factored out, stacked into a vector), landmark tracks read from CSV/JSON with
//! lost points repaired, the fully connected landmark network, its training against the frozen
//! expression VAE's μ plus a geometry loss through the frozen decoder, and its file.

use super::performance::{check_frames_increase, parse_number, read_csv_table};
use super::rig::{rows_tensor, FaceRig};
use crate::dataset::{Dataset, Split};
use crate::random::SplitMix64;
use crate::io::tensor_file::TensorFile;
use crate::io::weights::{load_varstore, write_varstore};
use crate::tensor_ops::to_host_f32;
use crate::progress::{self, Progress};
use crate::settings::{Key, Settings};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use tch::nn::{self, Module, OptimizerConfig};
use tch::{Device, Kind, Tensor};

/// Points in the iBUG 300-W layout (docs/landmarks.md).
pub const IBUG68: usize = 68;
/// Outer corner of the subject's right eye (image left), 0-based iBUG index.
pub const RIGHT_EYE_OUTER: usize = 36;
/// Outer corner of the subject's left eye (image right).
pub const LEFT_EYE_OUTER: usize = 45;
pub const NOSE_TIP: usize = 30;
pub const FORMAT: &str = "sdfm-landmark-net";
pub const FORMAT_VERSION: u32 = 1;

/// Which point becomes the origin.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Center {
    #[default]
    Centroid,
    #[serde(alias = "nose-tip")]
    NoseTip,
}

/// Landmarks (68 points in pixels) with translation removed and divided by the inter-ocular
/// distance, stacked as x0, y0, x1, y1, …; `None` when a point is not finite or the eyes coincide.
pub fn normalize(points: &[[f32; 2]], center: Center) -> Option<Vec<f32>> {
    if points.len() != IBUG68 || points.iter().flatten().any(|v| !v.is_finite()) {
        return None;
    }
    let (a, b) = (points[RIGHT_EYE_OUTER], points[LEFT_EYE_OUTER]);
    let iod = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    if iod < 1e-6 {
        return None;
    }
    let origin = match center {
        Center::NoseTip => points[NOSE_TIP],
        Center::Centroid => {
            let n = points.len() as f32;
            [points.iter().map(|p| p[0]).sum::<f32>() / n, points.iter().map(|p| p[1]).sum::<f32>() / n]
        }
    };
    Some(points.iter().flat_map(|p| [(p[0] - origin[0]) / iod, (p[1] - origin[1]) / iod]).collect())
}

/// A landmark track: 68 points per frame, NaN where a point was lost.
#[derive(Clone, Debug, PartialEq)]
pub struct LandmarkTrack {
    pub frames: Vec<i64>,
    pub points: Vec<Vec<[f32; 2]>>,
    pub fps: Option<f32>,
}

#[derive(Deserialize)]
struct TrackJson {
    #[serde(default)]
    fps: Option<f32>,
    #[serde(default)]
    frames: Option<Vec<i64>>,
    landmarks: Vec<Vec<[Option<f32>; 2]>>,
}

impl LandmarkTrack {
    /// CSV `frame,x0,y0,…,x67,y67` (empty or `nan` = lost) or JSON
    /// `{"fps": 30, "frames": [...], "landmarks": [[[x, y] × 68], …]}` (`null` = lost).
    pub fn read(path: &Path) -> Result<Self> {
        match path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase().as_str() {
            "csv" => Self::parse_csv(&crate::io::read_text_lines(path)?, path),
            "json" => {
                let text = crate::io::read_text_document(path, crate::io::MAX_TRACK_DOCUMENT_BYTES)?;
                let j: TrackJson = serde_json::from_str(&text).map_err(|e| Error::format(path, Some(format!("line {}", e.line())), e.to_string()))?;
                let frames = j.frames.unwrap_or_else(|| (0..j.landmarks.len() as i64).collect());
                if frames.len() != j.landmarks.len() {
                    return Err(Error::format(path, Some("frames".into()), format!("{} frame numbers for {} landmark sets", frames.len(), j.landmarks.len())));
                }
                check_frames_increase(path, &frames, |r| format!("frames[{r}]"))?;
                let mut points = Vec::with_capacity(frames.len());
                for (f, set) in frames.iter().zip(j.landmarks) {
                    if set.len() != IBUG68 {
                        return Err(Error::format(path, Some(format!("frame {f}")), format!("{} points, the iBUG layout has {IBUG68}", set.len())));
                    }
                    points.push(set.iter().map(|p| [p[0].unwrap_or(f32::NAN), p[1].unwrap_or(f32::NAN)]).collect());
                }
                Ok(LandmarkTrack { frames, points, fps: j.fps })
            }
            other => Err(Error::format(path, None, format!("unknown landmark file extension '{other}' (expected .csv or .json)"))),
        }
    }

    fn parse_csv(text: &str, path: &Path) -> Result<Self> {
        let table = read_csv_table(text, path)?;
        let expected: Vec<String> = std::iter::once("frame".to_string()).chain((0..IBUG68).flat_map(|i| [format!("x{i}"), format!("y{i}")])).collect();
        if table.header != expected {
            let k = table.header.iter().zip(&expected).position(|(a, b)| a != b).unwrap_or(table.header.len().min(expected.len()));
            return Err(Error::format(
                path,
                Some(format!("line 1, column {}", k + 1)),
                format!("expected the header frame,x0,y0,…,x67,y67 ({} columns); found '{}'", expected.len(), table.header.get(k).cloned().unwrap_or_default()),
            ));
        }
        let mut frames = Vec::new();
        let mut points = Vec::new();
        for (line, fields) in &table.rows {
            frames.push(fields[0].parse::<i64>().map_err(|_| Error::format(path, Some(format!("line {line}, column 'frame'")), format!("'{}' is not a frame number", fields[0])))?);
            let mut set = Vec::with_capacity(IBUG68);
            for i in 0..IBUG68 {
                let x = parse_number(&fields[1 + 2 * i], path, *line, &expected[1 + 2 * i], true)?;
                let y = parse_number(&fields[2 + 2 * i], path, *line, &expected[2 + 2 * i], true)?;
                set.push([x, y]);
            }
            points.push(set);
        }
        check_frames_increase(path, &frames, |r| format!("line {}", table.rows[r].0))?;
        Ok(LandmarkTrack { frames, points, fps: None })
    }

    /// (frames, 68, 2) row-major; NaN marks lost points.
    pub fn from_flat(values: &[f32], fps: Option<f32>) -> Result<Self> {
        if values.len() % (IBUG68 * 2) != 0 {
            return Err(Error::invalid("landmarks", format!("{} values", values.len()), "expected (frames, 68, 2)"));
        }
        let points: Vec<Vec<[f32; 2]>> = values.chunks(IBUG68 * 2).map(|c| bytemuck::cast_slice(c).to_vec()).collect();
        Ok(LandmarkTrack { frames: (0..points.len() as i64).collect(), points, fps })
    }

    /// Normalised vectors per frame; lost points are interpolated along their own track from the
    /// nearest frames that have them, frames that still cannot be normalised are `None`. Every
    /// repair is reported in a warning naming the frame.
    pub fn normalized(&self, center: Center, source: &str) -> (Vec<Option<Vec<f32>>>, Vec<String>) {
        let n = self.points.len();
        let mut points = self.points.clone();
        let mut warnings = Vec::new();
        let mut repaired: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
        for k in 0..IBUG68 {
            let good: Vec<bool> = (0..n).map(|f| points[f].get(k).is_some_and(|p| p[0].is_finite() && p[1].is_finite())).collect();
            if good.iter().all(|&g| g) {
                continue;
            }
            let mut track: Vec<Vec<f32>> = (0..n).map(|f| points[f].get(k).map_or(vec![f32::NAN; 2], |p| p.to_vec())).collect();
            if super::performance::interpolate_rows(&mut track, &good).is_some() {
                for f in (0..n).filter(|&f| !good[f]) {
                    points[f][k] = [track[f][0], track[f][1]];
                    repaired.entry(f).or_default().push(k);
                }
            }
        }
        for (f, ks) in &repaired {
            if ks.len() == IBUG68 {
                warnings.push(format!("warning: {source} frame {}: no landmarks; interpolated from neighbouring frames", self.frames[*f]));
            } else {
                let list: Vec<String> = ks.iter().map(usize::to_string).collect();
                warnings.push(format!("warning: {source} frame {}: landmarks {} lost; interpolated along their tracks", self.frames[*f], list.join(", ")));
            }
        }
        let out: Vec<Option<Vec<f32>>> = points.iter().map(|p| normalize(p, center)).collect();
        for (f, v) in out.iter().enumerate() {
            if v.is_none() {
                warnings.push(format!("warning: {source} frame {}: landmarks unusable (lost throughout or eyes coincide); frame interpolated", self.frames[f]));
            }
        }
        (out, warnings)
    }
}

/// Network shape and how its inputs are normalised.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LandmarkNetConfig {
    pub hidden: i64,
    pub layers: usize,
    pub expression_dim: i64,
    pub center: Center,
}

impl Default for LandmarkNetConfig {
    fn default() -> Self {
        LandmarkNetConfig { hidden: 256, layers: 3, expression_dim: 256, center: Center::Centroid }
    }
}

impl Settings for LandmarkNetConfig {
    const TITLE: &'static str = "Landmark network: `[network]`";
    const USED_BY: &'static str = "The `network` table of a landmark configuration; kept in the landmark file.";
    /// Each key's meaning and the measured reason for its default (docs/config.md is rendered from it).
    const KEYS: &'static [Key] = &[
        Key {
            name: "hidden",
            meaning: "Width of each hidden layer.",
            why: "",
        },
        Key {
            name: "layers",
            meaning: "Fully connected leaky-ReLU hidden layers.",
            why: "",
        },
        Key {
            name: "expression_dim",
            meaning: "Output size: the face model's n_exp (training sets it from the model).",
            why: "",
        },
        Key {
            name: "center",
            meaning: "Origin of the normalised landmarks: `centroid` or `nose_tip`.",
            why: "",
        },
    ];

    fn validate(&self) -> Result<()> {
        if self.layers == 0 || self.hidden <= 0 || self.expression_dim <= 0 {
            return Err(Error::invalid("landmark network", format!("{self:?}"), "needs at least one hidden layer and positive sizes"));
        }
        Ok(())
    }
}

/// Fully connected, leaky-ReLU hidden layers (as the paper's encoders), inputs standardised by
/// the training set's per-coordinate mean and deviation (stored with the weights).
pub struct LandmarkNet {
    pub config: LandmarkNetConfig,
    input_mean: Tensor,
    input_std: Tensor,
    hidden: Vec<nn::Linear>,
    out: nn::Linear,
}

impl LandmarkNet {
    pub fn new(vs: &nn::Path, config: &LandmarkNetConfig) -> Result<Self> {
        config.validate()?;
        let d = (IBUG68 * 2) as i64;
        let input_mean = vs.zeros_no_train("input_mean", &[d]);
        let input_std = vs.ones_no_train("input_std", &[d]);
        let hidden = (0..config.layers)
            .map(|i| nn::linear(vs / format!("fc{i}"), if i == 0 { d } else { config.hidden }, config.hidden, Default::default()))
            .collect();
        let out = nn::linear(vs / "out", config.hidden, config.expression_dim, Default::default());
        Ok(LandmarkNet { config: config.clone(), input_mean, input_std, hidden, out })
    }

    /// z_exp (n, n_exp) of normalised landmark vectors (n, 136).
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let mut h = (x - &self.input_mean) / &self.input_std;
        for layer in &self.hidden {
            h = layer.forward(&h).leaky_relu();
        }
        self.out.forward(&h)
    }

    fn set_input_statistics(&mut self, inputs: &Tensor) {
        tch::no_grad(|| {
            self.input_mean.copy_(&inputs.mean_dim(0, false, Kind::Float));
            self.input_std.copy_(&(inputs.std_dim(0, false, false) + 1e-3));
        });
    }
}

/// A landmark network with the variables that hold its weights.
pub struct LandmarkModel {
    pub vs: nn::VarStore,
    pub net: LandmarkNet,
    pub meta: LandmarkMeta,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LandmarkMeta {
    pub format: String,
    pub version: u32,
    pub config: LandmarkNetConfig,
    /// File name of the face model whose expression space the network maps into.
    pub model: String,
    pub expressions: Vec<String>,
    pub training: LandmarkTrainConfig,
    #[serde(default)]
    pub report: Option<LandmarkTrainReport>,
}

impl LandmarkModel {
    pub fn new(config: &LandmarkNetConfig, device: Device) -> Result<Self> {
        let vs = nn::VarStore::new(device);
        let net = LandmarkNet::new(&vs.root(), config)?;
        let meta = LandmarkMeta {
            format: FORMAT.into(),
            version: FORMAT_VERSION,
            config: config.clone(),
            model: String::new(),
            expressions: Vec::new(),
            training: LandmarkTrainConfig::default(),
            report: None,
        };
        Ok(LandmarkModel { vs, net, meta })
    }

    /// Writes the weights and metadata as one tensor file, atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let meta = BTreeMap::from([("sdfm".to_string(), serde_json::to_string(&self.meta).expect("meta serialises"))]);
        write_varstore(path, &self.vs, "", &meta)
    }

    pub fn load(path: &Path, device: Device) -> Result<Self> {
        let file = TensorFile::open(path)?;
        let meta: LandmarkMeta = file.metadata_json("sdfm")?;
        if meta.format != FORMAT || meta.version != FORMAT_VERSION {
            return Err(Error::format(path, Some("metadata 'format'".into()), format!("is {} v{}, expected {FORMAT} v{FORMAT_VERSION}", meta.format, meta.version)));
        }
        let mut model = LandmarkModel::new(&meta.config, device)?;
        model.meta = meta;
        load_varstore(&file, &model.vs, "", true)?;
        Ok(model)
    }

    /// z_exp (n × n_exp) for normalised landmark vectors (n × 136).
    pub fn predict(&self, normalized: &[f32]) -> Result<Vec<f32>> {
        let x = rows_tensor(normalized, IBUG68 * 2, self.vs.device())?;
        tch::no_grad(|| to_host_f32(&self.net.forward(&x)))
    }
}

/// How `train_landmark_net` trains (a [`Settings`] type, its keys in `TRAIN_KEYS`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LandmarkTrainConfig {
    pub epochs: usize,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub geometry_weight: f64,
    pub input_noise: f64,
    pub seed: u64,
}

impl Default for LandmarkTrainConfig {
    fn default() -> Self {
        LandmarkTrainConfig { epochs: 200, batch_size: 64, learning_rate: 1e-3, geometry_weight: 1.0, input_noise: 0.002, seed: 0 }
    }
}

impl Settings for LandmarkTrainConfig {
    const TITLE: &'static str = "Landmark network: `[training]`";
    const USED_BY: &'static str = "The `training` table of a landmark configuration; kept in the landmark file.";
    /// Each key's meaning and the measured reason for its default (docs/config.md is rendered from it).
    const KEYS: &'static [Key] = &[
        Key {
            name: "epochs",
            meaning: "Passes over the training samples.",
            why: "",
        },
        Key {
            name: "batch_size",
            meaning: "Samples per step.",
            why: "",
        },
        Key {
            name: "learning_rate",
            meaning: "Adam's rate.",
            why: "",
        },
        Key {
            name: "geometry_weight",
            meaning: "Weight of the geometry loss (L1 through the frozen decoder, relative to the data's expression \
                     displacement scale) against the latent loss (MSE to μ_exp).",
            why: "",
        },
        Key {
            name: "input_noise",
            meaning: "Gaussian jitter added to normalised inputs (inter-ocular units): detector noise.",
            why: "",
        },
        Key {
            name: "seed",
            meaning: "Seeds initialisation, shuffling and the input noise.",
            why: "",
        },
    ];

    fn validate(&self) -> Result<()> {
        if self.epochs == 0 || self.batch_size == 0 {
            return Err(Error::invalid("landmark training epochs / batch_size", format!("{} / {}", self.epochs, self.batch_size), "must be at least 1"));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(Error::invalid("landmark training learning_rate", self.learning_rate, "must be positive"));
        }
        for (field, v) in [("geometry_weight", self.geometry_weight), ("input_noise", self.input_noise)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid(format!("landmark training {field}"), v, "must be finite and ≥ 0"));
            }
        }
        Ok(())
    }
}

/// A landmark network's whole configuration: its shape and how it trains.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LandmarkConfig {
    pub network: LandmarkNetConfig,
    pub training: LandmarkTrainConfig,
}

impl Settings for LandmarkConfig {
    const TITLE: &'static str = "Landmark network";
    const USED_BY: &'static str = "`sdfm train-landmarks --config FILE` (flags such as `--epochs` and \
        `--hidden` override single keys), `sdfm.apps.train_landmarks(…, network={…}, \
        training={…})` in Python: two tables, below.";
    const KEYS: &'static [Key] = &[
        Key { name: "network", meaning: "The network's shape and input normalisation: the `[network]` table below.", why: "" },
        Key { name: "training", meaning: "How it trains: the `[training]` table below.", why: "" },
    ];

    fn validate(&self) -> Result<()> {
        self.network.validate()?;
        self.training.validate()
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LandmarkTrainReport {
    pub samples: usize,
    pub skipped: usize,
    pub final_latent_loss: f64,
    pub final_geometry_loss: f64,
    pub warnings: Vec<String>,
}

/// The training samples: normalised landmarks, E_exp's μ of their blendweights, their
/// subject's z_id, their registered shape, and the blendweights themselves.
struct Batch {
    inputs: Tensor,
    targets: Tensor,
    identity: Tensor,
    positions: Tensor,
    weights: Tensor,
}

/// Trains a landmark network on the dataset's `split` samples that carry landmarks: inputs their
/// normalised landmarks, targets the frozen E_exp's μ of their blendweights, plus the geometry
/// loss of D(z_id of the subject's neutral, prediction) against the sample's registered shape.
pub fn train_landmark_net(
    rig: &dyn FaceRig,
    dataset: &Dataset,
    split: Split,
    net_config: &LandmarkNetConfig,
    config: &LandmarkTrainConfig,
    progress: &dyn Progress,
) -> Result<LandmarkModel> {
    check_landmark_dataset(rig, dataset)?;
    let device = rig.device();
    let cfg = LandmarkNetConfig { expression_dim: rig.expression_dim(), ..net_config.clone() };
    // Seeded initialisation, safe from other threads' use of torch's global generator.
    let mut model = crate::model::face_model::seeded_init(config.seed, || LandmarkModel::new(&cfg, device))?;
    let mut warnings = Vec::new();
    let identity_of = identity_codes(rig, dataset, split, &mut warnings, progress)?;
    let (data, skipped) = landmark_batch(rig, dataset, split, &identity_of, cfg.center, &mut warnings)?;
    let n = data.identity.size()[0] as usize;
    // Unit-free geometry loss: divide by the mean absolute expression displacement.
    let scale = tch::no_grad(|| -> Result<f64> {
        let neutral = rig.decode(&data.identity, &rig.expression_code(&data.weights.f_zeros_like()?)?)?;
        Ok(data.positions.f_sub(&neutral)?.f_abs()?.f_mean(Kind::Float)?.double_value(&[]).max(1e-6))
    })?;
    model.net.set_input_statistics(&data.inputs);
    let (last_latent, last_geometry) = train_epochs(rig, &model, &data, scale, config, progress)?;
    for w in &warnings {
        progress.message(w);
    }
    model.meta.expressions = rig.expressions().to_vec();
    model.meta.training = config.clone();
    model.meta.report = Some(LandmarkTrainReport { samples: n, skipped, final_latent_loss: last_latent, final_geometry_loss: last_geometry, warnings });
    Ok(model)
}

/// Errors unless `dataset` has iBUG-68 landmarks and the model's expressions and vertex count.
fn check_landmark_dataset(rig: &dyn FaceRig, dataset: &Dataset) -> Result<()> {
    if !dataset.has_landmarks() {
        return Err(Error::format(dataset.path(), Some("tensor 'landmarks'".into()), "the dataset has no 2D landmarks to train on"));
    }
    if dataset.meta().expressions != rig.expressions() {
        return Err(Error::invalid(
            "dataset expressions",
            dataset.meta().expressions.join(","),
            format!("the model's are {}", rig.expressions().join(",")),
        ));
    }
    if dataset.vertex_count() != rig.vertex_count() {
        return Err(Error::invalid("dataset vertices", dataset.vertex_count(), format!("the model has {}", rig.vertex_count())));
    }
    if dataset.landmark_vertices().map(<[u32]>::len) != Some(IBUG68) {
        return Err(Error::format(dataset.path(), Some("tensor 'landmark_vertices'".into()), format!("the landmark network needs the iBUG {IBUG68}-point layout")));
    }
    Ok(())
}

/// z_id of each `split` subject's neutral; a subject without one gets a warning and no code.
fn identity_codes(rig: &dyn FaceRig, dataset: &Dataset, split: Split, warnings: &mut Vec<String>, progress: &dyn Progress) -> Result<BTreeMap<u32, Tensor>> {
    progress.start("identities", dataset.meta().splits.subjects(split).len() as u64);
    let mut identity_of: BTreeMap<u32, Tensor> = BTreeMap::new();
    for &s in dataset.meta().splits.subjects(split) {
        progress::check(progress)?;
        match dataset.neutral_of(s) {
            Some(n) => {
                let neutral: Vec<f32> = dataset.positions(n).into_iter().flatten().collect();
                identity_of.insert(s, tch::no_grad(|| rig.identity_code(&neutral))?.f_detach()?);
            }
            None => warnings.push(format!("warning: {}: subject '{}' has no neutral; its samples are skipped", dataset.path().display(), dataset.meta().subjects[s as usize])),
        }
        progress.advance(1);
    }
    Ok(identity_of)
}

/// Every `split` sample of a subject with a code and usable landmarks, as tensors on the rig's
/// device; and how many were skipped for their landmarks (each with a warning).
fn landmark_batch(rig: &dyn FaceRig, dataset: &Dataset, split: Split, identity_of: &BTreeMap<u32, Tensor>, center: Center, warnings: &mut Vec<String>) -> Result<(Batch, usize)> {
    let (mut inputs, mut weights, mut ids, mut positions) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut skipped = 0;
    for i in dataset.samples_in(split) {
        let Some(z) = identity_of.get(&dataset.subject(i)) else { continue };
        match dataset.landmarks(i).and_then(|l| normalize(l, center)) {
            Some(x) => {
                inputs.extend(x);
                weights.extend_from_slice(dataset.blendweights(i));
                ids.push(z.shallow_clone());
                positions.extend(dataset.positions(i).into_iter().flatten());
            }
            None => {
                skipped += 1;
                warnings.push(format!("warning: {}: sample {i}: landmarks not finite or degenerate; skipped", dataset.path().display()));
            }
        }
    }
    if ids.is_empty() {
        return Err(Error::format(dataset.path(), None, "no sample with usable landmarks in the split"));
    }
    let device = rig.device();
    let inputs = rows_tensor(&inputs, IBUG68 * 2, device)?;
    let b = rows_tensor(&weights, rig.expressions().len(), device)?;
    let targets = tch::no_grad(|| rig.expression_code(&b))?.f_detach()?;
    let identity = Tensor::f_stack(&ids, 0)?;
    let positions = rows_tensor(&positions, rig.vertex_count() * 3, device)?;
    Ok((Batch { inputs, targets, identity, positions, weights: b }, skipped))
}

/// The training epochs (seeded shuffles and input noise); the last epoch's mean latent and
/// geometry losses.
fn train_epochs(rig: &dyn FaceRig, model: &LandmarkModel, data: &Batch, scale: f64, config: &LandmarkTrainConfig, progress: &dyn Progress) -> Result<(f64, f64)> {
    let device = rig.device();
    let n = data.identity.size()[0] as usize;
    let mut opt = nn::Adam::default().build(&model.vs, config.learning_rate)?;
    let batch = config.batch_size.clamp(1, n);
    let steps_per_epoch = n.div_ceil(batch);
    let mut order: Vec<i64> = (0..n as i64).collect();
    let mut rng = config.seed ^ 0x5DEE_CE66;
    // The input noise comes from our own generator, from (seed, step) alone: torch's global one
    // is shared with every other thread (tests run in parallel) and would make runs differ.
    let mut noise_step = 0u64;
    let (mut last_latent, mut last_geometry) = (0.0, 0.0);
    progress.start("train landmarks", config.epochs as u64);
    for epoch in 0..config.epochs {
        progress::check(progress)?;
        for i in (1..n).rev() {
            rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            order.swap(i, ((rng >> 33) % (i as u64 + 1)) as usize);
        }
        let (mut sum_latent, mut sum_geometry) = (0.0, 0.0);
        for step in 0..steps_per_epoch {
            let idx = Tensor::from_slice(&order[step * batch..((step + 1) * batch).min(n)]).to_device(device);
            let mut x = data.inputs.f_index_select(0, &idx)?;
            if config.input_noise > 0.0 {
                noise_step += 1;
                let normals = SplitMix64(config.seed ^ noise_step.wrapping_mul(0x9E37_79B9_7F4A_7C15)).normals(x.numel());
                x = x.f_add(&Tensor::from_slice(&normals).f_view(x.size().as_slice())?.f_to_device(device)?.f_mul_scalar(config.input_noise)?)?;
            }
            let z = model.net.forward(&x);
            let latent = z.f_mse_loss(&data.targets.f_index_select(0, &idx)?, tch::Reduction::Mean)?;
            let decoded = rig.decode(&data.identity.f_index_select(0, &idx)?, &z)?;
            let geometry = decoded.f_sub(&data.positions.f_index_select(0, &idx)?)?.f_abs()?.f_mean(Kind::Float)?.f_div_scalar(scale)?;
            let loss = latent.f_add(&geometry.f_mul_scalar(config.geometry_weight)?)?;
            opt.backward_step(&loss);
            sum_latent += latent.double_value(&[]);
            sum_geometry += geometry.double_value(&[]);
        }
        last_latent = sum_latent / steps_per_epoch as f64;
        last_geometry = sum_geometry / steps_per_epoch as f64;
        if epoch % 20 == 0 || epoch + 1 == config.epochs {
            progress.message(&format!("epoch {epoch}: latent {last_latent:.5}, geometry {last_geometry:.5}"));
        }
        progress.advance(1);
    }
    Ok((last_latent, last_geometry))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn face() -> Vec<[f32; 2]> {
        (0..IBUG68).map(|i| [100.0 + 3.0 * i as f32, 200.0 + (i as f32 * 0.7).sin() * 20.0]).collect()
    }

    #[test]
    fn normalisation_removes_translation_and_scale() {
        let a = face();
        let b: Vec<[f32; 2]> = a.iter().map(|p| [2.5 * p[0] + 40.0, 2.5 * p[1] - 13.0]).collect();
        for center in [Center::Centroid, Center::NoseTip] {
            let (na, nb) = (normalize(&a, center).unwrap(), normalize(&b, center).unwrap());
            let diff = na.iter().zip(&nb).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
            assert!(diff < 1e-4, "{center:?}: {diff}");
            let iod = ((na[2 * 36] - na[2 * 45]).powi(2) + (na[2 * 36 + 1] - na[2 * 45 + 1]).powi(2)).sqrt();
            assert!((iod - 1.0).abs() < 1e-5);
        }
        let mut nan = a.clone();
        nan[3][1] = f32::NAN;
        assert!(normalize(&nan, Center::Centroid).is_none());
        let mut same = a;
        same[45] = same[36];
        assert!(normalize(&same, Center::Centroid).is_none());
    }

    #[test]
    fn track_files_read_and_lost_points_are_repaired_with_warnings() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.csv");
        let mut text = String::from("frame");
        for i in 0..IBUG68 {
            text += &format!(",x{i},y{i}");
        }
        text.push('\n');
        for f in 0..4 {
            text += &f.to_string();
            for (i, p) in face().iter().enumerate() {
                if (f == 1 && i == 36) || f == 2 {
                    text += ",,nan";
                } else {
                    text += &format!(",{},{}", p[0] + f as f32, p[1]);
                }
            }
            text.push('\n');
        }
        std::fs::write(&path, &text).unwrap();
        let track = LandmarkTrack::read(&path).unwrap();
        assert_eq!(track.frames, vec![0, 1, 2, 3]);
        assert!(track.points[1][36][0].is_nan());
        let (norm, warnings) = track.normalized(Center::Centroid, "t.csv");
        assert!(norm.iter().all(Option::is_some), "every frame repaired");
        assert!(warnings.iter().any(|w| w.contains("frame 1") && w.contains("36")), "{warnings:?}");
        assert!(warnings.iter().any(|w| w.contains("frame 2") && w.contains("no landmarks")), "{warnings:?}");

        std::fs::write(&path, text.replace("x5,", "x_5,")).unwrap();
        let err = LandmarkTrack::read(&path).unwrap_err().to_string();
        assert!(err.contains("t.csv") && err.contains("x_5"), "{err}");
        std::fs::write(&path, text.replacen(",103,", ",abc,", 1)).unwrap();
        let err = LandmarkTrack::read(&path).unwrap_err().to_string();
        assert!(err.contains("line 2") && err.contains("abc"), "{err}");

        let json = dir.path().join("t.json");
        let sets: Vec<Vec<[Option<f32>; 2]>> = vec![face().iter().map(|p| [Some(p[0]), Some(p[1])]).collect(), vec![[None, None]; IBUG68]];
        std::fs::write(&json, serde_json::json!({"fps": 30.0, "frames": [5, 6], "landmarks": sets}).to_string()).unwrap();
        let t = LandmarkTrack::read(&json).unwrap();
        assert_eq!((t.frames.clone(), t.fps), (vec![5, 6], Some(30.0)));
        assert!(t.points[1][0][0].is_nan());
        std::fs::write(&json, serde_json::json!({"landmarks": [[[1.0, 2.0]]]}).to_string()).unwrap();
        assert!(LandmarkTrack::read(&json).unwrap_err().to_string().contains("1 points"));

        // Issue 37: repeated or decreasing frame numbers are refused, naming both rows.
        std::fs::write(&json, serde_json::json!({"frames": [6, 6], "landmarks": sets}).to_string()).unwrap();
        let err = LandmarkTrack::read(&json).unwrap_err().to_string();
        assert!(err.contains("t.json (frames[1]): frame 6 appears twice, first at frames[0]"), "{err}");
        let swapped: String = text.lines().enumerate().map(|(i, l)| if i == 3 { l.replacen('2', "0", 1) } else { l.to_string() } + "\n").collect();
        std::fs::write(&path, swapped).unwrap();
        let err = LandmarkTrack::read(&path).unwrap_err().to_string();
        assert!(err.contains("t.csv (line 4): frame 0 appears twice, first at line 2"), "{err}");
    }
}
