//! The generic folder layout (docs/dataset-import.md): one folder per subject, one mesh (OBJ or
//! PLY) per expression named after it (`neutral` required), optional `dynamic/<sequence>/<frame>`
//! meshes with an optional `blendweights.csv`, optional landmark, camera and albedo texture files
//! beside each mesh, and an optional manifest (TOML or JSON). Every mesh is checked against the
//! template (the first subject's neutral): vertex count and face list.

use crate::dataset::albedo_texture::{find_texture, load_texture};
use crate::dataset::source::{FramePlan, LoadedShape, ShapeKey, ShapeSource, SourcePlan, SubjectPlan};
use crate::dataset::format::{Camera, Splits, Unit};
use crate::io::mesh_file::{has_mesh_extension, is_ply, read_mesh_with_known_sections};
use crate::io::obj::KnownSections;
use crate::mesh::Mesh;
use crate::{Error, Result};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};


/// The optional manifest: `manifest.toml` or `manifest.json` in the input folder, or given.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Manifest {
    /// Expression names in blendweight order (without `neutral`).
    pub expressions: Option<Vec<String>>,
    /// Subject folders to import, in order (default: all, sorted).
    pub subjects: Option<Vec<String>>,
    pub unit: Option<Unit>,
    /// Subject names per split; subjects not named go to training.
    pub splits: Option<NamedSplits>,
    pub landmarks: Option<LandmarkSpec>,
    /// Template vertices known to be rigid, for stabilisation.
    pub stable_vertices: Option<Vec<u32>>,
    /// The file this was read from, for messages (not a field of the file).
    #[serde(skip)]
    pub path: Option<PathBuf>,
}

/// The largest manifest read: 1M expression names of 16 bytes are under 32 MB, and a larger
/// file is a mistake (or hostile) that would otherwise be read into memory whole.
pub const MANIFEST_MAX_BYTES: u64 = 32 << 20;

#[derive(Clone, Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NamedSplits {
    pub train: Vec<String>,
    pub validation: Vec<String>,
    pub test: Vec<String>,
}

/// Landmarks: each mesh then has `<stem>.landmarks.txt` (one `x y` pixel pair per line).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LandmarkSpec {
    pub layout: String,
    /// Template vertex of each landmark.
    pub vertices: Vec<u32>,
    #[serde(default)]
    pub image_size: Option<[u32; 2]>,
}

pub fn read_manifest(path: &Path) -> Result<Manifest> {
    let text = crate::io::read_text_document(path, MANIFEST_MAX_BYTES)?;
    let mut manifest: Manifest = if path.extension().and_then(|e| e.to_str()) == Some("json") {
        serde_json::from_str(&text).map_err(|e| Error::format(path, Some(format!("line {}", e.line())), e.to_string()))?
    } else {
        toml::from_str(&text).map_err(|e| {
            let line = e.span().map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1);
            Error::format(path, line.map(|l| format!("line {l}")), e.message().to_string())
        })?
    };
    manifest.path = Some(path.to_path_buf());
    Ok(manifest)
}

impl Manifest {
    /// An error about `field` = `value`, naming the manifest file when there is one.
    fn error(&self, field: &str, value: impl std::fmt::Display, message: impl Into<String>) -> Error {
        match &self.path {
            Some(p) => Error::format(p, Some(field.to_string()), format!("{value}: {}", message.into())),
            None => Error::invalid(field, value, message),
        }
    }
}

/// A subject folder name from a manifest: one plain path component, so `../x` or `/abs` cannot
/// reach outside the input folder.
fn check_subject_name(name: &str) -> std::result::Result<(), &'static str> {
    let mut parts = Path::new(name).components();
    match (parts.next(), parts.next()) {
        (Some(std::path::Component::Normal(_)), None) if !name.contains('/') => Ok(()),
        _ => Err("a subject is one folder name inside the input folder (no '/', '..' or absolute paths)"),
    }
}

/// The manifest beside the data, if any.
pub fn find_manifest(root: &Path) -> Option<PathBuf> {
    ["manifest.toml", "manifest.json"].iter().map(|n| root.join(n)).find(|p| p.is_file())
}

/// A sequence's frames (number, file) in order, and its optional blendweights.csv.
pub type SequenceFiles = (Vec<(u32, PathBuf)>, Option<PathBuf>);

/// A subject's files as found on disk.
#[derive(Clone, Debug)]
pub struct ScannedSubject {
    pub name: String,
    pub dir: PathBuf,
    /// Static shapes by name (file stem).
    pub statics: BTreeMap<String, PathBuf>,
    /// Sequences by name: frames (number, file) in order, and the optional weights file.
    pub sequences: BTreeMap<String, SequenceFiles>,
}


fn stem(p: &Path) -> String {
    p.file_stem().and_then(|s| s.to_str()).unwrap_or("").to_string()
}

fn sorted_entries(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| !p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with('.')))
        .collect();
    v.sort();
    Ok(v)
}

/// Meshes in `dir` by stem; two files with one stem (`smile.obj`, `smile.ply`) are an error.
pub fn meshes_by_stem(dir: &Path) -> Result<BTreeMap<String, PathBuf>> {
    let mut out: BTreeMap<String, PathBuf> = BTreeMap::new();
    for p in sorted_entries(dir)?.into_iter().filter(|p| has_mesh_extension(p)) {
        // A mesh name that is a folder, a FIFO, a dangling or looping link is a mistake to name,
        // not a shape to skip (and opening a FIFO would block).
        crate::io::regular_file_len(&p)?;
        if let Some(first) = out.insert(stem(&p), p.clone()) {
            return Err(Error::format(&p, None, format!("duplicate expression '{}': also {}", stem(&p), first.display())));
        }
    }
    Ok(out)
}

