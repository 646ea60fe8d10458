//! Tensor files: safetensors (arrays) with sdfm's JSON metadata in `__metadata__`. The dataset,
//! the model and the super-resolution weights are all such files. Reading memory-maps the file and
//! validates the header (bounded by the safetensors crate) and every tensor's dtype and shape, then
//! checks one CRC-32 over the whole file (header, metadata and data: one pass over every byte, at
//! memory speed; `file_crc32`); writing is atomic, either from slices in memory or streamed tensor by
//! tensor into a pre-sized temporary file (data larger than RAM).

use crate::io::atomic::{commit, temp_file_for};
use crate::{Error, Result};
use safetensors::tensor::{Dtype, SafeTensors};
use std::collections::{BTreeMap, HashMap};
use std::ops::Range;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

/// Element types sdfm stores.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DType {
    F32,
    /// IEEE half precision: network weights stored compactly (`sdfm model pack --precision f16`);
    /// read back as f32 by [`TensorFile::floats`].
    F16,
    I32,
    U8,
}

impl DType {
    pub fn size(self) -> usize {
        match self {
            DType::F32 | DType::I32 => 4,
            DType::F16 => 2,
            DType::U8 => 1,
        }
    }
    fn name(self) -> &'static str {
        match self {
            DType::F32 => "F32",
            DType::F16 => "F16",
            DType::I32 => "I32",
            DType::U8 => "U8",
        }
    }
    fn from_safetensors(d: Dtype) -> Option<Self> {
        match d {
            Dtype::F32 => Some(DType::F32),
            Dtype::F16 => Some(DType::F16),
            Dtype::I32 => Some(DType::I32),
            Dtype::U8 => Some(DType::U8),
            _ => None,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct TensorSpec {
    pub name: String,
    pub dtype: DType,
    pub shape: Vec<usize>,
}

impl TensorSpec {
    pub fn new(name: impl Into<String>, dtype: DType, shape: &[usize]) -> Self {
        TensorSpec { name: name.into(), dtype, shape: shape.to_vec() }
    }
    pub fn byte_len(&self) -> usize {
        self.shape.iter().product::<usize>() * self.dtype.size()
    }
}

/// Where each tensor lands in the file. Tensors are laid out in the given order; callers put
/// 4-byte types before 2-byte (f16) and u8 ones so every tensor stays aligned to its element size
/// in the mapping.
struct Layout {
    header: Vec<u8>,
    ranges: Vec<Range<usize>>,
    total_len: usize,
}

fn layout(specs: &[TensorSpec], metadata: &BTreeMap<String, String>) -> Layout {
    let mut json = serde_json::Map::new();
    json.insert("__metadata__".into(), serde_json::to_value(metadata).expect("string map"));
    let mut offset = 0usize;
    let mut data_ranges = Vec::with_capacity(specs.len());
    for s in specs {
        let end = offset + s.byte_len();
        json.insert(
            s.name.clone(),
            serde_json::json!({"dtype": s.dtype.name(), "shape": s.shape, "data_offsets": [offset, end]}),
        );
        data_ranges.push(offset..end);
        offset = end;
    }
    let mut text = serde_json::to_vec(&json).expect("json");
    while (text.len() + 8) % 8 != 0 {
        text.push(b' ');
    }
    let mut header = (text.len() as u64).to_le_bytes().to_vec();
    header.extend_from_slice(&text);
    let base = header.len();
    Layout {
        ranges: data_ranges.into_iter().map(|r| r.start + base..r.end + base).collect(),
        total_len: base + offset,
        header,
    }
}

/// Metadata key of the CRC-32 of the whole file (the length, the header with every tensor entry and
/// all metadata, and the data), as 8 hex digits, computed with these 8 digits replaced by
/// [`CHECKSUM_PLACEHOLDER`]: a flipped data byte, two tensor entries swapped or a metadata edit
/// (`unit` relabelled) otherwise loads silently. Checked on every open.
pub const CHECKSUM_KEY: &str = "file_crc32";
/// The key of files written before [`CHECKSUM_KEY`]: a CRC-32 of the tensor data alone. No longer
/// written; still checked on such files, which load with a warning that their header is unverified.
const LEGACY_DATA_CHECKSUM_KEY: &str = "data_crc32";
/// Stands in for the checksum while it is computed (and in a streamed file until `finish`).
const CHECKSUM_PLACEHOLDER: &str = "________";

/// The layout of a file whose metadata holds the checksum placeholder, and where the placeholder's
/// 8 digits sit in the header.
fn sealed_layout(specs: &[TensorSpec], metadata: &BTreeMap<String, String>) -> Result<(Layout, usize)> {
    let mut m = metadata.clone();
    m.insert(CHECKSUM_KEY.into(), CHECKSUM_PLACEHOLDER.into());
    let layout = layout(specs, &m);
    let at = checksum_position(&layout.header)
        .ok_or_else(|| Error::invalid("metadata", CHECKSUM_KEY, "the checksum placeholder is not in the header"))?;
    Ok((layout, at))
}

/// Where the checksum's 8 digits start in a file's `header` (the length and JSON), as sdfm writes
/// it; `None` when the key is not there exactly once in that form. Inside JSON strings every quote
/// is escaped, so the needle can only match the metadata key itself.
fn checksum_position(header: &[u8]) -> Option<usize> {
    let needle = format!("\"{CHECKSUM_KEY}\":\"");
    let mut found = header.windows(needle.len()).enumerate().filter(|(_, w)| *w == needle.as_bytes()).map(|(i, _)| i + needle.len());
    let at = found.next()?;
    (found.next().is_none() && at + CHECKSUM_PLACEHOLDER.len() <= header.len()).then_some(at)
}

/// The CRC-32 of `piece` (which starts at file offset `offset`) with the bytes of `digits` (the
/// checksum's place) read as the placeholder. Pieces' hashers combine in file order into the
/// whole file's ([`crc32fast::Hasher::combine`]), so pieces can be hashed on several threads.
fn hash_piece(piece: &[u8], offset: usize, digits: &Range<usize>) -> crc32fast::Hasher {
    let mut crc = crc32fast::Hasher::new();
    let (lo, hi) = (digits.start.clamp(offset, offset + piece.len()) - offset, digits.end.clamp(offset, offset + piece.len()) - offset);
    crc.update(&piece[..lo]);
    if lo < hi {
        crc.update(&CHECKSUM_PLACEHOLDER.as_bytes()[offset + lo - digits.start..offset + hi - digits.start]);
    }
    crc.update(&piece[hi..]);
    crc
}

/// Pieces this large are hashed in parallel, and hashed while the next one is read.
const CRC_PIECE: usize = 4 << 20;

/// [`CHECKSUM_KEY`]'s value for `bytes` (a whole file) whose digits sit at `digits_at`: its
/// [`CRC_PIECE`]s hashed on rayon's threads, or taken from `raw` (the pieces' plain CRCs, from
/// [`read_hashing`]) where they do not hold the digits.
fn sealed_crc(bytes: &[u8], digits_at: usize, raw: Option<Vec<crc32fast::Hasher>>) -> u32 {
    use rayon::prelude::*;
    let digits = digits_at..digits_at + CHECKSUM_PLACEHOLDER.len();
    let hash = |k: usize, piece: &[u8]| hash_piece(piece, k * CRC_PIECE, &digits);
    let pieces: Vec<crc32fast::Hasher> = match raw {
        Some(raw) => raw
            .into_iter()
            .zip(bytes.chunks(CRC_PIECE))
            .enumerate()
            .map(|(k, (crc, piece))| if k * CRC_PIECE < digits.end && digits.start < k * CRC_PIECE + piece.len() { hash(k, piece) } else { crc })
            .collect(),
        None => bytes.par_chunks(CRC_PIECE).enumerate().map(|(k, piece)| hash(k, piece)).collect(),
    };
    let mut whole = crc32fast::Hasher::new();
    pieces.iter().for_each(|p| whole.combine(p));
    whole.finalize()
}

/// Fills `buf` from `file`, each [`CRC_PIECE`] hashed on rayon's threads while the next is read
/// (so the check adds little beyond the read); the pieces' plain CRCs, in order.
fn read_hashing(file: &mut std::fs::File, buf: &mut [u8]) -> std::io::Result<Vec<crc32fast::Hasher>> {
    let slots: Vec<std::sync::OnceLock<crc32fast::Hasher>> = buf.chunks(CRC_PIECE).map(|_| std::sync::OnceLock::new()).collect();
    let mut read = Ok(());
    rayon::scope(|s| {
        for (piece, slot) in buf.chunks_mut(CRC_PIECE).zip(&slots) {
            if let Err(e) = std::io::Read::read_exact(file, piece) {
                read = Err(e);
                return;
            }
            let piece = &*piece;
            s.spawn(move |_| {
                let mut crc = crc32fast::Hasher::new();
                crc.update(piece);
                let _ = slot.set(crc);
            });
        }
    });
    read?;
    Ok(slots.into_iter().map(|s| s.into_inner().expect("every piece was hashed")).collect())
}

/// Writes a whole tensor file from memory, atomically.
pub fn write_tensor_file(path: &Path, metadata: &BTreeMap<String, String>, tensors: &[(TensorSpec, &[u8])]) -> Result<()> {
    for (spec, bytes) in tensors {
        if spec.byte_len() != bytes.len() {
            return Err(Error::invalid(
                format!("tensor '{}'", spec.name),
                format!("{} bytes", bytes.len()),
                format!("shape {:?} of {:?} needs {} bytes", spec.shape, spec.dtype, spec.byte_len()),
            ));
        }
    }
    let specs: Vec<TensorSpec> = tensors.iter().map(|(s, _)| s.clone()).collect();
    let (mut layout, at) = sealed_layout(&specs, metadata)?;
    let (mut crc, mut offset, digits) = (crc32fast::Hasher::new(), 0, at..at + CHECKSUM_PLACEHOLDER.len());
    for piece in std::iter::once(layout.header.as_slice()).chain(tensors.iter().map(|(_, b)| *b)) {
        crc.combine(&hash_piece(piece, offset, &digits));
        offset += piece.len();
    }
    layout.header[digits].copy_from_slice(format!("{:08x}", crc.finalize()).as_bytes());
    crate::io::write_atomic(path, |w| {
        w.write_all(&layout.header).map_err(|e| Error::io(path, e))?;
        for (_, bytes) in tensors {
            w.write_all(bytes).map_err(|e| Error::io(path, e))?;
        }
        Ok(())
    })
}

/// A tensor file written piece by piece (positional writes into a pre-sized temporary file), then
/// renamed into place by [`StreamingTensorFile::finish`]. Dropped before `finish`, nothing appears.
pub struct StreamingTensorFile {
    path: PathBuf,
    tmp: tempfile::NamedTempFile,
    specs: Vec<TensorSpec>,
    ranges: Vec<Range<usize>>,
    /// Where the checksum placeholder's digits sit in the header, and the file's length.
    checksum_at: usize,
    len: usize,
}

impl StreamingTensorFile {
    pub fn create(path: &Path, specs: Vec<TensorSpec>, metadata: &BTreeMap<String, String>) -> Result<Self> {
        let (layout, checksum_at) = sealed_layout(&specs, metadata)?;
        let tmp = temp_file_for(path)?;
        tmp.as_file().set_len(layout.total_len as u64).map_err(|e| Error::io(path, e))?;
        tmp.as_file().write_all_at(&layout.header, 0).map_err(|e| Error::io(path, e))?;
        Ok(StreamingTensorFile { path: path.to_path_buf(), tmp, specs, ranges: layout.ranges, checksum_at, len: layout.total_len })
    }

    /// Writes `bytes` into tensor `name` starting `byte_offset` bytes into that tensor.
    pub fn write(&self, name: &str, byte_offset: usize, bytes: &[u8]) -> Result<()> {
        let i = self
            .specs
            .iter()
            .position(|s| s.name == name)
            .ok_or_else(|| Error::invalid("tensor", name, "not declared when the file was created"))?;
        let range = &self.ranges[i];
        if byte_offset + bytes.len() > range.len() {
            return Err(Error::invalid(
                format!("tensor '{name}'"),
                format!("bytes {}..{}", byte_offset, byte_offset + bytes.len()),
                format!("the tensor holds {} bytes", range.len()),
            ));
        }
        self.tmp
            .as_file()
            .write_all_at(bytes, (range.start + byte_offset) as u64)
            .map_err(|e| Error::io(&self.path, e))
    }

    /// Reads the file back once for its checksum (written in any order, it is only known now; the
    /// placeholder is still in place), fills it in and renames the file into place.
    pub fn finish(self) -> Result<()> {
        let mut crc = crc32fast::Hasher::new();
        let mut buf = vec![0u8; (8 << 20).min(self.len)];
        let mut at = 0;
        while at < self.len {
            let n = buf.len().min(self.len - at);
            self.tmp.as_file().read_exact_at(&mut buf[..n], at as u64).map_err(|e| Error::io(&self.path, e))?;
            crc.update(&buf[..n]);
            at += n;
        }
        self.tmp.as_file().write_all_at(format!("{:08x}", crc.finalize()).as_bytes(), self.checksum_at as u64).map_err(|e| Error::io(&self.path, e))?;
        commit(self.tmp, &self.path)
    }
}

/// Whether an opened file carried the whole-file checksum.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Seal {
    /// [`CHECKSUM_KEY`] matched every byte of the file.
    Checked,
    /// Written before the checksum (or the key was deleted): loaded with a warning.
    Unverified,
    /// Opened with [`TensorFile::open_foreign`]: not sdfm's file, no checksum expected.
    Foreign,
}

impl Seal {
    /// One line for `sdfm dataset info` and `sdfm model info`.
    pub fn describe(self) -> &'static str {
        match self {
            Seal::Checked => "verified: the whole file matches its checksum",
            Seal::Unverified => "unverified: no whole-file checksum (written before sdfm stored one)",
            Seal::Foreign => "not an sdfm file: no checksum expected",
        }
    }
}

