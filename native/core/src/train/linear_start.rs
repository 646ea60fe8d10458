//! The linear start (`Config::linear_start`): before the first step, the linear shortcuts are set
//! to the quality bar's linear baseline — whitened PCA of the training neutrals' geometry for the
//! identity, each expression's mean delta over the training subjects' static shapes — and the last
//! layer of every nonlinear branch starts at zero. Step 0 then decodes exactly what the baseline
//! (`eval::quality_bar`) does (plus the fitted bilinear term, when the model has one), and training
//! only has to add what is nonlinear. Why: from a Glorot
//! start the network had to find the linear part itself and ended far above the baseline (1.70×
//! on the built-in 300-subject database after 24 epochs).
//!
//! The layout it writes (k identity components, E expressions, last decoder width w ≥ k + E):
//! - E_id: shortcut rows j < k = U_j / σ_j on the geometry part of the input (U_j the j-th
//!   principal direction of the training neutrals, σ_j its standard deviation), μ bias
//!   −shortcut·mean, μ weights 0: μ is the whitened PCA code, which suits the N(0, I) prior.
//! - E_exp: shortcut rows e < E = unit vectors, μ weights 0: z_exp starts with b itself.
//! - Both encoders: log σ² weights 0, bias ln START_SIGMA².
//! - D: shortcut units j < k carry z_id[j], units k + e carry z_exp[e]; the last nonlinear layer
//!   is zero, so the hidden activation is exactly those units. The heads' columns for them map
//!   the codes to the training neutrals by least squares (for the geometry: σ_j·U_j; the albedo
//!   follows the geometry's codes) and b to the mean deltas (geometry and albedo); their bias is
//!   the mean neutral. The heads' other columns keep their Glorot values for the nonlinear part.
//! - With `Config::bilinear_rank` k_b: the term W_bil·(z_id ⊗ P·z_exp) is fitted too, so step 0
//!   decodes the linear baseline plus, for each expression, a delta that is linear in the identity
//!   code (see [`fit_bilinear`]); its r units are the ones after k + E, and their head columns
//!   are the fit's output directions. Without free units W_bil and P start at zero.

use crate::dataset::Dataset;
use crate::model::FaceModel;
use crate::{Error, Result};
use tch::nn::Linear;
use tch::{Device, Kind, Tensor};

/// σ of both posteriors at step 0.
pub const START_SIGMA: f64 = 0.01;

/// What the linear start set, for the training log.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearStart {
    pub identity_components: usize,
    pub expressions: usize,
    /// Share of the training neutrals' variance the k components keep.
    pub identity_variance_kept: f64,
}