/// Frames of a sequence folder, numbered by their stems when all are numbers, else by order.
fn scan_sequence(dir: &Path) -> Result<SequenceFiles> {
    let files: Vec<PathBuf> = meshes_by_stem(dir)?.into_values().collect();
    let numbers: Option<Vec<u32>> = files.iter().map(|p| stem(p).parse().ok()).collect();
    let mut frames: Vec<(u32, PathBuf)> = match numbers {
        Some(n) => n.into_iter().zip(files).collect(),
        None => files.into_iter().enumerate().map(|(i, p)| (i as u32, p)).collect(),
    };
    frames.sort_by_key(|f| f.0);
    if let Some(w) = frames.windows(2).find(|w| w[0].0 == w[1].0) {
        return Err(Error::format(&w[1].1, None, format!("frame {} again: also {}", w[1].0, w[0].1.display())));
    }
    let weights = Some(dir.join("blendweights.csv")).filter(|p| p.is_file());
    Ok((frames, weights))
}

/// One subject folder: meshes directly in it, sequences under `dynamic/`.
pub fn scan_subject(name: &str, dir: &Path) -> Result<ScannedSubject> {
    let statics = meshes_by_stem(dir)?;
    let mut sequences = BTreeMap::new();
    let dynamic = dir.join("dynamic");
    if dynamic.is_dir() {
        for seq in sorted_entries(&dynamic)?.into_iter().filter(|p| p.is_dir()) {
            let (frames, weights) = scan_sequence(&seq)?;
            if !frames.is_empty() {
                sequences.insert(seq.file_name().unwrap().to_string_lossy().into_owned(), (frames, weights));
            }
        }
    }
    if statics.is_empty() && sequences.is_empty() {
        return Err(Error::format(dir, None, "empty folder: no OBJ or PLY meshes"));
    }
    Ok(ScannedSubject { name: name.to_string(), dir: dir.to_path_buf(), statics, sequences })
}

/// The subject folders of `root` (sorted; hidden ones skipped), or those the manifest names.
pub fn scan_generic(root: &Path, manifest: &Manifest) -> Result<Vec<ScannedSubject>> {
    if !root.is_dir() {
        return Err(Error::format(root, None, "not a folder"));
    }
    let names: Vec<String> = match &manifest.subjects {
        Some(names) if names.is_empty() => return Err(manifest.error("subjects", "[]", "the manifest lists no subjects")),
        Some(names) => {
            let mut seen = std::collections::HashSet::new();
            for n in names {
                check_subject_name(n).map_err(|why| manifest.error("subjects", format!("'{n}'"), why))?;
                if !seen.insert(n) {
                    return Err(manifest.error("subjects", format!("'{n}'"), "listed twice"));
                }
            }
            names.clone()
        }
        None => sorted_entries(root)?.into_iter().filter(|p| p.is_dir()).map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect(),
    };
    if names.is_empty() {
        return Err(Error::format(root, None, "empty folder: no subject folders (one folder per subject, one mesh per expression)"));
    }
    for n in &names {
        crate::dataset::format::check_subject_name(n).map_err(|why| Error::format(root.join(n), None, format!("subject {n:?}: {why}")))?;
    }
    names.iter().map(|n| scan_subject(n, &root.join(n))).collect()
}

/// Per shape, where to read it and whether its texture is stored.
#[derive(Clone, Debug)]
struct ShapeFile {
    path: PathBuf,
    texture: Option<PathBuf>,
    store_texture: bool,
    weights: Option<Vec<f32>>,
}

/// An importer over scanned folders; the FaceWarehouse preset reuses it.
pub struct FolderSource {
    plan: SourcePlan,
    /// Per subject: neutral, expressions (by dataset index), frames (as in the plan).
    files: Vec<(ShapeFile, Vec<Option<ShapeFile>>, Vec<ShapeFile>)>,
    template_path: PathBuf,
    /// The folder read and the manifest, beside the shape files (see `ShapeSource::inputs`).
    read_paths: Vec<PathBuf>,
    /// The template's OBJ UV run and face section: meshes that repeat them skip parsing those.
    known_sections: Option<KnownSections>,
    check_faces: bool,
}

/// How [`FolderSource::new`] reads the scanned folders.
#[derive(Clone, Debug)]
pub struct FolderOptions {
    /// "generic", "facewarehouse", …, recorded as provenance.
    pub importer: String,
    /// The static shape that is the neutral.
    pub neutral: String,
    /// Expression order when the manifest gives none (default: the first subject's, sorted).
    pub expressions: Option<Vec<String>>,
    /// Splits prescribed by the layout's protocol (the manifest's win).
    pub splits: Option<Splits>,
    pub unit: Unit,
    /// Store 8-bit PNG textures in the file when all are square and of one size.
    pub store_textures: bool,
}

impl Default for FolderOptions {
    fn default() -> Self {
        FolderOptions { importer: "generic".into(), neutral: "neutral".into(), expressions: None, splits: None, unit: Unit::Unknown, store_textures: true }
    }
}