/// Checks `bytes` (a whole file whose header ends at `data_start`) against its checksum; for a
/// file without one, warns that it is unverified (after checking the older data-only CRC if it
/// has that).
/// `raw`: the plain CRCs of its [`CRC_PIECE`]s where the read computed them.
fn check_seal(path: &Path, bytes: &[u8], data_start: usize, metadata: &HashMap<String, String>, raw: Option<Vec<crc32fast::Hasher>>) -> Result<Seal> {
    let corrupt = |message: String| Error::format(path, Some(format!("metadata '{CHECKSUM_KEY}'")), message);
    let Some(want) = metadata.get(CHECKSUM_KEY) else {
        let what = match metadata.get(LEGACY_DATA_CHECKSUM_KEY) {
            Some(want) => {
                let got = format!("{:08x}", crc32fast::hash(&bytes[data_start..]));
                if got != *want {
                    return Err(Error::format(path, Some(format!("metadata '{LEGACY_DATA_CHECKSUM_KEY}'")), format!("the tensor data's CRC-32 is {got}, the header says {want}: the file is corrupt (a changed byte, or truncated and padded)")));
                }
                "its tensor data matches its older data-only checksum; the header and metadata are not checked"
            }
            None => "nothing in it is checked",
        };
        crate::progress::warn(format!("warning: {}: unverified: no '{CHECKSUM_KEY}' checksum (written before sdfm sealed whole files, or the key was removed); {what}", path.display()));
        return Ok(Seal::Unverified);
    };
    let at = checksum_position(&bytes[..data_start])
        .ok_or_else(|| corrupt(format!("is '{want}', but not where sdfm writes it: the header was rewritten by another tool, the file is corrupt")))?;
    let stored = &bytes[at..at + CHECKSUM_PLACEHOLDER.len()];
    if stored != want.as_bytes() || !want.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(corrupt(format!("is '{want}', not 8 hex digits in place: the file is corrupt")));
    }
    let got = format!("{:08x}", sealed_crc(bytes, at, raw));
    if got != *want {
        return Err(corrupt(format!("the file's CRC-32 is {got}, the header says {want}: the file is corrupt (a changed byte in the header, metadata or data, or truncated and padded)")));
    }
    Ok(Seal::Checked)
}

