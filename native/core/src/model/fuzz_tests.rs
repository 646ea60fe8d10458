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

fn exercise(bytes: &[u8]) {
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