/// Sets `model`'s shortcuts to the linear model of `dataset`'s training samples (see the module
/// doc). Returns `Ok(None)` (and changes nothing) when the model has no shortcuts, there are
/// fewer than two training neutrals, or the last decoder width cannot hold k + E units.
pub fn apply(model: &mut FaceModel, dataset: &Dataset, train_samples: &[usize]) -> Result<Option<LinearStart>> {
    let cfg = model.meta.config();
    let e = dataset.expression_count();
    let last = *cfg.architecture.decoder_widths.last().expect("validated");
    let train_subjects = &dataset.meta().splits.train;
    let neutrals: Vec<usize> = train_subjects.iter().filter_map(|&s| dataset.neutral_of(s)).collect();
    let k = cfg.architecture.n_id.min(neutrals.len().saturating_sub(1));
    let net = &model.net;
    let (Some(_), Some(_), Some(_), Some(_)) = (&net.identity.encoder.shortcut, &net.expression.encoder.shortcut, &net.decoder.shortcut_id, &net.decoder.shortcut_exp) else {
        return Ok(None);
    };
    if k == 0 || k + e > last || e > cfg.architecture.n_exp {
        return Ok(None);
    }
    let targets = Targets { dataset, v3: dataset.vertex_count() * 3, normalisation: model.meta.normalisation, albedo: model.has_albedo() };
    let input_dim = model.net.identity.input_dim;
    let neutral_targets = targets.of(&neutrals);
    let Some(identity) = IdentityBasis::fit(&neutral_targets, targets.v3, input_dim, k) else {
        return Ok(None);
    };
    // Dynamic frames stay out: their weights are a linear fit to the frame, and fitting the
    // blendshapes to them again generalised worse to held-out subjects on the built-in database.
    let statics: Vec<usize> = train_samples.iter().copied().filter(|&i| dataset.is_static(i)).collect();
    // Each sample's own neutral is a row of `neutral_targets`, not read from the dataset again.
    let neutral_row: std::collections::HashMap<u32, i64> = neutrals.iter().enumerate().map(|(r, &n)| (dataset.subject(n), r as i64)).collect();
    let blendshapes = mean_blendshapes(&targets, &statics, &neutral_row, &neutral_targets, e);
    let finite = |t: &Tensor| t.isfinite().all().int64_value(&[]) == 1;
    if !finite(&blendshapes) || !finite(&identity.directions) {
        return Err(Error::format(dataset.path(), None, "the linear start's fit is not finite (NaN or inf in the training samples?)"));
    }
    let k = identity.k;
    let bilinear = match &model.net.decoder.bilinear {
        Some(_) if last > k + e => Some(fit_bilinear(dataset, &statics, &neutral_row, &neutral_targets, &identity.codes, &blendshapes, cfg.architecture.bilinear_rank.min(e), last - k - e, |s| targets.of(s))?),
        _ => None,
    };
    let writer = Writer { model, k, e, last, n_id: cfg.architecture.n_id, n_exp: cfg.architecture.n_exp, bilinear_rank: cfg.architecture.bilinear_rank, device: model.vs.device() };
    tch::no_grad(|| {
        writer.encoders(&identity, input_dim);
        writer.decoder(bilinear.as_ref());
        writer.heads(&identity, &blendshapes, bilinear.as_ref(), targets.v3);
    });
    Ok(Some(LinearStart { identity_components: k, expressions: e, identity_variance_kept: identity.kept }))
}

/// The decoder's targets of samples: normalised displacements, then (with albedo) albedo deltas.
struct Targets<'a> {
    dataset: &'a Dataset,
    v3: usize,
    normalisation: crate::model::Normalisation,
    albedo: bool,
}

impl Targets<'_> {
    fn rows(&self, samples: &[usize], field: for<'a> fn(&'a Dataset, usize) -> &'a [f32], scale: f32) -> Tensor {
        let flat: Vec<f32> = samples.iter().flat_map(|&i| field(self.dataset, i).iter().copied()).collect();
        Tensor::from_slice(&flat).view([samples.len() as i64, self.v3 as i64]).to_kind(Kind::Double) / scale as f64
    }

    fn of(&self, samples: &[usize]) -> Tensor {
        let g = self.rows(samples, geometry_row, self.normalisation.geometry_scale);
        if self.albedo {
            Tensor::cat(&[g, self.rows(samples, albedo_row, self.normalisation.albedo_scale)], 1)
        } else {
            g
        }
    }
}

/// The identity part of the linear start: whitened PCA of the training neutrals' geometry.
struct IdentityBasis {
    /// Components kept (those with a variance above round-off), at most the k asked for.
    k: usize,
    /// The identity input's mean over the training neutrals, and the neutrals' centred inputs.
    mean: Tensor,
    centred: Tensor,
    /// Unit principal directions U (k × geometry dim).
    directions: Tensor,
    /// The training neutrals' whitened codes (S × k, unit variance).
    codes: Tensor,
    /// U/σ padded with zeros over the albedo part of the input: E_id's shortcut.
    whiten: Tensor,
    /// Share of the neutrals' geometry variance the components keep.
    kept: f64,
    /// Identity input = target / `to_input`'s inverse (`FaceModel::identity_input`).
    to_input: f64,
}

