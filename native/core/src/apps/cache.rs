//! The applications' animation cache (docs/cache-format.md): a tensor file holding a decoded
//! performance — positions per frame, the blendweights and codes that made them, topology and
//! provenance — for the add-on and other tools to load without the model.

use crate::io::tensor_file::{write_tensor_file, DType, TensorFile, TensorSpec};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

pub const FORMAT: &str = "sdfm-cache";
pub const FORMAT_VERSION: u32 = 1;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CacheMeta {
    pub format: String,
    pub version: u32,
    /// What produced it: "retarget" or "capture".
    pub source: String,
    /// File name of the face model.
    pub model: String,
    pub fps: f32,
    /// Blendweight column names (the model's order).
    pub expressions: Vec<String>,
    /// Length unit of the positions ("mm", "cm", "m" or "unknown").
    pub unit: String,
    pub frames: Vec<i64>,
    #[serde(default)]
    pub warnings: Vec<String>,
    /// Seed of anything random in the making (e.g. a sampled identity).
    #[serde(default)]
    pub seed: Option<u64>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Cache {
    pub meta: CacheMeta,
    pub vertex_count: usize,
    /// frames × V × 3
    pub positions: Vec<f32>,
    pub triangles: Vec<[u32; 3]>,
    /// frames × E
    pub weights: Option<Vec<f32>>,
    /// n_id
    pub z_id: Vec<f32>,
    /// frames × n_exp
    pub z_exp: Option<Vec<f32>>,
}

impl Cache {
    pub fn write(&self, path: &Path) -> Result<()> {
        let (f, v, e) = (self.meta.frames.len(), self.vertex_count, self.meta.expressions.len());
        if self.positions.len() != f * v * 3 {
            return Err(Error::invalid("cache positions", self.positions.len(), format!("expected {f} frames × {v} vertices × 3")));
        }
        let mut tensors: Vec<(TensorSpec, &[u8])> = vec![
            (TensorSpec::new("positions", DType::F32, &[f, v, 3]), bytemuck::cast_slice(&self.positions)),
            (TensorSpec::new("z_id", DType::F32, &[self.z_id.len()]), bytemuck::cast_slice(&self.z_id)),
            (TensorSpec::new("triangles", DType::I32, &[self.triangles.len(), 3]), bytemuck::cast_slice(&self.triangles)),
        ];
        if let Some(w) = &self.weights {
            if w.len() != f * e {
                return Err(Error::invalid("cache weights", w.len(), format!("expected {f} frames × {e} expressions")));
            }
            tensors.push((TensorSpec::new("weights", DType::F32, &[f, e]), bytemuck::cast_slice(w)));
        }
        if let Some(z) = &self.z_exp {
            if f == 0 || z.len() % f != 0 {
                return Err(Error::invalid("cache z_exp", z.len(), format!("not a multiple of {f} frames")));
            }
            tensors.push((TensorSpec::new("z_exp", DType::F32, &[f, z.len() / f]), bytemuck::cast_slice(z)));
        }
        let meta = BTreeMap::from([("sdfm".to_string(), serde_json::to_string(&self.meta).expect("meta serialises"))]);
        write_tensor_file(path, &meta, &tensors)
    }

    pub fn read(path: &Path) -> Result<Self> {
        let file = TensorFile::open(path)?;
        let meta: CacheMeta = file.metadata_json("sdfm")?;
        if meta.format != FORMAT {
            return Err(Error::format(path, Some("metadata 'format'".into()), format!("is '{}', expected '{FORMAT}'", meta.format)));
        }
        if meta.version != FORMAT_VERSION {
            return Err(Error::format(path, Some("metadata 'version'".into()), format!("is {}, this sdfm reads {FORMAT_VERSION}", meta.version)));
        }
        let f = meta.frames.len();
        let positions = file.f32s("positions", &[Some(f), None, Some(3)])?.to_vec();
        let vertex_count = file.shape("positions").map_or(0, |s| s[1]);
        let tri = file.i32s("triangles", &[None, Some(3)])?;
        if let Some(bad) = tri.iter().find(|&&i| i < 0 || i as usize >= vertex_count) {
            return Err(Error::format(path, Some("tensor 'triangles'".into()), format!("vertex index {bad} out of range 0..{vertex_count}")));
        }
        let weights = if file.has("weights") { Some(file.f32s("weights", &[Some(f), Some(meta.expressions.len())])?.to_vec()) } else { None };
        let z_exp = if file.has("z_exp") { Some(file.f32s("z_exp", &[Some(f), None])?.to_vec()) } else { None };
        Ok(Cache {
            vertex_count,
            positions,
            triangles: bytemuck::cast_slice(tri).to_vec(),
            weights,
            z_id: file.f32s("z_id", &[None])?.to_vec(),
            z_exp,
            meta,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_validation() {
        let dir = tempfile::tempdir().unwrap();
        let cache = Cache {
            meta: CacheMeta {
                format: FORMAT.into(),
                version: FORMAT_VERSION,
                source: "retarget".into(),
                model: "m.sdfm".into(),
                fps: 30.0,
                expressions: vec!["a".into(), "b".into()],
                unit: "mm".into(),
                frames: vec![0, 1],
                warnings: vec![],
                seed: None,
            },
            vertex_count: 3,
            positions: (0..18).map(|i| i as f32).collect(),
            triangles: vec![[0, 1, 2]],
            weights: Some(vec![0.1, 0.2, 0.3, 0.4]),
            z_id: vec![1.0, 2.0],
            z_exp: Some(vec![0.0; 6]),
        };
        let path = dir.path().join("c.sdfmcache");
        cache.write(&path).unwrap();
        assert_eq!(Cache::read(&path).unwrap(), cache);
        let bad = Cache { weights: Some(vec![0.0; 3]), ..cache };
        assert!(bad.write(&dir.path().join("d.sdfmcache")).unwrap_err().to_string().contains("weights"));
    }
}