fn read_weights_csv(path: &Path, expressions: &[String]) -> Result<BTreeMap<u32, Vec<f32>>> {
    let text = crate::io::read_text_lines(path)?;
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#'));
    let (_, head) = lines.next().ok_or_else(|| Error::format(path, None, "empty weights file"))?;
    let cols: Vec<&str> = head.split(',').map(str::trim).collect();
    if cols.first() != Some(&"frame") {
        return Err(Error::format(path, Some("line 1".into()), "the header must start with 'frame'"));
    }
    let mut index = Vec::new();
    for c in &cols[1..] {
        let k = expressions.iter().position(|e| e == c).ok_or_else(|| Error::format(path, Some("line 1".into()), format!("expression '{c}' is not in the dataset's list")))?;
        index.push(k);
    }
    let mut out = BTreeMap::new();
    let mut line_of_frame = BTreeMap::new();
    for (i, line) in lines {
        let at = || Some(format!("line {}", i + 1));
        let vals: Vec<&str> = line.split(',').map(str::trim).collect();
        if vals.len() != cols.len() {
            return Err(Error::format(path, at(), format!("{} values, the header has {}", vals.len(), cols.len())));
        }
        let frame: u32 = vals[0].parse().map_err(|_| Error::format(path, at(), format!("frame '{}' is not a number", vals[0])))?;
        let mut w = vec![0.0f32; expressions.len()];
        for (k, v) in index.iter().zip(&vals[1..]) {
            let x: f32 = v.parse().map_err(|_| Error::format(path, at(), format!("'{v}' is not a number")))?;
            if !x.is_finite() || !(-1.0..=2.0).contains(&x) {
                return Err(Error::format(path, at(), format!("weight {x} outside the hard range [-1, 2]")));
            }
            w[*k] = x;
        }
        if let Some(first) = line_of_frame.insert(frame, i + 1) {
            return Err(Error::format(path, at(), format!("frame {frame} appears twice, first at line {first}")));
        }
        out.insert(frame, w);
    }
    Ok(out)
}

fn read_landmarks(path: &Path, count: usize) -> Result<Vec<[f32; 2]>> {
    let text = crate::io::read_text_lines(path)?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let v: Vec<f32> = line.split([' ', ',', '\t']).filter(|s| !s.is_empty()).map(|s| s.parse::<f32>()).collect::<std::result::Result<_, _>>().map_err(|_| Error::format(path, Some(format!("line {}", i + 1)), "expected 'x y'"))?;
        if v.len() != 2 || v.iter().any(|x| !x.is_finite()) {
            return Err(Error::format(path, Some(format!("line {}", i + 1)), "expected two finite numbers 'x y'"));
        }
        out.push([v[0], v[1]]);
    }
    if out.len() != count {
        return Err(Error::format(path, None, format!("{} landmarks, the manifest names {count}", out.len())));
    }
    Ok(out)
}

/// `<stem>.<suffix>` beside `mesh`.
fn beside(mesh: &Path, suffix: &str) -> PathBuf {
    mesh.with_file_name(format!("{}.{suffix}", stem(mesh)))
}

/// The template mesh, and its OBJ sections to take the other meshes' UVs and faces after a memcmp.
fn read_template(path: &Path) -> Result<(Mesh, Option<KnownSections>)> {
    if is_ply(path) {
        return Ok((crate::io::ply::read_ply(path)?, None));
    }
    let (obj, known) = crate::io::obj::read_obj_template(path)?;
    Ok((obj.mesh, known))
}

/// Where the expression list came from, for messages: the manifest, the preset, or the first
/// subject.
fn listed_in(manifest: &Manifest, opts: &FolderOptions, first: &ScannedSubject) -> String {
    match (&manifest.expressions, &manifest.path) {
        (Some(_), Some(p)) => format!("from the manifest {}", p.display()),
        (Some(_), None) => "from the manifest".to_string(),
        (None, _) if opts.expressions.is_some() => format!("from the {} preset", opts.importer),
        (None, _) => format!("from the first subject's files, {}", first.dir.display()),
    }
}

/// Each expression's dataset index, the names checked: not the neutral, valid, no duplicate.
fn expression_index<'a>(expressions: &'a [String], manifest: &Manifest, opts: &FolderOptions) -> Result<std::collections::HashMap<&'a str, usize>> {
    let mut index: std::collections::HashMap<&str, usize> = std::collections::HashMap::with_capacity(expressions.len());
    for (i, n) in expressions.iter().enumerate() {
        let field = format!("expressions[{i}]");
        if *n == opts.neutral || n == "neutral" {
            return Err(manifest.error(&field, format!("'{n}'"), "the neutral is the zero blendweight vector, not an expression"));
        }
        crate::dataset::format::check_expression_name(n).map_err(|why| manifest.error(&field, format!("{n:?}"), why))?;
        if index.insert(n, i).is_some() {
            return Err(manifest.error(&field, format!("'{n}'"), "duplicate expression name"));
        }
    }
    Ok(index)
}

/// What the subjects' folders hold: sequence names (in order of first appearance), per subject its
/// files (neutral, expressions by dataset index, frames) and plan, every PNG texture with its size,
/// and which expressions some subject has.
struct SubjectFiles {
    sequences: Vec<String>,
    files: Vec<(ShapeFile, Vec<Option<ShapeFile>>, Vec<ShapeFile>)>,
    plans: Vec<SubjectPlan>,
    textures: Vec<(PathBuf, (usize, usize))>,
    present: Vec<bool>,
}

/// Every subject's shape files and plan; a static shape not in `expressions` is an error.
fn subject_files(subjects: &[ScannedSubject], expressions: &[String], index: &std::collections::HashMap<&str, usize>, manifest: &Manifest, opts: &FolderOptions) -> Result<SubjectFiles> {
    let mut sequences: Vec<String> = Vec::new();
    let mut files = Vec::new();
    let mut plans = Vec::new();
    let mut textures: Vec<(PathBuf, (usize, usize))> = Vec::new();
    let mut shape_file = |path: &Path, weights: Option<Vec<f32>>| -> Result<ShapeFile> {
        let texture = find_texture(path);
        if let Some(t) = texture.as_ref().filter(|t| t.extension().is_some_and(|e| e == "png")) {
            let dims = crate::io::image::png_dimensions(t)?;
            textures.push((t.clone(), dims));
        }
        Ok(ShapeFile { path: path.to_path_buf(), texture, store_texture: false, weights })
    };
    let mut present = vec![false; expressions.len()];
    for s in subjects {
        for (name, path) in &s.statics {
            match index.get(name.as_str()) {
                Some(&k) => present[k] = true,
                None if *name == opts.neutral => {}
                None => return Err(Error::format(path, None, format!("expression '{name}' is not in the dataset's list ({})", listed_in(manifest, opts, &subjects[0])))),
            }
        }
        let neutral = shape_file(&s.statics[&opts.neutral], None)?;
        let exprs = expressions.iter().map(|e| s.statics.get(e).map(|p| shape_file(p, None)).transpose()).collect::<Result<Vec<_>>>()?;
        let mut frames = Vec::new();
        let mut frame_plans = Vec::new();
        for (seq, (list, weights_file)) in &s.sequences {
            let seq_index = match sequences.iter().position(|x| x == seq) {
                Some(i) => i,
                None => {
                    sequences.push(seq.clone());
                    sequences.len() - 1
                }
            } as u32;
            let mut given = match weights_file {
                Some(w) => read_weights_csv(w, expressions)?,
                None => BTreeMap::new(),
            };
            for (frame, path) in list {
                frames.push(shape_file(path, given.remove(frame))?);
                frame_plans.push(FramePlan { sequence: seq_index, frame: *frame });
            }
        }
        plans.push(SubjectPlan { name: s.name.clone(), expressions: exprs.iter().map(Option::is_some).collect(), frames: frame_plans });
        files.push((neutral, exprs, frames));
    }
    Ok(SubjectFiles { sequences, files, plans, textures, present })
}