#[derive(Clone, Debug)]
struct Entry {
    dtype: DType,
    shape: Vec<usize>,
    range: Range<usize>,
}

/// Where a tensor file's bytes live.
enum Storage {
    /// Mapped: nothing is read until used, but a file rewritten in place (`cp` over it, not
    /// sdfm's rename) makes a later read of a page past the new end a SIGBUS that kills the
    /// process.
    Mapped(memmap2::Mmap),
    /// Read into memory: immune to what happens to the file afterwards. `u64`s so that every
    /// tensor (8-byte aligned by safetensors) can be viewed as `f32`/`i32` in place.
    Owned { words: Vec<u64>, len: usize },
}

impl Storage {
    fn bytes(&self) -> &[u8] {
        match self {
            Storage::Mapped(map) => map,
            Storage::Owned { words, len } => &bytemuck::cast_slice(words)[..*len],
        }
    }
}

/// A validated tensor file, memory-mapped ([`TensorFile::open`]) or read into memory
/// ([`TensorFile::read`]).
pub struct TensorFile {
    path: PathBuf,
    map: Storage,
    metadata: HashMap<String, String>,
    entries: HashMap<String, Entry>,
    seal: Seal,
}

impl std::fmt::Debug for TensorFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TensorFile").field("path", &self.path).field("tensors", &self.entries.len()).finish()
    }
}

