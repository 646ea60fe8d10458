//! Wavefront OBJ as real tools write it: `v` (with optional sRGB `r g b`), `vt`, `vn`, polygonal
//! `f` with any of the four corner forms and negative indices, fan-triangulated in file order (so
//! every mesh of one topology gets the same triangles); material, group and smoothing lines are
//! skipped. Errors name the file and line. Plus a writer (positions, colours, UVs, faces).

use crate::io::vertex_color::{linear_to_srgb3, srgb_to_linear3};
use crate::mesh::Mesh;
use crate::{Error, Result};
use std::io::Write;
use std::path::Path;

/// What an OBJ file holds beyond [`Mesh`]: normals and the material libraries it names.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ObjMesh {
    pub mesh: Mesh,
    pub normals: Vec<[f32; 3]>,
    /// For each triangle, indices into `normals` (empty when the faces carry none).
    pub triangle_normals: Vec<[u32; 3]>,
    /// `mtllib` file names, relative to the OBJ's folder.
    pub material_libs: Vec<String>,
    /// How many polygons of more than three corners were triangulated.
    pub polygons_split: usize,
}

/// Statements that carry nothing sdfm uses (materials, groups, smoothing, free-form geometry).
const IGNORED: &[&str] = &[
    "usemtl", "mtllib", "o", "g", "s", "vp", "l", "p", "mg", "maplib", "usemap", "lod", "bevel", "c_interp", "d_interp",
    "shadow_obj", "trace_obj", "ctech", "stech", "cstype", "deg", "bmat", "step", "curv", "curv2", "surf", "parm", "trim",
    "hole", "scrv", "sp", "end", "con", "call", "csh",
];

/// Reads the mesh of an OBJ file.
pub fn read_obj(path: &Path) -> Result<Mesh> {
    Ok(read_obj_full(path)?.mesh)
}

/// Reads an OBJ file with its normals and material libraries.
pub fn read_obj_full(path: &Path) -> Result<ObjMesh> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_obj(&bytes, path)
}

struct Corner {
    v: u32,
    vt: Option<u32>,
    vn: Option<u32>,
}

