//! Training checkpoints: the model (template + weights), Adam's moments and step, the epochs
//! done and the loss history in one tensor file, so a resumed run continues the same curve.
//! Randomness needs no saved state: shuffles derive from (seed, epoch) and the reparametrisation
//! noise from (seed, step), both from sdfm's own generator.

use super::optimizer::Adam;
use crate::io::tensor_file::TensorFile;
use crate::model::face_model::{FaceModel, ModelMeta};
use crate::model::file::{read_template, var_tensors, template_tensors, write_tensors, META_KEY, WEIGHTS_PREFIX};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub const FORMAT: &str = "sdfm-checkpoint";
pub const FORMAT_VERSION: u32 = 1;

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CheckpointMeta {
    pub format: String,
    pub version: u32,
    pub model: ModelMeta,
    pub epochs_done: usize,
    pub adam_step: u64,
    pub seconds: f64,
    pub history: Vec<EpochStats>,
}

/// Mean losses of one epoch (per-element L1 on normalised data; KL per sample, unweighted).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpochStats {
    pub epoch: usize,
    pub loss: f64,
    pub geometry_l1: f64,
    pub albedo_l1: f64,
    pub kl_id: f64,
    pub kl_exp: f64,
    /// Mean vertex error on held-out subjects, in `TrainReport::unit`.
    pub validation_error: Option<f64>,
}

/// `dir/checkpoint-epoch00012.sdfmckpt`.
pub fn path_for(dir: &Path, epochs_done: usize) -> PathBuf {
    dir.join(format!("checkpoint-epoch{epochs_done:05}.sdfmckpt"))
}

pub fn save(path: &Path, model: &FaceModel, adam: &Adam, epochs_done: usize, seconds: f64, history: &[EpochStats]) -> Result<()> {
    let meta = CheckpointMeta {
        format: FORMAT.into(),
        version: FORMAT_VERSION,
        model: model.meta.clone(),
        epochs_done,
        adam_step: adam.step,
        seconds,
        history: history.to_vec(),
    };
    let mut tensors = template_tensors(&model.template);
    tensors.extend(var_tensors(&model.vs, WEIGHTS_PREFIX)?);
    tensors.extend(adam.state_tensors()?);
    write_tensors(path, serde_json::to_string(&meta).expect("checkpoint meta serialises"), &tensors)
}

/// A checkpoint opened for resuming: its metadata and the file to read weights and moments from.
pub struct Checkpoint {
    pub meta: CheckpointMeta,
    pub file: TensorFile,
}

impl Checkpoint {
    pub fn open(path: &Path) -> Result<Self> {
        let file = TensorFile::open(path)?;
        let raw: serde_json::Value = file.metadata_json(META_KEY)?;
        if raw.get("format").and_then(|f| f.as_str()) != Some(FORMAT) {
            return Err(Error::format(path, Some("metadata 'format'".into()), format!("expected '{FORMAT}' (not an sdfm training checkpoint)")));
        }
        if raw.get("version").and_then(|v| v.as_u64()) != Some(FORMAT_VERSION as u64) {
            return Err(Error::format(path, Some("metadata 'version'".into()), format!("is {}, this sdfm resumes checkpoint version {FORMAT_VERSION}", raw["version"])));
        }
        let meta: CheckpointMeta = serde_json::from_value(raw).map_err(|e| Error::format(path, Some("metadata 'sdfm'".into()), e.to_string()))?;
        crate::model::file::check_config(&meta.model, path)?;
        Ok(Checkpoint { meta, file })
    }

    /// The model with the checkpoint's weights on `device`.
    pub fn model(&self, device: tch::Device) -> Result<FaceModel> {
        let m = &self.meta.model;
        let template = read_template(&self.file, m)?;
        let mut model = FaceModel::new(&m.config(), m.expressions.clone(), m.unit, template, m.normalisation, device)?;
        crate::io::weights::load_varstore(&self.file, &model.vs, WEIGHTS_PREFIX, false)?;
        model.meta = m.clone();
        Ok(model)
    }
}
