//! The model file: one safetensors file with the network weights (`net.*`), the template
//! (`mesh.*`) and JSON metadata (`ModelMeta`: format, version, architecture, expressions,
//! normalisation, provenance). Loading validates the format, the version and every tensor's
//! dtype and shape, and names the file in every error. Tensors under `super_resolution.` are
//! left for the super-resolution network (optional companion).

use super::config::Config;
use super::face_model::{FaceModel, ModelMeta, Template, FORMAT, FORMAT_VERSION};
use crate::io::tensor_file::{write_tensor_file, DType, TensorFile, TensorSpec};
use crate::io::weights::{check_implied, Implied};
use crate::{Error, Result};
use std::collections::BTreeMap;
use std::path::Path;
use tch::{nn, Device, Tensor};

pub const META_KEY: &str = "sdfm";
pub const WEIGHTS_PREFIX: &str = "net.";
pub const SUPER_RESOLUTION_PREFIX: &str = "super_resolution.";

/// A named host copy of a tensor, ready for `write_tensor_file`.
pub struct HostTensor {
    pub spec: TensorSpec,
    pub bytes: Vec<u8>,
}

impl HostTensor {
    pub fn f32(name: impl Into<String>, shape: &[usize], values: &[f32]) -> Self {
        HostTensor { spec: TensorSpec::new(name, DType::F32, shape), bytes: bytemuck::cast_slice(values).to_vec() }
    }
    pub fn i32(name: impl Into<String>, shape: &[usize], values: &[u32]) -> Self {
        HostTensor { spec: TensorSpec::new(name, DType::I32, shape), bytes: bytemuck::cast_slice(values).to_vec() }
    }
    pub fn from_tensor(name: impl Into<String>, t: &Tensor) -> Result<Self> {
        let shape: Vec<usize> = t.size().iter().map(|&d| d as usize).collect();
        let values = crate::tensor_ops::to_host_f32(t)?;
        Ok(Self::f32(name, &shape, &values))
    }
}

/// Every variable of `vs` as `prefix + name`, sorted by name.
pub fn var_tensors(vs: &nn::VarStore, prefix: &str) -> Result<Vec<HostTensor>> {
    let mut vars: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    vars.iter().map(|(n, t)| HostTensor::from_tensor(format!("{prefix}{n}"), t)).collect()
}

pub fn write_tensors(path: &Path, meta_json: String, tensors: &[HostTensor]) -> Result<()> {
    let meta = BTreeMap::from([(META_KEY.to_string(), meta_json)]);
    let refs: Vec<(TensorSpec, &[u8])> = tensors.iter().map(|t| (t.spec.clone(), t.bytes.as_slice())).collect();
    write_tensor_file(path, &meta, &refs)
}

pub(crate) fn template_tensors(t: &Template) -> Vec<HostTensor> {
    let v = t.reference.len();
    let mut out = vec![
        HostTensor::f32("mesh.reference", &[v, 3], bytemuck::cast_slice(&t.reference)),
        HostTensor::f32("mesh.uvs", &[t.uvs.len(), 2], bytemuck::cast_slice(&t.uvs)),
        HostTensor::i32("mesh.triangles", &[t.triangles.len(), 3], bytemuck::cast_slice(&t.triangles)),
        HostTensor::i32("mesh.triangle_uvs", &[t.triangle_uvs.len(), 3], bytemuck::cast_slice(&t.triangle_uvs)),
    ];
    if let Some(m) = &t.mean_albedo {
        out.push(HostTensor::f32("mesh.mean_albedo", &[v, 3], bytemuck::cast_slice(m)));
    }
    out
}

