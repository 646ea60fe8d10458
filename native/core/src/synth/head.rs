//! The head `sdfm synth --head` builds identities on: ICT-FaceKit's (Li et al. 2020, MIT), either
//! the built-in compact copy (`native/core/assets/ict-facekit/`, embedded in the library so the CLI
//! and the Python module have it offline) or a FaceXModel folder read at full precision. Both
//! give the same [`Head`]: the neutral mesh in cm (its quads fan-triangulated as the OBJ reader
//! does), 100 identity modes, the expression shapes as deltas (53 ARKit names first), the 17 parts,
//! the 68 iBUG landmark vertices and ICT's rigid vertices. The asset's layout is docs/synth.md's
//! "Built-in head"; `scripts/build_ict_asset.py` rebuilds it byte for byte.

use crate::dataset::ict::{read_model, NEUTRAL_FILE};
use crate::mesh::Mesh;
use crate::progress::Progress;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::Read;
use std::path::{Path, PathBuf};

/// The built-in head, xz-compressed (3.6 MB).
pub const BUILTIN_ASSET: &[u8] = include_bytes!("../../assets/ict-facekit/ict-facekit.sdfmhead.xz");
/// sha256 of the built-in asset's decompressed payload (what [`Head::builtin`] checks: a
/// different xz encoder may pack the same payload into other bytes).
pub const BUILTIN_PAYLOAD_SHA256: &str = "b1c0b983916c488dfadfb63ecc9c035be8af4b9b5ac72403f948f94b40c65230";
const BUILTIN_LABEL: &str = "built-in head (native/core/assets/ict-facekit/ict-facekit.sdfmhead.xz)";
const MAGIC: &[u8; 8] = b"SDFMHEAD";
const FORMAT_VERSION: u32 = 1;
/// Larger than any payload this format holds (the built-in one is 26.6 MB): a corrupt length
/// field cannot make the reader allocate without bound.
const MAX_PAYLOAD_BYTES: u64 = 256 << 20;

/// ICT-FaceKit's geometries (its README): name, vertices [start, end), polygons [start, end). The
/// builder (`scripts/build_ict_asset.py`) writes the same table into the asset.
pub const ICT_PARTS: [(&str, [usize; 2], [usize; 2]); 17] = [
    ("face", [0, 9409], [0, 9230]),
    ("head_and_neck", [9409, 11248], [9230, 11144]),
    ("mouth_socket", [11248, 13294], [11144, 13226]),
    ("eye_socket_left", [13294, 13678], [13226, 13630]),
    ("eye_socket_right", [13678, 14062], [13630, 14034]),
    ("gums_and_tongue", [14062, 17039], [14034, 17006]),
    ("teeth", [17039, 21451], [17006, 21496]),
    ("eyeball_left", [21451, 23021], [21496, 23094]),
    ("eyeball_right", [23021, 24591], [23094, 24692]),
    ("lacrimal_fluid_left", [24591, 24795], [24692, 24855]),
    ("lacrimal_fluid_right", [24795, 24999], [24855, 25018]),
    ("eye_blend_left", [24999, 25023], [25018, 25033]),
    ("eye_blend_right", [25023, 25047], [25033, 25048]),
    ("eye_occlusion_left", [25047, 25199], [25048, 25176]),
    ("eye_occlusion_right", [25199, 25351], [25176, 25304]),
    ("eyelashes_left", [25351, 26035], [25304, 25844]),
    ("eyelashes_right", [26035, 26719], [25844, 26384]),
];

/// One part of the head. The stitched parts (head, mouth and eye sockets) also use the face's
/// border vertices, so a part's triangles may index vertices before its own range.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Part {
    pub name: String,
    /// Its own vertices, [start, end).
    pub vertices: [usize; 2],
    /// Its polygons in the OBJ's order, [start, end).
    pub polygons: [usize; 2],
    /// Its triangles in [`Head::mesh`], [start, end).
    pub triangles: [usize; 2],
}

