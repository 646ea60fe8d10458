//! The super-resolution file: G_Res's weights (safetensors, `generator.*`) with JSON metadata
//! under `sdfm` (sizes, configuration, training facts), and inference with it.

use super::pipeline::{bilinear_upsample_tensor, image_to_tensor, low_res_albedo, tensor_to_image};
use super::UvLayout;
use crate::io::image::Rgb32Image;
use crate::io::tensor_file::TensorFile;
use crate::io::weights::{check_implied, load_varstore, write_varstore, Implied};
use crate::model::super_resolution::{parameter_count, Config, Generator, Upsampling};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use tch::{nn, Device, Tensor};

pub const FORMAT: &str = "sdfm-super-resolution";
/// 2: `generator.upsampling` names the decoder's ×2 step and `generator.skips` says whether
/// encoder features reach the decoder, `generator.noise` whether it has noise inputs (version 1
/// files: transposed convolutions, no skips, no noise). 3: `generator.linear_kernel`, the linear
/// branch on A_up (version 1 and 2 files: none).
pub const FORMAT_VERSION: u32 = 3;
const PREFIX: &str = "generator.";

/// What the file says about its network and how it was made.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SrMeta {
    pub format: String,
    pub version: u32,
    pub generator: Config,
    /// Side of the low-resolution UV raster the network was trained from.
    pub low_res: usize,
    /// Side of the output texture (A_up and A').
    pub target_size: usize,
    /// Whether L_VGG was part of the generator loss, and the weights file it used.
    pub perceptual_loss: bool,
    pub vgg_weights: Option<String>,
    pub seed: u64,
    pub steps: usize,
    /// Where the training pairs came from (dataset path and sample count, or a test's name).
    pub provenance: String,
    /// The full training configuration (losses, optimiser, crops), as JSON.
    pub training: serde_json::Value,
    pub sdfm_version: String,
}

impl SrMeta {
    /// Metadata of a network not trained yet.
    pub fn untrained(generator: Config, low_res: usize, target_size: usize) -> Self {
        SrMeta {
            format: FORMAT.into(),
            version: FORMAT_VERSION,
            generator,
            low_res,
            target_size,
            perceptual_loss: false,
            vgg_weights: None,
            seed: 0,
            steps: 0,
            provenance: "untrained".into(),
            training: serde_json::Value::Null,
            sdfm_version: crate::VERSION.into(),
        }
    }

    pub fn validate(&self) -> Result<()> {
        self.generator.validate()?;
        let m = self.generator.size_multiple();
        if self.target_size == 0 || self.target_size % m != 0 {
            return Err(Error::invalid("target_size", self.target_size, format!("must be a positive multiple of {m} for this generator")));
        }
        if self.low_res == 0 || self.low_res > self.target_size {
            return Err(Error::invalid("low_res", self.low_res, format!("must be in 1..={}", self.target_size)));
        }
        Ok(())
    }
}

/// The tensors a generator configuration implies (see [`Implied`]), each size introduced by the
/// entry before the ones that use it.
fn implied_tensors(g: &Config) -> Vec<Implied> {
    let p = |name: String| format!("{PREFIX}{name}");
    let c = |level: usize| g.channels(level).max(0) as usize;
    let (ek, lk) = (g.edge_kernel.max(0) as usize, g.linear_kernel.max(0) as usize);
    let edges = format!("{}/{}", g.base_channels, g.edge_kernel);
    let mut out = vec![Implied::new("generator.base_channels/edge_kernel", &edges, p("head.weight".into()), &[c(0), 3, ek, ek])];
    out.extend((0..g.downsamplings).map(|i| Implied::new("generator.max_channels", g.max_channels, p(format!("down.{i}.weight")), &[c(i + 1), c(i), 3, 3])));
    if let Some(last) = g.residual_blocks.checked_sub(1) {
        let inner = c(g.downsamplings);
        out.push(Implied::new("generator.residual_blocks", g.residual_blocks, p(format!("blocks.{last}.conv1.weight")), &[inner, inner, 3, 3]));
    }
    out.push(Implied::new("generator.base_channels/edge_kernel", &edges, p("tail.weight".into()), &[3, c(0), ek, ek]));
    if lk > 0 {
        out.push(Implied::new("generator.linear_kernel", g.linear_kernel, p("linear.weight".into()), &[3, 3, lk, lk]));
    }
    out
}

