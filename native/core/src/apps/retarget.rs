//! Blendweight retargeting (§4.3.1, Fig. 6): the target actor's neutral through the identity VAE
//! gives z_id; each frame's blendweights through the expression VAE and the decoder give the
//! target's performance. Also the mesh-sequence input (read, then fitted by `fit`) and outputs
//! (an OBJ per frame, the cache file).

use super::performance::Performance;
use super::rig::{decode_blendweights, to_vec, FaceRig, DECODE_BATCH};
use crate::io::obj::{read_obj, write_obj};
use crate::mesh::Mesh;
use crate::progress::{self, Progress};
use crate::{Error, Result};
use std::path::{Path, PathBuf};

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
    Ok(Retargeted { performance, z_id: to_vec(&z_id)?, positions, warnings })
}

/// Writes `frame_00012.obj`… into `dir` with `template`'s topology and UVs; returns the paths.
pub fn write_obj_sequence(dir: &Path, template: &Mesh, frames: &[i64], positions: &[f32], progress: &dyn Progress) -> Result<Vec<PathBuf>> {
    let v = template.vertex_count();
    if positions.len() != frames.len() * v * 3 {
        return Err(Error::invalid("positions", positions.len(), format!("expected {} frames × {v} vertices × 3", frames.len())));
    }
    let paths: Vec<PathBuf> = frames.iter().map(|f| dir.join(format!("frame_{f:05}.obj"))).collect();
    // A failed run (disk full, cancelled) removes the frames and folder it created.
    let outputs = crate::io::atomic::NewFiles::new(paths.iter().cloned());
    outputs.keep_if_ok((|| {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        progress.start("write OBJ", frames.len() as u64);
        let mut mesh = Mesh { colors: None, ..template.clone() };
        for (path, p) in paths.iter().zip(positions.chunks(v * 3)) {
            progress::check(progress)?;
            mesh.positions = bytemuck::cast_slice(p).to_vec();
            write_obj(path, &mesh)?;
            progress.advance(1);
        }
        Ok(paths.clone())
    })())
}

/// The trailing number of a file stem ("take_0042" → 42).
fn trailing_number(stem: &str) -> Option<i64> {
    let digits: String = stem.chars().rev().take_while(char::is_ascii_digit).collect::<Vec<_>>().into_iter().rev().collect();
    digits.parse().ok()
}

/// A mesh sequence: one OBJ, or every `.obj` in a folder ordered by the number ending its name
/// (then by name). Unreadable files become empty frames with a warning (fitting skips them).
pub struct MeshSequence {
    pub paths: Vec<PathBuf>,
    pub frames: Vec<i64>,
    /// 3V positions per frame (empty where the file could not be read).
    pub meshes: Vec<Vec<f32>>,
    pub warnings: Vec<String>,
}

pub fn read_mesh_sequence(path: &Path, progress: &dyn Progress) -> Result<MeshSequence> {
    let mut paths: Vec<PathBuf> = if path.is_dir() {
        std::fs::read_dir(path)
            .map_err(|e| Error::io(path, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("obj")))
            .collect()
    } else {
        vec![path.to_path_buf()]
    };
    let key = |p: &PathBuf| {
        let stem = p.file_stem().and_then(|s| s.to_str()).unwrap_or("").to_string();
        (trailing_number(&stem), stem)
    };
    paths.sort_by_key(key);
    if paths.is_empty() {
        return Err(Error::format(path, None, "no .obj files"));
    }
    let numbered = paths.iter().all(|p| trailing_number(p.file_stem().and_then(|s| s.to_str()).unwrap_or("")).is_some());
    let frames: Vec<i64> = if numbered {
        paths.iter().map(|p| trailing_number(p.file_stem().and_then(|s| s.to_str()).unwrap_or("")).unwrap()).collect()
    } else {
        (0..paths.len() as i64).collect()
    };
    progress.start("read meshes", paths.len() as u64);
    let mut meshes = Vec::with_capacity(paths.len());
    let mut warnings = Vec::new();
    for (p, f) in paths.iter().zip(&frames) {
        progress::check(progress)?;
        match read_obj(p) {
            Ok(m) => meshes.push(bytemuck::cast_slice(&m.positions).to_vec()),
            Err(e) => {
                warnings.push(format!("warning: frame {f}: {e}; skipped"));
                meshes.push(Vec::new());
            }
        }
        progress.advance(1);
    }
    Ok(MeshSequence { paths, frames, meshes, warnings })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::apps::fit::{fit_meshes, FitConfig};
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
        let fitted = fit_meshes(&rig, &z_actor, &seq.meshes, &seq.frames, &FitConfig { refine_steps: 300, ..FitConfig::default() }, &Silent).unwrap();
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
