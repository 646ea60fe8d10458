//! Wavefront OBJ as real tools write it: `v` (with optional sRGB `r g b`), `vt`, `vn`, polygonal
//! `f` with any of the four corner forms and negative indices, fan-triangulated in file order (so
//! every mesh of one topology gets the same triangles); material, group and smoothing lines are
//! skipped. Errors name the file and line. Plus a writer (positions, colours, UVs, faces).

use crate::io::image::{linear_to_srgb3, srgb_to_linear3};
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
    let bytes = crate::io::read_text_bounded(path, crate::io::MAX_LINE_BYTES)?;
    parse_obj(&bytes, path)
}

/// Reads the mesh of an OBJ file whose UVs and faces are likely those of `known` (see [`KnownSections`]);
/// with `None`, [`read_obj`].
pub fn read_obj_with_known_sections(path: &Path, known: Option<&KnownSections>) -> Result<Mesh> {
    let bytes = crate::io::read_text_bounded(path, crate::io::MAX_LINE_BYTES)?;
    Ok(parse(&bytes, path, known)?.0.mesh)
}

/// Reads a template OBJ, and its sections for [`read_obj_with_known_sections`] when it has a face section.
pub fn read_obj_template(path: &Path) -> Result<(ObjMesh, Option<KnownSections>)> {
    let bytes = crate::io::read_text_bounded(path, crate::io::MAX_LINE_BYTES)?;
    parse_obj_template(&bytes, path)
}

/// The sections of a template OBJ that files of its topology repeat byte for byte: its first run
/// of `vt` lines, and its face section (its bytes from the first `f` line to the end). One tool
/// writing one topology writes the same UVs and faces in every file, so a parse that finds the
/// same bytes at the same place takes the template's values after one memcmp instead of parsing
/// most of the file; on any difference it parses as usual. The result, errors included, is the
/// same as [`parse_obj`]'s either way: the template parsed those bytes without error, `vt` lines
/// depend on nothing before them, and the face section (only faces and ignored statements)
/// depends only on the `v`, `vt` and `vn` counts, which must match.
#[derive(Clone, Debug)]
pub struct KnownSections {
    /// The first run of `vt` lines, when a line other than `vt` follows it.
    uv_run: Option<UvRun>,
    bytes: Vec<u8>,
    /// `v`, `vt`, `vn` counts before the face section (negative indices are relative to them).
    counts: [usize; 3],
    triangles: Vec<[u32; 3]>,
    triangle_uvs: Vec<[u32; 3]>,
    triangle_normals: Vec<[u32; 3]>,
    polygons_split: usize,
}

/// A template's first run of `vt` lines: its bytes (ending with a newline), lines and values.
#[derive(Clone, Debug)]
struct UvRun {
    bytes: Vec<u8>,
    lines: usize,
    uvs: Vec<[f32; 2]>,
}

/// Where a parse met its first `f` line, and whether only faces and ignored statements followed.
struct FaceSection {
    at: usize,
    counts: [usize; 3],
    faces_only: bool,
}

/// What a parse learnt about the file's layout: its face section, its first run of `vt` lines
/// (start, end, how many UVs it holds), and the byte ranges it took from [`KnownSections`]
/// instead of reading them (a taken UV run comes first: a taken face section ends the parse).
#[derive(Default)]
struct Layout {
    face_section: Option<FaceSection>,
    uv_run: Option<(usize, usize, usize)>,
    taken_uvs: Option<std::ops::Range<usize>>,
    taken_faces: Option<std::ops::Range<usize>>,
}

/// [`parse_obj`], plus the sections files of the template's topology repeat, when its face
/// section can serve as [`KnownSections`].
pub fn parse_obj_template(bytes: &[u8], path: &Path) -> Result<(ObjMesh, Option<KnownSections>)> {
    let (mesh, layout) = parse(bytes, path, None)?;
    let uv_run = layout.uv_run.map(|(start, end, count)| UvRun {
        bytes: bytes[start..end].to_vec(),
        lines: memchr::memchr_iter(b'\n', &bytes[start..end]).count(),
        uvs: mesh.mesh.uvs[..count].to_vec(),
    });
    let known = layout.face_section.filter(|s| s.faces_only).map(|s| KnownSections {
        uv_run,
        bytes: bytes[s.at..].to_vec(),
        counts: s.counts,
        triangles: mesh.mesh.triangles.clone(),
        triangle_uvs: mesh.mesh.triangle_uvs.clone(),
        triangle_normals: mesh.triangle_normals.clone(),
        polygons_split: mesh.polygons_split,
    });
    Ok((mesh, known))
}

/// [`parse_obj`] taking `known`'s values where the file repeats its sections (same result).
pub fn parse_obj_with_known_sections(bytes: &[u8], path: &Path, known: &KnownSections) -> Result<ObjMesh> {
    Ok(parse(bytes, path, Some(known))?.0)
}

struct Corner {
    v: u32,
    vt: Option<u32>,
    vn: Option<u32>,
}

/// Byte classes for the scanner: 1 = blank (space, tab, CR, VT, FF), 2 = ends a line's content
/// (`\n`, or `#` starting a comment), 0 = part of a field.
const CLASS: [u8; 256] = {
    let mut t = [0u8; 256];
    t[b' ' as usize] = 1;
    t[b'\t' as usize] = 1;
    t[b'\r' as usize] = 1;
    t[0x0b] = 1;
    t[0x0c] = 1;
    t[b'\n' as usize] = 2;
    t[b'#' as usize] = 2;
    t
};