/// Marks the PNG textures to store (when `store_textures` and there are any): they are stored as
/// one K×K stack, so one of another size or shape is named, not allowed to drop all the others
/// silently. Returns how many are stored and K.
fn mark_stored_textures(files: &mut [(ShapeFile, Vec<Option<ShapeFile>>, Vec<ShapeFile>)], textures: &[(PathBuf, (usize, usize))], opts: &FolderOptions) -> Result<(usize, usize)> {
    if let (true, Some((first_png, size))) = (opts.store_textures, textures.first()) {
        if let Some((odd, d)) = textures.iter().find(|(_, d)| d.0 != d.1 || d != size) {
            return Err(Error::format(odd, None, format!("texture is {}×{}, {} is {}×{}: stored textures must be square and of one size (resize them, or build without textures)", d.0, d.1, first_png.display(), size.0, size.1)));
        }
    }
    let storable = opts.store_textures && !textures.is_empty();
    let texture_size = if storable { textures[0].1 .0 } else { 0 };
    let mut texture_count = 0;
    if storable {
        for (n, e, f) in files {
            for sf in std::iter::once(n).chain(e.iter_mut().flatten()).chain(f.iter_mut()) {
                if sf.texture.as_ref().is_some_and(|t| t.extension().is_some_and(|e| e == "png")) {
                    sf.store_texture = true;
                    texture_count += 1;
                }
            }
        }
    }
    Ok((texture_count, texture_size))
}

impl FolderSource {
    /// The source over scanned `subjects`: the expression list, the template, every subject's
    /// files, the textures to store, then the plan (splits, landmarks, stable vertices).
    pub fn new(subjects: Vec<ScannedSubject>, manifest: &Manifest, opts: &FolderOptions, root: &Path) -> Result<Self> {
        let first = subjects.first().ok_or_else(|| Error::format(root, None, "empty folder: no subjects"))?;
        for s in &subjects {
            if !s.statics.contains_key(&opts.neutral) {
                return Err(Error::format(s.dir.join(format!("{}.obj", opts.neutral)), None, format!("missing: every subject needs a '{}' mesh", opts.neutral)));
            }
        }
        let expressions: Vec<String> = match (&manifest.expressions, &opts.expressions) {
            (Some(e), _) | (None, Some(e)) => e.clone(),
            (None, None) => first.statics.keys().filter(|k| **k != opts.neutral).cloned().collect(),
        };
        let index = expression_index(&expressions, manifest, opts)?;
        let template_path = first.statics[&opts.neutral].clone();
        let (template, known_sections) = read_template(&template_path)?;
        if template.positions.is_empty() {
            return Err(Error::format(&template_path, None, "the template mesh has no vertices"));
        }
        let SubjectFiles { sequences, mut files, plans, textures, present } = subject_files(&subjects, &expressions, &index, manifest, opts)?;
        if let Some(k) = present.iter().position(|p| !p) {
            return Err(manifest.error(&format!("expressions[{k}]"), format!("'{}'", expressions[k]), format!("no subject has this expression (listed {})", listed_in(manifest, opts, first))));
        }
        let (texture_count, texture_size) = mark_stored_textures(&mut files, &textures, opts)?;
        let names: Vec<String> = subjects.iter().map(|s| s.name.clone()).collect();
        let splits = match &manifest.splits {
            Some(ns) => Some(named_splits(ns, &names, manifest)?),
            None => opts.splits.clone(),
        };
        let (landmark_layout, landmark_vertices, image_size) = match &manifest.landmarks {
            Some(l) => (Some(l.layout.clone()), Some(l.vertices.clone()), l.image_size),
            None => (None, None, None),
        };
        if let Some(stable) = &manifest.stable_vertices {
            crate::dataset::stabilize::check_stable_vertices(&template.positions, stable).map_err(|why| manifest.error("stable_vertices", format!("{stable:?}"), format!("{why} (template {})", template_path.display())))?;
        }
        let plan = SourcePlan {
            importer: opts.importer.clone(),
            expressions,
            subjects: plans,
            sequences,
            unit: manifest.unit.unwrap_or(opts.unit),
            template: Mesh { positions: template.positions.clone(), triangles: template.triangles.clone(), uvs: template.uvs.clone(), triangle_uvs: template.triangle_uvs.clone(), colors: None },
            splits,
            landmark_layout,
            landmark_vertices,
            image_size,
            texture_count,
            texture_size,
            stable_vertices: manifest.stable_vertices.clone(),
            source: serde_json::json!({ "folder": root.display().to_string(), "template": template_path.display().to_string() }),
        };
        Ok(FolderSource { plan, files, template_path, read_paths: vec![root.to_path_buf()], known_sections, check_faces: true })
    }