/// Parses OBJ text; `path` only names the source in errors.
pub fn parse_obj(bytes: &[u8], path: &Path) -> Result<ObjMesh> {
    let mut out = ObjMesh::default();
    let mesh = &mut out.mesh;
    let mut colors: Vec<[f32; 3]> = Vec::new();
    let mut colored: Option<bool> = None;
    let mut faces_have_uv: Option<bool> = None;
    let mut faces_have_normal: Option<bool> = None;
    let mut corners: Vec<Corner> = Vec::with_capacity(8);
    for (number, raw) in bytes.split(|&b| b == b'\n').enumerate() {
        let line_no = number + 1;
        let err = |msg: String| Error::format(path, Some(format!("line {line_no}")), msg);
        let line = std::str::from_utf8(raw).map_err(|_| err("not UTF-8 text".into()))?;
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let mut fields = line.split_ascii_whitespace();
        let keyword = fields.next().unwrap_or("");
        match keyword {
            "v" => {
                let mut vals = [0.0f32; 7];
                let mut n = 0;
                for f in fields {
                    if n == vals.len() {
                        return Err(err("vertex with more than 7 values".into()));
                    }
                    vals[n] = parse_float(f).map_err(err)?;
                    n += 1;
                }
                let has_color = match n {
                    3 | 4 => false,
                    6 | 7 => true,
                    _ => return Err(err(format!("vertex with {n} values, expected x y z [w] or x y z r g b"))),
                };
                if *colored.get_or_insert(has_color) != has_color {
                    return Err(err("some vertices have colours and others do not".into()));
                }
                mesh.positions.push([vals[0], vals[1], vals[2]]);
                if has_color {
                    colors.push(srgb_to_linear3([vals[3], vals[4], vals[5]]));
                }
            }
            "vt" => {
                let vals = floats::<3>(fields, 1, "texture coordinate").map_err(err)?;
                mesh.uvs.push([vals[0], vals[1]]);
            }
            "vn" => {
                let vals = floats::<3>(fields, 3, "normal").map_err(err)?;
                out.normals.push(vals);
            }
            "f" => {
                corners.clear();
                for f in fields {
                    corners.push(parse_corner(f, mesh.positions.len(), mesh.uvs.len(), out.normals.len()).map_err(err)?);
                }
                if corners.len() < 3 {
                    return Err(err(format!("face with {} corners", corners.len())));
                }
                let has_uv = corners[0].vt.is_some();
                let has_n = corners[0].vn.is_some();
                if corners.iter().any(|c| c.vt.is_some() != has_uv || c.vn.is_some() != has_n) {
                    return Err(err("face mixes corner forms (v, v/vt, v//vn, v/vt/vn)".into()));
                }
                if *faces_have_uv.get_or_insert(has_uv) != has_uv {
                    return Err(err("some faces have texture coordinates and others do not".into()));
                }
                if *faces_have_normal.get_or_insert(has_n) != has_n {
                    return Err(err("some faces have normals and others do not".into()));
                }
                if corners.len() > 3 {
                    out.polygons_split += 1;
                }
                // Fan from the first corner: deterministic, so one topology gives one triangulation.
                for k in 1..corners.len() - 1 {
                    let (a, b, c) = (&corners[0], &corners[k], &corners[k + 1]);
                    mesh.triangles.push([a.v, b.v, c.v]);
                    if has_uv {
                        mesh.triangle_uvs.push([a.vt.unwrap(), b.vt.unwrap(), c.vt.unwrap()]);
                    }
                    if has_n {
                        out.triangle_normals.push([a.vn.unwrap(), b.vn.unwrap(), c.vn.unwrap()]);
                    }
                }
            }
            "mtllib" => out.material_libs.extend(fields.map(String::from)),
            k if IGNORED.contains(&k) => {}
            k => return Err(err(format!("unknown statement '{}'", truncate(k)))),
        }
    }
    // Positive indices may point forward in loose files; check them all once the counts are known.
    let (v, vt, vn) = (mesh.positions.len(), mesh.uvs.len(), out.normals.len());
    if let Some(i) = mesh.triangles.iter().flatten().find(|&&i| i as usize >= v) {
        return Err(Error::format(path, None, format!("face vertex index {} out of range, the file has {v} vertices", i + 1)));
    }
    if let Some(i) = mesh.triangle_uvs.iter().flatten().find(|&&i| i as usize >= vt) {
        return Err(Error::format(path, None, format!("face texture index {} out of range, the file has {vt}", i + 1)));
    }
    if let Some(i) = out.triangle_normals.iter().flatten().find(|&&i| i as usize >= vn) {
        return Err(Error::format(path, None, format!("face normal index {} out of range, the file has {vn}", i + 1)));
    }
    if colored == Some(true) {
        mesh.colors = Some(colors);
    }
    Ok(out)
}

fn truncate(s: &str) -> String {
    s.chars().take(32).collect()
}

fn parse_float(f: &str) -> std::result::Result<f32, String> {
    let v: f32 = f.parse().map_err(|_| format!("'{}' is not a number", truncate(f)))?;
    if !v.is_finite() {
        return Err(format!("value '{}' is not finite", truncate(f)));
    }
    Ok(v)
}

/// At least `min`, at most `N` numbers; missing ones are 0.
fn floats<'a, const N: usize>(fields: impl Iterator<Item = &'a str>, min: usize, what: &str) -> std::result::Result<[f32; N], String> {
    let mut vals = [0.0f32; N];
    let mut n = 0;
    for f in fields {
        if n == N {
            return Err(format!("{what} with more than {N} values"));
        }
        vals[n] = parse_float(f)?;
        n += 1;
    }
    if n < min {
        return Err(format!("{what} with {n} values, expected at least {min}"));
    }
    Ok(vals)
}