/// One pass over the bytes, field by field, without building lines or strings: the parser runs
/// at several hundred MB/s per core, so a dataset build waits on the disk, not on parsing.
struct Scanner<'a> {
    bytes: &'a [u8],
    at: usize,
    /// 1-based number of the line `at` is on.
    line: usize,
}

impl<'a> Scanner<'a> {
    /// The next whitespace-separated field of the current line; `None` at its end or comment.
    #[inline]
    fn field(&mut self) -> Option<&'a [u8]> {
        let b = self.bytes;
        let mut i = self.at;
        while i < b.len() && CLASS[b[i] as usize] == 1 {
            i += 1;
        }
        if i == b.len() || CLASS[b[i] as usize] == 2 {
            self.at = i;
            return None;
        }
        let start = i;
        while i < b.len() && CLASS[b[i] as usize] == 0 {
            i += 1;
        }
        self.at = i;
        Some(&b[start..i])
    }

    /// Skips blanks; false at the end of the line's content.
    #[inline]
    fn skip_blanks(&mut self) -> bool {
        let b = self.bytes;
        while self.at < b.len() && CLASS[b[self.at] as usize] == 1 {
            self.at += 1;
        }
        self.at < b.len() && CLASS[b[self.at] as usize] != 2
    }

    /// Whether the field that started before `at` ends there.
    #[inline]
    fn field_ends(&self, at: usize) -> bool {
        at == self.bytes.len() || CLASS[self.bytes[at] as usize] != 0
    }

    /// The next field as a number: parsed in place (the common case, one look at each byte), or
    /// through [`parse_float`] (which names what is wrong).
    #[inline(always)]
    fn float(&mut self) -> Option<std::result::Result<f32, String>> {
        if !self.skip_blanks() {
            return None;
        }
        let rest = &self.bytes[self.at..];
        if let Some((v, n)) = plain_decimal_prefix(rest).or_else(|| fast_float_prefix(rest)) {
            if self.field_ends(self.at + n) && v.is_finite() {
                self.at += n;
                return Some(Ok(v));
            }
        }
        self.field().map(parse_float)
    }

    /// The next field as a face corner `v`, `v/vt`, `v//vn` or `v/vt/vn`, in place when it is
    /// plain positive indices, else through [`parse_corner`].
    #[inline(always)]
    fn corner(&mut self, v: usize, vt: usize, vn: usize) -> Option<std::result::Result<Corner, String>> {
        if !self.skip_blanks() {
            return None;
        }
        let b = self.bytes;
        let index = |at: &mut usize| index_prefix(b, at);
        let mut at = self.at;
        if let Some(iv) = index(&mut at) {
            let (mut it, mut i_n) = (None, None);
            let mut ok = true;
            if at < b.len() && b[at] == b'/' {
                at += 1;
                if at < b.len() && b[at] != b'/' {
                    it = index(&mut at);
                    ok = it.is_some();
                }
                if ok && at < b.len() && b[at] == b'/' {
                    at += 1;
                    i_n = index(&mut at);
                    ok = i_n.is_some();
                }
            }
            if ok && self.field_ends(at) {
                self.at = at;
                return Some(Ok(Corner { v: iv, vt: it, vn: i_n }));
            }
        }
        self.field().map(|f| parse_corner(f, v, vt, vn))
    }

    /// Moves to the start of the next line (past any unread fields or comment); false at the end.
    #[inline]
    fn next_line(&mut self) -> bool {
        let rest = &self.bytes[self.at..];
        let skip = if rest.first() == Some(&b'\n') { Some(0) } else { memchr::memchr(b'\n', rest) };
        match skip {
            Some(k) => {
                self.at += k + 1;
                self.line += 1;
                true
            }
            None => {
                self.at = self.bytes.len();
                false
            }
        }
    }
}

/// A field as text, for messages (fields split at ASCII bytes of checked UTF-8, so they are UTF-8).
fn text(field: &[u8]) -> String {
    String::from_utf8_lossy(field).chars().take(32).collect()
}

/// Parses OBJ text; `path` only names the source in errors.
pub fn parse_obj(bytes: &[u8], path: &Path) -> Result<ObjMesh> {
    Ok(parse(bytes, path, None)?.0)
}

/// The parser: `known` sections are taken where the file repeats them. The file must be UTF-8;
/// the check runs after the parse so that it can skip the taken bytes (the template's, checked
/// when it was read), and its error wins over any the parse found.
fn parse(bytes: &[u8], path: &Path, known: Option<&KnownSections>) -> Result<(ObjMesh, Layout)> {
    let parsed = parse_text(bytes, path, known);
    let mut unchecked = vec![0..bytes.len()];
    if let Ok((_, layout)) = &parsed {
        // Taken sections start at a line and end after a newline or at the end: ASCII boundaries,
        // so the pieces between them are valid exactly when the whole file is.
        unchecked.clear();
        let mut from = 0;
        for r in layout.taken_uvs.iter().chain(&layout.taken_faces) {
            unchecked.push(from..r.start);
            from = r.end;
        }
        unchecked.push(from..bytes.len());
    }
    for r in unchecked {
        if let Err(e) = std::str::from_utf8(&bytes[r.clone()]) {
            let line = memchr::memchr_iter(b'\n', &bytes[..r.start + e.valid_up_to()]).count() + 1;
            return Err(Error::format(path, Some(format!("line {line}")), "not UTF-8 text"));
        }
    }
    let parsed = parsed?;
    crate::io::check_plausible(path, &parsed.0.mesh)?;
    Ok(parsed)
}

