//! The configuration of a semantic deep face model ([`Architecture`]: what its file's network
//! is) and of its training ([`Training`]: how a run makes one), filled together as one flat
//! [`Config`] by TOML files, CLI flags and Python dicts (a [`Settings`] type); every key has the
//! paper's or a measured default, its meaning and reason listed in `KEYS` (rendered into
//! docs/config.md).

use crate::device::DeviceChoice;
use crate::settings::{serialised_keys, Key, Settings};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// What a model's network is: stored in every model file (its `architecture`), read by every
/// load and decode; a checkpoint resumes only with the same.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Architecture {
    pub n_id: usize,
    pub n_exp: usize,
    pub encoder_residual_layers: usize,
    pub leaky_slope: f64,
    pub decoder_widths: Vec<usize>,
    pub linear_shortcuts: bool,
    pub bilinear_rank: usize,
    pub albedo: bool,
}

/// How a run trains a model: its start, losses, optimiser, schedule and bookkeeping. A model
/// file keeps them (its `training`) as provenance; nothing that decodes reads them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Training {
    pub linear_start: bool,
    pub fixed_linear_identity: bool,
    pub trunk_identity_noise: f64,
    pub true_weights: bool,
    pub rig_poses: usize,
    pub reestimate_turns: usize,
    pub reestimate_from: ReestimateFrom,
    pub geometry_weight: f64,
    pub contact_weight: f64,
    pub albedo_weight: f64,
    pub kl_id_weight: f64,
    pub kl_exp_weight: f64,
    pub kl_warmup_epochs: usize,
    pub learning_rate: f64,
    pub learning_rate_schedule: LearningRateSchedule,
    pub batch_size: usize,
    pub epochs: usize,
    pub seed: u64,
    pub device: DeviceChoice,
    pub validate_every: usize,
    pub checkpoint_every: usize,
}

/// Both, as the one flat set of keys that TOML files, CLI flags and Python dicts fill (`n_id`,
/// `epochs`, … side by side); each key belongs to exactly one part.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Config {
    pub architecture: Architecture,
    pub training: Training,
}

/// What a model was trained on, named so that a model trained on what no studio has is not
/// mistaken for one trained on captures (docs/model.md, "Training protocols").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Protocol {
    /// Poses drawn from a ground-truth rig and dynamic frames on the weights that made them:
    /// the built-in database's defaults, which no capture has.
    Rig,
    /// Only what a capture has: static scans with their expression names and performances with
    /// fitted (or re-estimated) weights (`rig_poses = 0`, `true_weights = false`; the paper's).
    Studio,
    /// One of the two a capture lacks, not both.
    Mixed,
}

impl Protocol {
    /// From what training read: rig poses, and dynamic frames on their true weights (all of them
    /// for `all_true`, none of them for `none_true`; with no dynamic frames both hold).
    pub fn of(rig_poses: bool, all_true: bool, none_true: bool) -> Self {
        match (rig_poses, all_true, none_true) {
            (true, true, _) => Protocol::Rig,
            (false, _, true) => Protocol::Studio,
            _ => Protocol::Mixed,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Protocol::Rig => "rig",
            Protocol::Studio => "studio",
            Protocol::Mixed => "mixed",
        }
    }

    /// One line saying what the name means.
    pub fn meaning(self) -> &'static str {
        match self {
            Protocol::Rig => "rig poses and true blendweights, which no capture has",
            Protocol::Studio => "only what a capture has: named static scans, performances on estimated weights",
            Protocol::Mixed => "either rig poses or true blendweights, not both",
        }
    }
}

impl std::fmt::Display for Protocol {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({})", self.name(), self.meaning())
    }
}

/// What the first `reestimate_turns` turn fits the dynamic frames' weights through (the reason
/// for the default: `reestimate_from` in `Config`'s `KEYS`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReestimateFrom {
    /// The network as trained on every sample, the frames on their stored fits.
    Fit,
    /// A network whose first part trained on the samples of known weights alone (the named
    /// static scans, the neutrals, rig poses where there are any), so it never saw the fits.
    Statics,
}

/// The learning rate over a run (the reason for the default: `learning_rate_schedule` in
/// `Config`'s `KEYS`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LearningRateSchedule {
    /// `learning_rate` throughout.
    Constant,
    /// From `learning_rate` down to 0 at the last step along half a cosine.
    Cosine,
}