impl TensorFile {
    /// Maps and validates sdfm's tensor file at `path`, checking its whole-file checksum (one read
    /// of every byte, at memory or disk speed); a file without one loads with a warning
    /// ([`crate::progress::warn`]) that names it as unverified.
    pub fn open(path: &Path) -> Result<Self> {
        Self::map(path, true)
    }

    /// [`TensorFile::open`] for a safetensors file written by another tool (VGG-19 weights): no
    /// sdfm checksum is expected or checked.
    pub fn open_foreign(path: &Path) -> Result<Self> {
        Self::map(path, false)
    }

    fn map(path: &Path, sealed: bool) -> Result<Self> {
        // Before the open: opening a FIFO blocks (a model path in a .blend would hang Blender).
        crate::io::regular_file_len(path)?;
        let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        // SAFETY: the mapping is read-only; sdfm replaces files by rename, never in place, so the
        // mapped inode does not change underneath sdfm's own writes (see `Storage::Mapped` for
        // what another program's in-place rewrite does, and `read` for the long runs).
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| Error::io(path, e))?;
        Self::from_storage(path, Storage::Mapped(map), sealed.then_some(None))
    }

    /// Like [`TensorFile::open`], but reads the whole file into memory first, for work that runs
    /// long (training, evaluation) while someone may rewrite the file in place. When the memory
    /// cannot be reserved it maps the file instead, as `open` does. The checksum is checked as by `open`.
    pub fn read(path: &Path) -> Result<Self> {
        let len = crate::io::regular_file_len(path)? as usize;
        let mut words: Vec<u64> = Vec::new();
        if words.try_reserve_exact(len.div_ceil(8)).is_err() {
            return Self::map(path, true);
        }
        words.resize(len.div_ceil(8), 0);
        let mut file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        let raw = read_hashing(&mut file, &mut bytemuck::cast_slice_mut::<u64, u8>(&mut words)[..len]).map_err(|e| Error::io(path, e))?;
        Self::from_storage(path, Storage::Owned { words, len }, Some(Some(raw)))
    }

    /// `sealed`: `None` for a foreign file (nothing checked), else the pieces' CRCs if the read
    /// computed them.
    fn from_storage(path: &Path, map: Storage, sealed: Option<Option<Vec<crc32fast::Hasher>>>) -> Result<Self> {
        let (header_len, meta) = SafeTensors::read_metadata(map.bytes())
            .map_err(|e| Error::format(path, Some("safetensors header".into()), format!("not a valid tensor file: {e}")))?;
        let base = 8 + header_len;
        let mut entries = HashMap::new();
        for (name, info) in meta.tensors() {
            let dtype = DType::from_safetensors(info.dtype).ok_or_else(|| {
                Error::format(path, Some(format!("tensor '{name}'")), format!("unsupported dtype {:?}", info.dtype))
            })?;
            let range = base + info.data_offsets.0..base + info.data_offsets.1;
            entries.insert(name, Entry { dtype, shape: info.shape.clone(), range });
        }
        let metadata = meta.metadata().clone().unwrap_or_default();
        let seal = match sealed {
            Some(raw) => check_seal(path, map.bytes(), base, &metadata, raw)?,
            None => Seal::Foreign,
        };
        Ok(TensorFile { path: path.to_path_buf(), map, metadata, entries, seal })
    }

    /// What the open found of the whole-file checksum (a corrupt file does not open at all).
    pub fn seal(&self) -> Seal {
        self.seal
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Every byte of the file, as read or mapped.
    pub fn whole_file(&self) -> &[u8] {
        self.map.bytes()
    }

    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.entries.keys().map(String::as_str)
    }

    pub fn has(&self, name: &str) -> bool {
        self.entries.contains_key(name)
    }

    pub fn shape(&self, name: &str) -> Option<&[usize]> {
        self.entries.get(name).map(|e| e.shape.as_slice())
    }

    /// The raw metadata string under `key`.
    pub fn metadata(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(String::as_str)
    }

    /// Every metadata entry but the checksums, which a writer computes afresh: what a tool that
    /// rewrites the file's tensors (`io::weights::repack`) carries over.
    pub fn metadata_entries(&self) -> BTreeMap<String, String> {
        self.metadata.iter().filter(|(k, _)| *k != CHECKSUM_KEY && *k != LEGACY_DATA_CHECKSUM_KEY).map(|(k, v)| (k.clone(), v.clone())).collect()
    }

    /// The JSON metadata under `key`, deserialised.
    pub fn metadata_json<T: serde::de::DeserializeOwned>(&self, key: &str) -> Result<T> {
        let text = self
            .metadata(key)
            .ok_or_else(|| Error::format(&self.path, Some("metadata".into()), format!("missing key '{key}' (not an sdfm file?)")))?;
        serde_json::from_str(text).map_err(|e| Error::format(&self.path, Some(format!("metadata '{key}'")), e.to_string()))
    }

    /// The tensor `name` after checking its dtype and shape; `None` in `shape` matches any size.
    fn entry(&self, name: &str, dtype: DType, shape: &[Option<usize>]) -> Result<&Entry> {
        let e = self
            .entries
            .get(name)
            .ok_or_else(|| Error::format(&self.path, Some(format!("tensor '{name}'")), "missing"))?;
        let shape_ok = e.shape.len() == shape.len() && e.shape.iter().zip(shape).all(|(&a, b)| b.is_none_or(|b| a == b));
        if e.dtype != dtype || !shape_ok {
            let want: Vec<String> = shape.iter().map(|d| d.map_or("*".to_string(), |d| d.to_string())).collect();
            return Err(Error::format(
                &self.path,
                Some(format!("tensor '{name}'")),
                format!("is {:?} {:?}, expected {:?} [{}]", e.dtype, e.shape, dtype, want.join(", ")),
            ));
        }
        Ok(e)
    }

    pub fn bytes(&self, name: &str, dtype: DType, shape: &[Option<usize>]) -> Result<&[u8]> {
        let e = self.entry(name, dtype, shape)?;
        Ok(&self.map.bytes()[e.range.clone()])
    }

    pub fn f32s(&self, name: &str, shape: &[Option<usize>]) -> Result<&[f32]> {
        let bytes = self.bytes(name, DType::F32, shape)?;
        bytemuck::try_cast_slice(bytes).map_err(|e| Error::format(&self.path, Some(format!("tensor '{name}'")), format!("misaligned: {e:?}")))
    }

    /// The tensor `name` as f32 values whether it is stored as f32 (borrowed from the mapping) or
    /// as f16 (converted): what network weights are read with.
    pub fn floats(&self, name: &str, shape: &[Option<usize>]) -> Result<std::borrow::Cow<'_, [f32]>> {
        match self.entries.get(name).map(|e| e.dtype) {
            Some(DType::F16) => {
                let bytes = self.bytes(name, DType::F16, shape)?;
                Ok(std::borrow::Cow::Owned(bytes.chunks_exact(2).map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32()).collect()))
            }
            _ => self.f32s(name, shape).map(std::borrow::Cow::Borrowed),
        }
    }

    /// The stored element type of tensor `name`, if the file has it.
    pub fn dtype(&self, name: &str) -> Option<DType> {
        self.entries.get(name).map(|e| e.dtype)
    }

    pub fn i32s(&self, name: &str, shape: &[Option<usize>]) -> Result<&[i32]> {
        let bytes = self.bytes(name, DType::I32, shape)?;
        bytemuck::try_cast_slice(bytes).map_err(|e| Error::format(&self.path, Some(format!("tensor '{name}'")), format!("misaligned: {e:?}")))
    }

    pub fn u8s(&self, name: &str, shape: &[Option<usize>]) -> Result<&[u8]> {
        self.bytes(name, DType::U8, shape)
    }
}