impl IdentityBasis {
    /// None when no component has any variance.
    fn fit(neutral_targets: &Tensor, pca_dim: usize, input_dim: usize, k: usize) -> Option<Self> {
        // The identity input is the neutral's targets over √(input dim) (`FaceModel::identity_input`).
        let to_input = 1.0 / (input_dim as f64).sqrt();
        let x = neutral_targets * to_input;
        let mean = x.mean_dim(0, false, Kind::Double);
        let centred = &x - &mean;
        // The identity components are the neutral GEOMETRY's, as the baseline's; albedo follows
        // them by least squares in the heads.
        let centred_geometry = centred.narrow(1, 0, pca_dim as i64);
        // PCA through the S×S Gram matrix: S ≪ input dim, and this never forms an input-sized square.
        let (eigenvalues, eigenvectors) = centred_geometry.matmul(&centred_geometry.tr()).linalg_eigh("L");
        let total: f64 = eigenvalues.clamp_min(0.0).sum(Kind::Double).double_value(&[]);
        let s = neutral_targets.size()[0];
        let top = eigenvalues.flip([0]).narrow(0, 0, k as i64);
        let floor = 1e-12 * top.double_value(&[0]).max(f64::MIN_POSITIVE);
        let k = (0..k as i64).take_while(|&j| top.double_value(&[j]) > floor).count();
        if k == 0 {
            return None;
        }
        let top = top.narrow(0, 0, k as i64);
        let vectors = eigenvectors.flip([1]).narrow(1, 0, k as i64); // S × k
        // Each component's standard deviation σ, and the whitened codes Z = vectors·√(S − 1).
        let directions = (vectors.tr().matmul(&centred_geometry)) / top.sqrt().unsqueeze(1);
        let sigma = (&top / (s - 1) as f64).sqrt();
        let codes = &vectors * ((s - 1) as f64).sqrt();
        let kept = top.sum(Kind::Double).double_value(&[]) / total.max(f64::MIN_POSITIVE);
        let whiten = Tensor::cat(&[&directions / sigma.unsqueeze(1), Tensor::zeros([k as i64, (input_dim - pca_dim) as i64], (Kind::Double, Device::Cpu))], 1);
        Some(IdentityBasis { k, mean, centred, directions, codes, whiten, kept, to_input })
    }
}

/// Least-squares blendshapes B (E × outputs): target − own neutral's target ≈ b·B over the
/// training subjects' static shapes (with one-hot weights: each expression's mean delta, the
/// baseline's), accumulated in chunks so paper-scale data never sits in memory at once.
fn mean_blendshapes(targets: &Targets, statics: &[usize], neutral_row: &std::collections::HashMap<u32, i64>, neutral_targets: &Tensor, e: usize) -> Tensor {
    let dataset = targets.dataset;
    let outputs = neutral_targets.size()[1];
    let (mut btb, mut btr) = (Tensor::zeros([e as i64, e as i64], (Kind::Double, Device::Cpu)), Tensor::zeros([e as i64, outputs], (Kind::Double, Device::Cpu)));
    for chunk in statics.chunks(256) {
        let own: Vec<i64> = chunk.iter().map(|&i| neutral_row[&dataset.subject(i)]).collect();
        let residual = targets.of(chunk) - neutral_targets.index_select(0, &Tensor::from_slice(&own));
        let flat: Vec<f32> = chunk.iter().flat_map(|&i| dataset.blendweights(i).iter().copied()).collect();
        let b = Tensor::from_slice(&flat).view([chunk.len() as i64, e as i64]).to_kind(Kind::Double);
        btb = btb + b.tr().matmul(&b);
        btr = btr + b.tr().matmul(&residual);
    }
    // A tiny ridge keeps expressions that never occur (all-zero columns) at zero, not NaN.
    let ridge = 1e-8 * (btb.trace().double_value(&[]) / e as f64).max(1e-12);
    Tensor::linalg_solve(&(btb + Tensor::eye(e as i64, (Kind::Double, Device::Cpu)) * ridge), &btr, true)
}

