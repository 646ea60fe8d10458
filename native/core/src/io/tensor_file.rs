//! Tensor files: safetensors (arrays) with sdfm's JSON metadata in `__metadata__`. The dataset,
//! the model and the super-resolution weights are all such files. Reading memory-maps the file and
//! validates the header (bounded by the safetensors crate), every tensor's dtype and shape before
//! any data is touched; writing is atomic, either from slices in memory or streamed tensor by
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
    I32,
    U8,
}

impl DType {
    pub fn size(self) -> usize {
        match self {
            DType::F32 | DType::I32 => 4,
            DType::U8 => 1,
        }
    }
    fn name(self) -> &'static str {
        match self {
            DType::F32 => "F32",
            DType::I32 => "I32",
            DType::U8 => "U8",
        }
    }
    fn from_safetensors(d: Dtype) -> Option<Self> {
        match d {
            Dtype::F32 => Some(DType::F32),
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
/// 4-byte types before u8 ones so every f32/i32 tensor stays 4-byte aligned in the mapping.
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

/// Metadata key of the CRC-32 of all tensor data (every byte after the header), as 8 hex digits:
/// a flipped byte in the data otherwise loads silently and changes the output. Files written
/// before it have none and still read ([`TensorFile::verify`] says so).
pub const CHECKSUM_KEY: &str = "data_crc32";
/// Stands in for the checksum in a streamed file's header until `finish` knows it.
const CHECKSUM_PLACEHOLDER: &str = "________";

fn with_checksum(metadata: &BTreeMap<String, String>, crc: &str) -> BTreeMap<String, String> {
    let mut m = metadata.clone();
    m.insert(CHECKSUM_KEY.into(), crc.into());
    m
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
    let mut crc = crc32fast::Hasher::new();
    tensors.iter().for_each(|(_, b)| crc.update(b));
    let layout = layout(&specs, &with_checksum(metadata, &format!("{:08x}", crc.finalize())));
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
    /// Where the checksum placeholder sits in the header, and the data's byte range.
    checksum_at: usize,
    data: Range<usize>,
}

impl StreamingTensorFile {
    pub fn create(path: &Path, specs: Vec<TensorSpec>, metadata: &BTreeMap<String, String>) -> Result<Self> {
        let layout = layout(&specs, &with_checksum(metadata, CHECKSUM_PLACEHOLDER));
        let needle = format!("\"{CHECKSUM_KEY}\":\"{CHECKSUM_PLACEHOLDER}\"");
        let checksum_at = layout.header.windows(needle.len()).position(|w| w == needle.as_bytes()).map(|i| i + needle.len() - 1 - CHECKSUM_PLACEHOLDER.len())
            .ok_or_else(|| Error::invalid("metadata", CHECKSUM_KEY, "the checksum placeholder is not in the header"))?;
        let tmp = temp_file_for(path)?;
        tmp.as_file().set_len(layout.total_len as u64).map_err(|e| Error::io(path, e))?;
        tmp.as_file().write_all_at(&layout.header, 0).map_err(|e| Error::io(path, e))?;
        Ok(StreamingTensorFile { path: path.to_path_buf(), tmp, specs, ranges: layout.ranges, checksum_at, data: layout.header.len()..layout.total_len })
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

    /// Reads the data back once for its checksum (written in any order, it is only known now),
    /// fills it in and renames the file into place.
    pub fn finish(self) -> Result<()> {
        let crc = checksum(|at, buf| self.tmp.as_file().read_exact_at(buf, at as u64), self.data.clone()).map_err(|e| Error::io(&self.path, e))?;
        self.tmp.as_file().write_all_at(format!("{crc:08x}").as_bytes(), self.checksum_at as u64).map_err(|e| Error::io(&self.path, e))?;
        commit(self.tmp, &self.path)
    }
}

/// CRC-32 of `range`, read through `read_at` in 8 MB pieces.
fn checksum(read_at: impl Fn(usize, &mut [u8]) -> std::io::Result<()>, range: Range<usize>) -> std::io::Result<u32> {
    let mut crc = crc32fast::Hasher::new();
    let mut buf = vec![0u8; (8 << 20).min(range.len())];
    let mut at = range.start;
    while at < range.end {
        let n = buf.len().min(range.end - at);
        read_at(at, &mut buf[..n])?;
        crc.update(&buf[..n]);
        at += n;
    }
    Ok(crc.finalize())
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
    /// Where the tensor data starts (after the header).
    data_start: usize,
}

impl std::fmt::Debug for TensorFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TensorFile").field("path", &self.path).field("tensors", &self.entries.len()).finish()
    }
}

impl TensorFile {
    pub fn open(path: &Path) -> Result<Self> {
        // Before the open: opening a FIFO blocks (a model path in a .blend would hang Blender).
        crate::io::regular_file_len(path)?;
        let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        // SAFETY: the mapping is read-only; sdfm replaces files by rename, never in place, so the
        // mapped inode does not change underneath sdfm's own writes (see `Storage::Mapped` for
        // what another program's in-place rewrite does, and `read` for the long runs).
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| Error::io(path, e))?;
        Self::from_storage(path, Storage::Mapped(map))
    }

    /// Like [`TensorFile::open`], but reads the whole file into memory first, for work that runs
    /// long (training, evaluation) while someone may rewrite the file in place. When the memory
    /// cannot be reserved it maps the file instead, as `open` does.
    pub fn read(path: &Path) -> Result<Self> {
        let len = crate::io::regular_file_len(path)? as usize;
        let mut words: Vec<u64> = Vec::new();
        if words.try_reserve_exact(len.div_ceil(8)).is_err() {
            return Self::open(path);
        }
        words.resize(len.div_ceil(8), 0);
        let mut file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        std::io::Read::read_exact(&mut file, &mut bytemuck::cast_slice_mut::<u64, u8>(&mut words)[..len])
            .map_err(|e| Error::io(path, e))?;
        Self::from_storage(path, Storage::Owned { words, len })
    }

    fn from_storage(path: &Path, map: Storage) -> Result<Self> {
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
        Ok(TensorFile { path: path.to_path_buf(), map, metadata, entries, data_start: base })
    }

    /// Checks the tensor data against the header's checksum: `Ok(true)` when it matches,
    /// `Ok(false)` for a file written before checksums, an error naming the file otherwise.
    pub fn verify(&self) -> Result<bool> {
        let Some(want) = self.metadata(CHECKSUM_KEY) else { return Ok(false) };
        let bytes = self.map.bytes();
        let data = &bytes[self.data_start.min(bytes.len())..];
        let got = format!("{:08x}", crc32fast::hash(data));
        if got != want {
            return Err(Error::format(&self.path, Some(format!("metadata '{CHECKSUM_KEY}'")), format!("the tensor data's CRC-32 is {got}, the header says {want}: the file is corrupt (a changed byte, or truncated and padded)")));
        }
        Ok(true)
    }

    pub fn path(&self) -> &Path {
        &self.path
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

    pub fn i32s(&self, name: &str, shape: &[Option<usize>]) -> Result<&[i32]> {
        let bytes = self.bytes(name, DType::I32, shape)?;
        bytemuck::try_cast_slice(bytes).map_err(|e| Error::format(&self.path, Some(format!("tensor '{name}'")), format!("misaligned: {e:?}")))
    }

    pub fn u8s(&self, name: &str, shape: &[Option<usize>]) -> Result<&[u8]> {
        self.bytes(name, DType::U8, shape)
    }
}

#[cfg(test)]
/// `bytes` (a tensor file) with its JSON metadata under `sdfm` edited; tensors untouched.
pub(crate) fn with_metadata(bytes: &[u8], edit: impl FnOnce(&mut serde_json::Value)) -> Vec<u8> {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let mut meta: serde_json::Value = serde_json::from_str(header["__metadata__"]["sdfm"].as_str().unwrap()).unwrap();
    edit(&mut meta);
    header["__metadata__"]["sdfm"] = meta.to_string().into();
    let mut text = serde_json::to_vec(&header).unwrap();
    while (text.len() + 8) % 8 != 0 {
        text.push(b' ');
    }
    [&(text.len() as u64).to_le_bytes()[..], &text, &bytes[8 + n..]].concat()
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
        assert!(read.verify().unwrap());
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

    #[test]
    fn checksums_catch_one_flipped_data_byte_and_old_files_still_read() {
        let dir = tempfile::tempdir().unwrap();
        let floats: Vec<f32> = (0..64).map(|i| i as f32).collect();
        let (a, b) = (dir.path().join("a.safetensors"), dir.path().join("b.safetensors"));
        let spec = TensorSpec::new("f", DType::F32, &[64]);
        write_tensor_file(&a, &meta(), &[(spec.clone(), bytemuck::cast_slice(&floats))]).unwrap();
        let s = StreamingTensorFile::create(&b, vec![spec.clone()], &meta()).unwrap();
        s.write("f", 128, bytemuck::cast_slice(&floats[32..])).unwrap();
        s.write("f", 0, bytemuck::cast_slice(&floats[..32])).unwrap();
        s.finish().unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap(), "streamed and in-memory files agree, checksum included");
        assert!(TensorFile::open(&a).unwrap().verify().unwrap());
        let mut bytes = std::fs::read(&a).unwrap();
        let last = bytes.len() - 3;
        bytes[last] ^= 0x01;
        std::fs::write(&a, &bytes).unwrap();
        let e = TensorFile::open(&a).unwrap().verify().unwrap_err().to_string();
        assert!(e.contains("a.safetensors") && e.contains("data_crc32") && e.contains("corrupt"), "{e}");
        // A file without the key (written before checksums) reads and says it has none.
        let f = TensorFile::open(&b).unwrap();
        let old = dir.path().join("old.safetensors");
        let l = layout(&[spec], &meta());
        std::fs::write(&old, [l.header.as_slice(), f.bytes("f", DType::F32, &[None]).unwrap()].concat()).unwrap();
        let f = TensorFile::open(&old).unwrap();
        assert_eq!(f.f32s("f", &[None]).unwrap(), &floats[..]);
        assert!(!f.verify().unwrap());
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
