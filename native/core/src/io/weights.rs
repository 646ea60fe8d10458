//! Network weights in tensor files ([`super::tensor_file`]): a VarStore's variables by name, as
//! f32 (or f16, for a packed model), checked by name and shape when read back.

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
        let values = file.floats(&key, &dims.iter().map(|&d| Some(d)).collect::<Vec<_>>())?;
        check_finite(file.path(), &key, &dims, &values)?;
        loaded.push((var.shallow_clone(), Tensor::from_slice(&values).f_view(var.size().as_slice())?));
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

/// How network weights are stored in a file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    F32,
    /// Half the bytes; every weight within f16's range (|w| ≤ 65504), relative error ≤ 2⁻¹¹.
    F16,
}

impl std::str::FromStr for Precision {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "f32" => Ok(Precision::F32),
            "f16" => Ok(Precision::F16),
            other => Err(Error::invalid("precision", other, "expected f32 or f16")),
        }
    }
}

/// What [`repack`] wrote.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Repacked {
    pub tensors_converted: usize,
    pub bytes_before: u64,
    pub bytes_after: u64,
}

/// Rewrites the tensor file `src` as `dst` (atomically) with every floating-point tensor for which
/// `is_weight(name)` holds stored at `precision`, and everything else (the template, integer
/// tables, metadata) as it was. A weight outside f16's range is refused naming it; f16 weights
/// are read back as f32 by [`load_varstore`], so a packed file loads wherever a full one does.
/// `edit` may change the metadata carried over (a packed model names its packed companion).
pub fn repack(src: &Path, dst: &Path, precision: Precision, is_weight: impl Fn(&str) -> bool, edit: impl FnOnce(&mut BTreeMap<String, String>) -> Result<()>) -> Result<Repacked> {
    let file = TensorFile::open(src)?;
    let mut names: Vec<&str> = file.names().collect();
    names.sort_unstable();
    let mut converted = 0;
    let mut out: Vec<(TensorSpec, Vec<u8>)> = Vec::with_capacity(names.len());
    for name in names {
        let (dtype, shape) = (file.dtype(name).expect("listed"), file.shape(name).expect("listed").to_vec());
        let any: Vec<Option<usize>> = vec![None; shape.len()];
        let float = matches!(dtype, DType::F32 | DType::F16);
        let target = match precision {
            _ if !float || !is_weight(name) => dtype,
            Precision::F32 => DType::F32,
            Precision::F16 => DType::F16,
        };
        let bytes = if target == dtype {
            file.bytes(name, dtype, &any)?.to_vec()
        } else {
            converted += 1;
            let values = file.floats(name, &any)?;
            check_finite(src, name, &shape, &values)?;
            match target {
                DType::F16 => {
                    if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| v.abs() > f32::from(half::f16::MAX)) {
                        return Err(Error::format(src, Some(format!("tensor '{name}'")), format!("value {v} at flat index {i} is outside f16's range (|w| ≤ 65504): keep this file at f32")));
                    }
                    values.iter().flat_map(|v| half::f16::from_f32(*v).to_le_bytes()).collect()
                }
                _ => bytemuck::cast_slice(&values).to_vec(),
            }
        };
        out.push((TensorSpec::new(name, target, &shape), bytes));
    }
    // 4-byte tensors first, then f16, then u8: each stays aligned to its element size.
    out.sort_by_key(|(spec, _)| std::cmp::Reverse(spec.dtype.size()));
    let tensors: Vec<(TensorSpec, &[u8])> = out.iter().map(|(s, b)| (s.clone(), b.as_slice())).collect();
    let mut metadata = file.metadata_entries();
    edit(&mut metadata)?;
    write_tensor_file(dst, &metadata, &tensors)?;
    let len = |p: &Path| std::fs::metadata(p).map(|m| m.len()).map_err(|e| Error::io(p, e));
    Ok(Repacked { tensors_converted: converted, bytes_before: len(src)?, bytes_after: len(dst)? })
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

    #[test]
    fn half_precision_weights_load_as_f32_within_half_an_ulp_and_the_rest_is_kept() {
        let dir = tempfile::tempdir().unwrap();
        let (full, half_path, back) = (dir.path().join("w.safetensors"), dir.path().join("h.safetensors"), dir.path().join("b.safetensors"));
        let vs = VarStore::new(tch::Device::Cpu);
        let a = vs.root().randn("a", &[64, 3], 0.0, 1.0);
        let meta = BTreeMap::from([("k".to_string(), "v".to_string())]);
        write_varstore(&full, &vs, "net.", &meta).unwrap();
        let r = repack(&full, &half_path, Precision::F16, |n| n.starts_with("net."), |_| Ok(())).unwrap();
        assert_eq!(r.tensors_converted, 1);
        assert!(r.bytes_after < r.bytes_before, "{r:?}");
        let file = TensorFile::open(&half_path).unwrap();
        assert_eq!((file.dtype("net.a"), file.metadata("k")), (Some(DType::F16), Some("v")));
        let other = VarStore::new(tch::Device::Cpu);
        let b = other.root().zeros("a", &[64, 3]);
        load_varstore(&file, &other, "net.", true).unwrap();
        let err = f64::try_from((&b - &a).abs().max()).unwrap();
        assert!(err > 0.0 && err <= 4.0 * f64::from(half::f16::EPSILON) / 2.0, "{err}");
        // Back to f32 is exact (f16 → f32 loses nothing), and names outside `is_weight` stay.
        repack(&half_path, &back, Precision::F32, |_| true, |_| Ok(())).unwrap();
        let file = TensorFile::open(&back).unwrap();
        assert_eq!(file.dtype("net.a"), Some(DType::F32));
        assert_eq!(repack(&full, &back, Precision::F16, |_| false, |_| Ok(())).unwrap().tensors_converted, 0);
        assert_eq!(TensorFile::open(&back).unwrap().dtype("net.a"), Some(DType::F32));
    }

    #[test]
    fn a_weight_outside_f16s_range_is_refused_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let (full, half_path) = (dir.path().join("w.safetensors"), dir.path().join("h.safetensors"));
        let vs = VarStore::new(tch::Device::Cpu);
        let _ = vs.root().var_copy("big", &Tensor::from_slice(&[1.0f32, 1e6]));
        write_varstore(&full, &vs, "net.", &BTreeMap::new()).unwrap();
        let e = repack(&full, &half_path, Precision::F16, |_| true, |_| Ok(())).unwrap_err().to_string();
        assert!(e.contains("w.safetensors") && e.contains("net.big") && e.contains("1000000") && e.contains("f16"), "{e}");
        assert!(!half_path.exists());
        assert!("f8".parse::<Precision>().unwrap_err().to_string().contains("f8"));
    }
}