pub(crate) fn read_template(file: &TensorFile, meta: &ModelMeta) -> Result<Template> {
    let path = file.path();
    let v = meta.vertex_count;
    let rows3 = |name: &str| -> Result<Vec<[f32; 3]>> {
        let values = file.f32s(name, &[Some(v), Some(3)])?;
        crate::io::weights::check_finite(path, name, &[v, 3], values)?;
        Ok(bytemuck::cast_slice(values).to_vec())
    };
    let indices = |name: &str, limit: usize| -> Result<Vec<[u32; 3]>> {
        let ix = file.i32s(name, &[None, Some(3)])?;
        if let Some(bad) = ix.iter().find(|&&i| i < 0 || i as usize >= limit) {
            return Err(Error::format(path, Some(format!("tensor '{name}'")), format!("index {bad} out of range 0..{limit}")));
        }
        Ok(bytemuck::cast_slice(ix).to_vec())
    };
    let uv_values = file.f32s("mesh.uvs", &[None, Some(2)])?;
    crate::io::weights::check_finite(path, "mesh.uvs", &[uv_values.len() / 2, 2], uv_values)?;
    let uvs: Vec<[f32; 2]> = bytemuck::cast_slice(uv_values).to_vec();
    let triangles = indices("mesh.triangles", v)?;
    let triangle_uvs = indices("mesh.triangle_uvs", uvs.len())?;
    if !triangle_uvs.is_empty() && triangle_uvs.len() != triangles.len() {
        return Err(Error::format(path, Some("tensor 'mesh.triangle_uvs'".into()), format!("{} rows for {} triangles", triangle_uvs.len(), triangles.len())));
    }
    let mean_albedo = match (meta.has_albedo, file.has("mesh.mean_albedo")) {
        (true, true) => Some(rows3("mesh.mean_albedo")?),
        (false, false) => None,
        (true, false) => return Err(Error::format(path, Some("tensor 'mesh.mean_albedo'".into()), "missing, but the metadata says the model has albedo")),
        (false, true) => return Err(Error::format(path, Some("tensor 'mesh.mean_albedo'".into()), "present, but the metadata says the model has no albedo")),
    };
    super::face_model::check_parts(&meta.parts, v, triangles.len()).map_err(|why| Error::format(path, Some("metadata 'parts'".into()), why))?;
    Ok(Template { reference: rows3("mesh.reference")?, mean_albedo, triangles, uvs, triangle_uvs })
}

impl FaceModel {
    /// Writes the model file atomically. `extra` tensors (e.g. `super_resolution.*`) are stored
    /// alongside.
    pub fn save_with(&self, path: &Path, extra: Vec<HostTensor>) -> Result<()> {
        let mut tensors = template_tensors(&self.template);
        tensors.extend(var_tensors(&self.vs, WEIGHTS_PREFIX)?);
        for t in &extra {
            if !t.spec.name.starts_with(SUPER_RESOLUTION_PREFIX) {
                return Err(Error::invalid("tensor", &t.spec.name, format!("extra tensors must be under '{SUPER_RESOLUTION_PREFIX}'")));
            }
        }
        tensors.extend(extra);
        write_tensors(path, serde_json::to_string(&self.meta).expect("meta serialises"), &tensors)
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        self.save_with(path, Vec::new())
    }

    /// Reads the metadata, validating format and version (and, as every open does, the file's
    /// checksum).
    pub fn read_meta(path: &Path) -> Result<ModelMeta> {
        Self::read_meta_of(&TensorFile::open(path)?)
    }

    /// [`FaceModel::read_meta`] of a file already open (`sdfm model info` also says what it
    /// found of the checksum).
    pub fn read_meta_of(file: &TensorFile) -> Result<ModelMeta> {
        read_meta_of(file)
    }

    /// Loads a model file onto `device`, validating version, every tensor's shape, and that
    /// no tensor is left unexplained.
    pub fn load(path: &Path, device: Device) -> Result<Self> {
        let file = TensorFile::open(path)?;
        let meta = read_meta_of(&file)?;
        let template = read_template(&file, &meta)?;
        check_implied(&file, implied_tensors(&meta))?;
        let mut model = FaceModel::new(&meta.config(), meta.expressions.clone(), meta.unit, template, meta.normalisation, device)
            .map_err(|e| Error::format(path, Some("metadata".into()), e.to_string()))?;
        let known = model.vs.variables();
        for name in file.names() {
            let explained = name.starts_with("mesh.")
                || name.starts_with(SUPER_RESOLUTION_PREFIX)
                || name.strip_prefix(WEIGHTS_PREFIX).is_some_and(|n| known.contains_key(n));
            if !explained {
                return Err(Error::format(path, Some(format!("tensor '{name}'")), "unexpected: the architecture in the metadata has no such tensor"));
            }
        }
        crate::io::weights::load_varstore(&file, &model.vs, WEIGHTS_PREFIX, false)?;
        model.meta = meta;
        Ok(model)
    }
}