impl Default for Architecture {
    fn default() -> Self {
        Architecture {
            n_id: 32,
            n_exp: 256,
            encoder_residual_layers: 4,
            leaky_slope: 0.2,
            decoder_widths: vec![512, 512, 128],
            linear_shortcuts: true,
            bilinear_rank: 0,
            albedo: true,
        }
    }
}

impl Default for Training {
    fn default() -> Self {
        Training {
            linear_start: true,
            fixed_linear_identity: true,
            trunk_identity_noise: 0.1,
            true_weights: true,
            rig_poses: 96,
            reestimate_turns: 0,
            reestimate_from: ReestimateFrom::Fit,
            geometry_weight: 1.0,
            contact_weight: 1.0,
            albedo_weight: 0.25,
            kl_id_weight: 1e-4,
            kl_exp_weight: 1e-5,
            kl_warmup_epochs: 10,
            learning_rate: 5e-4,
            learning_rate_schedule: LearningRateSchedule::Cosine,
            batch_size: 32,
            epochs: 200,
            seed: 0,
            device: DeviceChoice::Auto,
            validate_every: 5,
            checkpoint_every: 10,
        }
    }
}

impl Serialize for Config {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct Flat<'a> {
            #[serde(flatten)]
            architecture: &'a Architecture,
            #[serde(flatten)]
            training: &'a Training,
        }
        Flat { architecture: &self.architecture, training: &self.training }.serialize(serializer)
    }
}

impl<'de> Deserialize<'de> for Config {
    /// From the flat keys; a key of neither part is an error naming it (serde's `flatten` cannot
    /// deny unknown fields, so the split is done here).
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> std::result::Result<Self, D::Error> {
        use serde::de::Error as _;
        let flat = serde_json::Map::<String, serde_json::Value>::deserialize(deserializer)?;
        Config::from_flat(flat).map_err(D::Error::custom)
    }
}

impl Config {
    /// Splits flat keys into the two parts; unknown keys are an error naming them.
    pub fn from_flat(flat: serde_json::Map<String, serde_json::Value>) -> std::result::Result<Self, String> {
        let (architecture_keys, training_keys) = (serialised_keys(&Architecture::default()), serialised_keys(&Training::default()));
        let (mut architecture, mut training) = (serde_json::Map::new(), serde_json::Map::new());
        for (key, value) in flat {
            if architecture_keys.contains(&key) {
                architecture.insert(key, value);
            } else if training_keys.contains(&key) {
                training.insert(key, value);
            } else {
                let mut known = [architecture_keys.clone(), training_keys.clone()].concat();
                known.sort();
                return Err(format!("unknown field `{key}`, expected one of {}", known.join(", ")));
            }
        }
        Ok(Config {
            architecture: serde_json::from_value(serde_json::Value::Object(architecture)).map_err(|e| e.to_string())?,
            training: serde_json::from_value(serde_json::Value::Object(training)).map_err(|e| e.to_string())?,
        })
    }

    /// The architecture's and the training's checks (what [`Settings::load`] runs once).
    pub fn validate(&self) -> Result<()> {
        self.architecture.validate()?;
        self.training.validate()
    }
}