    /// Reads the generic layout at `root` with the manifest at `manifest` (or the one found there).
    pub fn open(root: &Path, manifest: Option<&Path>, opts: &FolderOptions) -> Result<Self> {
        let manifest_path = manifest.map(Path::to_path_buf).or_else(|| find_manifest(root));
        let manifest = match &manifest_path {
            Some(p) => read_manifest(p)?,
            None => Manifest::default(),
        };
        let subjects = scan_generic(root, &manifest)?;
        let mut source = Self::new(subjects, &manifest, opts, root)?;
        source.read_paths.extend(manifest_path);
        Ok(source)
    }

    /// The template, every shape's mesh and texture.
    fn files_read(&self) -> impl Iterator<Item = &PathBuf> {
        let shapes = self.files.iter().flat_map(|(n, e, f)| std::iter::once(n).chain(e.iter().flatten()).chain(f));
        std::iter::once(&self.template_path).chain(shapes.flat_map(|s| std::iter::once(&s.path).chain(&s.texture)))
    }

    /// Refuses a mesh, texture or subject folder reached through a symbolic link that resolves
    /// outside `root` (what `--follow-links` allows), naming the link and where it points.
    pub fn refuse_links_outside(&self, root: &Path) -> Result<()> {
        let inside = root.canonicalize().map_err(|e| Error::io(root, e))?;
        for file in self.files_read() {
            let target = file.canonicalize().map_err(|e| Error::io(file, e))?;
            if !target.starts_with(&inside) {
                return Err(Error::format(
                    file,
                    None,
                    format!("is reached through a symbolic link and resolves to {}, outside the input folder {}; pass --follow-links (Python: follow_links=True) to read it", target.display(), root.display()),
                ));
            }
        }
        Ok(())
    }

    /// The file of a shape; `None` for an expression the subject does not have (or a key out of
    /// range), which the plan never asks for.
    fn file(&self, subject: usize, key: ShapeKey) -> Option<&ShapeFile> {
        let (n, e, f) = self.files.get(subject)?;
        match key {
            ShapeKey::Neutral => Some(n),
            ShapeKey::Expression(k) => e.get(k)?.as_ref(),
            ShapeKey::Frame(k) => f.get(k),
        }
    }
}

/// The manifest's named splits as indices; a subject named in two splits (or twice in one) is an
/// error, since a validation subject that is also trained on reports a flattering error.
fn named_splits(ns: &NamedSplits, names: &[String], manifest: &Manifest) -> Result<Splits> {
    let by_name: std::collections::HashMap<&str, u32> = names.iter().enumerate().map(|(i, n)| (n.as_str(), i as u32)).collect();
    let mut split_of: Vec<Option<&str>> = vec![None; names.len()];
    let mut index = |split: &'static str, list: &[String]| -> Result<Vec<u32>> {
        let field = format!("splits.{split}");
        list.iter()
            .map(|n| {
                let i = *by_name.get(n.as_str()).ok_or_else(|| manifest.error(&field, format!("'{n}'"), format!("no such subject (the subjects are {})", preview(names))))?;
                if let Some(other) = split_of[i as usize].replace(split) {
                    return Err(manifest.error(&field, format!("'{n}'"), format!("also in splits.{other}: each subject belongs to one split")));
                }
                Ok(i)
            })
            .collect()
    };
    let validation = index("validation", &ns.validation)?;
    let test = index("test", &ns.test)?;
    let mut train = index("train", &ns.train)?;
    train.extend((0..names.len() as u32).filter(|&i| split_of[i as usize].is_none()));
    train.sort_unstable();
    Ok(Splits { train, validation, test })
}

/// The first few names of a list, for messages.
fn preview(names: &[String]) -> String {
    let shown: Vec<&str> = names.iter().take(5).map(String::as_str).collect();
    format!("{}{}", shown.join(", "), if names.len() > 5 { format!(", … ({} in all)", names.len()) } else { String::new() })
}

impl ShapeSource for FolderSource {
    fn plan(&self) -> &SourcePlan {
        &self.plan
    }

    fn inputs(&self) -> Vec<PathBuf> {
        self.read_paths.iter().chain(self.files_read()).cloned().collect()
    }

    fn prefetch(&self, subject: usize, keys: &[ShapeKey]) {
        crate::io::prefetch::read_ahead(keys.iter().filter_map(|&k| self.file(subject, k)).map(|f| f.path.as_path()));
    }

