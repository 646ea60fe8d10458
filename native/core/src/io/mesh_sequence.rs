//! Mesh sequences on disk: a folder of numbered meshes read in frame order, and a performance
//! written back as `frame_00012.obj`….

use super::obj::{read_obj, write_obj};
use crate::mesh::Mesh;
use crate::progress::{self, Progress};
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// Writes `frame_00012.obj`… into `dir` with `template`'s topology and UVs; returns the paths.
pub fn write_obj_sequence(dir: &Path, template: &Mesh, frames: &[i64], positions: &[f32], progress: &dyn Progress) -> Result<Vec<PathBuf>> {
    let v = template.vertex_count();
    if positions.len() != frames.len() * v * 3 {
        return Err(Error::invalid("positions", positions.len(), format!("expected {} frames × {v} vertices × 3", frames.len())));
    }
    let paths: Vec<PathBuf> = frames.iter().map(|f| dir.join(format!("frame_{f:05}.obj"))).collect();
    // A failed run (disk full, cancelled) removes the frames and folder it created.
    let outputs = super::atomic::NewFiles::new(paths.iter().cloned());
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