/// [`parse`] on bytes not yet checked as UTF-8 (the fields it reads are split at ASCII bytes, and
/// messages quote them lossily).
fn parse_text(bytes: &[u8], path: &Path, known: Option<&KnownSections>) -> Result<(ObjMesh, Layout)> {
    let mut out = ObjMesh::default();
    let mut colors: Vec<[f32; 3]> = Vec::new();
    let mut colored: Option<bool> = None;
    let mut forms = CornerForms::default();
    let mut corners: Vec<Corner> = Vec::with_capacity(8);
    let mut layout = Layout::default();
    // The first run of `vt` lines, while it lasts: where it started.
    let mut uv_run_start: Option<usize> = None;
    // The start of the last line that changed state the known faces do not carry (`v`, `vt`,
    // `vn`, `mtllib`): the face section is known-faces material only if none follows its start.
    let mut state_changed_at = 0;
    let mut s = Scanner { bytes, at: 0, line: 1 };
    loop {
        let line_no = s.line;
        let line_start = s.at;
        let err = |msg: String| Error::format(path, Some(format!("line {line_no}")), msg);
        let keyword = s.field();
        if let Some(start) = uv_run_start.filter(|_| keyword != Some(b"vt")) {
            layout.uv_run = Some((start, line_start, out.mesh.uvs.len()));
            uv_run_start = None;
        }
        if let Some(keyword) = keyword {
            match keyword {
                b"v" => {
                    state_changed_at = line_start;
                    vertex_line(&mut s, &mut out.mesh, &mut colors, &mut colored).map_err(err)?;
                }
                b"vt" => {
                    state_changed_at = line_start;
                    let run = known.and_then(|k| k.uv_run.as_ref());
                    if let Some(run) = run.filter(|r| out.mesh.uvs.is_empty() && bytes[line_start..].starts_with(&r.bytes)) {
                        // Onto the run's last newline, which `next_line` steps over.
                        out.mesh.uvs.extend_from_slice(&run.uvs);
                        s.at = line_start + run.bytes.len() - 1;
                        s.line += run.lines - 1;
                        layout.taken_uvs = Some(line_start..line_start + run.bytes.len());
                    } else {
                        if out.mesh.uvs.is_empty() {
                            uv_run_start = Some(line_start);
                        }
                        let vals = floats::<3>(&mut s, 1, "texture coordinate").map_err(err)?;
                        out.mesh.uvs.push([vals[0], vals[1]]);
                    }
                }
                b"vn" => {
                    state_changed_at = line_start;
                    let vals = floats::<3>(&mut s, 3, "normal").map_err(err)?;
                    out.normals.push(vals);
                }
                b"f" => {
                    if layout.face_section.is_none() {
                        let counts = [out.mesh.positions.len(), out.mesh.uvs.len(), out.normals.len()];
                        if let Some(k) = known.filter(|k| k.counts == counts && bytes[line_start..] == k.bytes[..]) {
                            out.mesh.triangles = k.triangles.clone();
                            out.mesh.triangle_uvs = k.triangle_uvs.clone();
                            out.triangle_normals = k.triangle_normals.clone();
                            out.polygons_split = k.polygons_split;
                            layout.taken_faces = Some(line_start..bytes.len());
                            break;
                        }
                        layout.face_section = Some(FaceSection { at: line_start, counts, faces_only: true });
                    }
                    face_line(&mut s, &mut out, &mut corners, &mut forms).map_err(err)?;
                }
                b"mtllib" => {
                    state_changed_at = line_start;
                    while let Some(f) = s.field() {
                        out.material_libs.push(String::from_utf8_lossy(f).into_owned());
                    }
                }
                k if IGNORED.iter().any(|i| i.as_bytes() == k) => {}
                k => return Err(err(format!("unknown statement '{}'", text(k)))),
            }
        }
        if !s.next_line() {
            break;
        }
    }
    // Taken faces passed the index check in the template, whose counts the file has (nothing follows them).
    if layout.taken_faces.is_none() {
        check_indices(&out, path)?;
    }
    if colored == Some(true) {
        out.mesh.colors = Some(colors);
    }
    if let Some(sec) = layout.face_section.as_mut() {
        sec.faces_only = state_changed_at < sec.at;
    }
    Ok((out, layout))
}

/// The corner forms the faces so far used (texture coordinates, normals; `None` before the first
/// face): every face must use the same.
#[derive(Default)]
struct CornerForms {
    uv: Option<bool>,
    normal: Option<bool>,
}