    fn load(&self, subject: usize, key: ShapeKey) -> Result<LoadedShape> {
        let f = self.file(subject, key).ok_or_else(|| {
            let name = self.plan.subjects.get(subject).map_or("?", |s| s.name.as_str());
            Error::invalid("shape", format!("{key:?} of subject '{name}'"), "the subject has no such shape")
        })?;
        let mesh = read_mesh_with_known_sections(&f.path, self.known_sections.as_ref())?;
        let t = &self.plan.template;
        if mesh.positions.len() != t.positions.len() {
            return Err(Error::format(&f.path, None, format!("{} vertices, the template ({}) has {}", mesh.positions.len(), self.template_path.display(), t.positions.len())));
        }
        if self.check_faces && !mesh.triangles.is_empty() && mesh.triangles != t.triangles {
            let at = mesh.triangles.iter().zip(&t.triangles).position(|(a, b)| a != b).unwrap_or(mesh.triangles.len().min(t.triangles.len()));
            return Err(Error::format(&f.path, None, format!("face list differs from the template ({}): {} triangles vs {}, first difference at triangle {at}", self.template_path.display(), mesh.triangles.len(), t.triangles.len())));
        }
        let mut albedo = mesh.colors.clone();
        let mut texture = None;
        if let Some(tp) = &f.texture {
            let tex = load_texture(tp)?;
            if albedo.is_none() {
                // The mesh's own UVs if it has them, else the template's (same topology).
                let with_uv = if mesh.triangle_uvs.is_empty() { t } else { &mesh };
                albedo = Some(tex.sample_vertices(with_uv, tp)?);
            }
            if f.store_texture {
                texture = tex.srgb8;
            }
        }
        let landmarks = match &self.plan.landmark_vertices {
            Some(lv) => Some(read_landmarks(&beside(&f.path, "landmarks.txt"), lv.len())?),
            None => None,
        };
        let camera_path = beside(&f.path, "camera.json");
        let camera = if camera_path.is_file() {
            let text = crate::io::read_text_document(&camera_path, crate::io::MAX_SMALL_DOCUMENT_BYTES)?;
            Some(serde_json::from_str::<Camera>(&text).map_err(|e| Error::format(&camera_path, Some(format!("line {}", e.line())), e.to_string()))?)
        } else {
            None
        };
        Ok(LoadedShape { positions: mesh.positions, albedo, landmarks, camera, texture, weights: f.weights.clone(), origin: f.path.display().to_string() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::build::{build, BuildOptions};
    use crate::dataset::testing::{generic_folder, grid, neutral, write_shape};
    use crate::progress::Silent;

    fn build_err(root: &Path) -> String {
        let outs = tempfile::tempdir().unwrap(); // builds refuse outputs inside their input folder
        let out = outs.path().join("out.sdfmdata");
        let r = FolderSource::open(root, None, &FolderOptions::default()).and_then(|src| build(&src, &out, &BuildOptions::default(), &Silent));
        assert!(!out.exists(), "a failed build left a dataset file");
        r.expect_err("bad input was accepted").to_string()
    }

    #[test]
    fn each_bad_input_names_its_file() {
        let base = grid(5, 4);
        let fresh = || {
            let dir = tempfile::tempdir().unwrap();
            generic_folder(dir.path(), &base, 2, 2);
            dir
        };
        // Malformed OBJ: the line is named.
        let d = fresh();
        let bad = d.path().join("subject_1/e1.obj");
        let text = std::fs::read_to_string(&bad).unwrap().replacen("v ", "v x", 1);
        std::fs::write(&bad, text).unwrap();
        let e = build_err(d.path());
        assert!(e.contains("subject_1/e1.obj") && e.contains("line 2") && e.contains("not a number"), "{e}");
        // NaN.
        let d = fresh();
        let bad = d.path().join("subject_0/e0.obj");
        let text = std::fs::read_to_string(&bad).unwrap();
        let mut lines: Vec<String> = text.lines().map(String::from).collect();
        lines[3] = "v 1 nan 0".into();
        std::fs::write(&bad, lines.join("\n")).unwrap();
        let e = build_err(d.path());
        assert!(e.contains("subject_0/e0.obj") && e.contains("line 4") && e.contains("not finite"), "{e}");
        // Missing neutral.
        let d = fresh();
        std::fs::remove_file(d.path().join("subject_1/neutral.obj")).unwrap();
        let e = build_err(d.path());
        assert!(e.contains("subject_1/neutral.obj") && e.contains("missing"), "{e}");
        // Duplicate expression (OBJ and PLY of one name).
        let d = fresh();
        std::fs::write(d.path().join("subject_0/e1.ply"), "ply\nformat ascii 1.0\nelement vertex 0\nend_header\n").unwrap();
        let e = build_err(d.path());
        assert!(e.contains("subject_0/e1") && e.contains("duplicate expression 'e1'"), "{e}");
        // Wrong vertex count: the file and both counts.
        let d = fresh();
        write_shape(&d.path().join("subject_1/e0.obj"), &grid(4, 4), grid(4, 4).positions, None);
        let e = build_err(d.path());
        assert!(e.contains("subject_1/e0.obj") && e.contains("16 vertices") && e.contains("has 20"), "{e}");
        // Same count, other faces.
        let d = fresh();
        let mut other = base.clone();
        other.triangles.swap(0, 1);
        write_shape(&d.path().join("subject_1/e0.obj"), &other, base.positions.clone(), None);
        let e = build_err(d.path());
        assert!(e.contains("subject_1/e0.obj") && e.contains("face list differs"), "{e}");
        // An expression the first subject does not have.
        let d = fresh();
        write_shape(&d.path().join("subject_1/wink.obj"), &base, base.positions.clone(), None);
        let e = build_err(d.path());
        assert!(e.contains("subject_1/wink.obj") && e.contains("not in the dataset's list"), "{e}");
        // Empty folders.
        let d = tempfile::tempdir().unwrap();
        let e = build_err(d.path());
        assert!(e.contains(&d.path().display().to_string()) && e.contains("empty folder"), "{e}");
        let d = fresh();
        std::fs::create_dir(d.path().join("subject_2")).unwrap();
        let e = build_err(d.path());
        assert!(e.contains("subject_2") && e.contains("empty folder"), "{e}");
        // A manifest listing an expression twice, and one with a typo'd field.
        let d = fresh();
        std::fs::write(d.path().join("manifest.toml"), "expressions = [\"e0\", \"e0\"]\n").unwrap();
        assert!(build_err(d.path()).contains("duplicate"));
        std::fs::write(d.path().join("manifest.toml"), "unit = \"mm\"\nexpresions = [\"e0\"]\n").unwrap();
        let e = build_err(d.path());
        assert!(e.contains("manifest.toml") && e.contains("line 2"), "{e}");
    }

    /// Issue 37: a sequence frame number twice (in blendweights.csv, or as two mesh names) is
    /// refused naming both lines or files, not one of the two silently kept.
    #[test]
    fn repeated_sequence_frames_are_refused() {
        let base = grid(5, 4);
        let d = tempfile::tempdir().unwrap();
        generic_folder(d.path(), &base, 2, 1);
        let seq = d.path().join("subject_0/dynamic/talk");
        for f in ["0", "1"] {
            write_shape(&seq.join(format!("{f}.obj")), &base, neutral(&base, 0), None);
        }
        std::fs::write(seq.join("blendweights.csv"), "frame,e0\n0,0.5\n1,0.2\n0,0.1\n").unwrap();
        let e = build_err(d.path());
        assert!(e.contains("talk/blendweights.csv (line 4): frame 0 appears twice, first at line 2"), "{e}");
        std::fs::remove_file(seq.join("blendweights.csv")).unwrap();
        write_shape(&seq.join("01.obj"), &base, neutral(&base, 0), None);
        let e = build_err(d.path());
        assert!(e.contains("talk/1.obj") && e.contains("frame 1 again: also") && e.contains("talk/01.obj"), "{e}");
    }

    #[test]
    fn a_subject_missing_an_expression_builds_with_that_shape_absent() {
        let outs = tempfile::tempdir().unwrap(); // builds refuse outputs inside their input folder
        use crate::dataset::format::Dataset;
        let dir = tempfile::tempdir().unwrap();
        generic_folder(dir.path(), &grid(5, 4), 3, 3);
        std::fs::remove_file(dir.path().join("subject_2/e1.obj")).unwrap();
        let out = outs.path().join("x.sdfmdata");
        let src = FolderSource::open(dir.path(), None, &FolderOptions::default()).unwrap();
        build(&src, &out, &BuildOptions::default(), &Silent).unwrap();
        let d = Dataset::open(&out).unwrap();
        assert_eq!(d.sample_count(), 3 * 4 - 1);
        assert!(d.samples_of(2).iter().all(|&i| d.blendweights(i)[1] == 0.0), "subject 2 has no e1 sample");
        // The FaceWarehouse preset runs through the same planner: one shape missing builds too.
        let fw = tempfile::tempdir().unwrap();
        crate::dataset::facewarehouse::tests::write_release(fw.path(), &grid(3, 3), 2);
        let missing = fw.path().join("Tester_2/Blendshape/shape_7.obj");
        std::fs::remove_file(&missing).unwrap();
        let src = crate::dataset::facewarehouse::open_facewarehouse(fw.path(), &Default::default()).unwrap();
        build(&src, &outs.path().join("fw.sdfmdata"), &BuildOptions::default(), &Silent).unwrap();
    }

    #[test]
    fn mesh_names_that_are_not_regular_files_are_named() {
        let fresh = || {
            let dir = tempfile::tempdir().unwrap();
            generic_folder(dir.path(), &grid(5, 4), 2, 2);
            std::fs::remove_file(dir.path().join("subject_1/e1.obj")).unwrap();
            dir
        };
        let d = fresh();
        std::fs::create_dir(d.path().join("subject_1/e1.obj")).unwrap();
        assert!(build_err(d.path()).contains("subject_1/e1.obj: is a folder"));
        let d = fresh();
        let c = std::ffi::CString::new(d.path().join("subject_1/e1.obj").to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        assert!(build_err(d.path()).contains("subject_1/e1.obj: is a FIFO"), "a FIFO must be named, not opened (it blocks)");
        let d = fresh();
        std::os::unix::fs::symlink(d.path().join("gone.obj"), d.path().join("subject_1/e1.obj")).unwrap();
        assert!(build_err(d.path()).contains("subject_1/e1.obj"));
        let d = fresh();
        std::os::unix::fs::symlink(d.path().join("subject_1/e1.obj"), d.path().join("subject_1/e1.obj")).unwrap();
        assert!(build_err(d.path()).contains("subject_1/e1.obj"));
    }

    #[test]
    fn hostile_manifests_are_refused_naming_the_manifest_field_and_value() {
        let outs = tempfile::tempdir().unwrap(); // builds refuse outputs inside their input folder
        let d = tempfile::tempdir().unwrap();
        generic_folder(d.path(), &grid(5, 4), 3, 2);
        let case = |toml: &str, says: &[&str]| {
            std::fs::write(d.path().join("manifest.toml"), toml).unwrap();
            let e = build_err(d.path());
            assert!(e.contains("manifest.toml") && says.iter().all(|s| e.contains(s)), "{toml}: {e}");
        };
        case("expressions = [\"e0\", \"e1\", \"wink\"]\n", &["expressions[2]", "'wink'", "no subject has"]);
        case("expressions = [\"\", \"e1\"]\n", &["expressions[0]", "empty"]);
        case("expressions = [\"e0\", \"e0\"]\n", &["expressions[1]", "duplicate"]);
        for bad in ["a,b", "say \\\"hi\\\"", "two\\nlines", " e0"] {
            case(&format!("expressions = [\"e0\", \"{bad}\"]\n"), &["expressions[1]", "cannot"]);
        }
        case("subjects = []\n", &["subjects", "lists no subjects"]);
        case("subjects = [\"../elsewhere\"]\n", &["subjects", "../elsewhere", "inside the input folder"]);
        case("subjects = [\"/etc\"]\n", &["subjects", "/etc"]);
        case("subjects = [\"subject_0\", \"subject_0\"]\n", &["subjects", "listed twice"]);
        case("stable_vertices = [5, 5, 5]\n", &["stable_vertices", "[5, 5, 5]", "on one line"]);
        case("stable_vertices = [0, 7, 0, 7]\n", &["stable_vertices", "on one line"]);
        case("stable_vertices = [0, 999]\n", &["stable_vertices", "999", "out of range"]);
        case("[splits]\nvalidation = [\"nobody\"]\n", &["splits.validation", "'nobody'", "no such subject", "subject_0"]);
        case("[splits]\nvalidation = [\"subject_1\"]\ntrain = [\"subject_1\"]\n", &["splits.train", "'subject_1'", "also in splits.validation"]);
        case("[splits]\ntest = [\"subject_1\", \"subject_1\"]\n", &["splits.test", "also in splits.test"]);
        // Sane ones still build.
        std::fs::write(d.path().join("manifest.toml"), "stable_vertices = [0, 4, 19]\n[splits]\ntest = [\"subject_2\"]\n").unwrap();
        let src = FolderSource::open(d.path(), None, &FolderOptions::default()).unwrap();
        build(&src, &outs.path().join("ok.sdfmdata"), &BuildOptions::default(), &Silent).unwrap();
    }

    #[test]
    fn oversized_manifests_and_many_expressions_fail_fast() {
        let d = tempfile::tempdir().unwrap();
        let big = d.path().join("manifest.toml");
        // Sparse: 4 GB that take no disk, which read whole would be a 4 GB allocation.
        std::fs::File::create(&big).unwrap().set_len(4 << 30).unwrap();
        let e = read_manifest(&big).unwrap_err().to_string();
        assert!(e.contains("manifest.toml") && e.contains("at most"), "{e}");
        // 200k names: the duplicate check is linear (it was quadratic: minutes at 1M).
        generic_folder(d.path(), &grid(3, 3), 2, 1);
        let names: Vec<String> = (0..200_000).map(|i| format!("\"x{i}\"")).collect();
        std::fs::write(&big, format!("expressions = [{}, \"x7\"]\n", names.join(", "))).unwrap();
        let e = build_err(d.path());
        assert!(e.contains("expressions[200000]") && e.contains("duplicate"), "{e}");
    }

    #[test]
    fn a_texture_of_another_size_is_named_not_silently_dropping_all() {
        let outs = tempfile::tempdir().unwrap(); // builds refuse outputs inside their input folder
        use crate::io::image::write_png_srgb8;
        let dir = tempfile::tempdir().unwrap();
        generic_folder(dir.path(), &grid(5, 4), 2, 1);
        write_png_srgb8(&dir.path().join("subject_0/neutral.png"), 4, 4, &[128u8; 48]).unwrap();
        write_png_srgb8(&dir.path().join("subject_1/neutral.png"), 8, 8, &[128u8; 192]).unwrap();
        let e = build_err(dir.path());
        assert!(e.contains("subject_1/neutral.png") && e.contains("8×8") && e.contains("subject_0/neutral.png is 4×4"), "{e}");
        // Without stored textures they still give albedo.
        let src = FolderSource::open(dir.path(), None, &FolderOptions { store_textures: false, ..Default::default() }).unwrap();
        build(&src, &outs.path().join("ok.sdfmdata"), &BuildOptions::default(), &Silent).unwrap();
    }

    #[test]
    fn known_faces_give_the_same_dataset_file_byte_for_byte() {
        let outs = tempfile::tempdir().unwrap(); // builds refuse outputs inside their input folder
        let dir = tempfile::tempdir().unwrap();
        generic_folder(dir.path(), &grid(6, 5), 3, 2);
        // One mesh whose face section differs (an added statement): it takes the full parse.
        let other = dir.path().join("subject_1/e0.obj");
        let text = std::fs::read_to_string(&other).unwrap() + "s 1\n";
        std::fs::write(&other, text).unwrap();
        let mut src = FolderSource::open(dir.path(), None, &FolderOptions::default()).unwrap();
        assert!(src.known_sections.is_some(), "the OBJ template's faces are kept");
        let (fast, full) = (outs.path().join("fast.sdfmdata"), outs.path().join("full.sdfmdata"));
        build(&src, &fast, &BuildOptions::default(), &Silent).unwrap();
        src.known_sections = None;
        build(&src, &full, &BuildOptions::default(), &Silent).unwrap();
        assert_eq!(std::fs::read(&fast).unwrap(), std::fs::read(&full).unwrap());
    }

    #[test]
    fn textures_beside_meshes_give_albedo_png_srgb_exr_linear() {
        let outs = tempfile::tempdir().unwrap(); // builds refuse outputs inside their input folder
        use crate::io::image::write_png_srgb8;
        use crate::dataset::format::Dataset;
        let dir = tempfile::tempdir().unwrap();
        let base = grid(5, 4);
        generic_folder(dir.path(), &base, 2, 1);
        // Subject 0: a uniform sRGB-128 PNG; subject 1: a linear EXR, left half 0.25, right 0.75.
        write_png_srgb8(&dir.path().join("subject_0/neutral.png"), 4, 4, &[128u8; 48]).unwrap();
        exr::prelude::write_rgb_file(dir.path().join("subject_1/neutral_albedo.exr"), 4, 4, |x, _| if x < 2 { (0.25f32, 0.25f32, 0.25f32) } else { (0.75, 0.75, 0.75) }).unwrap();
        let out = outs.path().join("t.sdfmdata");
        let src = FolderSource::open(dir.path(), None, &FolderOptions::default()).unwrap();
        build(&src, &out, &BuildOptions::default(), &Silent).unwrap();
        let d = Dataset::open(&out).unwrap();
        assert!(d.has_albedo());
        assert_eq!(d.texture_size(), Some(4));
        assert_eq!((0..d.sample_count()).filter(|&i| d.texture(i).is_some()).count(), 1, "only the PNG is stored");
        let a0 = d.albedo(d.neutral_of(0).unwrap()).unwrap();
        assert!(a0.iter().flatten().all(|&c| (c - crate::io::image::srgb8_to_linear(128)).abs() < 1e-5));
        let a1 = d.albedo(d.neutral_of(1).unwrap()).unwrap();
        assert!((a1[0][0] - 0.25).abs() < 1e-5 && (a1[4][0] - 0.75).abs() < 1e-5, "{:?} {:?}", a1[0], a1[4]);
        // The expression has no colour of its own: it takes its subject's neutral albedo.
        let e1 = d.samples_of(1).into_iter().find(|&i| d.blendweights(i) == [1.0]).unwrap();
        assert_eq!(d.albedo(e1).unwrap(), a1);
    }
}
