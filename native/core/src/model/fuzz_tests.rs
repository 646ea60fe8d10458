//! Hostile model files: byte flips and truncations of a valid model must give an error naming
//! the file, or a model that decodes without panicking.

use super::face_model::tests::tiny_model;
use super::FaceModel;
use proptest::prelude::*;

fn valid_model_bytes() -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let (_, model) = tiny_model(dir.path(), true);
    let path = dir.path().join("m.sdfm");
    model.save(&path).unwrap();
    std::fs::read(&path).unwrap()
}

/// Loads `bytes` as they are (the checksum refuses almost all) and resealed, so that the
/// damage also reaches the validation behind the checksum.
fn exercise(bytes: &[u8]) {
    let mut resealed = bytes.to_vec();
    crate::io::tensor_file::reseal(&mut resealed);
    load_without_panicking(bytes);
    load_without_panicking(&resealed);
}

fn load_without_panicking(bytes: &[u8]) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fuzzed.sdfm");
    std::fs::write(&path, bytes).unwrap();
    match FaceModel::load(&path, tch::Device::Cpu) {
        Err(e) => assert!(e.to_string().contains("fuzzed.sdfm"), "error does not name the file: {e}"),
        Ok(m) => {
            let z = m.sample_identity(1);
            let b = vec![0.5; m.expression_count()];
            // Corrupt weights may decode to non-finite values; they must not panic.
            let _ = m.decode_blendweights(&z, &b);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(64), ..ProptestConfig::default() })]

    #[test]
    fn byte_flips_of_a_valid_model(flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6)) {
        let mut bytes = valid_model_bytes();
        for (at, value) in flips {
            let i = at.index(bytes.len().min(4096)); // the header and the first tensors
            bytes[i] = value;
        }
        exercise(&bytes);
    }

    #[test]
    fn truncations_of_a_valid_model(cut in any::<prop::sample::Index>()) {
        let bytes = valid_model_bytes();
        exercise(&bytes[..cut.index(bytes.len())]);
    }
}

pub(crate) use crate::io::tensor_file::with_metadata;

/// Sizes a hostile or mistaken configuration may hold: each must be refused from the tensor
/// table before anything is allocated (60 000 wide tried 14.4 GB, 2³¹ overflowed).
const HOSTILE_SIZES: &[u64] = &[0, 1, 2, 3, 7, 9, 31, 33, 1000, 30_000, 60_000, 1 << 31, 1 << 40, u64::MAX];

/// The architecture fields of a model's metadata and how to set one.
fn set_architecture_field(meta: &mut serde_json::Value, field: usize, value: u64, at: usize) {
    let c = &mut meta["architecture"];
    match field {
        0 => c["n_id"] = value.into(),
        1 => c["n_exp"] = value.into(),
        2 => c["encoder_residual_layers"] = value.into(),
        3 => c["bilinear_rank"] = value.into(),
        4 => {
            let w = c["decoder_widths"].as_array_mut().unwrap();
            let i = at % w.len();
            w[i] = value.into();
        }
        5 => c["decoder_widths"].as_array_mut().unwrap().push(value.into()),
        6 => meta["vertex_count"] = value.into(),
        _ => c["linear_shortcuts"] = (value % 2 == 0).into(),
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(64), ..ProptestConfig::default() })]

    /// Values, not bytes: the loader's config is checked against the tensors before allocating.
    #[test]
    fn hostile_architecture_fields_are_refused_before_allocation(edits in proptest::collection::vec((0usize..8, prop::sample::select(HOSTILE_SIZES), any::<usize>()), 1..4)) {
        let bytes = with_metadata(&valid_model_bytes(), |m| for &(f, v, at) in &edits { set_architecture_field(m, f, v, at) });
        exercise(&bytes);
    }
}