impl Settings for Config {
    const TITLE: &'static str = "Model: architecture and training";
    const USED_BY: &'static str = "`sdfm train --config FILE` (TOML, or JSON by extension; flags such as \
        `--epochs` override single keys), `sdfm.model.train(…, config={…})` in Python. One flat set of keys: \
        `n_id` … `albedo` are the architecture, stored in every model file (its `architecture`) and \
        read by every decode, so a checkpoint resumes only with the same; the rest are training, kept \
        in the model file (its `training`) as provenance.";
    /// Each key's meaning and the measured reason for its default (docs/config.md is rendered from it).
    const KEYS: &'static [Key] = &[
        // Architecture: kept in every model file, read by every load and decode.
        Key {
            name: "n_id",
            meaning: "Identity latent size (paper §3.3: 32).",
            why: "",
        },
        Key {
            name: "n_exp",
            meaning: "Expression latent size (paper §3.3: 256).",
            why: "",
        },
        Key {
            name: "encoder_residual_layers",
            meaning: "Residual layers in each encoder, each as wide as its latent (paper: four).",
            why: "",
        },
        Key {
            name: "leaky_slope",
            meaning: "Negative slope of every leaky ReLU.",
            why: "",
        },
        Key {
            name: "decoder_widths",
            meaning: "Hidden widths of the joint decoder D on [z_id, z_exp]; the last one is the input of the geometry \
                      and albedo heads.",
            why: "Why a last width of 128: the geometry head is a (last width) × (V·3) matrix read in full on \
                  every decode, so its bytes ÷ memory bandwidth is a floor per decode. At 49k vertices a width of \
                  128 is 128·147k·4 B = 75 MB, ≈ 2.5–3.4 ms at 22–30 GB/s, which with E_exp, the trunk (< 0.2 ms: \
                  small matrices), the copy out (0.6 MB) and Blender's ≈ 6.5 ms mesh write stays well inside the \
                  16.7 ms of 60 updates/s; 256 doubles the floor to 5–7 ms and leaves almost no margin, 64 halves \
                  it but caps the output at a 64-dimensional span. Measured with `sdfm model bench --widths \
                  64,128,256` (one thread, the 2-core development machine shared with other builds, ≈ 4.5 GB/s \
                  effective): geometry-only decode best 8.3 / 17.4 / 31.7 ms for 64 / 128 / 256 — linear in the \
                  width, i.e. bandwidth-bound as predicted. The trunk layers before the head carry the \
                  nonlinearity and cost almost nothing; they are 512 wide since the true-weight training (was 256; \
                  the wider trunk was not measured alone). A last width of 256 on the quality bar (`sdfm synth \
                  --subjects 300 --vertices 3000 --seed 91`, 60 epochs, geometry-only, `sdfm model probe`) moved \
                  no nonlinearity figure beyond the seed spread (docs/model.md), so the head stays at 128.",
        },
        Key {
            name: "linear_shortcuts",
            meaning: "Linear shortcuts beside the nonlinear paths: each encoder's input → μ, and [z_id, z_exp] → the \
                      decoder's last hidden layer (added after its activation).",
            why: "Why (not in the paper): with a few hundred training identities the purely nonlinear identity \
                  path generalises poorly. On the built-in 300-subject database (`sdfm synth --subjects 300 \
                  --vertices 3000 --texture-size 0 --dynamic-subjects 8 --frames 120`, 24 epochs) the held-out \
                  mean vertex error was 1.73 mm without the shortcuts and 0.65 mm with them (`sdfm train … \
                  --config` with `linear_shortcuts = false` / the defaults), although the held-out neutrals lie \
                  within 0.06 mm of the span of the training neutrals. The network can still learn any \
                  nonlinearity on top; the shortcuts only make the linear part easy to find.",
        },
        Key {
            name: "bilinear_rank",
            meaning: "Rank k of the decoder's bilinear term W_bil·(z_id ⊗ P·z_exp), added to its last hidden layer \
                      beside the shortcuts (0: none; model files from before it read as 0). It reads the clean z_id, \
                      so how an expression moves a face can depend on the face, smoothly, without the trunk's \
                      memorising path. The linear start fits it (`train::linear_start`): each expression's delta \
                      linear in the identity code (ridge), its min(k, E) strongest expression patterns, through the \
                      last layer's units the shortcuts leave free. A decode adds an n_id·k-wide product and one n_id·k \
                      × (last width) matrix: nothing beside the head.",
            why: "Why: a linear model misses that a smile differs from face to face, and the trunk could not learn \
                  it from 240 identities without memorising them. On the built-in 300-subject database (12 epochs, \
                  `sdfm model compare-linear`): the fitted start alone is at 0.972× the baseline; trained \
                  geometry-only 0.973× (0.996× without the term), with albedo 0.999× and 0.995× (seeds 0, 1; \
                  1.018× without). Starting the term at zero instead, training never found it (1.023×, k = 16).\n\n\
                  Why 0 now (since the true-weight training): the trunk learns how expressions depend on the face, \
                  nonlinearly, and the fitted term only holds it back. On the quality bar (`sdfm synth --subjects \
                  300 --vertices 3000 --seed 91`, `--epochs 120 --geometry-only`, seeds 0 and 1, `sdfm model \
                  probe` on the 30 test subjects; docs/model.md) k = 0 against 24: non-additive R² on intermediate \
                  intensities 0.86 / 0.86 against 0.81 / 0.74, on pairs 0.86 / 0.88 against 0.85 / 0.83, on the \
                  dynamic frames 0.90 / 0.89 against 0.82 / 0.81, extrapolation below 0 0.75 / 0.67 against 0.68 / \
                  0.46; the same Δ error on intermediate intensities and pairs, a little worse on three or more \
                  (0.88–0.91× against 0.83–0.86× the best closed-form model); the same total error (0.544–0.554×); \
                  fewer flipped triangles and self-intersections over the sweeps (22–26 k against 28–29 k). The \
                  fitted start itself is what breaks meshes: with the term it breaks 169–229 of 690 sweep shapes \
                  per in-range weight, without it 8–24.",
        },
        Key {
            name: "albedo",
            meaning: "Model the albedo when the dataset has it (E_id reads the neutral's albedo deltas, D gets the \
                     albedo head). False gives a geometry-only model from any dataset: the decoder reads half the \
                     weights per decode, and z_id holds the shape alone. On the built-in 300-subject database (12 \
                     epochs) that is what decides the quality bar: 0.996 and 1.000 (seeds 0, 1) against the PCA-32 + \
                     mean-delta baseline geometry-only, 1.018 with albedo, whose identity must share the 32 \
                     dimensions of z_id with the shape.",
            why: "",
        },