/// A `v` line's values onto `mesh` (colours, linear, onto `colors`): x y z [w] or x y z r g b,
/// and every vertex coloured or none (`colored` holds what the first was).
#[inline]
fn vertex_line(s: &mut Scanner, mesh: &mut Mesh, colors: &mut Vec<[f32; 3]>, colored: &mut Option<bool>) -> std::result::Result<(), String> {
    let mut vals = [0.0f32; 7];
    let mut n = 0;
    while let Some(x) = s.float() {
        if n == vals.len() {
            return Err("vertex with more than 7 values".into());
        }
        vals[n] = x?;
        n += 1;
    }
    let has_color = match n {
        3 | 4 => false,
        6 | 7 => true,
        _ => return Err(format!("vertex with {n} values, expected x y z [w] or x y z r g b")),
    };
    if *colored.get_or_insert(has_color) != has_color {
        return Err("some vertices have colours and others do not".into());
    }
    mesh.positions.push([vals[0], vals[1], vals[2]]);
    if has_color {
        crate::io::check_colour(&vals[3..6])?;
        colors.push(srgb_to_linear3([vals[3], vals[4], vals[5]]));
    }
    Ok(())
}

/// An `f` line's corners, fan-triangulated onto `out`.
#[inline]
fn face_line(s: &mut Scanner, out: &mut ObjMesh, corners: &mut Vec<Corner>, forms: &mut CornerForms) -> std::result::Result<(), String> {
    corners.clear();
    while let Some(c) = s.corner(out.mesh.positions.len(), out.mesh.uvs.len(), out.normals.len()) {
        corners.push(c?);
    }
    if corners.len() < 3 {
        return Err(format!("face with {} corners", corners.len()));
    }
    let has_uv = corners[0].vt.is_some();
    let has_n = corners[0].vn.is_some();
    if corners.iter().any(|c| c.vt.is_some() != has_uv || c.vn.is_some() != has_n) {
        return Err("face mixes corner forms (v, v/vt, v//vn, v/vt/vn)".into());
    }
    if *forms.uv.get_or_insert(has_uv) != has_uv {
        return Err("some faces have texture coordinates and others do not".into());
    }
    if *forms.normal.get_or_insert(has_n) != has_n {
        return Err("some faces have normals and others do not".into());
    }
    if corners.len() > 3 {
        out.polygons_split += 1;
    }
    // Fan from the first corner: deterministic, so one topology gives one triangulation.
    for k in 1..corners.len() - 1 {
        let (a, b, c) = (&corners[0], &corners[k], &corners[k + 1]);
        out.mesh.triangles.push([a.v, b.v, c.v]);
        if has_uv {
            out.mesh.triangle_uvs.push([a.vt.unwrap(), b.vt.unwrap(), c.vt.unwrap()]);
        }
        if has_n {
            out.triangle_normals.push([a.vn.unwrap(), b.vn.unwrap(), c.vn.unwrap()]);
        }
    }
    Ok(())
}

/// Positive indices may point forward in loose files: all are checked once the counts are known.
fn check_indices(out: &ObjMesh, path: &Path) -> Result<()> {
    let (v, vt, vn) = (out.mesh.positions.len(), out.mesh.uvs.len(), out.normals.len());
    if let Some(i) = out.mesh.triangles.iter().flatten().find(|&&i| i as usize >= v) {
        return Err(Error::format(path, None, format!("face vertex index {} out of range, the file has {v} vertices", i + 1)));
    }
    if let Some(i) = out.mesh.triangle_uvs.iter().flatten().find(|&&i| i as usize >= vt) {
        return Err(Error::format(path, None, format!("face texture index {} out of range, the file has {vt}", i + 1)));
    }
    if let Some(i) = out.triangle_normals.iter().flatten().find(|&&i| i as usize >= vn) {
        return Err(Error::format(path, None, format!("face normal index {} out of range, the file has {vn}", i + 1)));
    }
    Ok(())
}

/// Plain decimals (`-12.5`, `3e-2`) with ≤ 15 significant digits and a small exponent, exactly
/// as f64 (mantissa and power of ten both exact), then rounded to f32; `None` sends anything
/// else to the standard parser. Parsing dominates import time, hence the fast path.
fn fast_float(s: &[u8]) -> Option<f32> {
    fast_float_prefix(s).filter(|&(_, n)| n == s.len()).map(|(v, _)| v)
}

/// A plain positive index at `s[at..]`, 0-based, moving `at` past it: up to 8 digits at once
/// (a longer index stops on a digit, which sends the corner to the slow path).
#[inline(always)]
fn index_prefix(s: &[u8], at: &mut usize) -> Option<u32> {
    let (n, x) = digits8(word(s, *at));
    *at += n as usize;
    (x > 0).then(|| (x - 1) as u32)
}

/// The 8 bytes at `s[at..]` as a little-endian word, zero-padded past the end.
#[inline(always)]
fn word(s: &[u8], at: usize) -> u64 {
    match s.get(at..at + 8) {
        Some(w) => u64::from_le_bytes(w.try_into().unwrap()),
        None => {
            let mut w = [0u8; 8];
            let rest = s.get(at..).unwrap_or(&[]);
            w[..rest.len()].copy_from_slice(rest);
            u64::from_le_bytes(w)
        }
    }
}