/// Where a head comes from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum HeadSource {
    /// Today's procedural template and rig (`synth/template.rs`, `synth/rig.rs`).
    Procedural,
    /// The built-in ICT-FaceKit asset.
    Builtin,
    /// A FaceXModel folder, read at full precision.
    Folder(PathBuf),
}

impl HeadSource {
    /// `procedural`, `ict`, or a FaceXModel folder's path.
    pub fn parse(text: &str) -> Result<Self> {
        match text {
            "procedural" | "" => Ok(HeadSource::Procedural),
            "ict" => Ok(HeadSource::Builtin),
            path if Path::new(path).join(NEUTRAL_FILE).is_file() => Ok(HeadSource::Folder(PathBuf::from(path))),
            other => Err(Error::invalid("head", other, format!("expected procedural, ict or a FaceXModel folder (one holding {NEUTRAL_FILE})"))),
        }
    }
}

/// An ICT-FaceKit head, in cm.
#[derive(Clone, Debug)]
pub struct Head {
    /// The neutral positions, triangles (polygons fan-triangulated in file order), UVs and
    /// per-corner UV indices.
    pub mesh: Mesh,
    pub identity_names: Vec<String>,
    /// Identity `k`'s offset from the neutral, per vertex (ICT scales each to one standard
    /// deviation of its scans: its own sampler draws the coefficients from N(0, 1)).
    pub identity_modes: Vec<Vec<[f32; 3]>>,
    pub expressions: Vec<String>,
    /// Expression `e`'s offset from the neutral, per vertex.
    pub expression_deltas: Vec<Vec<[f32; 3]>>,
    pub parts: Vec<Part>,
    /// The 68 iBUG landmarks' vertices (empty when the source has none).
    pub landmarks: Vec<u32>,
    /// Vertices ICT marks as moving rigidly with the skull.
    pub rigid_vertices: Vec<u32>,
    /// `ict` or the folder's path.
    pub origin: String,
    /// sha256 (hex) of the built-in payload, or of the folder's files read (name, length, bytes each).
    pub checksum: String,
}

#[derive(Deserialize)]
struct Header {
    unit: String,
    quantum: f64,
    vertices: usize,
    identity_modes: Vec<String>,
    expressions: Vec<String>,
    parts: Vec<HeaderPart>,
    landmarks: Vec<u32>,
    rigid_vertices: Vec<u32>,
    arrays: Vec<HeaderArray>,
}

#[derive(Deserialize)]
struct HeaderPart {
    name: String,
    vertices: [usize; 2],
    polygons: [usize; 2],
}