        // Training: kept in a model file as provenance.
        Key {
            name: "linear_start",
            meaning: "With `linear_shortcuts`: before the first step, set the shortcuts to the linear model of the \
                      training data (whitened PCA identity + least-squares blendshapes) and start the last layer of \
                      each nonlinear branch at zero (`train::linear_start`), so training begins at the linear baseline \
                      and learns only the nonlinear rest. The paper's layers keep their Glorot initialisation \
                      otherwise.",
            why: "Why (with the rig poses, the quality bar at 40 epochs, seed 0; docs/model.md): without it the Δ \
                  error is 0.53 / 0.57 / 0.64× the best closed-form model on intermediate intensities, pairs and \
                  three or more (0.45 / 0.49–0.51 / 0.55–0.57× with it) and the total error 0.665× the linear \
                  baseline (0.50–0.51×); what it costs is extrapolation below 0.",
        },
        Key {
            name: "fixed_linear_identity",
            meaning: "With the linear start: keep the geometry's linear identity part as the start set it — the \
                      decoder's identity shortcut, the geometry head's columns for those units and its bias (the mean \
                      neutral) — so z_id → geometry stays the PCA basis and training adds to it only what the \
                      nonlinear trunk learns. E_id and the albedo head still train: z_id must also carry the neutral's \
                      albedo, which the geometry's PCA code does not.",
            why: "Why: trained, these parts fit the training identities' surface detail and lose on new ones. On \
                  the built-in 300-subject database after 12 epochs, the bar's ratio (`sdfm model compare-linear`) \
                  was 1.092 with every part trained and 1.018 with this and `trunk_identity_noise`, and the \
                  held-out albedo error halved (0.0134 → 0.0072). Fixing E_id and the albedo head's identity part \
                  as well reached 0.999, but then a new face's albedo cannot be encoded (0.115). On the quality \
                  bar's nonlinearity figures (`sdfm model probe`, 60 epochs, with the bilinear term then in the \
                  defaults; docs/model.md) switching it off moved no figure beyond the seed spread, and the total \
                  error rose a little (0.577× against 0.532–0.544×). With the rig poses (40 epochs, seed 0): off, \
                  every figure within the seed spread (total 0.511×): still not justified by the yardstick.",
        },
        Key {
            name: "trunk_identity_noise",
            meaning: "With `linear_shortcuts`: σ of the Gaussian noise added, in training only, to the trunk's copy of \
                      z_id (the shortcut's copy stays clean); z_id is whitened, so 1 is the spread of the training \
                      identities.",
            why: "Why: the trunk sees a clean z_id as a key to each training identity and memorises its residual; \
                  blurred by noise it can only learn what varies smoothly with the identity, such as how an \
                  expression's shape depends on the face (the part a linear model misses). Measured with \
                  `fixed_linear_identity` (300 subjects, 12 epochs): 1.042 without noise, 1.018 with σ = 1; with \
                  E_id fixed too, σ = 2 blurred more than it helped (1.003 against 0.999). It is 0.1 since the \
                  true-weight training, where the trunk must learn how expressions depend on the face (the change \
                  from 1 was made with it and not measured alone). On the quality bar (60 epochs, docs/model.md) σ \
                  = 0 moved no nonlinearity figure beyond the seed spread; the sweeps had more self-intersections \
                  (35 k against 27–31 k). With the rig poses (40 epochs, seeds 0 and 1, paired against the \
                  defaults): σ = 0 lowers the Δ error on pairs and three or more by 0.007–0.012 mm (5–7 %, \
                  intervals excluding 0) at the same total error, and breaks about twice the shapes in the \
                  sliders' range (33 and 16 at 0.25–1 against 16 and 10; the own linear rig 25). Kept at 0.1 for \
                  the in-range meshes; both seeds are within the 0.6× target either way.",
        },
        Key {
            name: "true_weights",
            meaning: "Train dynamic frames on the blendweights that made them where the dataset records them (the \
                      built-in database), instead of the least-squares fitted weights the dataset stores (the paper's \
                      protocol, for captures without true weights). Fitted weights absorb the non-additive part into a \
                      linear fit, so the network is never shown what a combination does beyond adding up. Datasets \
                      without true weights train on their fitted ones either way.",
            why: "Why: on `sdfm synth --subjects 120 --vertices 1000 --texture-size 0 --dynamic-subjects 120 \
                  --frames 60 --seed 11` (12 epochs, geometry-only, `sdfm model probe` on the 12 test subjects) \
                  the non-additive R² on held-out dynamic frames was 0.95 [0.89, 0.98] with true weights and 0.00 \
                  [−0.04, 0.03] with the fitted ones; on intermediate intensities 0.77 against 0.00 \
                  (docs/model.md, the ablation).",
        },
        Key {
            name: "rig_poses",
            meaning: "Poses per training subject drawn from the built-in database's rig (`train::rig_poses`): random \
                      combinations of 1–6 expressions at weights in [0.1, 1], evaluated by each training subject's \
                      ground-truth rig and trained on beside the dataset's samples (their true weights known). \
                      Datasets without a rig (captures, imports) ignore it. 0 turns it off.",
            why: "Why 96 (not in the paper, whose captures have no rig): the stored frames hold few poses of many \
                  expressions at once (the bar's 5,760 dynamic training frames: 808 with three or more above 0.3, \
                  18 with five), and showing those more often did not help; fresh poses did. On the quality bar \
                  (docs/model.md; `sdfm train bar/dataset.sdfmdata --epochs 40 --geometry-only`, 42,920 steps \
                  against the 42,360 of 120 epochs without them), seeds 0 / 1, `sdfm model probe` on the 30 test \
                  subjects: non-additive R² on three or more 0.92 / 0.92 (without: 0.60 / 0.63), identity-specific \
                  0.88 / 0.88 (0.44 / 0.45), Δ error 0.55× / 0.57× the best closed-form model (0.78× / 0.77×); \
                  pairs 0.49× / 0.51× (0.58×), total held-out error 0.496× / 0.513× the linear baseline (0.570× / \
                  0.551×). What it costs: extrapolation below 0 (R² 0.38 / 0.32 against 0.65 / 0.57), which \
                  training never shows.",
        },
        Key {
            name: "reestimate_turns",
            meaning: "Turns of blendweights re-estimated through the network (`train::reestimate`), for dynamic \
                      frames that train on their stored fitted weights (captures; the studio protocol): the run's \
                      epochs are cut into turns + 1 equal parts, and before each part after the first every such \
                      training frame's weights are fitted through the decoder as trained so far (its subject's \
                      identity code fixed, weights in [0, 2], a small L1 pull), starting from the current ones, \
                      and train from then on. Needs nothing a capture lacks. 0 turns it off. A resumed run \
                      re-estimates once from the checkpoint's model when it resumes past the first part.",
            why: "Why 0: not measured to help yet (docs/model.md, \"Training protocols\").",
        },
        Key {
            name: "reestimate_from",
            meaning: "What the first `reestimate_turns` turn fits the weights through. `\"fit\"`: the network as trained \
                      so far on every sample, the dynamic frames on their stored least-squares fits. `\"statics\"`: \
                      statics first — the run's first part trains on the samples whose weights are known (the named \
                      static scans and the neutrals; rig poses where there are any), each epoch as many steps as a \
                      full one, so the network learns each identity's own expressions without ever seeing the fitted \
                      weights; the first turn fits the frames through that network (from their stored fits) and the \
                      rest of the run trains on every sample. Needs `reestimate_turns` ≥ 1.",
            why: "Why \"fit\": statics first did not help (docs/model.md, \"Statics first\"). On `sdfm synth --subjects \
                  40 --vertices 800 --seed 4242 --texture-size 0 --dynamic-subjects 40 --frames 60`, studio settings, \
                  3 epochs, one turn, `sdfm model probe --split test`: the held-out frames' weights re-estimated \
                  through it were no closer to the true ones than least squares (RMS 0.332 against 0.331, \
                  difference +0.001 [-0.046, 0.106]) and its non-additive R² at true weights stayed about 0 \
                  (-0.015 on dynamic frames, 0.011 on pairs); one seed.",
        },
        Key {
            name: "geometry_weight",
            meaning: "Weight of the L1 loss on (normalised) geometry.",
            why: "",
        },
        Key {
            name: "contact_weight",
            meaning: "Weight of the contact loss (`train::contact`): vertex pairs that touch in the training data \
                      (closed lips and lids) may open past their target but not close past it, in the L1's units. 0 \
                      turns it off (and skips the search for pairs).",
            why: "Why 1 (not in the paper): without it a trained model's held-out faces had their closed lips pass \
                  through each other in a quarter of the sweep's in-range shapes (the L1 on each vertex does not \
                  see a 0.1 mm error that crosses two touching rows). On the quality bar (`sdfm synth --subjects \
                  300 --vertices 3000 --seed 91`, 120 epochs, geometry-only, `sdfm model probe` on the 30 test \
                  subjects; docs/model.md), seeds 0 / 1: self-intersections over the [-1, 2] sweeps 10,217 / \
                  12,023 against 22,006 / 25,526 without it (the own linear rig: 15,405), broken shapes 531 / 580 \
                  against 1,710 / 1,760 (rig 609), at the in-range weights 0.25, 0.5, 1: 2, 0, 7 / 3, 2, 6 against \
                  160, 155, 194 (rig 2, 5, 18); every nonlinearity figure within the seed spread or better (Δ \
                  error on pairs 0.584× / 0.583× the best closed-form model against 0.605× / 0.584×), total error \
                  0.570× / 0.551× against 0.554× / 0.544×. Pairs within half an edge instead of one (only the \
                  lips' middle) left 15,400 self-intersections and 127–163 broken shapes per in-range weight (seed \
                  0). With the rig poses (40 epochs, seed 0): off, every nonlinearity figure within the seed \
                  spread, and 45,634 self-intersections and 2,766 broken shapes (340–366 per in-range weight) \
                  against 12.5–13.7 k and 541–708.",
        },
        Key {
            name: "albedo_weight",
            meaning: "Weight of the L1 loss on (normalised) albedo deltas; ignored without albedo.",
            why: "Why 0.25: z_id's 32 dimensions hold the neutral's albedo as well as its shape, so weight on the \
                  albedo is taken from the geometry. On the built-in 300-subject database (12 epochs, with the \
                  bilinear term; held-out mean vertex error / mean absolute linear-RGB albedo error): 0.5 gave \
                  0.3831 mm / 0.0079, 0.25 gave 0.3800 mm / 0.0092 (0.991× and 0.986× the linear baseline, seeds 0 \
                  and 1), 0.1 gave 0.3779 mm / 0.0144.",
        },
        Key {
            name: "kl_id_weight",
            meaning: "KL weight of the identity latent (after warm-up).",
            why: "",
        },
        Key {
            name: "kl_exp_weight",
            meaning: "KL weight of the expression latent (after warm-up).",
            why: "",
        },
        Key {
            name: "kl_warmup_epochs",
            meaning: "Epochs over which both KL weights rise linearly from 0 to their value.",
            why: "",
        },
        Key {
            name: "learning_rate",
            meaning: "Adam learning rate (paper §3.5: 5e-4).",
            why: "",
        },
        Key {
            name: "learning_rate_schedule",
            meaning: "How the learning rate changes over the run's steps: `constant` (the paper states only the \
                      rate) or `cosine`, from `learning_rate` down to 0 at the last step along half a cosine \
                      (Loshchilov & Hutter 2017, without restarts). The schedule spans the run's `epochs`, so a run \
                      interrupted and resumed with the same `epochs` replays exactly; resuming with more epochs \
                      stretches what is left of it.",
            why: "Why cosine: an L1 loss keeps its gradient's size near the optimum, so at a constant rate Adam \
                  keeps jittering the weights by about the rate; the decay lets the last epochs settle. With the \
                  rig poses (the quality bar, 40 epochs, seed 0): constant was 0.52 / 0.55 / 0.61× on the Δ errors \
                  and 0.629× in total, against 0.45 / 0.49–0.51 / 0.55–0.57× and 0.50–0.51×.",
        },
        Key {
            name: "batch_size",
            meaning: "Samples per step.",
            why: "",
        },
        Key {
            name: "epochs",
            meaning: "Passes over the training samples; the learning-rate schedule spans them.",
            why: "",
        },
        Key {
            name: "seed",
            meaning: "Seeds initialisation, shuffling and the reparametrisation noise.",
            why: "",
        },
        Key {
            name: "device",
            meaning: "Where training runs.",
            why: "",
        },
        Key {
            name: "validate_every",
            meaning: "Validate every this many epochs (and after the last).",
            why: "",
        },
        Key {
            name: "checkpoint_every",
            meaning: "Write a checkpoint every this many epochs when a checkpoint folder is given.",
            why: "",
        },
    ];

    fn validate(&self) -> Result<()> {
        Config::validate(self)
    }
}

