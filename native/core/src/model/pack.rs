//! `sdfm model pack`: a model file (and its super-resolution companion) rewritten with its network
//! weights at another precision — f16 halves the file for shipping (the extension's built-in
//! head). The template, the metadata and everything else are kept; a packed file loads wherever
//! a full one does (weights are read back as f32). What f16 changes in the probe's figures is
//! measured in docs/model-format.md.

use super::file::{META_KEY, SUPER_RESOLUTION_PREFIX, WEIGHTS_PREFIX};
use super::FaceModel;
pub use crate::io::weights::Precision;
use crate::io::weights::{repack, Repacked};
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// What [`pack`] wrote.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PackReport {
    pub path: PathBuf,
    pub precision: Precision,
    pub model: Repacked,
    /// The packed companion (beside `path`, named after it) and what it took, if the model names one.
    pub super_resolution: Option<(PathBuf, Repacked)>,
}

/// Writes `model` as `out` with its weights (`net.*`, `super_resolution.*`) at `precision`. A
/// companion super-resolution file is packed too, as `<out's stem>.sr.safetensors` beside `out`,
/// and the packed model names it: the input model and its companion are never touched.
pub fn pack(model: &Path, out: &Path, precision: Precision) -> Result<PackReport> {
    let meta = FaceModel::read_meta(model)?;
    let companion = meta.super_resolution_path(model);
    let packed_companion = companion.as_ref().map(|_| {
        let stem = out.file_stem().map_or("model".into(), |s| s.to_string_lossy().into_owned());
        out.with_file_name(format!("{stem}.sr.safetensors"))
    });
    let super_resolution = match (&companion, &packed_companion) {
        (Some(src), Some(dst)) => Some((dst.clone(), repack(src, dst, precision, |_| true, |_| Ok(()))?)),
        _ => None,
    };
    let is_weight = |n: &str| n.starts_with(WEIGHTS_PREFIX) || n.starts_with(SUPER_RESOLUTION_PREFIX);
    let renamed = packed_companion.as_ref().and_then(|p| p.file_name()).map(|n| n.to_string_lossy().into_owned());
    let report = repack(model, out, precision, is_weight, |metadata| {
        if let Some(name) = renamed {
            let text = metadata.get(META_KEY).ok_or_else(|| Error::format(model, Some("metadata".into()), format!("missing key '{META_KEY}'")))?;
            let mut json: serde_json::Value = serde_json::from_str(text).map_err(|e| Error::format(model, Some(format!("metadata '{META_KEY}'")), e.to_string()))?;
            json["super_resolution"] = name.into();
            metadata.insert(META_KEY.into(), json.to_string());
        }
        Ok(())
    })?;
    Ok(PackReport { path: out.to_path_buf(), precision, model: report, super_resolution })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::tensor_file::{DType, TensorFile};

    #[test]
    fn a_packed_model_halves_its_weights_and_decodes_within_f16s_rounding() {
        let dir = tempfile::tempdir().unwrap();
        let (full, half) = (dir.path().join("m.sdfm"), dir.path().join("m16.sdfm"));
        let (_, model) = crate::model::face_model::tests::tiny_model(dir.path(), true);
        model.save(&full).unwrap();
        let report = pack(&full, &half, Precision::F16).unwrap();
        assert!(report.model.tensors_converted > 0 && report.super_resolution.is_none());
        let file = TensorFile::open(&half).unwrap();
        assert!(file.names().filter(|n| n.starts_with(WEIGHTS_PREFIX)).all(|n| file.dtype(n) == Some(DType::F16)));
        assert_eq!(file.dtype("mesh.reference"), Some(DType::F32));
        let weights = |f: &TensorFile| f.names().filter(|n| n.starts_with(WEIGHTS_PREFIX)).map(|n| f.shape(n).unwrap().iter().product::<usize>()).sum::<usize>() as u64;
        // Two bytes saved per weight, give or take the header's few bytes of padding.
        assert!((report.model.bytes_before - report.model.bytes_after).abs_diff(2 * weights(&file)) < 64, "{report:?}");
        let packed = FaceModel::load(&half, tch::Device::Cpu).unwrap();
        assert_eq!(packed.meta.expressions, model.meta.expressions);
        let (z, w) = (model.sample_identity(1), vec![0.5; model.expression_count()]);
        let (a, b) = (model.decode_blendweights(&z, &w).unwrap().vertices, packed.decode_blendweights(&z, &w).unwrap().vertices);
        let diff = a.iter().zip(&b).map(|(p, q)| (p - q).abs()).fold(0.0f32, f32::max);
        let scale = a.iter().map(|x| x.abs()).fold(0.0f32, f32::max);
        assert!(diff > 0.0 && diff < 1e-2 * scale.max(1.0), "{diff} of {scale}");
        // Back to f32 loads too; the input is untouched.
        pack(&half, &dir.path().join("back.sdfm"), Precision::F32).unwrap();
        FaceModel::load(&dir.path().join("back.sdfm"), tch::Device::Cpu).unwrap();
        assert_eq!(TensorFile::open(&full).unwrap().dtype("mesh.reference"), Some(DType::F32));
    }
}