#[derive(Deserialize)]
struct HeaderArray {
    name: String,
    dtype: String,
    shape: Vec<usize>,
    offset: usize,
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Triangles of polygons given by their sizes and corners, fanned from each first corner (as
/// `io::obj` does), and the first triangle of each polygon (one past the end last).
fn fan_triangulate(sizes: &[u8], corners: &[u32]) -> (Vec<[u32; 3]>, Vec<usize>) {
    let mut triangles = Vec::with_capacity(corners.len());
    let mut first = Vec::with_capacity(sizes.len() + 1);
    let mut at = 0;
    for &n in sizes {
        first.push(triangles.len());
        let c = &corners[at..at + n as usize];
        for k in 1..c.len() - 1 {
            triangles.push([c[0], c[k], c[k + 1]]);
        }
        at += n as usize;
    }
    first.push(triangles.len());
    (triangles, first)
}

impl Head {
    /// The built-in head (decompresses 26.6 MB: about half a second).
    pub fn builtin() -> Result<Self> {
        Head::from_asset(BUILTIN_ASSET, BUILTIN_LABEL, Some(BUILTIN_PAYLOAD_SHA256))
    }

    /// The head for `source` (`None` for the procedural one).
    pub fn open(source: &HeadSource, progress: &dyn Progress) -> Result<Option<Self>> {
        match source {
            HeadSource::Procedural => Ok(None),
            HeadSource::Builtin => Head::builtin().map(Some),
            HeadSource::Folder(dir) => Head::from_folder(dir, progress).map(Some),
        }
    }

    /// Reads an `.sdfmhead.xz` file's bytes; `label` names it in errors. With `expected_sha256`,
    /// the payload must have that checksum.
    pub fn from_asset(packed: &[u8], label: &str, expected_sha256: Option<&str>) -> Result<Self> {
        let bad = |field: &str, msg: String| Error::format(label, Some(field.to_string()), msg);
        let mut payload = Vec::with_capacity(32 << 20);
        lzma_rust2::XzReader::new(packed, false)
            .take(MAX_PAYLOAD_BYTES + 1)
            .read_to_end(&mut payload)
            .map_err(|e| bad("xz stream", format!("does not decompress: {e}")))?;
        if payload.len() as u64 > MAX_PAYLOAD_BYTES {
            return Err(bad("xz stream", format!("decompresses past {MAX_PAYLOAD_BYTES} bytes")));
        }
        let checksum = hex(&Sha256::digest(&payload));
        if let Some(want) = expected_sha256 {
            if checksum != want {
                return Err(bad("payload sha256", format!("{checksum}, expected {want}: the file is damaged or not this sdfm's head")));
            }
        }
        if payload.len() < 16 || &payload[..8] != MAGIC {
            return Err(bad("magic", "not an sdfm head (no SDFMHEAD)".into()));
        }
        let word = |at: usize| u32::from_le_bytes(payload[at..at + 4].try_into().unwrap());
        if word(8) != FORMAT_VERSION {
            return Err(bad("format version", format!("{}, this sdfm reads {FORMAT_VERSION}", word(8))));
        }
        let header_len = word(12) as usize;
        let header_bytes = payload.get(16..16 + header_len).ok_or_else(|| bad("header length", format!("{header_len} bytes, past the payload's end")))?;
        let header: Header = serde_json::from_slice(header_bytes).map_err(|e| bad("header", e.to_string()))?;
        let body = &payload[16 + header_len..];
        if header.unit != "cm" || !(header.quantum > 0.0 && header.quantum < 1.0) {
            return Err(bad("header unit/quantum", format!("{} / {}, expected cm and a step below 1", header.unit, header.quantum)));
        }
        let v = header.vertices;
        let (k, e) = (header.identity_modes.len(), header.expressions.len());
        let array = |name: &str, dtype: &str, shape: &[Option<usize>]| -> Result<(&[u8], Vec<usize>)> {
            let a = header.arrays.iter().find(|a| a.name == name).ok_or_else(|| bad(&format!("array {name}"), "missing".into()))?;
            let shape_ok = a.shape.len() == shape.len() && a.shape.iter().zip(shape).all(|(&got, want)| want.is_none_or(|w| w == got));
            if a.dtype != dtype || !shape_ok {
                return Err(bad(&format!("array {name}"), format!("{} {:?}, expected {dtype} {shape:?} (None: any)", a.dtype, a.shape)));
            }
            let bytes = a.shape.iter().product::<usize>() * dtype[1..].parse::<usize>().unwrap_or(1);
            let data = a.offset.checked_add(bytes).and_then(|end| body.get(a.offset..end)).ok_or_else(|| bad(&format!("array {name}"), format!("{bytes} bytes at {} run past the payload's end", a.offset)))?;
            Ok((data, a.shape.clone()))
        };
        let q = header.quantum;
        let planar = |data: &[u8], scale: f64, width: usize| -> Vec<[f32; 3]> {
            let value = |i: usize| -> f64 {
                if width == 2 { i16::from_le_bytes([data[2 * i], data[2 * i + 1]]) as f64 } else { i32::from_le_bytes(data[4 * i..4 * i + 4].try_into().unwrap()) as f64 }
            };
            (0..v).map(|i| [0, 1, 2].map(|c| (value(c * v + i) * scale) as f32)).collect()
        };
        let (neutral, _) = array("neutral", "i4", &[Some(3), Some(v)])?;
        let (modes, _) = array("identity_modes", "i2", &[Some(k), Some(3), Some(v)])?;
        let (deltas, _) = array("expression_deltas", "i2", &[Some(e), Some(3), Some(v)])?;
        let (uvs, uv_shape) = array("uvs", "f4", &[None, Some(2)])?;
        let (sizes, size_shape) = array("polygon_sizes", "u1", &[None])?;
        let corners: usize = sizes.iter().map(|&n| n as usize).sum();
        let (corner_vertices, _) = array("polygon_vertices", "u4", &[Some(corners)])?;
        let (corner_uvs, _) = array("polygon_uvs", "u4", &[Some(corners)])?;
        let u32s = |d: &[u8]| -> Vec<u32> { d.chunks_exact(4).map(|c| u32::from_le_bytes(c.try_into().unwrap())).collect() };
        let (corner_vertices, corner_uvs) = (u32s(corner_vertices), u32s(corner_uvs));
        if sizes.iter().any(|&n| n < 3) {
            return Err(bad("array polygon_sizes", "a polygon with fewer than 3 corners".into()));
        }
        if let Some(i) = corner_vertices.iter().find(|&&i| i as usize >= v) {
            return Err(bad("array polygon_vertices", format!("vertex {i}, the head has {v}")));
        }
        if let Some(i) = corner_uvs.iter().find(|&&i| i as usize >= uv_shape[0]) {
            return Err(bad("array polygon_uvs", format!("UV {i}, the head has {}", uv_shape[0])));
        }
        let (triangles, first_triangle) = fan_triangulate(sizes, &corner_vertices);
        let (triangle_uvs, _) = fan_triangulate(sizes, &corner_uvs);
        let mesh = Mesh {
            positions: planar(neutral, q, 4),
            triangles,
            uvs: uvs.chunks_exact(8).map(|c| [f32::from_le_bytes(c[..4].try_into().unwrap()), f32::from_le_bytes(c[4..].try_into().unwrap())]).collect(),
            triangle_uvs,
            colors: None,
        };
        let stride = 3 * v * 2;
        let parts = header
            .parts
            .into_iter()
            .map(|p| {
                if p.vertices[0] > p.vertices[1] || p.vertices[1] > v || p.polygons[0] > p.polygons[1] || p.polygons[1] > size_shape[0] {
                    return Err(bad(&format!("part {}", p.name), format!("vertices {:?} / polygons {:?} outside the head's {v} / {}", p.vertices, p.polygons, size_shape[0])));
                }
                Ok(Part { triangles: [first_triangle[p.polygons[0]], first_triangle[p.polygons[1]]], name: p.name, vertices: p.vertices, polygons: p.polygons })
            })
            .collect::<Result<Vec<_>>>()?;
        if let Some(i) = header.landmarks.iter().chain(&header.rigid_vertices).find(|&&i| i as usize >= v) {
            return Err(bad("landmarks/rigid_vertices", format!("vertex {i}, the head has {v}")));
        }
        Ok(Head {
            mesh,
            identity_names: header.identity_modes,
            identity_modes: modes.chunks_exact(stride).map(|m| planar(m, q, 2)).collect(),
            expressions: header.expressions,
            expression_deltas: deltas.chunks_exact(stride).map(|d| planar(d, q, 2)).collect(),
            parts,
            landmarks: header.landmarks,
            rigid_vertices: header.rigid_vertices,
            origin: "ict".into(),
            checksum,
        })
    }

    /// Reads a FaceXModel folder at full precision: the same expressions, parts and landmarks
    /// as the built-in head (`vertex_indices.json`'s expressions, then the folder's other OBJs
    /// sorted; ICT's part table where the mesh has ICT's vertex and polygon counts).
    pub fn from_folder(dir: &Path, progress: &dyn Progress) -> Result<Self> {
        let config_path = dir.join("vertex_indices.json");
        let text = std::fs::read_to_string(&config_path).map_err(|e| Error::io(&config_path, e))?;
        let config: serde_json::Value = serde_json::from_str(&text).map_err(|e| Error::format(&config_path, Some(format!("line {}", e.line())), e.to_string()))?;
        let indices = |key: &str| -> Result<Vec<u32>> {
            match config.get(key) {
                None => Ok(Vec::new()),
                Some(v) => serde_json::from_value(v.clone()).map_err(|e| Error::format(&config_path, Some(key.to_string()), e.to_string())),
            }
        };
        let listed: Vec<String> = match config.get("expressions") {
            None => Vec::new(),
            Some(v) => serde_json::from_value(v.clone()).map_err(|e| Error::format(&config_path, Some("expressions".into()), e.to_string()))?,
        };
        let mut others: Vec<String> = std::fs::read_dir(dir)
            .map_err(|e| Error::io(dir, e))?
            .filter_map(|e| e.ok()?.file_name().to_str()?.strip_suffix(".obj").map(String::from))
            .filter(|n| n.as_str() != NEUTRAL_FILE.trim_end_matches(".obj") && !listed.contains(n) && !is_identity_name(n))
            .collect();
        others.sort();
        let expressions: Vec<String> = listed.into_iter().chain(others).collect();
        let model = read_model(dir, Some(&expressions), progress)?;
        // The checksum of what was read: each file's name, length and bytes, in reading order.
        let mut hasher = Sha256::new();
        let files = std::iter::once(NEUTRAL_FILE.to_string()).chain(model.identity_names.iter().chain(&model.expressions).map(|n| format!("{n}.obj"))).chain(["vertex_indices.json".to_string()]);
        for name in files {
            let path = dir.join(&name);
            let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
            hasher.update(name.as_bytes());
            hasher.update((bytes.len() as u64).to_le_bytes());
            hasher.update(&bytes);
        }
        let v = model.template.positions.len();
        let polygons = model.template.triangles.len(); // fan triangles; the polygon table needs the OBJ's polygon count
        let landmarks = indices("idx_to_landmark_verts")?;
        let rigid_vertices = indices("idx_to_rigid_verts")?;
        if let Some(i) = landmarks.iter().chain(&rigid_vertices).find(|&&i| i as usize >= v) {
            return Err(Error::format(&config_path, Some("idx_to_landmark_verts/idx_to_rigid_verts".into()), format!("vertex {i}, the neutral has {v}")));
        }
        let parts = folder_parts(&model.template, polygons);
        Ok(Head {
            mesh: model.template,
            identity_names: model.identity_names,
            identity_modes: model.identity_modes,
            expressions: model.expressions,
            expression_deltas: model.expression_offsets,
            parts,
            landmarks,
            rigid_vertices,
            origin: dir.display().to_string(),
            checksum: hex(&hasher.finalize()),
        })
    }

    pub fn vertex_count(&self) -> usize {
        self.mesh.positions.len()
    }

    /// The part named `name`.
    pub fn part(&self, name: &str) -> Option<&Part> {
        self.parts.iter().find(|p| p.name == name)
    }

    /// The neutral of the identity with coefficients `c` (one per mode; missing ones are 0).
    pub fn identity(&self, c: &[f32]) -> Vec<[f32; 3]> {
        let mut p = self.mesh.positions.clone();
        for (mode, &w) in self.identity_modes.iter().zip(c) {
            for (q, d) in p.iter_mut().zip(mode) {
                for j in 0..3 {
                    q[j] += w * d[j];
                }
            }
        }
        p
    }

    /// The index of expression `name`.
    pub fn expression_index(&self, name: &str) -> Option<usize> {
        self.expressions.iter().position(|n| n == name)
    }
}

fn is_identity_name(stem: &str) -> bool {
    stem.strip_prefix("identity").is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
}

/// ICT's part table where the mesh is ICT's (its vertex count and, from the triangles, each
/// part's polygon range, whose fan triangles start where its first own vertex is first used);
/// else one part, the whole mesh.
fn folder_parts(mesh: &Mesh, triangle_count: usize) -> Vec<Part> {
    let v = mesh.positions.len();
    let whole = || vec![Part { name: "whole".into(), vertices: [0, v], polygons: [0, 0], triangles: [0, triangle_count] }];
    if v != ICT_PARTS[16].1[1] {
        return whole();
    }
    // A part's triangles are the run whose largest vertex lies in its own range (polygons never
    // index later parts' vertices, which the builder checks): the first triangle of each part is
    // the first one reaching into its range.
    let mut parts = Vec::new();
    let mut t = 0;
    for (k, &(name, vertices, polygons)) in ICT_PARTS.iter().enumerate() {
        let start = t;
        while t < triangle_count && (mesh.triangles[t].iter().copied().max().unwrap_or(0) as usize) < vertices[1] {
            t += 1;
        }
        if k == ICT_PARTS.len() - 1 && t != triangle_count {
            return whole();
        }
        parts.push(Part { name: name.into(), vertices, polygons, triangles: [start, t] });
    }
    parts
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::Silent;

    #[test]
    fn builtin_head_has_ict_facekits_shapes_and_checksum() {
        let head = Head::builtin().unwrap();
        assert_eq!(head.checksum, BUILTIN_PAYLOAD_SHA256);
        assert_eq!(head.vertex_count(), 26_719);
        assert_eq!(head.mesh.triangles.len(), 25_836 * 2 + 548, "quads fanned into two triangles");
        assert_eq!((head.mesh.uvs.len(), head.mesh.triangle_uvs.len()), (28_911, head.mesh.triangles.len()));
        assert_eq!((head.identity_modes.len(), head.identity_names[99].as_str()), (100, "identity099"));
        assert_eq!(head.expressions.len(), 57);
        assert_eq!(&head.expressions[..53], &crate::dataset::ict::ICT_EXPRESSIONS[..]);
        assert!(head.identity_modes.iter().chain(&head.expression_deltas).all(|m| m.len() == 26_719));
        assert_eq!(head.landmarks.len(), 68);
        assert_eq!(head.parts.len(), 17);
        for (part, &(name, vertices, polygons)) in head.parts.iter().zip(&ICT_PARTS) {
            assert_eq!((part.name.as_str(), part.vertices, part.polygons), (name, vertices, polygons));
            let own = head.mesh.triangles[part.triangles[0]..part.triangles[1]].iter().flatten().all(|&i| (i as usize) < vertices[1]);
            assert!(own && part.triangles[0] < part.triangles[1], "{name}");
        }
        assert_eq!(head.parts[16].triangles[1], head.mesh.triangles.len());
        // The landmarks lie on the face; the teeth do not move when the brows do.
        assert!(head.landmarks.iter().all(|&i| i < 9409));
        let brow = &head.expression_deltas[head.expression_index("browDown_L").unwrap()];
        let teeth = head.part("teeth").unwrap().vertices;
        assert!(brow[teeth[0]..teeth[1]].iter().all(|d| *d == [0.0; 3]));
        let jaw = &head.expression_deltas[head.expression_index("jawOpen").unwrap()];
        let drop = jaw.iter().map(|d| -d[1]).fold(0.0f32, f32::max);
        assert!((1.0..5.0).contains(&drop), "jawOpen lowers the chin by {drop} cm");
        // The folder reader's part boundaries agree with the asset's on the same topology.
        assert_eq!(folder_parts(&head.mesh, head.mesh.triangles.len()), head.parts);
    }

    #[test]
    fn damaged_assets_are_refused_by_name() {
        let mut bytes = BUILTIN_ASSET.to_vec();
        let e = Head::from_asset(&bytes[..1000], "x.sdfmhead.xz", None).unwrap_err().to_string();
        assert!(e.contains("x.sdfmhead.xz") && e.contains("xz"), "{e}");
        let e = Head::from_asset(&bytes, "x.sdfmhead.xz", Some("00")).unwrap_err().to_string();
        assert!(e.contains("sha256") && e.contains(BUILTIN_PAYLOAD_SHA256), "{e}");
        let n = bytes.len();
        bytes[n / 2] ^= 0x40;
        assert!(Head::from_asset(&bytes, "x", None).is_err(), "xz's CRC-64 or the decoder catches a flipped bit");
        assert!(matches!(HeadSource::parse("ict"), Ok(HeadSource::Builtin)));
        assert!(matches!(HeadSource::parse("procedural"), Ok(HeadSource::Procedural)));
        let e = HeadSource::parse("/no/such/FaceXModel").unwrap_err().to_string();
        assert!(e.contains("head") && e.contains("/no/such/FaceXModel") && e.contains(NEUTRAL_FILE), "{e}");
    }

    #[test]
    fn folder_head_reads_a_facexmodel_like_folder() {
        let dir = tempfile::tempdir().unwrap();
        let quad = "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 2 1\nf 1/1 2/2 3/3 4/4\nf 2/2 5/5 3/3\n";
        let obj = |p: [[f32; 3]; 5]| p.iter().map(|q| format!("v {} {} {}\n", q[0], q[1], q[2])).collect::<String>() + quad;
        let base = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [2.0, 1.0, 0.0]];
        let moved = |k: usize, d: [f32; 3]| { let mut p = base; p[k] = [p[k][0] + d[0], p[k][1] + d[1], p[k][2] + d[2]]; p };
        std::fs::write(dir.path().join(NEUTRAL_FILE), obj(base)).unwrap();
        std::fs::write(dir.path().join("identity000.obj"), obj(moved(4, [0.0, 0.0, 0.5]))).unwrap();
        std::fs::write(dir.path().join("jawOpen.obj"), obj(moved(0, [0.0, -1.25, 0.0]))).unwrap();
        std::fs::write(dir.path().join("cheekRaiser_L.obj"), obj(moved(3, [0.0, 0.125, 0.0]))).unwrap();
        std::fs::write(dir.path().join("vertex_indices.json"), r#"{"expressions": ["jawOpen"], "idx_to_landmark_verts": [2, 3], "idx_to_rigid_verts": [4]}"#).unwrap();
        let head = Head::from_folder(dir.path(), &Silent).unwrap();
        assert_eq!(head.expressions, ["jawOpen", "cheekRaiser_L"]);
        assert_eq!(head.identity_names, ["identity000"]);
        assert_eq!(head.mesh.triangles, [[0, 1, 2], [0, 2, 3], [1, 4, 2]]);
        assert_eq!(head.expression_deltas[0][0], [0.0, -1.25, 0.0]);
        assert_eq!(head.identity(&[2.0])[4], [2.0, 1.0, 1.0]);
        assert_eq!((head.landmarks.clone(), head.rigid_vertices.clone()), (vec![2, 3], vec![4]));
        assert_eq!(head.parts[0].name, "whole");
        assert_eq!(head.checksum, Head::from_folder(dir.path(), &Silent).unwrap().checksum);
        std::fs::write(dir.path().join("jawOpen.obj"), obj(moved(0, [0.0, -1.0, 0.0]))).unwrap();
        assert_ne!(head.checksum, Head::from_folder(dir.path(), &Silent).unwrap().checksum);
        std::fs::write(dir.path().join("vertex_indices.json"), r#"{"idx_to_landmark_verts": [7]}"#).unwrap();
        let e = Head::from_folder(dir.path(), &Silent).unwrap_err().to_string();
        assert!(e.contains("vertex_indices.json") && e.contains("vertex 7"), "{e}");
    }
}
