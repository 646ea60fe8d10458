//! A mesh file by its extension: OBJ or PLY. The one rule every reader of user meshes follows
//! (dataset folders, mesh sequences, `sdfm fit`/`retarget` neutrals, `sdfm.dataset.read_mesh`).

use super::obj::{read_obj_with_known_sections, KnownSections};
use super::ply::read_ply;
use crate::mesh::Mesh;
use crate::Result;
use std::path::Path;

/// The extensions read as meshes, lower case (matched case-insensitively).
pub const MESH_EXTENSIONS: &[&str] = &["obj", "ply"];

fn extension(p: &Path) -> Option<String> {
    p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase)
}

/// Whether `p` ends in one of [`MESH_EXTENSIONS`].
pub fn has_mesh_extension(p: &Path) -> bool {
    extension(p).is_some_and(|e| MESH_EXTENSIONS.contains(&e.as_str()))
}

pub fn is_ply(p: &Path) -> bool {
    extension(p).as_deref() == Some("ply")
}

/// Reads an OBJ or PLY mesh by extension (anything but `.ply` is read as OBJ).
pub fn read_mesh(path: &Path) -> Result<Mesh> {
    read_mesh_with_known_sections(path, None)
}

/// [`read_mesh`], an OBJ taking the template's UVs and faces where it repeats them byte for byte
/// (same result, faster).
pub fn read_mesh_with_known_sections(path: &Path, known: Option<&KnownSections>) -> Result<Mesh> {
    if is_ply(path) {
        read_ply(path)
    } else {
        read_obj_with_known_sections(path, known)
    }
}