#[cfg(test)]
/// `bytes` (a tensor file) with its JSON metadata under `sdfm` edited and the file resealed;
/// tensors untouched.
pub(crate) fn with_metadata(bytes: &[u8], edit: impl FnOnce(&mut serde_json::Value)) -> Vec<u8> {
    let mut edited = with_header(bytes, |header| {
        let mut meta: serde_json::Value = serde_json::from_str(header["__metadata__"]["sdfm"].as_str().unwrap()).unwrap();
        edit(&mut meta);
        header["__metadata__"]["sdfm"] = meta.to_string().into();
    });
    reseal(&mut edited);
    edited
}

#[cfg(test)]
/// `bytes` (a tensor file) with its JSON header edited and written back as sdfm writes headers
/// (compact, padded to 8 bytes); data untouched, checksum not recomputed.
pub(crate) fn with_header(bytes: &[u8], edit: impl FnOnce(&mut serde_json::Value)) -> Vec<u8> {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    edit(&mut header);
    let mut text = serde_json::to_vec(&header).unwrap();
    while (text.len() + 8) % 8 != 0 {
        text.push(b' ');
    }
    [&(text.len() as u64).to_le_bytes()[..], &text, &bytes[8 + n..]].concat()
}

/// Recomputes the whole-file checksum of `bytes` (a tensor file edited on purpose), so that a
/// test or fuzzer of something else is not refused as corrupt first (a CRC guards against
/// accidents, not forgery). Bytes without the key where sdfm writes it are left as they are.
pub fn reseal(bytes: &mut [u8]) {
    let Some(n) = bytes.get(..8).map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes"))) else { return };
    let header_end = usize::try_from(n).unwrap_or(usize::MAX).saturating_add(8).min(bytes.len());
    if let Some(at) = checksum_position(&bytes[..header_end]) {
        let crc = sealed_crc(bytes, at, None);
        bytes[at..at + CHECKSUM_PLACEHOLDER.len()].copy_from_slice(format!("{crc:08x}").as_bytes());
    }
}