/// How many of the word's bytes, lowest first (the text's order), are ASCII digits, and the
/// value of those digits: eight bytes examined at once, without a branch per digit (a digit
/// loop mispredicts the end of every number).
#[inline(always)]
fn digits8(w: u64) -> (u32, u64) {
    const LOW7: u64 = 0x7f7f_7f7f_7f7f_7f7f;
    let x = w ^ 0x3030_3030_3030_3030; // digits become 0..=9
    // A byte's high bit ends up set unless it is 0..=9 (the mask keeps the add within the byte).
    let not_digit = ((x & LOW7).wrapping_add(0x7676_7676_7676_7676) | x) & !LOW7;
    let n = not_digit.trailing_zeros() / 8;
    if n == 0 {
        return (0, 0);
    }
    // The n digits as the word's top bytes, zeros (leading zeros) below, then pairwise sums.
    let d = x << (8 * (8 - n));
    let d = ((d & 0x0f00_0f00_0f00_0f00) >> 8) + (d & 0x000f_000f_000f_000f) * 10;
    let d = ((d & 0x00ff_0000_00ff_0000) >> 16) + (d & 0x0000_00ff_0000_00ff) * 100;
    let d = ((d & 0x0000_ffff_0000_0000) >> 32) + (d & 0x0000_0000_0000_ffff) * 10000;
    (n, d)
}

/// The common case of [`fast_float_prefix`], as exporters write numbers (`-12.345678`): an
/// optional sign, under 8 digits, optionally `.` and under 8 more, no exponent; one 8-byte
/// look per part and no loop. The same arithmetic, so the same bits; `None` for anything else.
#[inline(always)]
fn plain_decimal_prefix(s: &[u8]) -> Option<(f32, usize)> {
    const POW10: [f64; 8] = [1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7];
    const POW10_INT: [u64; 8] = [1, 10, 100, 1000, 10_000, 100_000, 1_000_000, 10_000_000];
    let neg = *s.first()? == b'-';
    let mut i = (neg || s[0] == b'+') as usize;
    let (int_digits, int_value) = digits8(word(s, i));
    i += int_digits as usize;
    let (mut frac_digits, mut frac_value) = (0, 0);
    if s.get(i) == Some(&b'.') {
        (frac_digits, frac_value) = digits8(word(s, i + 1));
        i += 1 + frac_digits as usize;
    }
    if int_digits == 8 || frac_digits == 8 || int_digits + frac_digits == 0 || matches!(s.get(i), Some(b'e' | b'E')) {
        return None;
    }
    let v = (int_value * POW10_INT[frac_digits as usize] + frac_value) as f64 / POW10[frac_digits as usize];
    Some((if neg { -v as f32 } else { v as f32 }, i))
}

/// [`fast_float`] of the longest number at the start of `s`, and how many bytes it took.
#[inline]
fn fast_float_prefix(s: &[u8]) -> Option<(f32, usize)> {
    const POW10: [f64; 23] = [1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22];
    const POW10_INT: [u64; 9] = [1, 10, 100, 1000, 10_000, 100_000, 1_000_000, 10_000_000, 100_000_000];
    let (neg, mut i) = match s.first()? {
        b'-' => (true, 1),
        b'+' => (false, 1),
        _ => (false, 0),
    };
    // Digits of the integer then the fractional part into one mantissa, 8 at a time; at most 19
    // (no u64 overflow), and exact as f64 only up to 2^53 (checked below).
    let (mut mantissa, mut digits) = (0u64, 0u32);
    let mut run = |i: &mut usize| -> Option<u32> {
        let start = *i;
        loop {
            let (n, v) = digits8(word(s, *i));
            if digits + n > 19 {
                return None;
            }
            mantissa = mantissa * POW10_INT[n as usize] + v;
            digits += n;
            *i += n as usize;
            if n < 8 {
                return Some((*i - start) as u32);
            }
        }
    };
    let int_digits = run(&mut i)?;
    let mut exp = 0i32;
    let mut frac_digits = 0;
    if s.get(i) == Some(&b'.') {
        i += 1;
        frac_digits = run(&mut i)?;
        exp = -(frac_digits as i32);
    }
    if int_digits + frac_digits == 0 || mantissa > 1 << 53 {
        return None;
    }
    if let Some(b'e' | b'E') = s.get(i) {
        i += 1;
        let eneg = match s.get(i) {
            Some(b'-') => {
                i += 1;
                true
            }
            Some(b'+') => {
                i += 1;
                false
            }
            _ => false,
        };
        let (mut e, estart) = (0i32, i);
        while let Some(&c) = s.get(i).filter(|c| c.is_ascii_digit()) {
            e = e.saturating_mul(10).saturating_add((c - b'0') as i32);
            i += 1;
        }
        if i == estart {
            return None;
        }
        exp = exp.saturating_add(if eneg { -e } else { e });
    }
    if exp.unsigned_abs() > 22 {
        return None;
    }
    // Both operands exact, one correctly rounded f64 operation, then f32: double rounding is
    // harmless as f64 has more than 2·24 + 2 bits.
    let m = mantissa as f64;
    let v = if exp >= 0 { m * POW10[exp as usize] } else { m / POW10[(-exp) as usize] };
    Some((if neg { -v as f32 } else { v as f32 }, i))
}

#[inline]
fn parse_float(f: &[u8]) -> std::result::Result<f32, String> {
    if let Some(v) = fast_float(f) {
        if v.is_finite() {
            return Ok(v);
        }
    }
    let v: f32 = std::str::from_utf8(f).ok().and_then(|t| t.parse().ok()).ok_or_else(|| format!("'{}' is not a number", text(f)))?;
    if !v.is_finite() {
        return Err(format!("value '{}' is not finite", text(f)));
    }
    Ok(v)
}