/// G_Res with its metadata, ready to turn per-vertex albedo into a texture.
#[derive(Debug)]
pub struct SuperResolver {
    pub meta: SrMeta,
    pub generator: Generator,
    vs: nn::VarStore,
}

impl SuperResolver {
    /// Fresh (seeded through `tch::manual_seed` by the caller) weights for `meta`.
    pub fn new(meta: SrMeta, device: Device) -> Result<Self> {
        meta.validate()?;
        let vs = nn::VarStore::new(device);
        let generator = Generator::new(&vs.root(), &meta.generator);
        Ok(SuperResolver { meta, generator, vs })
    }

    pub fn var_store(&self) -> &nn::VarStore {
        &self.vs
    }

    pub fn device(&self) -> Device {
        self.vs.device()
    }

    pub fn parameter_count(&self) -> i64 {
        parameter_count(&self.vs)
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        let json = serde_json::to_string(&self.meta).map_err(|e| Error::invalid("super-resolution metadata", "", e.to_string()))?;
        write_varstore(path, &self.vs, PREFIX, &BTreeMap::from([("sdfm".to_string(), json)]))
    }

    /// Reads and validates a super-resolution file: format, version, sizes, then every weight.
    pub fn load(path: &Path, device: Device) -> Result<Self> {
        let file = TensorFile::open(path)?;
        let mut meta: SrMeta = file.metadata_json("sdfm")?;
        if meta.format != FORMAT {
            return Err(Error::format(path, Some("metadata 'sdfm'".into()), format!("format '{}', expected '{FORMAT}'", meta.format)));
        }
        if meta.version > FORMAT_VERSION {
            return Err(Error::format(path, Some("metadata 'sdfm'".into()), format!("version {} is newer than this sdfm reads ({FORMAT_VERSION})", meta.version)));
        }
        if meta.version < 2 {
            meta.generator.upsampling = Upsampling::Transposed;
            meta.generator.skips = false;
            meta.generator.noise = false;
        }
        if meta.version < 3 {
            meta.generator.linear_kernel = 0;
        }
        meta.validate().map_err(|e| Error::format(path, Some("metadata 'sdfm'".into()), e.to_string()))?;
        check_implied(&file, implied_tensors(&meta.generator))?;
        let mut sr = SuperResolver::new(meta, device)?;
        load_varstore(&file, &mut sr.vs, PREFIX, true)?;
        Ok(sr)
    }

    /// A' for N×3×T×T A_up, without gradients, clamped to the albedo range [0, 1].
    pub fn upscale_tensor(&self, a_up: &Tensor) -> Tensor {
        tch::no_grad(|| self.generator.forward(&a_up.to_device(self.device())).clamp(0.0, 1.0))
    }

    /// A' from a low-resolution texture (any size): bilinear to `target_size`², then G_Res.
    pub fn upscale(&self, low: &Rgb32Image) -> Result<Rgb32Image> {
        let a_up = bilinear_upsample_tensor(&image_to_tensor(low, self.device()), self.meta.target_size);
        tensor_to_image(&self.upscale_tensor(&a_up), 0)
    }

