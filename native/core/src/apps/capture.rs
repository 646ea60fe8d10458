//! Landmark-based capture and retargeting (§4.3.2, Fig. 7 right): a landmark track through the
//! landmark network gives z_exp per frame; the decoder turns it into the 3D performance of the
//! actor's own identity or any other; optionally the blendweights that explain each frame.

use super::fit::{fit_meshes, FitConfig, FitResult};
use super::landmarks::{LandmarkModel, LandmarkTrack, IBUG68};
use super::performance::interpolate_rows;
use super::rig::{decode_latents, FaceRig};
use crate::progress::Progress;
use crate::{Error, Result};
use tch::Tensor;

pub struct Captured {
    pub frames: Vec<i64>,
    /// frames × n_exp
    pub z_exp: Vec<f32>,
    /// frames × V × 3
    pub positions: Vec<f32>,
    /// Blendweights fitted to each captured frame, when asked.
    pub fit: Option<FitResult>,
    pub warnings: Vec<String>,
}

/// Captures `track` (named `source` in warnings) onto identity `z_id`. Frames whose landmarks
/// cannot be used even after repair get z_exp interpolated from their neighbours, with a warning.
pub fn capture(
    rig: &dyn FaceRig,
    net: &LandmarkModel,
    track: &LandmarkTrack,
    source: &str,
    z_id: &Tensor,
    fit_weights: Option<&FitConfig>,
    progress: &dyn Progress,
) -> Result<Captured> {
    if net.meta.expressions != rig.expressions() || net.net.config.expression_dim != rig.expression_dim() {
        return Err(Error::invalid(
            "landmark network",
            net.meta.model.clone(),
            format!("was trained for another model ({} expressions, z_exp {}); retrain it with sdfm train-landmarks", net.meta.expressions.len(), net.net.config.expression_dim),
        ));
    }
    if track.points.is_empty() {
        return Err(Error::invalid("landmarks", source, "no frames"));
    }
    let (normalized, mut warnings) = track.normalized(net.net.config.center, source);
    let good: Vec<bool> = normalized.iter().map(Option::is_some).collect();
    if !good.iter().any(|&g| g) {
        return Err(Error::invalid("landmarks", source, "no frame has usable landmarks"));
    }
    let inputs: Vec<f32> = normalized.iter().flat_map(|x| x.clone().unwrap_or_else(|| vec![0.0; IBUG68 * 2])).collect();
    progress.start("landmarks → z_exp", 1);
    let k = rig.expression_dim() as usize;
    let mut rows: Vec<Vec<f32>> = net.predict(&inputs)?.chunks(k).map(<[f32]>::to_vec).collect();
    interpolate_rows(&mut rows, &good);
    progress.advance(1);
    let z_exp = rows.concat();
    progress.start("decode", 1);
    let positions = decode_latents(rig, z_id, &z_exp)?;
    progress.advance(1);
    let fit = match fit_weights {
        Some(cfg) => {
            let v3 = rig.vertex_count() * 3;
            let meshes: Vec<Vec<f32>> = positions.chunks(v3).map(<[f32]>::to_vec).collect();
            let r = fit_meshes(rig, z_id, None, &meshes, &track.frames, &FitConfig { optimize_latent: false, ..cfg.clone() }, progress)?;
            warnings.extend(r.warnings.iter().cloned());
            Some(r)
        }
        None => None,
    };
    for w in &warnings {
        progress.message(w);
    }
    Ok(Captured { frames: track.frames.clone(), z_exp, positions, fit, warnings })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::apps::landmarks::{train_landmark_net, LandmarkNetConfig, LandmarkTrainConfig};
    use crate::apps::rig::vertex_error;
    use crate::tensor_ops::to_host_f32;
    use crate::apps::testing::{dataset, landmark_vertices, project, subject_code, TestRig};
    use crate::dataset::{Dataset, Split};
    use crate::progress::Silent;

    #[test]
    fn trained_network_recovers_one_hot_expressions_and_bad_frames_warn() {
        let rig = TestRig::new(4);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.sdfm");
        dataset(&path, &rig, 5, 30).unwrap();
        let data = Dataset::open(&path).unwrap();
        let net_cfg = LandmarkNetConfig { hidden: 64, layers: 2, ..LandmarkNetConfig::default() };
        let train_cfg = LandmarkTrainConfig { epochs: 400, batch_size: 32, learning_rate: 3e-3, ..LandmarkTrainConfig::default() };
        let net = train_landmark_net(&rig, &data, Split::Train, &net_cfg, &train_cfg, &Silent).unwrap();
        let saved = dir.path().join("lm.safetensors");
        net.save(&saved).unwrap();
        let net = LandmarkModel::load(&saved, tch::Device::Cpu).unwrap();
        assert_eq!(net.meta.report.as_ref().unwrap().samples, 4 * (1 + 4 + 30));

        // held-out subject 4 performing each one-hot expression, seen only through its landmarks
        let z_id = Tensor::from_slice(&subject_code(4));
        let e = 4;
        let mut b = vec![0.0f32; e * e];
        (0..e).for_each(|k| b[k * e + k] = 1.0);
        let truth = crate::apps::rig::decode_blendweights(&rig, &z_id, &b).unwrap();
        let lv = landmark_vertices(rig.v);
        let mut points: Vec<f32> = truth.chunks(rig.v * 3).enumerate().flat_map(|(k, p)| project(p, &lv, 1000 + k)).flatten().collect();
        points.extend(vec![f32::NAN; IBUG68 * 2]); // a frame with every landmark lost
        let track = LandmarkTrack::from_flat(&points, Some(30.0)).unwrap();
        let got = capture(&rig, &net, &track, "test track", &z_id, Some(&FitConfig::default()), &Silent).unwrap();
        assert!(got.warnings.iter().any(|w| w.contains("frame 4")), "{:?}", got.warnings);
        let fit = got.fit.unwrap();
        for k in 0..e {
            let w = &fit.weights[k];
            let argmax = (0..e).max_by(|&i, &j| w[i].total_cmp(&w[j])).unwrap();
            assert_eq!(argmax, k, "frame {k}: recovered weights {w:?}");
        }
        // z_exp closest to E_exp(one-hot) of the right expression
        let codes = to_host_f32(&rig.expression_code(&Tensor::from_slice(&b).view([e as i64, e as i64])).unwrap()).unwrap();
        let kd = rig.expression_dim() as usize;
        for k in 0..e {
            let z = &got.z_exp[k * kd..(k + 1) * kd];
            let dist = |j: usize| codes[j * kd..(j + 1) * kd].iter().zip(z).map(|(a, b)| (a - b).powi(2)).sum::<f32>();
            assert_eq!((0..e).min_by(|&i, &j| dist(i).total_cmp(&dist(j))).unwrap(), k);
        }
        // Against the error of not capturing at all (the neutral for every frame).
        let neutral = crate::apps::rig::decode_blendweights(&rig, &z_id, &vec![0.0; e * e]).unwrap();
        let err = vertex_error(&got.positions[..e * rig.v * 3], &truth, rig.unit());
        let baseline = vertex_error(&neutral, &truth, rig.unit());
        eprintln!("capture error {err:?}, neutral {baseline:?}");
        assert!(err.rms < 0.5 * baseline.rms, "vertex error {err:?} vs the neutral's {baseline:?}");
    }
}