impl Architecture {
    pub fn validate(&self) -> Result<()> {
        let positive = |name: &str, v: usize| if v == 0 { Err(Error::invalid(name, v, "must be at least 1")) } else { Ok(()) };
        positive("n_id", self.n_id)?;
        positive("n_exp", self.n_exp)?;
        if self.decoder_widths.is_empty() || self.decoder_widths.contains(&0) {
            return Err(Error::invalid("decoder_widths", format!("{:?}", self.decoder_widths), "needs at least one layer, none of width 0"));
        }
        if !(0.0..1.0).contains(&self.leaky_slope) {
            return Err(Error::invalid("leaky_slope", self.leaky_slope, "must be in [0, 1)"));
        }
        Ok(())
    }
}

impl Training {
    pub fn validate(&self) -> Result<()> {
        let positive = |name: &str, v: usize| if v == 0 { Err(Error::invalid(name, v, "must be at least 1")) } else { Ok(()) };
        positive("batch_size", self.batch_size)?;
        positive("validate_every", self.validate_every)?;
        positive("checkpoint_every", self.checkpoint_every)?;
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return Err(Error::invalid("learning_rate", self.learning_rate, "must be positive"));
        }
        if !(self.trunk_identity_noise >= 0.0 && self.trunk_identity_noise.is_finite()) {
            return Err(Error::invalid("trunk_identity_noise", self.trunk_identity_noise, "must be a finite σ ≥ 0"));
        }
        if self.reestimate_from == ReestimateFrom::Statics && self.reestimate_turns == 0 {
            return Err(Error::invalid(
                "reestimate_from",
                "\"statics\"",
                "needs reestimate_turns ≥ 1 (the turn that fits the dynamic frames' weights through the network trained on the statics)",
            ));
        }
        for (name, w) in [("geometry_weight", self.geometry_weight), ("contact_weight", self.contact_weight), ("albedo_weight", self.albedo_weight), ("kl_id_weight", self.kl_id_weight), ("kl_exp_weight", self.kl_exp_weight)] {
            if !(w >= 0.0 && w.is_finite()) {
                return Err(Error::invalid(name, w, "must be a finite weight ≥ 0"));
            }
        }
        Ok(())
    }

    /// The protocol these settings ask for, on a dataset with a rig and true weights (what a model
    /// file from before the protocol was recorded says; a run records what it actually read).
    pub fn protocol(&self) -> Protocol {
        let truth = self.true_weights;
        Protocol::of(self.rig_poses > 0, truth, !truth)
    }

    /// The learning rate of step `step` (0-based) of a run of `total_steps`.
    pub fn learning_rate_at(&self, step: u64, total_steps: u64) -> f64 {
        match self.learning_rate_schedule {
            LearningRateSchedule::Constant => self.learning_rate,
            LearningRateSchedule::Cosine => {
                let t = (step as f64 / total_steps.max(1) as f64).clamp(0.0, 1.0);
                self.learning_rate * 0.5 * (1.0 + (std::f64::consts::PI * t).cos())
            }
        }
    }

    /// The KL weight factor in [0, 1] at (fractional) `epoch` of the linear warm-up.
    pub fn kl_ramp(&self, epoch: f64) -> f64 {
        if self.kl_warmup_epochs == 0 {
            1.0
        } else {
            (epoch / self.kl_warmup_epochs as f64).clamp(0.0, 1.0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_key_is_documented_once() {
        crate::settings::check_keys::<Config>().unwrap();
    }

    #[test]
    fn toml_defaults_and_unknown_keys() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.toml");
        std::fs::write(&p, "n_id = 8\nepochs = 3\ndevice = \"cpu\"\n").unwrap();
        let c = Config::from_file(&p).unwrap();
        assert_eq!((c.architecture.n_id, c.architecture.n_exp, c.training.epochs, c.training.device), (8, 256, 3, DeviceChoice::Cpu));
        std::fs::write(&p, "n_idd = 8\n").unwrap();
        let err = Config::from_file(&p).unwrap_err().to_string();
        assert!(err.contains("c.toml") && err.contains("n_idd"), "{err}");
        std::fs::write(&p, "learning_rate_schedule = \"cosine2\"\n").unwrap();
        let err = Config::from_file(&p).unwrap_err().to_string();
        assert!(err.contains("c.toml") && err.contains("cosine2"), "{err}");
        let o = Config::default().with_overrides(&serde_json::json!({"batch_size": 4})).unwrap();
        assert_eq!(o.training.batch_size, 4);
        assert!(Config::default().with_overrides(&serde_json::json!({"batch_size": 0})).is_err());
    }

    #[test]
    fn cosine_schedule_falls_from_the_rate_to_zero_and_constant_stays() {
        let c = Training { learning_rate: 1e-3, ..Training::default() };
        assert_eq!(c.learning_rate_at(0, 100), 1e-3);
        assert!((c.learning_rate_at(50, 100) - 5e-4).abs() < 1e-12);
        assert!(c.learning_rate_at(100, 100).abs() < 1e-12);
        assert!(c.learning_rate_at(30, 100) > c.learning_rate_at(31, 100));
        let k = Training { learning_rate_schedule: LearningRateSchedule::Constant, ..c };
        assert_eq!(k.learning_rate_at(99, 100), 1e-3);
    }

    #[test]
    fn flat_keys_split_into_the_two_parts_and_serialise_back_flat() {
        let c: Config = serde_json::from_value(serde_json::json!({"n_id": 8, "epochs": 3, "contact_weight": 0.5})).unwrap();
        assert_eq!((c.architecture.n_id, c.training.epochs, c.training.contact_weight), (8, 3, 0.5));
        let flat = serde_json::to_value(&c).unwrap();
        assert_eq!((flat["n_id"].as_u64(), flat["epochs"].as_u64()), (Some(8), Some(3)));
        assert_eq!(serde_json::from_value::<Config>(flat).unwrap(), c);
        // No key is in both parts.
        let (a, t) = (serialised_keys(&Architecture::default()), serialised_keys(&Training::default()));
        assert!(a.iter().all(|k| !t.contains(k)), "{a:?} {t:?}");
        let err = serde_json::from_value::<Config>(serde_json::json!({"n_idd": 8})).unwrap_err().to_string();
        assert!(err.contains("n_idd") && err.contains("n_id"), "{err}");
    }
}
