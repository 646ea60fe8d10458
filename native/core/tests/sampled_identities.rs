//! Do sampled identities stay people? (issue 34; docs/builtin-head.md "Sampled identities").
//! For a trained model and its training database, 200 identities drawn each way — the VAE's
//! prior N(0, I), and the blend of a few training subjects' codes that `sample_identity` now
//! draws (model/identity_prior.rs) — decoded at the neutral: how many have a skin albedo mean
//! below 0.05 and below the darkest training face's, the most skin vertices at or below 0 in one
//! face (they render black), and how far their skin lies from the mean identity's (RMS, against
//! the training subjects' own). A model from before the prior gets the codes its trainer would
//! have kept. Ignored by default (it needs a trained head; ~1 min):
//!
//! SDFM_HEAD_MODEL=M SDFM_HEAD_DATASET=D \
//!   cargo test --release --locked -p sdfm --test sampled_identities -- --ignored --nocapture

use sdfm::dataset::Dataset;
use sdfm::model::FaceModel;

const SKIN_PARTS: [&str; 2] = ["face", "head_and_neck"];
const DARK: f64 = 0.05;

struct Face {
    albedo_mean: f64,
    /// Share of the skin's vertices whose albedo (mean of R, G, B) is at or below 0.
    black_share: f64,
    vertices: Vec<f32>,
}

fn neutral(model: &FaceModel, skin: &[usize], z: &[f32]) -> Face {
    let out = model.decode_blendweights(z, &vec![0.0; model.expression_count()]).unwrap();
    let albedo = out.albedo.expect("the model decodes albedo");
    let grey: Vec<f64> = skin.iter().map(|&v| (0..3).map(|c| albedo[v * 3 + c] as f64).sum::<f64>() / 3.0).collect();
    let albedo_mean = grey.iter().sum::<f64>() / skin.len() as f64;
    let black_share = grey.iter().filter(|&&g| g <= 0.0).count() as f64 / skin.len() as f64;
    Face { albedo_mean, black_share, vertices: skin.iter().flat_map(|&v| out.vertices[v * 3..v * 3 + 3].to_vec()).collect() }
}

fn rms(a: &[f32], b: &[f32]) -> f64 {
    (a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum::<f64>() / (a.len() / 3) as f64).sqrt()
}

fn summary(label: &str, faces: &[Face], mean: &Face, darkest_training: f64) {
    let dark = faces.iter().filter(|f| f.albedo_mean < DARK).count();
    let darker = faces.iter().filter(|f| f.albedo_mean < darkest_training).count();
    let black = faces.iter().map(|f| f.black_share).fold(0.0, f64::max);
    let mut albedo: Vec<f64> = faces.iter().map(|f| f.albedo_mean).collect();
    albedo.sort_by(f64::total_cmp);
    let spread: f64 = faces.iter().map(|f| rms(&f.vertices, &mean.vertices)).sum::<f64>() / faces.len() as f64;
    println!(
        "{label}: {} faces, {dark} with a skin albedo mean below {DARK}, {darker} below the darkest training face's; at most {:.1} % of one face's skin at or below 0; albedo mean min {:.3} median {:.3} max {:.3}; skin RMS from the mean identity {spread:.2} (model units)",
        faces.len(),
        100.0 * black,
        albedo[0],
        albedo[albedo.len() / 2],
        albedo[albedo.len() - 1]
    );
}

#[test]
#[ignore]
fn sampled_identities_against_the_training_faces() {
    let (Ok(model_path), Ok(dataset_path)) = (std::env::var("SDFM_HEAD_MODEL"), std::env::var("SDFM_HEAD_DATASET")) else {
        panic!("set SDFM_HEAD_MODEL and SDFM_HEAD_DATASET (a trained model and its database)");
    };
    let mut model = FaceModel::load(model_path.as_ref(), tch::Device::Cpu).unwrap();
    let dataset = Dataset::open(dataset_path.as_ref()).unwrap();
    let skin: Vec<usize> = model.parts().iter().filter(|p| SKIN_PARTS.contains(&p.name.as_str())).flat_map(|p| p.vertices[0]..p.vertices[1]).collect();
    assert!(!skin.is_empty(), "the model has no part named {SKIN_PARTS:?}");
    if model.meta.identity_prior.is_none() {
        model.meta.identity_prior = sdfm::train::geometry::identity_prior(&model, &dataset, &dataset.meta().splits.train).unwrap();
    }
    let codes = model.meta.identity_prior.as_ref().expect("the dataset has training subjects").codes.clone();
    let mean = neutral(&model, &skin, &vec![0.0; model.n_id()]);
    let training: Vec<Face> = codes.iter().map(|z| neutral(&model, &skin, z)).collect();
    let gaussian: Vec<Face> = (0..200).map(|s| neutral(&model, &skin, &sdfm::random::SplitMix64(s).normals(model.n_id()))).collect();
    let blended: Vec<Face> = (0..200).map(|s| neutral(&model, &skin, &model.sample_identity(s))).collect();
    let darkest = training.iter().map(|f| f.albedo_mean).fold(f64::MAX, f64::min);
    summary("training subjects", &training, &mean, darkest);
    summary("N(0, I)", &gaussian, &mean, darkest);
    summary("blend of training codes", &blended, &mean, darkest);
}