#[cfg(test)]
/// `bytes` (a sealed tensor file) as a file from before the whole-file checksum: the key removed,
/// the data untouched.
pub(crate) fn without_checksum(bytes: &[u8]) -> Vec<u8> {
    with_header(bytes, |h| {
        h["__metadata__"].as_object_mut().unwrap().remove(CHECKSUM_KEY).expect("a sealed file");
    })
}

#[cfg(test)]
/// Test cases shared by every sdfm file type: `sealed` (a valid file's bytes) tampered with in
/// each way the checksum must catch, each named; `metadata_edit` changes one metadata value.
pub(crate) fn tampered(sealed: &[u8], metadata_edit: impl FnOnce(&mut serde_json::Value)) -> Vec<(&'static str, Vec<u8>)> {
    let mut data_flip = sealed.to_vec();
    let last = data_flip.len() - 1;
    data_flip[last] ^= 0x01;
    // Two tensor entries of the header swapped (their names exchanged), lengths unchanged.
    let swapped = with_header(sealed, |h| {
        let obj = h.as_object_mut().unwrap();
        let mut names: Vec<String> = obj.keys().filter(|k| *k != "__metadata__").cloned().collect();
        names.sort_by_key(|n| obj[n]["data_offsets"][1].as_u64());
        let (a, b) = (names[names.len() - 2].clone(), names[names.len() - 1].clone());
        let (ea, eb) = (obj[&a].clone(), obj[&b].clone());
        obj.insert(a, eb);
        obj.insert(b, ea);
    });
    let edited = with_header(sealed, |h| {
        let mut meta: serde_json::Value = serde_json::from_str(h["__metadata__"]["sdfm"].as_str().unwrap()).unwrap();
        metadata_edit(&mut meta);
        h["__metadata__"]["sdfm"] = meta.to_string().into();
    });
    let mut padded = sealed[..sealed.len() - 4].to_vec();
    padded.extend_from_slice(&[0; 4]);
    vec![("a flipped data byte", data_flip), ("two tensor entries swapped", swapped), ("a metadata value changed", edited), ("the last 4 bytes zeroed (truncated and padded)", padded), ("truncated", sealed[..sealed.len() - 4].to_vec())]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta() -> BTreeMap<String, String> {
        BTreeMap::from([("sdfm".to_string(), r#"{"a":1}"#.to_string())])
    }

    #[test]
    fn a_file_read_into_memory_survives_being_rewritten_in_place() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.safetensors");
        let floats: Vec<f32> = (0..4096).map(|i| i as f32).collect();
        write_tensor_file(&path, &meta(), &[(TensorSpec::new("f", DType::F32, &[4096]), bytemuck::cast_slice(&floats))]).unwrap();
        let read = TensorFile::read(&path).unwrap();
        // What `cp other over-this` does: the same inode, truncated, then shorter contents. A
        // mapped file's pages past the new end would now raise SIGBUS on access.
        std::fs::write(&path, b"short").unwrap();
        assert_eq!(read.f32s("f", &[Some(4096)]).unwrap(), &floats[..]);
        assert_eq!(read.seal(), Seal::Checked);
    }

    #[test]
    fn round_trip_in_memory_and_streamed() {
        let dir = tempfile::tempdir().unwrap();
        let floats: Vec<f32> = (0..12).map(|i| i as f32 * 0.5).collect();
        let ints: Vec<i32> = vec![1, -2, 3];
        let bytes: Vec<u8> = vec![7, 8, 9, 10, 11];
        let specs = [
            TensorSpec::new("f", DType::F32, &[4, 3]),
            TensorSpec::new("i", DType::I32, &[3]),
            TensorSpec::new("u", DType::U8, &[5]),
        ];
        let a = dir.path().join("a.safetensors");
        write_tensor_file(
            &a,
            &meta(),
            &[
                (specs[0].clone(), bytemuck::cast_slice(&floats)),
                (specs[1].clone(), bytemuck::cast_slice(&ints)),
                (specs[2].clone(), &bytes),
            ],
        )
        .unwrap();
        let b = dir.path().join("b.safetensors");
        let s = StreamingTensorFile::create(&b, specs.to_vec(), &meta()).unwrap();
        s.write("u", 0, &bytes).unwrap();
        s.write("f", 24, bytemuck::cast_slice(&floats[6..])).unwrap();
        s.write("f", 0, bytemuck::cast_slice(&floats[..6])).unwrap();
        s.write("i", 0, bytemuck::cast_slice(&ints)).unwrap();
        assert!(s.write("i", 8, bytemuck::cast_slice(&ints)).is_err(), "overflowing write accepted");
        s.finish().unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());

        let f = TensorFile::open(&b).unwrap();
        assert_eq!(f.f32s("f", &[Some(4), None]).unwrap(), &floats[..]);
        assert_eq!(f.i32s("i", &[Some(3)]).unwrap(), &ints[..]);
        assert_eq!(f.u8s("u", &[None]).unwrap(), &bytes[..]);
        let err = f.f32s("f", &[Some(3), Some(4)]).unwrap_err().to_string();
        assert!(err.contains("b.safetensors") && err.contains("'f'") && err.contains("[4, 3]"), "{err}");
        assert!(f.f32s("i", &[None]).is_err());
        assert_eq!(f.metadata_json::<serde_json::Value>("sdfm").unwrap()["a"], 1);
    }

    fn two_tensors(dir: &Path) -> PathBuf {
        let floats: Vec<f32> = (0..64).map(|i| i as f32).collect();
        let path = dir.join("a.safetensors");
        let specs = [TensorSpec::new("f", DType::F32, &[32]), TensorSpec::new("g", DType::F32, &[32])];
        write_tensor_file(&path, &meta(), &[(specs[0].clone(), bytemuck::cast_slice(&floats[..32])), (specs[1].clone(), bytemuck::cast_slice(&floats[32..]))]).unwrap();
        path
    }

    #[test]
    fn streamed_and_in_memory_files_are_sealed_alike_and_every_tampering_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let floats: Vec<f32> = (0..64).map(|i| i as f32).collect();
        let a = two_tensors(dir.path());
        let b = dir.path().join("b.safetensors");
        let s = StreamingTensorFile::create(&b, vec![TensorSpec::new("f", DType::F32, &[32]), TensorSpec::new("g", DType::F32, &[32])], &meta()).unwrap();
        s.write("g", 0, bytemuck::cast_slice(&floats[32..])).unwrap();
        s.write("f", 0, bytemuck::cast_slice(&floats[..32])).unwrap();
        s.finish().unwrap();
        let good = std::fs::read(&a).unwrap();
        assert_eq!(good, std::fs::read(&b).unwrap(), "streamed and in-memory files agree, checksum included");
        let (f, warned) = crate::progress::collecting_warnings(|| TensorFile::open(&a).unwrap());
        assert_eq!((f.seal(), warned.len()), (Seal::Checked, 0));
        assert!(f.metadata(LEGACY_DATA_CHECKSUM_KEY).is_none(), "the data-only checksum is no longer written");
        let mut same = good.clone();
        reseal(&mut same);
        assert_eq!(same, good, "resealing a sealed file changes nothing");
        for (case, bytes) in tampered(&good, |m| m["a"] = 2.into()) {
            std::fs::write(&b, &bytes).unwrap();
            for e in [TensorFile::open(&b).unwrap_err(), TensorFile::read(&b).unwrap_err()] {
                let e = e.to_string();
                assert!(e.contains("b.safetensors"), "{case}: {e}");
                if case != "truncated" {
                    assert!(e.contains("'file_crc32'") && e.contains("corrupt") && e.contains("CRC-32 is") && e.contains("the header says"), "{case}: {e}");
                }
            }
            let mut again = bytes.clone();
            reseal(&mut again);
            assert_ne!(again, bytes, "{case}: the tampering changed nothing");
        }
        // The checksum's own digits edited, or moved where sdfm does not write them.
        let digits = checksum_position(&good).unwrap();
        let mut other = good.clone();
        other[digits] = if other[digits] == b'0' { b'1' } else { b'0' };
        std::fs::write(&b, &other).unwrap();
        assert!(TensorFile::open(&b).unwrap_err().to_string().contains("corrupt"));
        std::fs::write(&b, with_header(&good, |h| h["__metadata__"]["file_crc32"] = "nothex!!".into())).unwrap();
        assert!(TensorFile::open(&b).unwrap_err().to_string().contains("not 8 hex digits"));
    }

    #[test]
    fn a_file_without_the_checksum_loads_with_a_warning_naming_it_and_foreign_files_without() {
        let dir = tempfile::tempdir().unwrap();
        let path = two_tensors(dir.path());
        let good = std::fs::read(&path).unwrap();
        let legacy = dir.path().join("legacy.safetensors");
        std::fs::write(&legacy, without_checksum(&good)).unwrap();
        let (f, warned) = crate::progress::collecting_warnings(|| TensorFile::open(&legacy).unwrap());
        assert_eq!(f.seal(), Seal::Unverified);
        assert_eq!(f.f32s("g", &[Some(32)]).unwrap()[0], 32.0);
        assert!(warned.len() == 1 && warned[0].contains("legacy.safetensors") && warned[0].contains("unverified") && warned[0].contains("nothing in it is checked"), "{warned:?}");
        let ((), warned) = crate::progress::collecting_warnings(|| assert_eq!(TensorFile::read(&legacy).unwrap().seal(), Seal::Unverified));
        assert_eq!(warned.len(), 1);
        // Files of the previous version: their data-only CRC is still checked.
        let data_crc = format!("{:08x}", crc32fast::hash(&good[good.len() - 256..]));
        let old = with_header(&without_checksum(&good), |h| h["__metadata__"]["data_crc32"] = data_crc.clone().into());
        std::fs::write(&legacy, &old).unwrap();
        let (f, warned) = crate::progress::collecting_warnings(|| TensorFile::open(&legacy).unwrap());
        assert_eq!(f.seal(), Seal::Unverified);
        assert!(warned[0].contains("the header and metadata are not checked"), "{warned:?}");
        let mut flipped = old.clone();
        *flipped.last_mut().unwrap() ^= 1;
        std::fs::write(&legacy, &flipped).unwrap();
        let e = TensorFile::open(&legacy).unwrap_err().to_string();
        assert!(e.contains("legacy.safetensors") && e.contains("data_crc32") && e.contains("corrupt"), "{e}");
        // Another tool's safetensors file (VGG-19 weights) has no sdfm checksum to miss.
        std::fs::write(&legacy, without_checksum(&good)).unwrap();
        let (f, warned) = crate::progress::collecting_warnings(|| TensorFile::open_foreign(&legacy).unwrap());
        assert_eq!((f.seal(), warned.len()), (Seal::Foreign, 0));
    }

    #[test]
    fn unfinished_stream_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.safetensors");
        let s = StreamingTensorFile::create(&path, vec![TensorSpec::new("f", DType::F32, &[2])], &meta()).unwrap();
        drop(s);
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn truncated_and_garbage_files_are_rejected_with_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.safetensors");
        write_tensor_file(&path, &meta(), &[(TensorSpec::new("f", DType::F32, &[8]), &[0u8; 32])]).unwrap();
        let full = std::fs::read(&path).unwrap();
        std::fs::write(&path, &full[..full.len() - 3]).unwrap();
        let err = TensorFile::open(&path).unwrap_err().to_string();
        assert!(err.contains("t.safetensors"), "{err}");
        std::fs::write(&path, [0xffu8; 64]).unwrap();
        assert!(TensorFile::open(&path).is_err());
        std::fs::write(&path, []).unwrap();
        assert!(TensorFile::open(&path).is_err());
    }
}