/// Writes the linear start into a model's parameters (inside `no_grad`).
struct Writer<'a> {
    model: &'a FaceModel,
    /// Identity components, expressions, the last decoder width.
    k: usize,
    e: usize,
    last: usize,
    n_id: usize,
    n_exp: usize,
    bilinear_rank: usize,
    device: Device,
}

const CPU: (Kind, Device) = (Kind::Double, Device::Cpu);

impl Writer<'_> {
    fn put(&self, dst: &Tensor, src: &Tensor) {
        let mut dst = dst.shallow_clone();
        dst.copy_(&src.to_kind(Kind::Float).to_device(self.device));
    }

    fn zero(&self, layer: &Linear) {
        self.put(&layer.ws, &layer.ws.zeros_like());
        if let Some(b) = &layer.bs {
            self.put(b, &b.zeros_like());
        }
    }

    /// E_id: μ = (x − mean)·(U/σ)ᵀ; E_exp: z_exp starts with b; both posteriors narrow.
    fn encoders(&self, identity: &IdentityBasis, input_dim: usize) {
        let net = &self.model.net;
        let (enc_id, enc_exp) = (&net.identity.encoder, &net.expression.encoder);
        let (sc_id, sc_exp) = (enc_id.shortcut.as_ref().expect("checked"), enc_exp.shortcut.as_ref().expect("checked"));
        let (k, e) = (self.k as i64, self.e as i64);
        self.put(&sc_id.ws, &Tensor::cat(&[identity.whiten.shallow_clone(), Tensor::zeros([self.n_id as i64 - k, input_dim as i64], CPU)], 0));
        self.zero(&enc_id.mu);
        self.put(enc_id.mu.bs.as_ref().expect("μ head has a bias"), &Tensor::cat(&[-identity.whiten.matmul(&identity.mean), Tensor::zeros([self.n_id as i64 - k], CPU)], 0));
        self.put(&sc_exp.ws, &Tensor::eye_m(self.n_exp as i64, e, CPU));
        self.zero(&enc_exp.mu);
        // Both posteriors start narrow (σ = START_SIGMA for every input): a Glorot log σ² head
        // gives σ ≈ 1, noise as large as the whitened code, and the first epoch would spend
        // itself undoing that.
        for enc in [enc_id, enc_exp] {
            self.zero(&enc.logvar);
            let bias = enc.logvar.bs.as_ref().expect("log σ² head has a bias");
            self.put(bias, &Tensor::full([bias.size()[0]], (START_SIGMA * START_SIGMA).ln(), CPU));
        }
    }

    /// D: the hidden activation is [z_id (k), z_exp (E), bilinear units …, 0 …].
    fn decoder(&self, bilinear: Option<&BilinearFit>) {
        let dec = &self.model.net.decoder;
        let (k, e, last) = (self.k as i64, self.e as i64, self.last as i64);
        let unit_id = Tensor::zeros([last, self.n_id as i64], CPU);
        unit_id.narrow(0, 0, k).narrow(1, 0, k).copy_(&Tensor::eye(k, CPU));
        self.put(&dec.shortcut_id.as_ref().expect("checked").ws, &unit_id);
        let unit_exp = Tensor::zeros([last, self.n_exp as i64], CPU);
        unit_exp.narrow(0, k, e).narrow(1, 0, e).copy_(&Tensor::eye(e, CPU));
        self.put(&dec.shortcut_exp.as_ref().expect("checked").ws, &unit_exp);
        // The bilinear term: P's first rows mix b into the fitted expression patterns, W_bil
        // routes z_id ⊗ P·b to the free units k + E …, whose head columns get the fit's directions.
        if let Some(term) = &dec.bilinear {
            let (kc, n_id) = (self.bilinear_rank as i64, self.n_id as i64);
            let mixing = Tensor::zeros([kc, self.n_exp as i64], CPU);
            let ws = Tensor::zeros([last, n_id, kc], CPU);
            if let Some(fit) = bilinear {
                let (kb, r) = (fit.patterns.size()[1], fit.head_side.size()[0]);
                mixing.narrow(0, 0, kb).narrow(1, 0, e).copy_(&fit.patterns.tr());
                // unit_side rows are (pattern j, component a); W_bil's columns (a, j).
                let units = fit.unit_side.reshape([kb, k, r]).permute([2, 1, 0]);
                ws.narrow(0, k + e, r).narrow(1, 0, k).narrow(2, 0, kb).copy_(&units);
            }
            self.put(&term.exp.ws, &mixing);
            self.put(&term.out.ws, &ws.reshape([last, n_id * kc]));
        }
        match dec.hidden.last() {
            Some(layer) => self.zero(layer),
            None => {
                self.zero(&dec.input_id);
                self.zero(&dec.input_exp);
            }
        }
    }

    /// Heads: outputs = mean neutral + Σ_j z_j C_j + Σ_e b_e B_e, C = the least-squares map of
    /// the whitened codes to the neutrals' outputs (for the geometry, σ_j·U_j).
    fn heads(&self, identity: &IdentityBasis, blendshapes: &Tensor, bilinear: Option<&BilinearFit>, v3: usize) {
        let dec = &self.model.net.decoder;
        let (k, e) = (self.k as i64, self.e as i64);
        let s = identity.codes.size()[0];
        let scale = 1.0 / identity.to_input;
        let identity_columns = (&identity.centred * scale).tr().matmul(&identity.codes) / (s - 1) as f64; // outputs × k
        let columns = Tensor::cat(&[identity_columns, blendshapes.tr()], 1); // outputs × (k + E)
        let bias = &identity.mean * scale;
        let heads = [Some(&dec.geometry), dec.albedo.as_ref()];
        for (h, head) in heads.into_iter().enumerate() {
            let Some(head) = head else { continue };
            let part = |t: &Tensor, dim: i64| t.narrow(dim, h as i64 * v3 as i64, v3 as i64);
            let ws = head.ws.to_device(Device::Cpu).to_kind(Kind::Double);
            ws.narrow(1, 0, k + e).copy_(&part(&columns, 0));
            if let Some(fit) = bilinear {
                ws.narrow(1, k + e, fit.head_side.size()[0]).copy_(&part(&fit.head_side.tr(), 0));
            }
            self.put(&head.ws, &ws);
            self.put(head.bs.as_ref().expect("heads have a bias"), &part(&bias, 0));
        }
    }
}

