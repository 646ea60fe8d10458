//! PLY meshes (ascii and binary_little_endian): vertex `x y z`, optional sRGB `red green blue`
//! (uchar or float) and per-vertex `u v` / `s t` UVs, face `vertex_indices` lists fan-triangulated;
//! other elements and properties are skipped. Header counts are checked against the file size
//! before anything is allocated.

use crate::io::image::srgb_to_linear3;
use crate::mesh::Mesh;
use crate::{Error, Result};
use std::path::Path;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Scalar> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
    fn is_integer(self) -> bool {
        !matches!(self, Scalar::F32 | Scalar::F64)
    }
}

#[derive(Clone, Debug)]
enum Property {
    Scalar(String, Scalar),
    List(String, Scalar, Scalar),
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

impl Element {
    /// The most bytes (binary) one element can take: a list holds at most what its count type
    /// counts to.
    fn max_bytes(&self) -> u128 {
        self.properties.iter().map(|p| match p {
            Property::Scalar(_, s) => s.size() as u128,
            Property::List(_, c, item) => {
                let most = match c {
                    Scalar::I8 | Scalar::U8 => 255u128,
                    Scalar::I16 | Scalar::U16 => 65_535,
                    _ => u32::MAX as u128,
                };
                c.size() as u128 + most * item.size() as u128
            }
        }).sum()
    }

    /// The fewest bytes (binary) one element can take.
    fn min_bytes(&self) -> usize {
        self.properties.iter().map(|p| match p {
            Property::Scalar(_, s) => s.size(),
            Property::List(_, c, _) => c.size(),
        }).sum()
    }
}

/// The most bytes a PLY header may take (real ones are a few hundred).
const MAX_HEADER_BYTES: u64 = 1 << 16;

/// Reads the mesh of a PLY file.
pub fn read_ply(path: &Path) -> Result<Mesh> {
    let bytes = read_ply_bytes(path)?;
    let mesh = parse_ply(&bytes, path)?;
    crate::io::check_plausible(path, &mesh)?;
    Ok(mesh)
}

/// A PLY file's bytes, judged by its header before the body is read: not PLY, or a body longer
/// than the header's elements can take (binary), is refused in constant memory, and an ASCII body
/// is read line by line bounded as OBJ is ([`crate::io::read_text_bounded`]); a 2 GB sparse file
/// is never read whole.
fn read_ply_bytes(path: &Path) -> Result<Vec<u8>> {
    use std::io::Read;
    let len = crate::io::regular_file_len(path)?;
    let mut head = Vec::new();
    std::fs::File::open(path).and_then(|f| f.take(MAX_HEADER_BYTES).read_to_end(&mut head)).map_err(|e| Error::io(path, e))?;
    if !head.starts_with(b"ply") {
        return Err(Error::format(path, None, "not a PLY file (no 'ply' magic)"));
    }
    let body_start = header_end(&head).ok_or_else(|| Error::format(path, None, format!("no 'end_header' line in its first {MAX_HEADER_BYTES} bytes")))?;
    let header = std::str::from_utf8(&head[..body_start]).map_err(|_| Error::format(path, None, "header is not text"))?;
    let (binary, elements) = parse_header(header, path)?;
    if !binary {
        return crate::io::read_text_bounded(path, crate::io::MAX_LINE_BYTES);
    }
    let body = (len - body_start as u64) as u128;
    let most: u128 = elements.iter().map(|e| e.count as u128 * e.max_bytes()).sum();
    if body > most {
        return Err(Error::format(path, None, format!("{body} bytes after the header, more than its elements can take ({most})")));
    }
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// Values of the body, ascii or binary.
enum Body<'a> {
    Ascii { tokens: std::str::SplitAsciiWhitespace<'a> },
    Binary { data: &'a [u8], at: usize },
}

impl Body<'_> {
    fn read(&mut self, ty: Scalar, path: &Path, what: &At) -> Result<f64> {
        match self {
            Body::Ascii { tokens } => {
                let t = tokens.next().ok_or_else(|| Error::format(path, Some(what.to_string()), "file ends early"))?;
                let v: f64 = t.parse().map_err(|_| Error::format(path, Some(what.to_string()), format!("'{}' is not a number", t.chars().take(32).collect::<String>())))?;
                if ty.is_integer() && v.fract() != 0.0 {
                    return Err(Error::format(path, Some(what.to_string()), format!("{v} is not an integer")));
                }
                Ok(v)
            }
            Body::Binary { data, at } => {
                let n = ty.size();
                let b = data.get(*at..*at + n).ok_or_else(|| Error::format(path, Some(what.to_string()), "file ends early"))?;
                *at += n;
                Ok(match ty {
                    Scalar::I8 => b[0] as i8 as f64,
                    Scalar::U8 => b[0] as f64,
                    Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
                    Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
                    Scalar::I32 => i32::from_le_bytes(b.try_into().unwrap()) as f64,
                    Scalar::U32 => u32::from_le_bytes(b.try_into().unwrap()) as f64,
                    Scalar::F32 => f32::from_le_bytes(b.try_into().unwrap()) as f64,
                    Scalar::F64 => f64::from_le_bytes(b.try_into().unwrap()),
                })
            }
        }
    }
}

/// Where a value is, as errors name it: element name and index (`vertex 12`).
struct At<'a>(&'a str, usize);

impl std::fmt::Display for At<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "{} {}", self.0, self.1)
    }
}

