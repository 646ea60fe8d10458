//! Blendweight retargeting (§4.3.1, Fig. 6): the target actor's neutral through the identity VAE
//! gives z_id; each frame's blendweights through the expression VAE and the decoder give the
//! target's performance. Also the mesh-sequence input (read, then fitted by `fit`) and outputs
//! (an OBJ per frame, the cache file).

use super::performance::Performance;
use super::rig::{decode_blendweights, FaceRig, DECODE_BATCH};
use crate::progress::{self, Progress};
use crate::tensor_ops::to_host_f32;
use crate::{Error, Result};
use std::path::Path;

pub struct Retargeted {
    /// The performance in the model's expression order.
    pub performance: Performance,
    pub z_id: Vec<f32>,
    /// frames × V × 3
    pub positions: Vec<f32>,
    pub warnings: Vec<String>,
}

/// Drives the identity of `target_neutral` (3V positions) with `performance`, whose columns are
/// matched to the model's expressions by name (`source` names its file in messages).
pub fn retarget(rig: &dyn FaceRig, target_neutral: &[f32], performance: &Performance, source: &Path, progress: &dyn Progress) -> Result<Retargeted> {
    let v = rig.vertex_count();
    if target_neutral.len() != 3 * v {
        return Err(Error::invalid("target neutral", format!("{} vertices", target_neutral.len() / 3), format!("the model has {v} (meshes must be in the model's correspondence)")));
    }
    let (performance, warnings) = performance.conform(rig.expressions(), source)?;
    for w in &warnings {
        progress.message(w);
    }
    let z_id = tch::no_grad(|| rig.identity_code(target_neutral))?;
    let e = rig.expressions().len();
    let flat = performance.flat();
    let mut positions = Vec::with_capacity(performance.frame_count() * 3 * v);
    progress.start("retarget", performance.frame_count() as u64);
    for chunk in flat.chunks(DECODE_BATCH * e) {
        progress::check(progress)?;
        positions.extend(decode_blendweights(rig, &z_id, chunk)?);
        progress.advance((chunk.len() / e) as u64);
    }
    Ok(Retargeted { performance, z_id: to_host_f32(&z_id)?, positions, warnings })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::apps::fit::{fit_meshes, FitConfig};
    use crate::io::mesh_sequence::{read_mesh_sequence, write_obj_sequence};
    use crate::mesh::Mesh;
    use crate::apps::rig::vertex_error;
    use crate::apps::testing::{subject_code, TestRig};
    use crate::progress::Silent;
    use tch::Tensor;

    #[test]
    fn own_identity_reproduces_the_source_and_another_identity_differs() {
        let rig = TestRig::new(4);
        let actor = rig.neutral(&subject_code(1));
        let perf = Performance::from_flat(rig.names.clone(), &[0.0, 0.5, 0.0, 0.2, 1.0, 0.0, 0.3, 0.0, 0.1, 0.9, 0.4, 0.7], 30.0).unwrap();
        let z_actor = rig.identity_code(&actor).unwrap();
        let source = decode_blendweights(&rig, &z_actor, &perf.flat()).unwrap();
        // the source performance as a mesh sequence on disk, fitted, then retargeted onto itself
        let dir = tempfile::tempdir().unwrap();
        let template = Mesh { positions: bytemuck::cast_slice(&actor).to_vec(), triangles: vec![[0, 1, 2]], ..Mesh::default() };
        let written = write_obj_sequence(&dir.path().join("src"), &template, &perf.frames, &source, &Silent).unwrap();
        assert_eq!(written.len(), 3);
        std::fs::write(dir.path().join("src/frame_00007.obj"), "v 1 2 3\nf 1 1 1\n").unwrap(); // wrong vertex count
        let seq = read_mesh_sequence(&dir.path().join("src"), &Silent).unwrap();
        assert_eq!(seq.frames, vec![0, 1, 2, 7]);
        let fitted = fit_meshes(&rig, &z_actor, None, &seq.meshes, &seq.frames, &FitConfig { refine_steps: 300, ..FitConfig::default() }, &Silent).unwrap();
        assert!(fitted.warnings.iter().any(|w| w.contains("frame 7")), "{:?}", fitted.warnings);
        let fitted_perf = Performance { fps: 30.0, expressions: rig.names.clone(), frames: seq.frames[..3].to_vec(), weights: fitted.weights[..3].to_vec() };
        let own = retarget(&rig, &actor, &fitted_perf, Path::new("fit.csv"), &Silent).unwrap();
        let err = vertex_error(&own.positions, &source, rig.unit());
        assert!(err.rms < 0.05, "own identity: {err:?}");

        let other = rig.neutral(&subject_code(2));
        let moved = retarget(&rig, &other, &perf, Path::new("p.csv"), &Silent).unwrap();
        let truth = decode_blendweights(&rig, &Tensor::from_slice(&subject_code(2)), &perf.flat()).unwrap();
        assert!(vertex_error(&moved.positions, &truth, rig.unit()).rms < 1e-3);
        assert!(vertex_error(&moved.positions, &source, rig.unit()).rms > 1.0, "another identity looks different");
        let err = retarget(&rig, &other[3..], &perf, Path::new("p.csv"), &Silent).err().unwrap().to_string();
        assert!(err.contains("vertices"), "{err}");
    }
}