    /// The super-resolved texture of per-vertex linear `albedo` (V×3, flat) in `layout`.
    pub fn texture(&self, layout: &UvLayout, albedo: &[f32]) -> Result<Rgb32Image> {
        self.upscale(&low_res_albedo(layout, albedo, self.meta.low_res)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn save_load_round_trip_and_validation() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sr.safetensors");
        tch::manual_seed(3);
        // Non-zero output weights, so the texture depends on every loaded weight.
        let sr = SuperResolver::new(SrMeta::untrained(Config { output_init_scale: 1.0, ..Config::tiny() }, 8, 32), Device::Cpu).unwrap();
        sr.save(&path).unwrap();
        let back = SuperResolver::load(&path, Device::Cpu).unwrap();
        assert_eq!(back.meta, sr.meta);
        let low = Rgb32Image::from_data(8, 8, (0..192).map(|i| (i % 17) as f32 / 17.0).collect()).unwrap();
        let (a, b) = (sr.upscale(&low).unwrap(), back.upscale(&low).unwrap());
        assert_eq!((a.width, a.height), (32, 32));
        assert_eq!(a, b, "loaded weights give the same texture");
        assert_ne!(a, crate::texture::pipeline::bilinear_upsample(&low, 32).unwrap(), "the weights do something");
        assert!(a.data.iter().all(|v| (0.0..=1.0).contains(v)));

        assert!(SrMeta { target_size: 30, ..SrMeta::untrained(Config::tiny(), 8, 32) }.validate().is_err());
        // A file of another configuration is refused, naming the file.
        let mut meta = sr.meta.clone();
        meta.generator.residual_blocks = 3;
        let other = dir.path().join("other.safetensors");
        SuperResolver::new(meta, Device::Cpu).unwrap().save(&other).unwrap();
        std::fs::copy(&path, dir.path().join("copy.safetensors")).unwrap();
        let tf = TensorFile::open(&other).unwrap();
        let mut small = SuperResolver::new(sr.meta.clone(), Device::Cpu).unwrap();
        assert!(load_varstore(&tf, &mut small.vs, PREFIX, true).unwrap_err().to_string().contains("other.safetensors"));
    }

    #[test]
    fn hostile_generator_configs_fail_fast_naming_file_field_and_value() {
        use crate::model::fuzz_tests::with_metadata;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sr.safetensors");
        SuperResolver::new(SrMeta::untrained(Config::tiny(), 8, 32), Device::Cpu).unwrap().save(&path).unwrap();
        let good = std::fs::read(&path).unwrap();
        let hostile: [(&str, serde_json::Value, &str); 5] = [
            ("residual_blocks", 1_000_000.into(), "residual_blocks = 1000000"),
            ("linear_kernel", 100_001.into(), "linear_kernel = 100001"),
            ("base_channels", (1i64 << 40).into(), "base_channels"),
            ("max_channels", (1i64 << 40).into(), "max_channels"),
            ("edge_kernel", 100_001.into(), "edge_kernel = 4/100001"),
        ];
        for (field, value, says) in hostile {
            let bad = dir.path().join(format!("{field}.safetensors"));
            std::fs::write(&bad, with_metadata(&good, |m| m["generator"][field] = value.clone())).unwrap();
            let e = SuperResolver::load(&bad, Device::Cpu).unwrap_err().to_string();
            assert!(e.contains(&format!("{field}.safetensors")) && e.contains(says), "{e}");
        }
    }

    #[test]
    fn version_1_files_load_with_transposed_upsampling() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v1.safetensors");
        let old = SrMeta::untrained(Config { upsampling: Upsampling::Transposed, skips: false, noise: false, linear_kernel: 0, output_init_scale: 1.0, ..Config::tiny() }, 8, 32);
        let sr = SuperResolver::new(old, Device::Cpu).unwrap();
        // Version 1 metadata had no `upsampling` field.
        let mut json = serde_json::to_value(&sr.meta).unwrap();
        json["version"] = 1.into();
        for field in ["upsampling", "skips", "noise", "noise_seed", "linear_kernel"] {
            json["generator"].as_object_mut().unwrap().remove(field);
        }
        write_varstore(&path, &sr.vs, PREFIX, &BTreeMap::from([("sdfm".to_string(), json.to_string())])).unwrap();
        let back = SuperResolver::load(&path, Device::Cpu).unwrap();
        assert_eq!((back.meta.generator.upsampling, back.meta.generator.skips), (Upsampling::Transposed, false));
        let low = Rgb32Image::from_data(8, 8, (0..192).map(|i| (i % 13) as f32 / 13.0).collect()).unwrap();
        assert_eq!(back.upscale(&low).unwrap(), sr.upscale(&low).unwrap());
        assert_eq!(back.meta.generator.linear_kernel, 0);

        // Version 2 metadata had no `linear_kernel` (no linear branch).
        let v2 = SuperResolver::new(SrMeta::untrained(Config { linear_kernel: 0, output_init_scale: 1.0, ..Config::tiny() }, 8, 32), Device::Cpu).unwrap();
        let mut json = serde_json::to_value(&v2.meta).unwrap();
        json["version"] = 2.into();
        json["generator"].as_object_mut().unwrap().remove("linear_kernel");
        let path = dir.path().join("v2.safetensors");
        write_varstore(&path, &v2.vs, PREFIX, &BTreeMap::from([("sdfm".to_string(), json.to_string())])).unwrap();
        let back = SuperResolver::load(&path, Device::Cpu).unwrap();
        assert_eq!(back.meta.generator.linear_kernel, 0);
        assert_eq!(back.upscale(&low).unwrap(), v2.upscale(&low).unwrap());
    }
}