/// The tensors the metadata's architecture implies (see [`Implied`]), each size introduced by
/// the entry before the ones that use it; `vertex_count` was checked against `mesh.reference`.
fn implied_tensors(meta: &ModelMeta) -> Vec<Implied> {
    let c = &meta.architecture;
    let (n_id, n_exp, w, k) = (c.n_id, c.n_exp, &c.decoder_widths, c.bilinear_rank);
    let p = |name: String| format!("{WEIGHTS_PREFIX}{name}");
    let id_input = meta.vertex_count.saturating_mul(if meta.has_albedo { 6 } else { 3 });
    let mut out = vec![
        Implied::new("architecture.n_id", n_id, p("identity_encoder.mu.weight".into()), &[n_id, n_id]),
        Implied::new("architecture.n_exp", n_exp, p("expression_encoder.mu.weight".into()), &[n_exp, n_exp]),
        Implied::new("vertex_count", meta.vertex_count, p("identity_encoder.input.weight".into()), &[n_id, id_input]),
        Implied::new("expressions", meta.expressions.len(), p("expression_encoder.input.weight".into()), &[n_exp, meta.expressions.len()]),
    ];
    if let Some(last) = c.encoder_residual_layers.checked_sub(1) {
        out.push(Implied::new("architecture.encoder_residual_layers", c.encoder_residual_layers, p(format!("identity_encoder.blocks.{last}.fc.weight")), &[n_id, n_id]));
        out.push(Implied::new("architecture.encoder_residual_layers", c.encoder_residual_layers, p(format!("expression_encoder.blocks.{last}.fc.weight")), &[n_exp, n_exp]));
    }
    let widths = format!("{w:?}");
    if let (Some(&first), Some(&last)) = (w.first(), w.last()) {
        out.push(Implied::new("architecture.decoder_widths", &widths, p("decoder.input_id.weight".into()), &[first, n_id]));
        out.extend(w.windows(2).enumerate().map(|(i, pair)| Implied::new("architecture.decoder_widths", &widths, p(format!("decoder.hidden.{i}.weight")), &[pair[1], pair[0]])));
        out.push(Implied::new("architecture.decoder_widths", &widths, p("decoder.geometry.weight".into()), &[meta.vertex_count.saturating_mul(3), last]));
        if k > 0 {
            out.push(Implied::new("architecture.bilinear_rank", k, p("decoder.bilinear_exp.weight".into()), &[k, n_exp]));
            out.push(Implied::new("architecture.bilinear_rank", k, p("decoder.bilinear.weight".into()), &[last, n_id.saturating_mul(k)]));
        }
        if c.linear_shortcuts {
            out.push(Implied::new("architecture.linear_shortcuts", true, p("decoder.shortcut_id.weight".into()), &[last, n_id]));
        }
    }
    out
}

/// Version 2 kept the architecture and the training settings in one flat `config`; version 3
/// stores them apart. Version 2 files written before the decoder's bilinear term have none, and
/// those written before training read true weights trained on the dataset's fitted ones (the
/// defaults differ).
fn version_2_to_3(path: &Path, raw: &mut serde_json::Value) -> Result<()> {
    let at = || Some("metadata 'config'".to_string());
    let Some(serde_json::Value::Object(mut flat)) = raw.as_object_mut().and_then(|m| m.remove("config")) else {
        return Err(Error::format(path, at(), "missing: a version 2 model keeps its settings there"));
    };
    flat.entry("bilinear_rank").or_insert(0.into());
    flat.entry("true_weights").or_insert(false.into());
    flat.entry("rig_poses").or_insert(0.into());
    let config = Config::from_flat(flat).map_err(|e| Error::format(path, at(), e))?;
    raw["architecture"] = serde_json::to_value(&config.architecture).expect("serialises");
    raw["training"] = serde_json::to_value(&config.training).expect("serialises");
    raw["version"] = FORMAT_VERSION.into();
    Ok(())
}