#[test]
fn the_issues_hostile_configs_fail_fast_naming_file_field_and_value() {
    let good = valid_model_bytes();
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, Box<dyn Fn(&mut serde_json::Value)>, &str); 5] = [
        ("wide", Box::new(|m| m["architecture"]["decoder_widths"] = serde_json::json!([30000, 30000, 128])), "decoder_widths = [30000, 30000, 128]"),
        ("wider", Box::new(|m| m["architecture"]["decoder_widths"] = serde_json::json!([60000, 60000, 128])), "decoder_widths"),
        ("latent", Box::new(|m| m["architecture"]["n_id"] = (1u64 << 31).into()), "n_id = 2147483648"),
        ("deep", Box::new(|m| m["architecture"]["encoder_residual_layers"] = 1_000_000.into()), "encoder_residual_layers = 1000000"),
        ("rank", Box::new(|m| m["architecture"]["bilinear_rank"] = (1u64 << 40).into()), "bilinear_rank"),
    ];
    let path = dir.path().join("names.sdfm");
    std::fs::write(&path, with_metadata(&good, |m| m["expressions"][1] = "smile,\"wide\"".into())).unwrap();
    let e = FaceModel::read_meta(&path).unwrap_err().to_string();
    assert!(e.contains("names.sdfm") && e.contains("expressions[1]") && e.contains("commas"), "{e}");
    for (name, edit, says) in cases {
        let path = dir.path().join(format!("{name}.sdfm"));
        std::fs::write(&path, with_metadata(&good, edit)).unwrap();
        let e = FaceModel::load(&path, tch::Device::Cpu).unwrap_err().to_string();
        assert!(e.contains(&format!("{name}.sdfm")) && e.contains(says) && e.contains("implies tensor"), "{e}");
    }
}

#[test]
fn non_finite_weights_and_template_values_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (_, model) = tiny_model(dir.path(), true);
    let path = dir.path().join("nan.sdfm");
    tch::no_grad(|| {
        let w = model.vs.variables()["decoder.geometry.bias"].shallow_clone();
        let _ = w.get(3).fill_(f64::NAN);
    });
    model.save(&path).unwrap();
    let e = FaceModel::load(&path, tch::Device::Cpu).unwrap_err().to_string();
    assert!(e.contains("nan.sdfm") && e.contains("net.decoder.geometry.bias") && e.contains("index [3]") && e.contains("not finite"), "{e}");
}

#[test]
fn a_fifo_as_model_path_is_refused_without_blocking() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("pipe.sdfm");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let e = FaceModel::load(&fifo, tch::Device::Cpu).unwrap_err().to_string();
    assert!(e.contains("pipe.sdfm") && e.contains("FIFO"), "{e}");
    assert!(FaceModel::read_meta(&fifo).is_err());
}

/// Issue 37: a flipped data byte (still a finite float), a relabelled unit, two weight tensors
/// swapped in the header, truncation: each refused by the load and by `read_meta`; a model
/// without the checksum loads with a warning naming it.
#[test]
fn a_tampered_model_is_refused_and_an_unsealed_one_warns() {
    use crate::io::tensor_file::{tampered, without_checksum, Seal};
    let good = valid_model_bytes();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tampered.sdfm");
    for (case, bytes) in tampered(&good, |m| m["unit"] = "m".into()) {
        std::fs::write(&path, &bytes).unwrap();
        for e in [FaceModel::load(&path, tch::Device::Cpu).unwrap_err(), FaceModel::read_meta(&path).unwrap_err()] {
            let e = e.to_string();
            assert!(e.contains("tampered.sdfm") && (case == "truncated" || e.contains("'file_crc32'") && e.contains("corrupt")), "{case}: {e}");
        }
    }
    std::fs::write(&path, without_checksum(&good)).unwrap();
    let (model, warned) = crate::progress::collecting_warnings(|| FaceModel::load(&path, tch::Device::Cpu).unwrap());
    assert_eq!(model.expression_count(), FaceModel::read_meta(&path).unwrap().expressions.len());
    assert!(warned.len() == 1 && warned[0].contains("tampered.sdfm") && warned[0].contains("unverified"), "{warned:?}");
    assert_eq!(crate::io::tensor_file::TensorFile::open(&path).unwrap().seal(), Seal::Unverified);
}

/// Issue 37: a model consistent field by field but wrong as a whole.
#[test]
fn duplicate_expressions_and_non_finite_uvs_are_refused_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("twice.sdfm");
    std::fs::write(&path, with_metadata(&valid_model_bytes(), |m| m["expressions"][1] = m["expressions"][0].clone())).unwrap();
    let e = FaceModel::read_meta(&path).unwrap_err().to_string();
    assert!(e.contains("twice.sdfm") && e.contains("expressions[1]") && e.contains("is also expressions[0]"), "{e}");
    let (_, mut model) = tiny_model(dir.path(), true);
    model.template.uvs[1][0] = f32::NAN;
    let path = dir.path().join("uvs.sdfm");
    model.save(&path).unwrap();
    let e = FaceModel::load(&path, tch::Device::Cpu).unwrap_err().to_string();
    assert!(e.contains("uvs.sdfm") && e.contains("mesh.uvs") && e.contains("[1, 0]") && e.contains("not finite"), "{e}");
}