fn header_end(bytes: &[u8]) -> Option<usize> {
    let key = b"end_header";
    let pos = bytes.windows(key.len()).position(|w| w == key)?;
    let mut end = pos + key.len();
    if bytes.get(end) == Some(&b'\r') {
        end += 1;
    }
    (bytes.get(end) == Some(&b'\n')).then_some(end + 1)
}

/// Parses PLY bytes; `path` only names the source in errors. The header, a check that the body
/// can hold what it declares, the body, then the checks that need the whole mesh.
pub fn parse_ply(bytes: &[u8], path: &Path) -> Result<Mesh> {
    if !bytes.starts_with(b"ply") {
        return Err(Error::format(path, None, "not a PLY file (no 'ply' magic)"));
    }
    let body_start = header_end(bytes).ok_or_else(|| Error::format(path, None, "no 'end_header' line"))?;
    let header = std::str::from_utf8(&bytes[..body_start]).map_err(|_| Error::format(path, None, "header is not text"))?;
    let (binary, elements) = parse_header(header, path)?;
    let body = &bytes[body_start..];
    // Counts come from the file: make sure the body can hold them before reserving memory.
    let mut needed: u128 = 0;
    for e in &elements {
        let per = if binary { e.min_bytes().max(1) } else { e.properties.len().max(1) * 2 - 1 };
        needed += e.count as u128 * per as u128;
    }
    if needed > body.len() as u128 + 1 {
        return Err(Error::format(path, None, format!("header declares more elements than the {} bytes of data can hold", body.len())));
    }
    let mut src = if binary {
        Body::Binary { data: body, at: 0 }
    } else {
        let text = std::str::from_utf8(body).map_err(|_| Error::format(path, None, "ascii body is not text"))?;
        Body::Ascii { tokens: text.split_ascii_whitespace() }
    };
    let (mut mesh, colors, vertex_uvs, have_vertices) = read_body(&elements, &mut src, path)?;
    if !have_vertices {
        return Err(Error::format(path, None, "no vertex element"));
    }
    let v = mesh.positions.len();
    if let Some(i) = mesh.triangles.iter().flatten().find(|&&i| i as usize >= v) {
        return Err(Error::format(path, Some("element face".into()), format!("vertex index {i} out of range, the file has {v} vertices")));
    }
    if !colors.is_empty() {
        mesh.colors = Some(colors);
    }
    if !vertex_uvs.is_empty() {
        mesh.uvs = vertex_uvs;
        mesh.triangle_uvs = mesh.triangles.clone();
    }
    Ok(mesh)
}

/// The header's lines: the format (binary or ascii) and the elements with their properties.
fn parse_header(header: &str, path: &Path) -> Result<(bool, Vec<Element>)> {
    let header_err = |line: usize, msg: String| Error::format(path, Some(format!("header line {line}")), msg);
    let mut binary = None;
    let mut elements: Vec<Element> = Vec::new();
    for (i, line) in header.lines().enumerate() {
        let n = i + 1;
        let f: Vec<&str> = line.split_ascii_whitespace().collect();
        match f.as_slice() {
            ["ply"] | ["end_header"] | [] => {}
            ["comment", ..] | ["obj_info", ..] => {}
            ["format", "ascii", _] => binary = Some(false),
            ["format", "binary_little_endian", _] => binary = Some(true),
            ["format", other, ..] => return Err(header_err(n, format!("format '{other}' is not supported (ascii, binary_little_endian)"))),
            ["element", name, count] => {
                let count: usize = count.parse().map_err(|_| header_err(n, format!("element count '{count}' is not a number")))?;
                elements.push(Element { name: name.to_string(), count, properties: Vec::new() });
            }
            ["property", "list", c, t, name] => {
                let (c, t) = match (Scalar::parse(c), Scalar::parse(t)) {
                    (Some(c), Some(t)) if c.is_integer() => (c, t),
                    _ => return Err(header_err(n, format!("bad list types '{c} {t}'"))),
                };
                elements.last_mut().ok_or_else(|| header_err(n, "property before any element".into()))?.properties.push(Property::List(name.to_string(), c, t));
            }
            ["property", t, name] => {
                let t = Scalar::parse(t).ok_or_else(|| header_err(n, format!("unknown type '{t}'")))?;
                elements.last_mut().ok_or_else(|| header_err(n, "property before any element".into()))?.properties.push(Property::Scalar(name.to_string(), t));
            }
            _ => return Err(header_err(n, format!("cannot read '{}'", line.chars().take(60).collect::<String>()))),
        }
    }
    let binary = binary.ok_or_else(|| Error::format(path, None, "no 'format' line"))?;
    Ok((binary, elements))
}

