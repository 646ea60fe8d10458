//! Network weights in tensor files ([`super::tensor_file`]): a VarStore's variables by name, as
//! f32, checked by name and shape when read back.

use crate::io::tensor_file::{write_tensor_file, DType, TensorFile, TensorSpec};
use crate::tensor_ops::to_host_f32;
use crate::{Error, Result};
use std::collections::BTreeMap;
use std::path::Path;
use tch::{nn::VarStore, Tensor};

/// Writes every variable of `vs` (named `prefix` + its VarStore name) and `metadata` to `path`.
pub fn write_varstore(path: &Path, vs: &VarStore, prefix: &str, metadata: &BTreeMap<String, String>) -> Result<()> {
    let mut vars: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    let mut owned = Vec::with_capacity(vars.len());
    for (name, t) in &vars {
        let shape: Vec<usize> = t.size().iter().map(|&d| d as usize).collect();
        owned.push((TensorSpec::new(format!("{prefix}{name}"), DType::F32, &shape), to_host_f32(t)?));
    }
    let tensors: Vec<(TensorSpec, &[u8])> = owned.iter().map(|(s, v)| (s.clone(), bytemuck::cast_slice(v.as_slice()))).collect();
    write_tensor_file(path, metadata, &tensors)
}

/// A tensor a configuration field implies: checked against the file's tensor table before the
/// network is allocated, so a hostile or mistaken field (a width of 60 000, 2³¹ latents, a million
/// blocks) is an error naming it instead of gigabytes allocated, an overflow or an abort. Every
/// size a network allocates appears in one of these, so what passes is bounded by the file itself.
pub struct Implied {
    pub field: &'static str,
    pub value: String,
    pub tensor: String,
    pub shape: Vec<usize>,
}

impl Implied {
    pub fn new(field: &'static str, value: impl std::fmt::Display, tensor: impl Into<String>, shape: &[usize]) -> Self {
        Implied { field, value: value.to_string(), tensor: tensor.into(), shape: shape.to_vec() }
    }
}

/// The first of `implied` (in order: earlier entries bound the sizes later ones compute) that the
/// file's table contradicts, as an error naming the file, the field and its value.
pub fn check_implied(file: &TensorFile, implied: impl IntoIterator<Item = Implied>) -> Result<()> {
    for i in implied {
        let found = file.shape(&i.tensor);
        if found != Some(i.shape.as_slice()) {
            let has = found.map_or("no such tensor".to_string(), |s| format!("{s:?}"));
            return Err(Error::format(file.path(), Some(format!("metadata '{}'", i.field)), format!("{} = {} implies tensor '{}' {:?}, the file has {has}", i.field, i.value, i.tensor, i.shape)));
        }
    }
    Ok(())
}

/// The first non-finite value of a tensor of `shape`, as an error naming the file, the tensor
/// and the index (e.g. `[12, 407, 1]`: sample 12, vertex 407, y).
pub fn check_finite(path: &Path, name: &str, shape: &[usize], values: &[f32]) -> Result<()> {
    use rayon::prelude::*;
    const CHUNK: usize = 1 << 16;
    let bad = values.par_chunks(CHUNK).enumerate().find_first(|(_, c)| c.iter().any(|v| !v.is_finite()));
    match bad {
        None => Ok(()),
        Some((k, c)) => {
            let at = c.iter().position(|v| !v.is_finite()).unwrap_or(0);
            let (mut flat, mut index) = (k * CHUNK + at, vec![0; shape.len()]);
            for (i, &d) in shape.iter().enumerate().rev() {
                index[i] = flat % d.max(1);
                flat /= d.max(1);
            }
            Err(Error::format(path, Some(format!("tensor '{name}'")), format!("value {} at index {index:?} is not finite", c[at])))
        }
    }
}

/// Copies tensors `prefix` + name from `file` into every variable of `vs`, checking shapes. With
/// `exact`, the file may hold no other `prefix`ed tensors (a configuration mismatch).
/// Nothing is copied unless every tensor is there, of its shape and finite (a NaN weight decodes
/// NaN meshes: `v NaN` OBJs, a broken face in Blender).
pub fn load_varstore(file: &TensorFile, vs: &VarStore, prefix: &str, exact: bool) -> Result<()> {
    let vars = vs.variables();
    let mut loaded = Vec::with_capacity(vars.len());
    for (name, var) in &vars {
        let key = format!("{prefix}{name}");
        let dims: Vec<usize> = var.size().iter().map(|&d| d as usize).collect();
        let values = file.f32s(&key, &dims.iter().map(|&d| Some(d)).collect::<Vec<_>>())?;
        check_finite(file.path(), &key, &dims, values)?;
        loaded.push((var.shallow_clone(), Tensor::from_slice(values).f_view(var.size().as_slice())?));
    }
    if exact {
        if let Some(extra) = file.names().find(|n| n.starts_with(prefix) && !vars.contains_key(&n[prefix.len()..])) {
            return Err(Error::format(file.path(), Some(format!("tensor '{extra}'")), "not part of this network's configuration"));
        }
    }
    tch::no_grad(|| -> Result<()> {
        for (mut var, src) in loaded {
            var.f_copy_(&src.f_to_device(var.device())?)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_mismatches_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.safetensors");
        let vs = VarStore::new(tch::Device::Cpu);
        let a = vs.root().randn("a", &[2, 3], 0.0, 1.0);
        let meta = BTreeMap::from([("k".to_string(), "v".to_string())]);
        write_varstore(&path, &vs, "net.", &meta).unwrap();
        let file = TensorFile::open(&path).unwrap();
        assert_eq!(file.metadata("k"), Some("v"));
        let mut other = VarStore::new(tch::Device::Cpu);
        let b = other.root().zeros("a", &[2, 3]);
        load_varstore(&file, &mut other, "net.", true).unwrap();
        assert!(b.allclose(&a, 0.0, 0.0, false));
        let mut wrong = VarStore::new(tch::Device::Cpu);
        let _ = wrong.root().zeros("a", &[3, 2]);
        assert!(load_varstore(&file, &mut wrong, "net.", true).unwrap_err().to_string().contains("tensor 'net.a'"));
        let mut fewer = VarStore::new(tch::Device::Cpu);
        assert!(load_varstore(&file, &mut fewer, "net.", true).is_err());
        assert!(load_varstore(&file, &mut fewer, "net.", false).is_ok());
    }
}