/// A 1-based (or negative, relative) OBJ index as 0-based; `count` is how many are defined so far.
fn resolve(text: &str, count: usize, what: &str) -> std::result::Result<u32, String> {
    let i: i64 = text.parse().map_err(|_| format!("{what} index '{}' is not an integer", truncate(text)))?;
    let resolved = if i > 0 {
        i - 1
    } else if i < 0 {
        count as i64 + i
    } else {
        return Err(format!("{what} index 0 (OBJ indices start at 1)"));
    };
    if resolved < 0 || resolved > u32::MAX as i64 {
        return Err(format!("{what} index {i} out of range ({count} defined so far)"));
    }
    Ok(resolved as u32)
}

fn parse_corner(text: &str, v: usize, vt: usize, vn: usize) -> std::result::Result<Corner, String> {
    let mut parts = text.split('/');
    let pv = parts.next().unwrap_or("");
    let pt = parts.next();
    let pn = parts.next();
    if parts.next().is_some() {
        return Err(format!("face corner '{}' has more than three parts", truncate(text)));
    }
    let opt = |p: Option<&str>, count: usize, what: &str| match p {
        None | Some("") => Ok(None),
        Some(s) => resolve(s, count, what).map(Some),
    };
    if pn == Some("") {
        return Err(format!("face corner '{}' ends with '/'", truncate(text)));
    }
    Ok(Corner { v: resolve(pv, v, "vertex")?, vt: opt(pt, vt, "texture")?, vn: opt(pn, vn, "normal")? })
}

/// Writes `mesh` as OBJ: `v x y z [r g b]` (colours sRGB-encoded), `vt`, and `f v/vt …` (or `f v …`).
pub fn write_obj(path: &Path, mesh: &Mesh) -> Result<()> {
    crate::io::write_atomic(path, |w| write_obj_to(w, mesh).map_err(|e| Error::io(path, e)))
}

