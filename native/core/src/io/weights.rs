//! Network weights as safetensors files: named float tensors plus string metadata, read with
//! every name, dtype and shape checked before use.

use crate::{Error, Result};
use std::collections::HashMap;
use std::path::Path;
use tch::{Kind, Tensor};

/// A tensor as raw f32 bytes with its shape, for `safetensors::serialize`.
struct F32View {
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl safetensors::View for F32View {
    fn dtype(&self) -> safetensors::Dtype {
        safetensors::Dtype::F32
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> std::borrow::Cow<'_, [u8]> {
        std::borrow::Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

/// Writes `tensors` (stored as f32) and `metadata` to `path` atomically.
pub fn write_safetensors(path: &Path, tensors: &[(String, Tensor)], metadata: HashMap<String, String>) -> Result<()> {
    let mut views = Vec::with_capacity(tensors.len());
    for (name, t) in tensors {
        let t = t.f_detach()?.f_to_device(tch::Device::Cpu)?.f_to_kind(Kind::Float)?.f_contiguous()?;
        let values = Vec::<f32>::try_from(t.f_view([-1])?)?;
        let bytes = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        views.push((name.clone(), F32View { shape: t.size().iter().map(|&d| d as usize).collect(), bytes }));
    }
    let bytes = safetensors::serialize(views, Some(metadata)).map_err(|e| Error::format(path, None, format!("safetensors encoding: {e}")))?;
    crate::io::write_atomic_bytes(path, &bytes)
}

/// The tensors and metadata of a safetensors file; F32, F16 and BF16 tensors become f32.
pub struct SafetensorsFile {
    pub path: std::path::PathBuf,
    pub tensors: HashMap<String, Tensor>,
    pub metadata: HashMap<String, String>,
}

pub fn read_safetensors(path: &Path) -> Result<SafetensorsFile> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| Error::format(path, None, format!("not a safetensors file: {e}")))?;
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| Error::format(path, None, e.to_string()))?;
    let metadata = header.metadata().clone().unwrap_or_default();
    let mut tensors = HashMap::new();
    for (name, view) in st.tensors() {
        let shape: Vec<i64> = view.shape().iter().map(|&d| d as i64).collect();
        let data = view.data();
        let values: Vec<f32> = match view.dtype() {
            safetensors::Dtype::F32 => data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
            safetensors::Dtype::F16 => data.chunks_exact(2).map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
            safetensors::Dtype::BF16 => data.chunks_exact(2).map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
            other => return Err(Error::format(path, Some(format!("tensor '{name}'")), format!("dtype {other:?}: expected F32, F16 or BF16"))),
        };
        tensors.insert(name, Tensor::from_slice(&values).f_view(shape.as_slice())?);
    }
    Ok(SafetensorsFile { path: path.to_path_buf(), tensors, metadata })
}

impl SafetensorsFile {
    /// Copies the file's tensors into every variable of `vs`, checking that the names match
    /// one-to-one (apart from `ignore_prefix`ed extra tensors) and shapes agree.
    pub fn load_into(&self, vs: &mut tch::nn::VarStore, prefix: &str) -> Result<()> {
        let vars = vs.variables();
        for (name, var) in &vars {
            let key = format!("{prefix}{name}");
            let t = self.tensors.get(&key).ok_or_else(|| Error::format(&self.path, Some(format!("tensor '{key}'")), "missing"))?;
            if t.size() != var.size() {
                return Err(Error::format(&self.path, Some(format!("tensor '{key}'")), format!("shape {:?}, expected {:?}", t.size(), var.size())));
            }
        }
        let expected = self.tensors.keys().filter(|k| k.starts_with(prefix)).count();
        if expected != vars.len() {
            let extra: Vec<_> = self.tensors.keys().filter(|k| k.starts_with(prefix) && !vars.contains_key(&k[prefix.len()..])).take(3).collect();
            return Err(Error::format(&self.path, None, format!("unexpected tensors {extra:?} for this configuration")));
        }
        tch::no_grad(|| -> Result<()> {
            for (name, mut var) in vars {
                let src = &self.tensors[&format!("{prefix}{name}")];
                var.f_copy_(&src.f_to_device(var.device())?)?;
            }
            Ok(())
        })
    }

    pub fn metadata_field(&self, key: &str) -> Result<&str> {
        self.metadata.get(key).map(String::as_str).ok_or_else(|| Error::format(&self.path, Some("metadata".into()), format!("field '{key}' missing")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_with_metadata_and_checks() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.safetensors");
        let t = Tensor::from_slice(&[1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0]).view([2, 3]);
        write_safetensors(&path, &[("a/w".into(), t.shallow_clone())], HashMap::from([("k".into(), "v".into())])).unwrap();
        let f = read_safetensors(&path).unwrap();
        assert_eq!(f.metadata_field("k").unwrap(), "v");
        assert!(f.metadata_field("missing").is_err());
        assert_eq!(f.tensors["a/w"].size(), vec![2, 3]);
        assert!(f.tensors["a/w"].allclose(&t, 0.0, 0.0, false));
        std::fs::write(&path, b"garbage").unwrap();
        assert!(read_safetensors(&path).unwrap_err().to_string().contains("w.safetensors"));
    }
}