/// Names `sr_path` as the super-resolution companion of the model file `model_path`
/// (`ModelMeta::super_resolution`, relative to the model's folder when it sits there), rewriting
/// the model file atomically; the SR file is validated first.
pub fn link_to_model(model_path: &Path, sr_path: &Path) -> Result<()> {
    SuperResolver::load(sr_path, Device::Cpu)?;
    let mut model = crate::model::FaceModel::load(model_path, Device::Cpu)?;
    let same_dir = sr_path.parent().map(|p| p.canonicalize().ok()) == model_path.parent().map(|p| p.canonicalize().ok());
    let name = match (same_dir, sr_path.file_name()) {
        (true, Some(n)) => n.to_string_lossy().into_owned(),
        _ => std::path::absolute(sr_path).map_err(|e| Error::io(sr_path, e))?.display().to_string(),
    };
    model.meta.super_resolution = Some(name);
    model.save(model_path)
}

/// The super-resolution companion named by the model file at `model_path`.
pub fn companion_of(model_path: &Path, device: Device) -> Result<SuperResolver> {
    let meta = crate::model::FaceModel::read_meta(model_path)?;
    let path = meta.super_resolution_path(model_path).ok_or_else(|| {
        Error::format(model_path, Some("metadata".into()), "names no super-resolution file: run `sdfm train-albedo DATASET --out SR --model MODEL`")
    })?;
    SuperResolver::load(&path, device)
}

/// The super-resolved texture of one face of `model`: identity `z_id`, one frame of
/// `blendweights` (E values), decoded to per-vertex albedo and passed through `sr`.
pub fn model_texture(model: &crate::model::FaceModel, sr: &SuperResolver, z_id: &[f32], blendweights: &[f32]) -> Result<Rgb32Image> {
    if blendweights.len() != model.expression_count() {
        return Err(Error::invalid("blendweights", blendweights.len(), format!("the model has {} expressions (one frame)", model.expression_count())));
    }
    let decoded = model.decode_blendweights(z_id, blendweights)?;
    let albedo = decoded.albedo.ok_or_else(|| Error::invalid("model", "has_albedo = false", "the model predicts no albedo"))?;
    let t = &model.template;
    let layout = UvLayout { uvs: t.uvs.clone(), triangle_uvs: t.triangle_uvs.clone(), triangles: t.triangles.clone() };
    sr.texture(&layout, &albedo)
}

#[cfg(test)]
mod model_tests {
    use super::*;

    #[test]
    fn model_names_its_companion_and_textures_a_face() {
        let dir = tempfile::tempdir().unwrap();
        let (_, model) = crate::model::face_model::tests::tiny_model(dir.path(), true);
        let model_path = dir.path().join("m.sdfm");
        model.save(&model_path).unwrap();
        assert!(companion_of(&model_path, Device::Cpu).unwrap_err().to_string().contains("train-albedo"));
        let sr_path = dir.path().join("sr.safetensors");
        SuperResolver::new(SrMeta::untrained(Config::tiny(), 8, 32), Device::Cpu).unwrap().save(&sr_path).unwrap();
        link_to_model(&model_path, &sr_path).unwrap();
        assert_eq!(crate::model::FaceModel::read_meta(&model_path).unwrap().super_resolution.as_deref(), Some("sr.safetensors"));
        let sr = companion_of(&model_path, Device::Cpu).unwrap();
        let model = crate::model::FaceModel::load(&model_path, Device::Cpu).unwrap();
        let bw = vec![0.0; model.expression_count()];
        let tex = model_texture(&model, &sr, &model.sample_identity(1), &bw).unwrap();
        assert_eq!((tex.width, tex.height), (32, 32));
        assert!(model_texture(&model, &sr, &model.sample_identity(1), &[0.0]).is_err());
    }
}