/// Ridge weight of the bilinear fit, on whitened codes (unit variance over the training subjects):
/// on the built-in 300-subject database λ = 0, 10 and 100 gave held-out static delta errors of
/// 0.0623, 0.0619 and 0.0627 mm (mean deltas: 0.0813), 1000 gave 0.0747.
const BILINEAR_RIDGE: f64 = 10.0;

/// The linear start's bilinear term: how each expression's delta moves with the identity.
struct BilinearFit {
    /// E × kb: the expression patterns (b → P·b), orthonormal columns.
    patterns: Tensor,
    /// (kb · k) × r: each free unit's weights on pattern ⊗ identity component.
    unit_side: Tensor,
    /// r × outputs: each free unit's output direction.
    head_side: Tensor,
}

/// Fits residual − b·B ≈ Σ_e b_e (z·G_e) over the training statics (ridge on the E·k features
/// b ⊗ z, z the subject's whitened code), keeps the kb expression patterns that carry most of G,
/// and passes them through the r ≤ `free` spare units of the last layer: G ≈ P·H, H ≈ A·Σ·V (both
/// truncations by eigen-decompositions of small Gram matrices), A·Σ^½ into W_bil and Σ^½·V into
/// the heads. Memory: G is E·k × outputs doubles.
#[allow(clippy::too_many_arguments)]
fn fit_bilinear(
    dataset: &Dataset,
    statics: &[usize],
    neutral_row: &std::collections::HashMap<u32, i64>,
    neutral_targets: &Tensor,
    codes: &Tensor,
    blendshapes: &Tensor,
    kb: usize,
    free: usize,
    targets: impl Fn(&[usize]) -> Tensor,
) -> Result<BilinearFit> {
    let cpu = (Kind::Double, Device::Cpu);
    let (e, k) = (blendshapes.size()[0], codes.size()[1]);
    let outputs = blendshapes.size()[1];
    let features = e * k;
    let (mut ftf, mut ftr) = (Tensor::zeros([features, features], cpu), Tensor::zeros([features, outputs], cpu));
    for chunk in statics.chunks(256) {
        let own = Tensor::from_slice(&chunk.iter().map(|&i| neutral_row[&dataset.subject(i)]).collect::<Vec<i64>>());
        let flat: Vec<f32> = chunk.iter().flat_map(|&i| dataset.blendweights(i).iter().copied()).collect();
        let b = Tensor::from_slice(&flat).view([chunk.len() as i64, e]).to_kind(Kind::Double);
        let residual = targets(chunk) - neutral_targets.index_select(0, &own) - b.matmul(blendshapes);
        let phi = (b.unsqueeze(2) * codes.index_select(0, &own).unsqueeze(1)).reshape([chunk.len() as i64, features]);
        ftf = ftf + phi.tr().matmul(&phi);
        ftr = ftr + phi.tr().matmul(&residual);
    }
    let g = Tensor::linalg_solve(&(ftf + Tensor::eye(features, cpu) * BILINEAR_RIDGE), &ftr, true); // rows (e, a)
    let by_expression = g.reshape([e, k * outputs]);
    let (_, vectors) = by_expression.matmul(&by_expression.tr()).linalg_eigh("L");
    let patterns = vectors.flip([1]).narrow(1, 0, kb as i64); // E × kb
    let h = patterns.tr().matmul(&by_expression).reshape([kb as i64 * k, outputs]); // rows (j, a)
    let (values, vectors) = h.matmul(&h.tr()).linalg_eigh("L");
    let sorted = values.flip([0]);
    let floor = 1e-12 * sorted.double_value(&[0]).max(f64::MIN_POSITIVE);
    let r = (0..free.min(kb * k as usize) as i64).take_while(|&j| sorted.double_value(&[j]) > floor).count() as i64;
    let sigma = sorted.narrow(0, 0, r).sqrt();
    let a = vectors.flip([1]).narrow(1, 0, r);
    let v = a.tr().matmul(&h) / sigma.unsqueeze(1);
    let root = sigma.sqrt();
    let fit = BilinearFit { patterns, unit_side: &a * root.unsqueeze(0), head_side: v * root.unsqueeze(1) };
    if [&fit.unit_side, &fit.head_side].iter().any(|t| t.isfinite().all().int64_value(&[]) != 1) {
        return Err(Error::format(dataset.path(), None, "the linear start's bilinear fit is not finite (NaN or inf in the training samples?)"));
    }
    Ok(fit)
}

