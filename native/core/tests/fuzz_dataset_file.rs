//! Hostile dataset files: random bytes, truncations and byte flips of a valid file must give an
//! error (naming the file) or a dataset whose every accessor works — never a panic, never an
//! allocation sized by an unchecked header field. PROPTEST_CASES raises the case count for longer
//! fuzzing runs (docs/robustness.md).

use proptest::prelude::*;
use sdfm::dataset::{Dataset, DatasetHeader, DatasetMeta, DatasetWriter, Sample, Splits, Unit};
use std::path::Path;

fn valid_file(path: &Path) {
    let reference: Vec<[f32; 3]> = (0..6).map(|i| [i as f32, (i * i) as f32 * 0.1, 0.0]).collect();
    let header = DatasetHeader {
        meta: DatasetMeta::new(Unit::Mm, vec!["smile".into(), "jaw_open".into()], vec!["a".into(), "b".into()], Splits { train: vec![0], validation: vec![], test: vec![1] }),
        reference: reference.clone(),
        mean_albedo: Some(vec![[0.4; 3]; 6]),
        triangles: vec![[0, 1, 2], [2, 3, 4], [3, 4, 5]],
        uvs: vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]],
        triangle_uvs: vec![[0, 1, 2], [2, 3, 1], [0, 1, 3]],
        landmark_vertices: Some(vec![0, 5]),
        sample_count: 4,
        texture_count: 2,
        texture_size: 2,
    };
    let mut w = DatasetWriter::create(path, header).unwrap();
    for s in 0..2u32 {
        for (k, b) in [[0.0f32, 0.0], [1.0, 0.0]].iter().enumerate() {
            let p: Vec<[f32; 3]> = reference.iter().map(|r| [r[0], r[1] + k as f32, r[2] + s as f32]).collect();
            w.push(&Sample {
                subject: s,
                sequence: -1,
                frame: -1,
                blendweights: b,
                positions: &p,
                albedo: Some(&[[0.5; 3]; 6]),
                linear_fit_residual: 0.0,
                landmarks: Some(&[[1.0, 1.0], [2.0, 2.0]]),
                camera: None,
                texture: (k == 1).then_some(&[7u8; 12][..]),
            })
            .unwrap();
        }
    }
    w.finish().unwrap();
}

/// [`open_and_touch`] of `bytes` as they are (the checksum refuses almost every change) and
/// resealed, so that the damage also reaches the validation behind the checksum.
fn exercise(dir: &Path, bytes: &[u8]) {
    let mut resealed = bytes.to_vec();
    sdfm::io::tensor_file::reseal(&mut resealed);
    open_and_touch(dir, bytes);
    open_and_touch(dir, &resealed);
}

/// Opens `bytes` as a dataset and, if it opens, touches every accessor of every sample.
fn open_and_touch(dir: &Path, bytes: &[u8]) {
    let path = dir.join("fuzzed.sdfmdata");
    std::fs::write(&path, bytes).unwrap();
    match Dataset::open(&path) {
        Err(e) => assert!(e.to_string().contains("fuzzed.sdfmdata"), "error does not name the file: {e}"),
        Ok(d) => {
            let _ = (d.reference(), d.triangles(), d.uvs(), d.triangle_uvs(), d.mean_albedo(), d.landmark_vertices());
            for i in 0..d.sample_count() {
                let _ = (d.positions(i), d.albedo(i), d.blendweights(i), d.landmarks(i), d.camera(i), d.texture(i));
                let _ = (d.subject(i), d.sequence(i), d.frame(i), d.linear_fit_residual(i));
            }
            for s in 0..d.meta().subjects.len() as u32 {
                let _ = d.neutral_of(s);
            }
        }
    }
}

fn valid_bytes() -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("valid.sdfmdata");
    valid_file(&path);
    std::fs::read(&path).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(400), ..ProptestConfig::default() })]

    #[test]
    fn random_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let dir = tempfile::tempdir().unwrap();
        exercise(dir.path(), &bytes);
    }

    #[test]
    fn byte_flips_of_a_valid_file(flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8)) {
        let mut bytes = valid_bytes();
        for (at, value) in flips {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        let dir = tempfile::tempdir().unwrap();
        exercise(dir.path(), &bytes);
    }

    #[test]
    fn truncations_of_a_valid_file(cut in any::<prop::sample::Index>()) {
        let bytes = valid_bytes();
        let dir = tempfile::tempdir().unwrap();
        exercise(dir.path(), &bytes[..cut.index(bytes.len())]);
    }
}

#[test]
fn huge_header_length_is_rejected_without_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = (u64::MAX / 2).to_le_bytes().to_vec();
    bytes.extend_from_slice(b"{}");
    exercise(dir.path(), &bytes);
}
