//! Mesh sequences on disk: a folder of numbered OBJ/PLY meshes read in frame order, and a
//! performance written back as `frame_00012.obj`….

use super::mesh_file::{has_mesh_extension, read_mesh};
use super::obj::write_obj;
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

fn stem_of(p: &Path) -> String {
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}

/// The files of a mesh sequence and their frame numbers: one mesh file, or every OBJ and PLY
/// file in a folder (extensions in any case), ordered by the number ending the name, then by
/// name (`frame_2` before `frame_10`); frames are those numbers when every name ends in one,
/// else 0, 1, …. The rule set the CLI, the Python module and the Blender add-on share.
pub fn sequence_files(path: &Path) -> Result<(Vec<PathBuf>, Vec<i64>)> {
    let mut paths: Vec<PathBuf> = if path.is_dir() {
        std::fs::read_dir(path).map_err(|e| Error::io(path, e))?.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| has_mesh_extension(p)).collect()
    } else if path.exists() {
        vec![path.to_path_buf()]
    } else {
        return Err(Error::io(path, std::io::Error::new(std::io::ErrorKind::NotFound, "mesh sequence folder not found")));
    };
    paths.sort_by_key(|p| {
        let stem = stem_of(p);
        (trailing_number(&stem), stem)
    });
    if paths.is_empty() {
        return Err(Error::format(path, None, "no .obj or .ply files"));
    }
    let numbers: Option<Vec<i64>> = paths.iter().map(|p| trailing_number(&stem_of(p))).collect();
    // Sorted by number, so a repeat is adjacent: `take_1.obj` and `take_001.obj` are one frame twice.
    if let Some(k) = numbers.as_ref().and_then(|n| n.windows(2).position(|w| w[0] == w[1])) {
        let n = numbers.as_ref().map_or(0, |n| n[k]);
        return Err(Error::format(&paths[k + 1], None, format!("frame {n} again: {} has the same frame number; a sequence's frame numbers are unique", paths[k].display())));
    }
    let frames = numbers.unwrap_or_else(|| (0..paths.len() as i64).collect());
    Ok((paths, frames))
}

/// A mesh sequence ([`sequence_files`]'s rule). Unreadable files become empty frames with a
/// warning (fitting interpolates them).
pub struct MeshSequence {
    pub paths: Vec<PathBuf>,
    pub frames: Vec<i64>,
    /// 3V positions per frame (empty where the file could not be read).
    pub meshes: Vec<Vec<f32>>,
    pub warnings: Vec<String>,
}

pub fn read_mesh_sequence(path: &Path, progress: &dyn Progress) -> Result<MeshSequence> {
    let (paths, frames) = sequence_files(path)?;
    progress.start("read meshes", paths.len() as u64);
    let mut meshes = Vec::with_capacity(paths.len());
    let mut warnings = Vec::new();
    for (p, f) in paths.iter().zip(&frames) {
        progress::check(progress)?;
        match read_mesh(p) {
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
    use crate::progress::Silent;

    fn triangle(z: f32) -> Mesh {
        Mesh { positions: vec![[0.0, 0.0, z], [1.0, 0.0, z], [0.0, 1.0, z]], triangles: vec![[0, 1, 2]], ..Default::default() }
    }

    #[test]
    fn one_frame_number_twice_is_refused_naming_both_files() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["take_1.obj", "take_2.obj", "take_002.obj"] {
            write_obj(&dir.path().join(name), &triangle(0.0)).unwrap();
        }
        let e = sequence_files(dir.path()).unwrap_err().to_string();
        assert!(e.contains("take_2.obj") && e.contains("take_002.obj") && e.contains("frame 2 again"), "{e}");
    }

    #[test]
    fn obj_and_ply_frames_in_number_order_with_unreadable_ones_warned() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        write_obj(&d.join("frame_10.obj"), &triangle(10.0)).unwrap();
        write_obj(&d.join("FRAME_3.OBJ"), &triangle(3.0)).unwrap();
        let ply = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 2\n1 0 2\n0 1 2\n3 0 1 2\n";
        std::fs::write(d.join("frame_2.ply"), ply).unwrap();
        std::fs::write(d.join("frame_5.obj"), "v 0 0 nope\n").unwrap();
        std::fs::write(d.join("notes.txt"), "not a mesh").unwrap();
        let (paths, frames) = sequence_files(d).unwrap();
        let names: Vec<String> = paths.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
        assert_eq!(names, ["frame_2.ply", "FRAME_3.OBJ", "frame_5.obj", "frame_10.obj"]);
        assert_eq!(frames, [2, 3, 5, 10]);
        let seq = read_mesh_sequence(d, &Silent).unwrap();
        let z: Vec<Option<f32>> = seq.meshes.iter().map(|m| m.get(2).copied()).collect();
        assert_eq!(z, [Some(2.0), Some(3.0), None, Some(10.0)]);
        assert!(seq.warnings.len() == 1 && seq.warnings[0].contains("frame 5") && seq.warnings[0].contains("frame_5.obj"), "{:?}", seq.warnings);
        // Names without a trailing number: frames 0, 1, … in name order.
        std::fs::write(d.join("rest.obj"), "v 0 0 0\n").unwrap();
        assert_eq!(sequence_files(d).unwrap().1, [0, 1, 2, 3, 4]);
        let empty = tempfile::tempdir().unwrap();
        assert!(sequence_files(empty.path()).unwrap_err().to_string().contains("no .obj or .ply files"));
        assert!(sequence_files(&d.join("missing")).unwrap_err().to_string().contains("missing"));
    }
}