/// What `Config::fixed_linear_identity` keeps as the linear start set it, as (variable, gradient
/// mask) pairs for [`crate::train::optimizer::Adam::with_masks`]: the decoder's identity shortcut
/// and the geometry head's bias entirely, the geometry head's weights in the identity units'
/// columns. The identity units are the last hidden units the identity shortcut routes z_id to
/// (its non-zero rows), so this holds as well for a model resumed from a checkpoint.
pub fn fixed_identity(model: &FaceModel) -> Option<Vec<(String, Tensor)>> {
    let routing = model.net.decoder.shortcut_id.as_ref()?;
    let trained_units = tch::no_grad(|| routing.ws.abs().sum_dim_intlist([1i64].as_slice(), false, Kind::Float).eq(0.0).to_kind(Kind::Float).unsqueeze(0));
    let fixed = || Tensor::zeros([1], (Kind::Float, routing.ws.device()));
    Some(vec![
        ("decoder.geometry.bias".into(), fixed()),
        ("decoder.geometry.weight".into(), trained_units),
        ("decoder.shortcut_id.weight".into(), fixed()),
    ])
}

fn geometry_row(d: &Dataset, i: usize) -> &[f32] {
    bytemuck::cast_slice(d.displacement(i))
}

fn albedo_row(d: &Dataset, i: usize) -> &[f32] {
    bytemuck::cast_slice(d.albedo_delta(i).expect("dataset has albedo"))
}