/// The elements' values: vertices (positions, colours linear, UVs), faces fan-triangulated; other
/// elements are read past. Also whether there was a vertex element.
#[allow(clippy::type_complexity)]
fn read_body(elements: &[Element], src: &mut Body, path: &Path) -> Result<(Mesh, Vec<[f32; 3]>, Vec<[f32; 2]>, bool)> {
    let mut mesh = Mesh::default();
    let mut colors: Vec<[f32; 3]> = Vec::new();
    let mut vertex_uvs: Vec<[f32; 2]> = Vec::new();
    let mut have_vertices = false;
    for e in elements {
        let is_vertex = e.name == "vertex";
        let is_face = e.name == "face";
        let find = |names: &[&str]| e.properties.iter().position(|p| matches!(p, Property::Scalar(n, _) if names.contains(&n.as_str())));
        let xyz = [find(&["x"]), find(&["y"]), find(&["z"])];
        let rgb = [find(&["red", "r"]), find(&["green", "g"]), find(&["blue", "b"])];
        let uv = [find(&["u", "s", "texture_u"]), find(&["v", "t", "texture_v"])];
        let has_rgb = rgb.iter().all(Option::is_some);
        let has_uv = uv.iter().all(Option::is_some);
        let index_list = e.properties.iter().position(|p| matches!(p, Property::List(n, _, _) if n == "vertex_indices" || n == "vertex_index"));
        if is_vertex {
            if xyz.iter().any(Option::is_none) {
                return Err(Error::format(path, Some("element vertex".into()), "needs x, y and z properties"));
            }
            have_vertices = true;
            mesh.positions.reserve(e.count);
        }
        if is_face && index_list.is_none() {
            return Err(Error::format(path, Some("element face".into()), "needs a vertex_indices list"));
        }
        let mut values = vec![0.0f64; e.properties.len()];
        let mut indices: Vec<u32> = Vec::new();
        for k in 0..e.count {
            // Named only when an error needs it: formatting per element was a hot allocation.
            let what = At(&e.name, k);
            for (j, p) in e.properties.iter().enumerate() {
                match p {
                    Property::Scalar(_, t) => values[j] = src.read(*t, path, &what)?,
                    Property::List(_, c, t) => {
                        let n = src.read(*c, path, &what)?;
                        if !(0.0..=1.0e6).contains(&n) {
                            return Err(Error::format(path, Some(what.to_string()), format!("list length {n}")));
                        }
                        let keep = Some(j) == index_list && is_face;
                        if keep {
                            indices.clear();
                        }
                        for _ in 0..n as usize {
                            let v = src.read(*t, path, &what)?;
                            if keep {
                                if v < 0.0 || v >= u32::MAX as f64 || v.fract() != 0.0 {
                                    return Err(Error::format(path, Some(what.to_string()), format!("vertex index {v} is invalid")));
                                }
                                indices.push(v as u32);
                            }
                        }
                    }
                }
            }
            if is_vertex {
                let p = xyz.map(|i| values[i.unwrap()] as f32);
                if p.iter().any(|v| !v.is_finite()) {
                    return Err(Error::format(path, Some(what.to_string()), format!("position {p:?} is not finite")));
                }
                mesh.positions.push(p);
                if has_rgb {
                    let scale = match &e.properties[rgb[0].unwrap()] {
                        Property::Scalar(_, t) if t.is_integer() => 255.0,
                        _ => 1.0,
                    };
                    let c = rgb.map(|i| (values[i.unwrap()] / scale) as f32);
                    if c.iter().any(|v| !v.is_finite()) {
                        return Err(Error::format(path, Some(what.to_string()), "colour is not finite"));
                    }
                    crate::io::check_colour(&c).map_err(|m| Error::format(path, Some(what.to_string()), m))?;
                    colors.push(srgb_to_linear3(c));
                }
                if has_uv {
                    let t = uv.map(|i| values[i.unwrap()] as f32);
                    if t.iter().any(|v| !v.is_finite()) {
                        return Err(Error::format(path, Some(what.to_string()), "uv is not finite"));
                    }
                    vertex_uvs.push(t);
                }
            }
            if is_face {
                if indices.len() < 3 {
                    return Err(Error::format(path, Some(what.to_string()), format!("face with {} corners", indices.len())));
                }
                for j in 1..indices.len() - 1 {
                    mesh.triangles.push([indices[0], indices[j], indices[j + 1]]);
                }
            }
        }
    }
    Ok((mesh, colors, vertex_uvs, have_vertices))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn huge_sparse_files_are_refused_from_their_header_without_being_read() {
        let dir = tempfile::tempdir().unwrap();
        let sparse = |name: &str, header: &[u8]| {
            let p = dir.path().join(name);
            let mut f = std::fs::File::create(&p).unwrap();
            std::io::Write::write_all(&mut f, header).unwrap();
            f.set_len(2 << 30).unwrap();
            p
        };
        let ascii = sparse("a.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n");
        let e = read_ply(&ascii).unwrap_err().to_string();
        assert!(e.contains("a.ply") && e.contains("line") && e.contains("longer than"), "{e}");
        let bin = sparse("b.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n");
        let e = read_ply(&bin).unwrap_err().to_string();
        assert!(e.contains("b.ply") && e.contains("more than its elements can take (36)"), "{e}");
        let zeros = sparse("z.ply", b"");
        let e = read_ply(&zeros).unwrap_err().to_string();
        assert!(e.contains("z.ply") && e.contains("magic"), "{e}");
    }

    const ASCII: &str = "ply\nformat ascii 1.0\ncomment made by hand\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n\
        property uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n\
        0 0 0 255 0 0\n1 0 0 0 255 0\n1 1 0 0 0 255\n0 1 0 255 255 255\n4 0 1 2 3\n";

    #[test]
    fn ascii_with_colours_and_a_quad() {
        let m = parse_ply(ASCII.as_bytes(), Path::new("a.ply")).unwrap();
        assert_eq!(m.positions, vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]]);
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        let c = m.colors.unwrap();
        assert_eq!(c[0], [1.0, 0.0, 0.0]);
        assert_eq!(c[3], [1.0, 1.0, 1.0]);
    }

    fn binary(vertex_count: u32) -> Vec<u8> {
        let mut b = format!(
            "ply\r\nformat binary_little_endian 1.0\r\nelement vertex {vertex_count}\r\nproperty float x\r\nproperty float y\r\nproperty float z\r\n\
             property float red\r\nproperty float green\r\nproperty float blue\r\nproperty double quality\r\nelement face 1\r\nproperty list uchar uint vertex_indices\r\nend_header\r\n"
        )
        .into_bytes();
        for i in 0..3u32 {
            for v in [i as f32, (i * 2) as f32, 0.5] {
                b.extend(v.to_le_bytes());
            }
            for v in [0.5f32, 0.5, 1.0] {
                b.extend(v.to_le_bytes());
            }
            b.extend(7.0f64.to_le_bytes());
        }
        b.push(3);
        for i in [2u32, 1, 0] {
            b.extend(i.to_le_bytes());
        }
        b
    }

    #[test]
    fn binary_little_endian_with_float_colours_and_skipped_properties() {
        let m = parse_ply(&binary(3), Path::new("b.ply")).unwrap();
        assert_eq!(m.positions[2], [2.0, 4.0, 0.5]);
        assert_eq!(m.triangles, vec![[2, 1, 0]]);
        assert!((m.colors.unwrap()[0][0] - 0.21404).abs() < 1e-4);
    }

    #[test]
    fn counts_larger_than_the_file_are_rejected_before_allocating() {
        let e = parse_ply(&binary(4_000_000_000), Path::new("huge.ply")).unwrap_err().to_string();
        assert!(e.contains("huge.ply") && e.contains("more elements"), "{e}");
        let bad = ASCII.replace("0 0 0 255 0 0", "0 nan 0 255 0 0");
        let e = parse_ply(bad.as_bytes(), Path::new("n.ply")).unwrap_err().to_string();
        assert!(e.contains("n.ply") && e.contains("vertex 0") && e.contains("finite"), "{e}");
        let bad = ASCII.replace("4 0 1 2 3", "4 0 1 2 9");
        assert!(parse_ply(bad.as_bytes(), Path::new("i.ply")).unwrap_err().to_string().contains("out of range"));
    }

    proptest! {
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
            let _ = parse_ply(&bytes, Path::new("r.ply"));
        }

        #[test]
        fn corrupted_headers_and_bodies_never_panic(cut in 0usize..400, flip in 0usize..400, byte in any::<u8>()) {
            let mut b = binary(3);
            if flip < b.len() { b[flip] = byte; }
            b.truncate(cut.max(1));
            let _ = parse_ply(&b, Path::new("r.ply"));
            let mut a = ASCII.as_bytes().to_vec();
            if flip < a.len() { a[flip] = byte; }
            let _ = parse_ply(&a, Path::new("r.ply"));
        }
    }
}