/// Where a model's config enters from a file (a model's or a checkpoint's metadata): its one
/// validation, naming the file and the part.
pub(crate) fn check_config(meta: &ModelMeta, path: &Path) -> Result<()> {
    meta.architecture.validate().map_err(|e| Error::format(path, Some("metadata 'architecture'".into()), e.to_string()))?;
    meta.training.validate().map_err(|e| Error::format(path, Some("metadata 'training'".into()), e.to_string()))
}

fn read_meta_of(file: &TensorFile) -> Result<ModelMeta> {
    let path = file.path();
    let mut raw: serde_json::Value = file.metadata_json(META_KEY)?;
    let format = raw.get("format").and_then(|f| f.as_str()).unwrap_or("");
    if format != FORMAT {
        return Err(Error::format(path, Some("metadata 'format'".into()), format!("is '{format}', expected '{FORMAT}' (not an sdfm model file)")));
    }
    let version = raw.get("version").and_then(|v| v.as_u64());
    match version {
        Some(v) if v == FORMAT_VERSION as u64 => {
            // Models trained before the rig poses trained without them (the default may differ).
            if let Some(training) = raw.get_mut("training").and_then(|t| t.as_object_mut()) {
                training.entry("rig_poses").or_insert(0.into());
            }
        }
        Some(2) => version_2_to_3(path, &mut raw)?,
        _ => {
            return Err(Error::format(
                path,
                Some("metadata 'version'".into()),
                format!("is {}, this sdfm reads model versions 2 and {FORMAT_VERSION}; retrain or convert the model with a matching sdfm", version.map_or("missing".into(), |v| v.to_string())),
            ))
        }
    }
    let mut meta: ModelMeta = serde_json::from_value(raw).map_err(|e| Error::format(path, Some("metadata 'sdfm'".into()), e.to_string()))?;
    // Files from before the protocol was recorded: what their training settings asked for.
    meta.provenance.protocol = Some(meta.protocol());
    check_config(&meta, path)?;
    if meta.vertex_count == 0 || meta.expressions.is_empty() {
        return Err(Error::format(path, Some("metadata".into()), "vertex_count and expressions must be non-empty"));
    }
    // Names become CSV columns (`sdfm fit`, `sdfm edit`) and slider labels.
    for (i, name) in meta.expressions.iter().enumerate() {
        crate::dataset::format::check_expression_name(name).map_err(|why| Error::format(path, Some(format!("metadata 'expressions[{i}]'")), format!("{name:?}: {why}")))?;
        if let Some(j) = meta.expressions[..i].iter().position(|n| n == name) {
            return Err(Error::format(path, Some(format!("metadata 'expressions[{i}]'")), format!("{name:?} is also expressions[{j}]: a slider per name")));
        }
    }
    if let Some(prior) = &meta.identity_prior {
        prior.check(meta.architecture.n_id).map_err(|why| Error::format(path, Some("metadata 'identity_prior'".into()), why))?;
    }
    if let Some(bad) = meta.landmark_vertices.iter().flatten().find(|&&i| i as usize >= meta.vertex_count) {
        return Err(Error::format(path, Some("metadata 'landmark_vertices'".into()), format!("vertex {bad} is out of range: the model has {} vertices", meta.vertex_count)));
    }
    Ok(meta)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::face_model::tests::tiny_model;

    fn rewrite_meta(src: &Path, dst: &Path, edit: impl Fn(&mut serde_json::Value), drop_tensor: Option<&str>) {
        let f = TensorFile::open(src).unwrap();
        let mut meta: serde_json::Value = f.metadata_json(META_KEY).unwrap();
        edit(&mut meta);
        let tensors: Vec<HostTensor> = f
            .names()
            .filter(|n| Some(*n) != drop_tensor)
            .map(|n| {
                let shape = f.shape(n).unwrap().to_vec();
                let dtype = if n.ends_with("triangles") || n.ends_with("triangle_uvs") { DType::I32 } else { DType::F32 };
                HostTensor { spec: TensorSpec::new(n, dtype, &shape), bytes: f.bytes(n, dtype, &vec![None; shape.len()]).unwrap().to_vec() }
            })
            .collect();
        write_tensors(dst, meta.to_string(), &tensors).unwrap();
    }

    #[test]
    fn save_load_decodes_identically() {
        let dir = tempfile::tempdir().unwrap();
        let (_, m) = tiny_model(dir.path(), true);
        let path = dir.path().join("m.sdfm");
        m.save(&path).unwrap();
        let l = FaceModel::load(&path, Device::Cpu).unwrap();
        assert_eq!(l.meta, m.meta);
        assert_eq!(l.template, m.template);
        let z = m.sample_identity(1);
        let b = [0.3, 0.0, 1.0, 0.1];
        assert_eq!(l.decode_blendweights(&z, &b).unwrap(), m.decode_blendweights(&z, &b).unwrap());
        assert_eq!(FaceModel::read_meta(&path).unwrap().vertex_count, m.vertex_count());
    }

    /// Rewrites version 3 metadata as version 2 wrote it (one flat `config`), without `missing`.
    fn as_version_2(meta: &mut serde_json::Value, missing: &str) {
        let m = meta.as_object_mut().unwrap();
        let mut flat = m.remove("architecture").unwrap().as_object().unwrap().clone();
        flat.extend(m.remove("training").unwrap().as_object().unwrap().clone());
        flat.remove(missing);
        m.insert("config".into(), flat.into());
        m.insert("version".into(), 2.into());
    }

    #[test]
    fn version_2_files_load_with_their_settings_split() {
        let dir = tempfile::tempdir().unwrap();
        let (_, m) = tiny_model(dir.path(), false);
        let (saved, old) = (dir.path().join("saved.sdfm"), dir.path().join("v2.sdfm"));
        m.save(&saved).unwrap();
        rewrite_meta(&saved, &old, |meta| as_version_2(meta, "none"), None);
        let back = FaceModel::load(&old, tch::Device::Cpu).unwrap();
        assert_eq!((&back.meta.architecture, &back.meta.training, back.meta.version), (&m.meta.architecture, &m.meta.training, FORMAT_VERSION));
        let (z, b) = (m.sample_identity(3), [0.5, 0.0, 1.0, 0.2]);
        assert_eq!(back.decode_blendweights(&z, &b).unwrap(), m.decode_blendweights(&z, &b).unwrap());
        // Version 1 and a version 2 file without its config are refused, by name.
        let v1 = dir.path().join("v1.sdfm");
        rewrite_meta(&saved, &v1, |meta| meta["version"] = 1.into(), None);
        let err = FaceModel::load(&v1, tch::Device::Cpu).unwrap_err().to_string();
        assert!(err.contains("v1.sdfm") && err.contains("version") && err.contains("is 1"), "{err}");
        let bare = dir.path().join("bare.sdfm");
        rewrite_meta(&saved, &bare, |meta| meta["version"] = 2.into(), None);
        let err = FaceModel::load(&bare, tch::Device::Cpu).unwrap_err().to_string();
        assert!(err.contains("bare.sdfm") && err.contains("config"), "{err}");
    }

    #[test]
    fn files_from_before_true_weight_training_say_they_trained_on_fitted_weights() {
        let dir = tempfile::tempdir().unwrap();
        let (_, m) = tiny_model(dir.path(), false);
        assert!(m.meta.training.true_weights, "the default trains on true weights");
        let (saved, old) = (dir.path().join("saved.sdfm"), dir.path().join("old.sdfm"));
        m.save(&saved).unwrap();
        rewrite_meta(&saved, &old, |meta| as_version_2(meta, "true_weights"), None);
        assert!(!FaceModel::load(&old, tch::Device::Cpu).unwrap().meta.training.true_weights);
        assert!(FaceModel::load(&saved, tch::Device::Cpu).unwrap().meta.training.true_weights);
    }

    #[test]
    fn files_from_before_rig_poses_say_they_trained_without_them() {
        let dir = tempfile::tempdir().unwrap();
        let (_, mut m) = tiny_model(dir.path(), false);
        m.meta.training.rig_poses = 7;
        let (saved, old) = (dir.path().join("saved.sdfm"), dir.path().join("old.sdfm"));
        m.save(&saved).unwrap();
        rewrite_meta(&saved, &old, |meta| { meta["training"].as_object_mut().unwrap().remove("rig_poses"); }, None);
        assert_eq!(FaceModel::load(&old, tch::Device::Cpu).unwrap().meta.training.rig_poses, 0);
        assert_eq!(FaceModel::load(&saved, tch::Device::Cpu).unwrap().meta.training.rig_poses, 7);
    }

    #[test]
    fn the_training_protocol_is_recorded_and_older_files_derive_it_from_their_settings() {
        use crate::model::Protocol;
        let dir = tempfile::tempdir().unwrap();
        let (_, mut m) = tiny_model(dir.path(), false);
        m.meta.provenance.protocol = Some(Protocol::Studio);
        let saved = dir.path().join("saved.sdfm");
        m.save(&saved).unwrap();
        let raw: serde_json::Value = TensorFile::open(&saved).unwrap().metadata_json(META_KEY).unwrap();
        assert_eq!(raw["provenance"]["protocol"], "studio");
        assert_eq!(FaceModel::read_meta(&saved).unwrap().provenance.protocol, Some(Protocol::Studio));
        // Without the field: rig poses and true weights → rig; neither → studio; one → mixed.
        for (rig_poses, true_weights, expected) in [(96, true, Protocol::Rig), (0, false, Protocol::Studio), (0, true, Protocol::Mixed), (8, false, Protocol::Mixed)] {
            let old = dir.path().join(format!("old{rig_poses}{true_weights}.sdfm"));
            rewrite_meta(&saved, &old, |meta| {
                meta["provenance"].as_object_mut().unwrap().remove("protocol");
                meta["training"]["rig_poses"] = rig_poses.into();
                meta["training"]["true_weights"] = true_weights.into();
            }, None);
            let back = FaceModel::load(&old, Device::Cpu).unwrap();
            assert_eq!((back.meta.provenance.protocol, back.meta.protocol()), (Some(expected), expected), "{rig_poses} {true_weights}");
        }
        // A version 2 file (before true weights and rig poses) trained as a studio would.
        let v2 = dir.path().join("v2.sdfm");
        rewrite_meta(&saved, &v2, |meta| { meta["provenance"].as_object_mut().unwrap().remove("protocol"); meta["training"].as_object_mut().unwrap().remove("rig_poses"); as_version_2(meta, "true_weights") }, None);
        assert_eq!(FaceModel::read_meta(&v2).unwrap().protocol(), Protocol::Studio);
    }

    #[test]
    fn files_from_before_the_bilinear_term_load_without_it() {
        let dir = tempfile::tempdir().unwrap();
        let (d, with) = tiny_model(dir.path(), false);
        assert_eq!(with.meta.architecture.bilinear_rank, 24, "the test config has the term");
        let cfg = { let mut c = with.meta.config(); c.architecture.bilinear_rank = 0; c };
        let m = FaceModel::new(&cfg, d.meta().expressions.clone(), d.meta().unit, Template::from_dataset(&d), with.meta.normalisation, tch::Device::Cpu).unwrap();
        let (saved, old) = (dir.path().join("saved.sdfm"), dir.path().join("old.sdfm"));
        m.save(&saved).unwrap();
        let drop_rank = |meta: &mut serde_json::Value| as_version_2(meta, "bilinear_rank");
        rewrite_meta(&saved, &old, drop_rank, None);
        let back = FaceModel::load(&old, tch::Device::Cpu).unwrap();
        assert_eq!(back.meta.architecture.bilinear_rank, 0);
        let (z, b) = (m.sample_identity(2), [0.5, 0.0, 1.0, 0.2]);
        assert_eq!(back.decode_blendweights(&z, &b).unwrap(), m.decode_blendweights(&z, &b).unwrap());
        // A model with the term whose metadata lost it is a mismatch, named as such.
        let (with_path, broken) = (dir.path().join("with.sdfm"), dir.path().join("broken.sdfm"));
        with.save(&with_path).unwrap();
        rewrite_meta(&with_path, &broken, drop_rank, None);
        let err = FaceModel::load(&broken, tch::Device::Cpu).err().unwrap().to_string();
        assert!(err.contains("broken.sdfm") && err.contains("bilinear"), "{err}");
    }

    #[test]
    fn landmark_vertices_round_trip_and_files_without_them_load() {
        let dir = tempfile::tempdir().unwrap();
        let (_, mut m) = tiny_model(dir.path(), false);
        let old = dir.path().join("old.sdfm");
        m.save(&old).unwrap();
        let raw: serde_json::Value = TensorFile::open(&old).unwrap().metadata_json(META_KEY).unwrap();
        assert!(raw.get("landmark_vertices").is_none(), "a model without landmarks writes no field, as before");
        assert_eq!(FaceModel::load(&old, Device::Cpu).unwrap().meta.landmark_vertices, None);

        m.meta.landmark_vertices = Some(vec![2, 0, 1]);
        m.meta.landmark_layout = Some("ibug68".into());
        let new = dir.path().join("new.sdfm");
        m.save(&new).unwrap();
        let l = FaceModel::read_meta(&new).unwrap();
        assert_eq!((l.landmark_vertices, l.landmark_layout.as_deref()), (Some(vec![2, 0, 1]), Some("ibug68")));
    }

    #[test]
    fn the_identity_prior_round_trips_files_without_it_sample_the_gaussian_and_a_bad_one_is_named() {
        use crate::model::identity_prior::IdentityPrior;
        let dir = tempfile::tempdir().unwrap();
        let (_, mut m) = tiny_model(dir.path(), false);
        let gaussian = m.sample_identity(7);
        let n_id = m.n_id();
        let old = dir.path().join("old.sdfm");
        m.save(&old).unwrap();
        let raw: serde_json::Value = TensorFile::open(&old).unwrap().metadata_json(META_KEY).unwrap();
        assert!(raw.get("identity_prior").is_none(), "a model without a prior writes no field, as before");
        assert_eq!(FaceModel::load(&old, Device::Cpu).unwrap().sample_identity(7), gaussian);

        let prior = IdentityPrior { codes: vec![vec![0.25; n_id], vec![-0.5; n_id]] };
        m.meta.identity_prior = Some(prior.clone());
        let new = dir.path().join("new.sdfm");
        m.save(&new).unwrap();
        let loaded = FaceModel::load(&new, Device::Cpu).unwrap();
        assert_eq!(loaded.meta.identity_prior.as_ref(), Some(&prior));
        assert_eq!(loaded.sample_identity(7), prior.sample(7));

        let broken = dir.path().join("short-code.sdfm");
        rewrite_meta(&new, &broken, |meta| meta["identity_prior"]["codes"][1] = serde_json::json!([1.0]), None);
        let err = FaceModel::load(&broken, Device::Cpu).err().unwrap().to_string();
        assert!(err.contains("short-code.sdfm") && err.contains("identity_prior") && err.contains("codes[1] has 1 values"), "{err}");
    }

    #[test]
    fn parts_round_trip_and_files_without_them_read_as_one_skin_part() {
        use crate::model::face_model::{Part, WHOLE_PART};
        let dir = tempfile::tempdir().unwrap();
        let (d, mut m) = tiny_model(dir.path(), false);
        let (v, t) = (d.vertex_count(), d.triangles().len());
        let old = dir.path().join("old.sdfm");
        m.save(&old).unwrap();
        let raw: serde_json::Value = TensorFile::open(&old).unwrap().metadata_json(META_KEY).unwrap();
        assert!(raw.get("parts").is_none(), "a model without parts writes no field, as before");
        let whole = FaceModel::load(&old, Device::Cpu).unwrap().parts();
        assert_eq!(whole, vec![Part { name: WHOLE_PART.into(), vertices: [0, v], polygons: [0, t], triangles: [0, t] }]);

        let parts = vec![
            Part { name: "face".into(), vertices: [0, 100], polygons: [0, 150], triangles: [0, 150] },
            Part { name: "teeth".into(), vertices: [100, v], polygons: [150, 200], triangles: [150, t] },
        ];
        m.meta.parts = parts.clone();
        let new = dir.path().join("new.sdfm");
        m.save(&new).unwrap();
        assert_eq!(FaceModel::load(&new, Device::Cpu).unwrap().parts(), parts);
        assert_eq!(FaceModel::read_meta(&new).unwrap().parts, parts);

        // Ranges beyond the template are refused, naming the file, the field and the value.
        let far = dir.path().join("far.sdfm");
        rewrite_meta(&new, &far, |m| m["parts"][1]["triangles"] = serde_json::json!([150, t + 1]), None);
        let err = FaceModel::load(&far, Device::Cpu).unwrap_err().to_string();
        assert!(err.contains("far.sdfm") && err.contains("parts") && err.contains("teeth") && err.contains(&format!("{}", t + 1)), "{err}");
    }

    #[test]
    fn corrupt_truncated_and_mismatched_files_fail_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let (_, m) = tiny_model(dir.path(), false);
        let path = dir.path().join("good.sdfm");
        m.save(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();

        let cut = dir.path().join("truncated.sdfm");
        std::fs::write(&cut, &bytes[..bytes.len() - 100]).unwrap();
        let err = FaceModel::load(&cut, Device::Cpu).unwrap_err().to_string();
        assert!(err.contains("truncated.sdfm"), "{err}");

        let junk = dir.path().join("junk.sdfm");
        std::fs::write(&junk, b"definitely not a model").unwrap();
        assert!(FaceModel::load(&junk, Device::Cpu).unwrap_err().to_string().contains("junk.sdfm"));

        let v2 = dir.path().join("v9.sdfm");
        rewrite_meta(&path, &v2, |m| m["version"] = 9.into(), None);
        let err = FaceModel::load(&v2, Device::Cpu).unwrap_err().to_string();
        assert!(err.contains("v9.sdfm") && err.contains("version") && err.contains("is 9"), "{err}");

        let other = dir.path().join("other.sdfm");
        rewrite_meta(&path, &other, |m| m["format"] = "sdfm-dataset".into(), None);
        assert!(FaceModel::load(&other, Device::Cpu).unwrap_err().to_string().contains("not an sdfm model"));

        let missing = dir.path().join("missing.sdfm");
        rewrite_meta(&path, &missing, |_| {}, Some("net.decoder.geometry.weight"));
        let err = FaceModel::load(&missing, Device::Cpu).unwrap_err().to_string();
        assert!(err.contains("missing.sdfm") && err.contains("net.decoder.geometry.weight") && err.contains("missing"), "{err}");

        let far = dir.path().join("far.sdfm");
        rewrite_meta(&path, &far, |m| m["landmark_vertices"] = serde_json::json!([0, 999]), None);
        let err = FaceModel::load(&far, Device::Cpu).unwrap_err().to_string();
        assert!(err.contains("far.sdfm") && err.contains("landmark_vertices") && err.contains("999"), "{err}");

        let wide = dir.path().join("wide.sdfm");
        rewrite_meta(&path, &wide, |m| m["architecture"]["n_id"] = 9.into(), None);
        let err = FaceModel::load(&wide, Device::Cpu).unwrap_err().to_string();
        assert!(err.contains("wide.sdfm") && err.contains("n_id = 9"), "{err}");
    }
}