#[cfg(test)]
mod tests {
    use crate::dataset::Dataset;
    use crate::model::face_model::tests::small_config;
    use crate::eval::quality_bar::compare_linear;
    use crate::dataset::testing::{write_spec, Spec};
    use crate::train::{train, TrainOptions};

    fn dataset(dir: &std::path::Path) -> Dataset {
        dataset_of(dir, Spec { subjects: 14, expressions: 5, side: 12, albedo: true, validation: 3, dynamic_subjects: 2, frames: 4 })
    }

    fn dataset_of(dir: &std::path::Path, spec: Spec) -> Dataset {
        let path = dir.join("start.sdfmdata");
        write_spec(&path, spec);
        Dataset::open(&path).unwrap()
    }

    #[test]
    fn step_zero_is_the_linear_baseline() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path());
        let untrained = |linear_start| {
            let config = { let mut c = small_config(); c.training.epochs = 0; c.training.linear_start = linear_start; c.architecture.bilinear_rank = 0; c };
            train(&d, &TrainOptions::new(config).unwrap(), &crate::progress::Silent).unwrap().0
        };
        let c = compare_linear(&untrained(true), &d).unwrap();
        assert_eq!(c.identity_components, 8);
        assert!((c.model_error - c.linear_error).abs() < 1e-4 * c.linear_error, "model {} vs linear {}", c.model_error, c.linear_error);
        let glorot = compare_linear(&untrained(false), &d).unwrap();
        assert!(glorot.model_error > 2.0 * c.linear_error, "a Glorot start is far from the baseline: {}", glorot.model_error);
    }

    #[test]
    fn the_bilinear_start_fits_how_expressions_follow_the_identity() {
        // The test data's expression amplitudes and phases depend on the identity; a fit of how
        // needs more training subjects than the other tests' 11.
        let dir = tempfile::tempdir().unwrap();
        let d = dataset_of(dir.path(), Spec { subjects: 60, expressions: 5, side: 12, albedo: true, validation: 10, dynamic_subjects: 2, frames: 4 });
        let untrained = |bilinear_rank| {
            let config = { let mut c = small_config(); c.training.epochs = 0; c.architecture.bilinear_rank = bilinear_rank; c };
            train(&d, &TrainOptions::new(config).unwrap(), &crate::progress::Silent).unwrap().0
        };
        let linear = compare_linear(&untrained(0), &d).unwrap().model_error;
        let mut errors = Vec::new();
        for rank in [2, 5, 9] {
            let m = untrained(rank);
            errors.push(compare_linear(&m, &d).unwrap().model_error);
            // P's rows past the dataset's 5 expressions stay zero.
            let p = m.vs.variables()["decoder.bilinear_exp.weight"].copy();
            assert_eq!(p.size(), [rank as i64, 16]);
            assert_eq!(p.narrow(0, 5.min(rank) as i64, (rank as i64 - 5).max(0)).abs().sum(tch::Kind::Float).double_value(&[]), 0.0);
        }
        // Held-out errors (mean-delta linear start: 0.434 here): two patterns already cut it by a
        // third, five (all expressions) more; more than five patterns cannot add anything.
        assert!(errors[0] < 0.8 * linear && errors[1] < errors[0], "{errors:?} vs {linear}");
        assert!((errors[2] - errors[1]).abs() < 1e-6 * linear, "{errors:?}");
    }

    #[test]
    fn fixed_linear_identity_trains_all_but_the_geometrys_identity_part() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path());
        let run = |epochs, fixed_linear_identity| {
            let config = { let mut c = small_config(); c.training.epochs = epochs; c.training.fixed_linear_identity = fixed_linear_identity; c };
            train(&d, &TrainOptions::new(config).unwrap(), &crate::progress::Silent).unwrap().0
        };
        let (start, fixed, free) = (run(0, true), run(3, true), run(3, false));
        let var = |m: &crate::model::FaceModel, name: &str| m.vs.variables()[name].copy();
        let same = |a: &tch::Tensor, b: &tch::Tensor| a.equal(b);
        // The identity units are the rows the start routed z_id to (as many as the training
        // neutrals have components: 3 here).
        let masks = super::fixed_identity(&start).unwrap();
        let units = masks.iter().find(|(n, _)| n == "decoder.geometry.weight").unwrap().1.view([-1]).eq(0.0).nonzero().view([-1]);
        assert_eq!(units.size(), [3]);
        let identity_columns = |m: &crate::model::FaceModel| var(m, "decoder.geometry.weight").index_select(1, &units);
        let other_columns = |m: &crate::model::FaceModel| var(m, "decoder.geometry.weight").narrow(1, 3, 61);
        assert!(same(&identity_columns(&start), &identity_columns(&fixed)));
        assert!(!same(&identity_columns(&start), &identity_columns(&free)));
        assert!(!same(&other_columns(&start), &other_columns(&fixed)));
        for name in ["decoder.geometry.bias", "decoder.shortcut_id.weight"] {
            assert!(same(&var(&start, name), &var(&fixed, name)), "{name} moved");
            assert!(!same(&var(&start, name), &var(&free, name)), "{name} did not train without the option");
        }
        // z_id must still learn the neutral's albedo: E_id and the albedo head train.
        for name in ["identity_encoder.shortcut.weight", "decoder.albedo.weight", "decoder.albedo.bias"] {
            assert!(!same(&var(&start, name), &var(&fixed, name)), "{name} did not train");
        }
        assert!(fixed.meta.training.fixed_linear_identity);
        assert!(fixed.vs.variables().values().all(|t| t.requires_grad()), "the returned model is trainable again");
        // Without the linear start there is nothing to fix, and the stored config says so.
        let config = { let mut c = small_config(); c.training.epochs = 1; c.architecture.decoder_widths = vec![32, 12]; c };
        let skipped = train(&d, &TrainOptions::new(config).unwrap(), &crate::progress::Silent).unwrap().0;
        assert!(!skipped.meta.training.fixed_linear_identity);
    }

    #[test]
    fn skipped_when_the_last_width_cannot_hold_the_units() {
        let dir = tempfile::tempdir().unwrap();
        let d = dataset(dir.path());
        // n_id 8 + 5 expressions > 12 units: the run keeps the Glorot start (and says so).
        let config = { let mut c = small_config(); c.training.epochs = 0; c.architecture.decoder_widths = vec![32, 12]; c };
        let mut m = crate::model::FaceModel::new(&config, d.meta().expressions.clone(), d.meta().unit, crate::model::face_model::Template::from_dataset(&d), super::super::geometry::normalisation(&d, &d.samples_in(crate::dataset::Split::Train)), tch::Device::Cpu).unwrap();
        let before = m.decode_blendweights(&m.sample_identity(1), &[0.5; 5]).unwrap();
        assert!(super::apply(&mut m, &d, &d.samples_in(crate::dataset::Split::Train)).unwrap().is_none());
        assert_eq!(m.decode_blendweights(&m.sample_identity(1), &[0.5; 5]).unwrap(), before);
    }
}