/// The OBJ text of `mesh` into `w`.
pub fn write_obj_to(w: &mut dyn Write, mesh: &Mesh) -> std::io::Result<()> {
    writeln!(w, "# sdfm {}", crate::VERSION)?;
    match &mesh.colors {
        Some(colors) => {
            for (p, c) in mesh.positions.iter().zip(colors) {
                let s = linear_to_srgb3(*c);
                writeln!(w, "v {} {} {} {} {} {}", p[0], p[1], p[2], s[0], s[1], s[2])?;
            }
        }
        None => {
            for p in &mesh.positions {
                writeln!(w, "v {} {} {}", p[0], p[1], p[2])?;
            }
        }
    }
    for t in &mesh.uvs {
        writeln!(w, "vt {} {}", t[0], t[1])?;
    }
    let with_uv = !mesh.triangle_uvs.is_empty();
    for (k, t) in mesh.triangles.iter().enumerate() {
        if with_uv {
            let u = mesh.triangle_uvs[k];
            writeln!(w, "f {}/{} {}/{} {}/{}", t[0] + 1, u[0] + 1, t[1] + 1, u[1] + 1, t[2] + 1, u[2] + 1)?;
        } else {
            writeln!(w, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn parse(text: &str) -> Result<ObjMesh> {
        parse_obj(text.as_bytes(), Path::new("t.obj"))
    }

    #[test]
    fn quads_ngons_negative_indices_and_corner_forms() {
        let text = "# comment\r\nmtllib a.mtl\r\no head\r\nv 0 0 0\r\nv 1 0 0\r\nv 1 1 0\r\nv 0 1 0\r\nv 0.5 2 0\r\n\r\n\
                    vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 0.5 1\nvn 0 0 1\ng g1\nusemtl skin\ns 1\n\
                    f 1/1/1 2/2/1 3/3/1 4/4/1\nf -2/-2/-1 -3/-3/-1 -1/-1/-1\n";
        let m = parse(text).unwrap();
        assert_eq!(m.mesh.positions.len(), 5);
        assert_eq!(m.mesh.triangles, vec![[0, 1, 2], [0, 2, 3], [3, 2, 4]]);
        assert_eq!(m.mesh.triangle_uvs, vec![[0, 1, 2], [0, 2, 3], [3, 2, 4]]);
        assert_eq!(m.triangle_normals, vec![[0, 0, 0]; 3]);
        assert_eq!(m.material_libs, vec!["a.mtl"]);
        assert_eq!(m.polygons_split, 1);
        let ngon = parse("v 0 0 0\nv 1 0 0\nv 2 1 0\nv 1 2 0\nv 0 1 0\nf 1 2 3 4 5\n").unwrap();
        assert_eq!(ngon.mesh.triangles, vec![[0, 1, 2], [0, 2, 3], [0, 3, 4]]);
        let vn_only = parse("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n").unwrap();
        assert!(vn_only.mesh.triangle_uvs.is_empty());
        assert_eq!(vn_only.triangle_normals, vec![[0, 0, 0]]);
        let vt_only = parse("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1\n").unwrap();
        assert_eq!(vt_only.mesh.triangle_uvs, vec![[0, 0, 0]]);
    }

    #[test]
    fn vertex_colours_are_srgb_and_round_trip_through_the_writer() {
        let m = parse("v 0 0 0 1 0.5 0\nv 1 0 0 0 0 0\nv 0 1 0 1 1 1\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n").unwrap().mesh;
        let c = m.colors.as_ref().unwrap();
        assert!((c[0][1] - 0.21404).abs() < 1e-4);
        let mut bytes = Vec::new();
        write_obj_to(&mut bytes, &m).unwrap();
        let back = parse_obj(&bytes, Path::new("w.obj")).unwrap().mesh;
        assert_eq!(back.positions, m.positions);
        assert_eq!(back.triangles, m.triangles);
        assert_eq!(back.uvs, m.uvs);
        assert_eq!(back.triangle_uvs, m.triangle_uvs);
        for (a, b) in back.colors.unwrap().iter().flatten().zip(c.iter().flatten()) {
            assert!((a - b).abs() < 1e-5);
        }
    }

    #[test]
    fn errors_name_file_and_line() {
        let cases = [
            ("v 0 0 0\nv 1 nan 0\n", "line 2", "not finite"),
            ("v 0 0 0\nv 1 inf 0\n", "line 2", "not finite"),
            ("v 0 0 0\nv 1 1e39 0\n", "line 2", "not finite"),
            ("v 0 0\n", "line 1", "2 values"),
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\n\nf 1 2 x\n", "line 5", "not an integer"),
            ("v 0 0 0\nv 1 0 0\nf 1 2\n", "line 3", "2 corners"),
            ("v 0 0 0\nf 1 2 -5\n", "line 2", "out of range"),
            ("v 0 0 0\nf 0 1 1\n", "line 2", "start at 1"),
            ("v 0 0 0\nvt 0 0\nf 1/1 1 1\n", "line 3", "mixes"),
            ("bogus 1 2\n", "line 1", "unknown statement"),
            ("v 0 0 0 1 1 1\nv 0 0 0\n", "line 2", "colours"),
        ];
        for (text, line, msg) in cases {
            let e = parse(text).unwrap_err().to_string();
            assert!(e.contains("t.obj") && e.contains(line) && e.contains(msg), "{text:?}: {e}");
        }
        let e = parse("v 0 0 0\nf 1 2 3\n").unwrap_err().to_string();
        assert!(e.contains("t.obj") && e.contains("out of range"), "{e}");
    }

    proptest! {
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
            let _ = parse_obj(&bytes, Path::new("r.obj"));
        }

        #[test]
        fn random_obj_like_text_never_panics(lines in proptest::collection::vec(
            prop_oneof![
                Just("v 0 0 0".to_string()), Just("vt 0 1".to_string()), Just("vn 0 0 1".to_string()),
                "f( -?[0-9]{1,2}(/-?[0-9]{0,2}){0,2}){0,5}", "[a-z]{0,3} [-0-9e./]{0,8}",
            ], 0..20)) {
            let _ = parse_obj(lines.join("\n").as_bytes(), Path::new("r.obj"));
        }
    }
}