/// At least `min`, at most `N` numbers from the rest of the line; missing ones are 0.
fn floats<const N: usize>(s: &mut Scanner, min: usize, what: &str) -> std::result::Result<[f32; N], String> {
    let mut vals = [0.0f32; N];
    let mut n = 0;
    while let Some(x) = s.float() {
        if n == N {
            return Err(format!("{what} with more than {N} values"));
        }
        vals[n] = x?;
        n += 1;
    }
    if n < min {
        return Err(format!("{what} with {n} values, expected at least {min}"));
    }
    Ok(vals)
}

/// An optionally signed decimal integer of at most 18 digits (so no overflow); else `None`.
#[inline]
fn fast_int(t: &[u8]) -> Option<i64> {
    let (neg, digits) = match t.first()? {
        b'-' => (true, &t[1..]),
        b'+' => (false, &t[1..]),
        _ => (false, t),
    };
    if digits.is_empty() || digits.len() > 18 {
        return None;
    }
    let mut v = 0i64;
    for &c in digits {
        if !c.is_ascii_digit() {
            return None;
        }
        v = v * 10 + (c - b'0') as i64;
    }
    Some(if neg { -v } else { v })
}

/// A 1-based (or negative, relative) OBJ index as 0-based; `count` is how many are defined so far.
#[inline]
fn resolve(field: &[u8], count: usize, what: &str) -> std::result::Result<u32, String> {
    let i = fast_int(field)
        .or_else(|| std::str::from_utf8(field).ok()?.parse().ok())
        .ok_or_else(|| format!("{what} index '{}' is not an integer", text(field)))?;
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

#[inline]
fn parse_corner(field: &[u8], v: usize, vt: usize, vn: usize) -> std::result::Result<Corner, String> {
    let mut parts = field.splitn(4, |&b| b == b'/');
    let pv = parts.next().unwrap_or(b"");
    let pt = parts.next();
    let pn = parts.next();
    if parts.next().is_some() {
        return Err(format!("face corner '{}' has more than three parts", text(field)));
    }
    let opt = |p: Option<&[u8]>, count: usize, what: &str| match p {
        None | Some(b"") => Ok(None),
        Some(s) => resolve(s, count, what).map(Some),
    };
    if pn == Some(b"") {
        return Err(format!("face corner '{}' ends with '/'", text(field)));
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

    #[test]
    fn comments_blanks_and_bad_utf8() {
        let m = parse("v 0 0 0# c\nv\t1 0 0 \x0c\r\n  v 0 1 0\n# f 9 9 9\n\n#\nf 1 2 3#x\nvt 0.5 1e-1#\n").unwrap();
        assert_eq!(m.mesh.positions, vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
        assert_eq!(m.mesh.triangles, vec![[0, 1, 2]]);
        assert_eq!(m.mesh.uvs, vec![[0.5, 0.1]]);
        let e = parse_obj(b"v 0 0 0\r\n# ok\ng \xff\xfe\nv 1 1 1\n", Path::new("t.obj")).unwrap_err().to_string();
        assert!(e.contains("t.obj") && e.contains("line 3") && e.contains("not UTF-8"), "{e}");
        // No trailing newline; the last line still counts.
        let e = parse("v 0 0 0\nv 0 0").unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("2 values"), "{e}");
        let e = parse("v 0 0 0\nf 1 1 99999999999999999999\n").unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("not an integer"), "{e}");
        let e = parse("v 0 0 0\nf 1/1/1/1 1 1\n").unwrap_err().to_string();
        assert!(e.contains("more than three parts"), "{e}");
    }

    #[test]
    fn fast_float_agrees_with_the_standard_parser() {
        for s in ["0", "-0.5", "12.25", "+3", "1e3", "-2.5E-3", "0.000123456789", "123456.789", "3.4028234e38", "1.17549435e-38", "7.", ".5"] {
            let want: f32 = s.parse().unwrap();
            assert_eq!(parse_float(s.as_bytes()).unwrap(), want, "{s}");
        }
        for s in ["", "-", ".", "e5", "1e", "1.2.3", "--1", "0x10", "1e99999"] {
            assert!(fast_float(s.as_bytes()).is_none(), "{s}");
        }
        // Runs of more than 8 digits (several words), up to 19 digits and 2^53; past that, std.
        for s in ["0.004524887", "-89.18919034", "123456789.125", "9007199254740992", "9007199254740993", "0.0000000000000000001", "12345678901234567890.5", "00000000001.5"] {
            let want: f32 = s.parse().unwrap();
            assert_eq!(parse_float(s.as_bytes()).unwrap(), want, "{s}");
        }
        assert_eq!(fast_float(b"9007199254740993"), None, "past 2^53: not exact as f64");
        // Exporters' fixed format takes the loop-free path; longer runs and exponents do not.
        assert_eq!(plain_decimal_prefix(b"-12.345678 0"), Some((-12.345678, 10)));
        assert_eq!(plain_decimal_prefix(b"7 "), Some((7.0, 1)));
        for s in ["0.0045248866", "12345678", "1.5e3", ".", "-"] {
            assert_eq!(plain_decimal_prefix(s.as_bytes()), None, "{s}");
        }
        assert_eq!(fast_float(b"12345678901234567890"), None, "20 digits");
    }

    /// The eight-digits-at-once scanner against a byte loop, on words mixing digits and others.
    fn digits8_by_bytes(w: u64) -> (u32, u64) {
        let b = w.to_le_bytes();
        let n = b.iter().take_while(|c| c.is_ascii_digit()).count();
        (n as u32, b[..n].iter().fold(0, |v, c| v * 10 + (c - b'0') as u64))
    }

    /// Lines before the faces for the known-faces fuzzer: mostly valid, so the faces get parsed.
    fn obj_prefix_line() -> impl Strategy<Value = String> {
        prop_oneof![
            4 => Just("v 0 0 0".to_string()), 2 => Just("v 1 2 3".to_string()), 2 => Just("vt 0 1".to_string()),
            1 => Just("vn 0 0 1".to_string()), 1 => Just("v 1 1 1 0.5 0.5 0.5".to_string()), 1 => Just("# c".to_string()),
            1 => Just("vt 1 0 # c".to_string()), 1 => "vt( -?[0-9.e]{1,3}){0,4}",
            1 => Just("mtllib m.mtl".to_string()), 1 => Just("g x".to_string()), 1 => "v( -?[0-9.e]{1,3}){2,4}",
        ]
    }

    /// Face-section lines: faces of every corner form, ignored statements, and a few that end
    /// the known section or fail.
    fn obj_face_line() -> impl Strategy<Value = String> {
        prop_oneof![
            6 => "f( -?[1-4](/-?[0-3]?){0,2}){3,4}", 1 => Just("usemtl a".to_string()), 1 => Just("s 1\r".to_string()),
            1 => Just(String::new()), 1 => Just("v 0 0 0".to_string()), 1 => Just("mtllib b.mtl".to_string()),
            1 => Just("vn 1 0 0".to_string()), 1 => Just("bogus".to_string()),
        ]
    }

    #[test]
    fn corners_with_long_and_odd_indices_take_the_exact_path() {
        let m = parse("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 0001/1 000000002/1 3/0000000001\n").unwrap();
        assert_eq!(m.mesh.triangles, vec![[0, 1, 2]]);
        assert_eq!(m.mesh.triangle_uvs, vec![[0, 0, 0]]);
        let e = parse("v 0 0 0\nf 1 1 123456789012\n").unwrap_err().to_string();
        assert!(e.contains("out of range"), "{e}");
    }

    /// `parse_obj_with_known_sections` of `file` with `template`'s sections, against `parse_obj`:
    /// the same mesh or the same error message, and which known sections were taken (UVs, faces).
    fn same_as_a_full_parse(template: &str, file: &str) -> std::result::Result<(bool, bool), String> {
        let known = parse_obj_template(template.as_bytes(), Path::new("t.obj")).ok().and_then(|(_, k)| k);
        let Some(known) = known else { return Ok((false, false)) };
        let fast = parse_obj_with_known_sections(file.as_bytes(), Path::new("f.obj"), &known);
        let full = parse_obj(file.as_bytes(), Path::new("f.obj"));
        match (&fast, &full) {
            (Ok(a), Ok(b)) if a == b => {}
            (Err(a), Err(b)) if a.to_string() == b.to_string() => {}
            _ => return Err(format!("template {template:?}, file {file:?}: {fast:?} vs {full:?}")),
        }
        let layout = super::parse(file.as_bytes(), Path::new("f.obj"), Some(&known)).map(|(_, l)| l);
        Ok(layout.map_or((false, false), |l| (l.taken_uvs.is_some(), l.taken_faces.is_some())))
    }

    #[test]
    fn known_faces_are_taken_only_when_the_result_is_the_same() {
        let faces = "usemtl skin\ns 1\nf 1/1/1 2/2/1 3/3/1 4/4/1\r\nf -1/-1/-1 -2/-2/-1 -3/-3/-1 # c\n\n";
        let prefix = |x: f32| format!("mtllib a.mtl\nv 0 0 {x}\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n");
        let template = format!("{}{faces}", prefix(0.0));
        // Another shape, same faces: taken (one memcmp), and the same mesh as a full parse.
        assert_eq!(same_as_a_full_parse(&template, &format!("{}{faces}", prefix(0.5))), Ok((true, true)));
        // Any other face section or count before it: parsed, same result or same error.
        for file in [
            format!("{}{}", prefix(0.5), faces.replace("f 1/1/1 2/2/1", "f 2/2/1 1/1/1")),
            format!("{}{faces}v 0 0 0\n", prefix(0.5)),
            format!("{}v 2 2 2\n{faces}", prefix(0.5)), // the negative indices now mean other vertices
            format!("v 0 0 0\nv 1 0 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n{faces}"), // out of range
            format!("{}{}", prefix(0.5), faces.replace("s 1", "s 1\nbogus")),
            format!("{}{}", prefix(0.5), &faces[..faces.len() - 1]),
        ] {
            assert_eq!(same_as_a_full_parse(&template, &file).map(|(_, faces)| faces), Ok(false), "{file:?}");
        }
        // A template whose faces are followed by other state has no known faces.
        for tail in ["v 0 0 0\n", "vt 0 0\n", "mtllib b.mtl\n"] {
            let t = format!("{template}{tail}");
            assert!(parse_obj_template(t.as_bytes(), Path::new("t.obj")).unwrap().1.is_none(), "{tail}");
        }
        assert!(parse_obj_template(prefix(0.0).as_bytes(), Path::new("t.obj")).unwrap().1.is_none(), "no faces");
    }

    #[test]
    fn known_uvs_are_taken_only_when_the_result_is_the_same() {
        let template = "v 0 0 0\nv 1 0 0\nv 1 1 0\n# uvs\nvt 0 0\nvt 1 0 # c\r\n  vt 1 1\nvn 0 0 1\nf 1/1/1 2/2/1 3/3/1\n";
        let edit = |from: &str, to: &str| template.replacen(from, to, 1);
        // Other positions, the same UVs and faces: both taken; a later error keeps its line number.
        assert_eq!(same_as_a_full_parse(template, &edit("v 1 0 0", "v 1 0 2")), Ok((true, true)));
        let late_error = edit("vn 0 0 1", "vn 0 0 x");
        assert_eq!(same_as_a_full_parse(template, &late_error), Ok((false, false)));
        assert!(parse_obj(late_error.as_bytes(), Path::new("f.obj")).unwrap_err().to_string().contains("line 8"));
        // A run that goes on: the template's part taken, the rest parsed.
        assert_eq!(same_as_a_full_parse(template, &edit("vt 1 1\n", "vt 1 1\nvt 0 1\n")), Ok((true, false)));
        // Any change in the run, a run that stops early, a run after other UVs: parsed.
        for file in [
            edit("vt 1 0 #", "vt 1 0.5 #"),
            edit("vt 1 1\n", "vt 1 1 0\n"),
            edit("  vt 1 1\n", ""),
            edit("# uvs\n", "vt 0 0\n"),
            edit("vt 1 0 # c", "vt 1 0 # \u{e9}"),
        ] {
            assert_eq!(same_as_a_full_parse(template, &file).map(|(uvs, _)| uvs), Ok(false), "{file:?}");
        }
        // Bad UTF-8 outside the taken sections is still found, with its line.
        let mut bad = edit("v 1 0 0", "v 1 0 2").replace("# uvs", "# \u{1}").into_bytes();
        let at = bad.iter().position(|&b| b == 1).unwrap();
        bad[at] = 0xff;
        let known = parse_obj_template(template.as_bytes(), Path::new("t.obj")).unwrap().1.unwrap();
        let e = parse_obj_with_known_sections(&bad, Path::new("f.obj"), &known).unwrap_err().to_string();
        assert!(e.contains("line 4") && e.contains("not UTF-8"), "{e}");
    }

    proptest! {
        #[test]
        fn known_faces_never_change_the_result(
            prefix_t in proptest::collection::vec(obj_prefix_line(), 0..8),
            prefix_f in proptest::collection::vec(obj_prefix_line(), 0..8),
            faces in proptest::collection::vec(obj_face_line(), 1..6),
            change in proptest::option::of((0..6usize, obj_face_line())),
            change_prefix in proptest::option::of((0..8usize, obj_prefix_line())),
            same_prefix in any::<bool>(),
        ) {
            // Half the cases share the template's lines before the faces, but perhaps one, so the
            // UV run and the faces get taken.
            let mut prefix_f = if same_prefix { prefix_t.clone() } else { prefix_f };
            if let Some((at, line)) = change_prefix.filter(|_| same_prefix && !prefix_t.is_empty()) {
                prefix_f[at % prefix_t.len()] = line;
            }
            let template = format!("{}\n{}\n", prefix_t.join("\n"), faces.join("\n"));
            let mut faces_f = faces.clone();
            if let Some((at, line)) = change {
                faces_f[at % faces.len()] = line;
            }
            let file = format!("{}\n{}\n", prefix_f.join("\n"), faces_f.join("\n"));
            prop_assert_eq!(same_as_a_full_parse(&template, &file).map(|_| ()), Ok(()));
        }

        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
            let _ = parse_obj(&bytes, Path::new("r.obj"));
        }

        #[test]
        fn fast_float_matches_std_on_shortest_f32_text(bits in any::<u32>()) {
            let x = f32::from_bits(bits);
            if x.is_finite() {
                for text in [format!("{x}"), format!("{x:e}")] {
                    let want: f32 = text.parse().unwrap();
                    prop_assert_eq!(parse_float(text.as_bytes()).unwrap().to_bits(), want.to_bits(), "{}", text);
                }
            }
        }

        #[test]
        fn plain_decimals_match_the_general_fast_path(
            sign in prop_oneof![Just(""), Just("-"), Just("+")], int in "[0-9]{0,9}", dot in any::<bool>(), frac in "[0-9]{0,9}",
            tail in prop_oneof![Just(""), Just(" 1"), Just("e5"), Just("E-2"), Just("\n"), Just("."), Just("x")],
        ) {
            let text = format!("{sign}{int}{}{tail}", if dot { format!(".{frac}") } else { String::new() });
            if let Some((v, n)) = plain_decimal_prefix(text.as_bytes()) {
                let (want, want_n) = fast_float_prefix(text.as_bytes()).expect("the general path takes every plain decimal");
                prop_assert_eq!((v.to_bits(), n), (want.to_bits(), want_n), "{}", text);
            }
        }

        #[test]
        fn digits8_matches_a_byte_loop(bytes in proptest::collection::vec(prop_oneof![4 => b'0'..=b'9', 1 => any::<u8>()], 8)) {
            let w = u64::from_le_bytes(bytes.try_into().unwrap());
            prop_assert_eq!(digits8(w), digits8_by_bytes(w));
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
