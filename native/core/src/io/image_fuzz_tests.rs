//! Hostile PNG and EXR files: truncations, byte flips (raw, and with the PNG chunk CRC fixed so
//! they reach the decoder), header fields set to any value (PNG IHDR width/height/depth/colour
//! type, chunk lengths; EXR data and display windows, offset tables) and NaN pixels must give an
//! error naming the file or an image of the size it claims — never a panic, never an allocation
//! sized by an unchecked header field. PROPTEST_CASES raises the case count (scripts/fuzz.sh).

use super::image::*;
use proptest::prelude::*;

fn cases(default: u32) -> ProptestConfig {
    ProptestConfig { cases: std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(default), ..ProptestConfig::default() }
}

fn gradient(w: usize, h: usize) -> Rgb32Image {
    let mut img = Rgb32Image::new(w, h);
    for y in 0..h {
        for x in 0..w {
            img.set_pixel(x, y, [x as f32 / w as f32, y as f32 / h as f32, 0.18]);
        }
    }
    img
}

/// Valid files to mutate: 8-bit RGB, 16-bit RGBA and grey PNGs; half and float EXRs.
fn valid(kind: usize) -> (Vec<u8>, &'static str) {
    let dir = tempfile::tempdir().unwrap();
    let img = gradient(9, 7);
    let p = |name: &str| dir.path().join(name);
    match kind % 5 {
        0 => {
            write_png(&p("a.png"), &img).unwrap();
            (std::fs::read(p("a.png")).unwrap(), "png")
        }
        1 | 2 => {
            use image::ImageEncoder;
            let mut out = Vec::new();
            let enc = image::codecs::png::PngEncoder::new(&mut out);
            if kind % 5 == 1 {
                let px: Vec<u8> = (0..9 * 7 * 8).map(|i| (i * 37 % 251) as u8).collect();
                enc.write_image(&px, 9, 7, image::ExtendedColorType::Rgba16).unwrap();
            } else {
                let px: Vec<u8> = (0..9 * 7).map(|i| (i * 11 % 256) as u8).collect();
                enc.write_image(&px, 9, 7, image::ExtendedColorType::L8).unwrap();
            }
            (out, "png")
        }
        k => {
            let precision = if k == 3 { ExrPrecision::Half } else { ExrPrecision::Float };
            write_exr(&p("a.exr"), &img, precision).unwrap();
            (std::fs::read(p("a.exr")).unwrap(), "exr")
        }
    }
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
        }
    }
    !c
}

/// PNG chunks as (offset of the length field, data length), stopping at anything malformed.
fn png_chunks(b: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 12 <= b.len() {
        let len = u32::from_be_bytes(b[at..at + 4].try_into().unwrap()) as usize;
        if at + 12 + len > b.len() {
            break;
        }
        out.push((at, len));
        at += 12 + len;
    }
    out
}

/// Recomputes the CRC of the chunk at `at`, so a mutation inside it reaches the decoder.
fn fix_crc(b: &mut [u8], at: usize, len: usize) {
    let crc = crc32(&b[at + 4..at + 8 + len]);
    b[at + 8 + len..at + 12 + len].copy_from_slice(&crc.to_be_bytes());
}

/// The offset of the 16-byte box2i value of EXR attribute `name`, if present.
fn exr_box(b: &[u8], name: &[u8]) -> Option<usize> {
    let key = [name, b"\0box2i\0"].concat();
    b.windows(key.len()).position(|w| w == key).map(|i| i + key.len() + 4).filter(|&i| i + 16 <= b.len())
}

#[derive(Clone, Debug)]
enum Mutation {
    Truncate(prop::sample::Index),
    Flips(Vec<(prop::sample::Index, u8)>),
    /// PNG: flips inside one chunk, CRC fixed. EXR: flips in the header's first 400 bytes.
    FlipsInChunk(prop::sample::Index, Vec<(prop::sample::Index, u8)>),
    /// PNG: IHDR width, height, bit depth, colour type, interlace. EXR: data/display window.
    Header(u32, u32, u8, u8, u8, bool),
    /// PNG: a chunk's length field. EXR: a u64 of the offset table (just after the header).
    Length(prop::sample::Index, u64),
    /// Float EXR: pixels set to NaN / ±inf (PNG: left as it is).
    NonFinite(Vec<prop::sample::Index>, u8),
}

fn size_value() -> impl Strategy<Value = u32> {
    prop_oneof![0u32..64, Just(u32::MAX), Just(1 << 31), Just(65_536), Just(100_000), any::<u32>()]
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let flips = || proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8);
    prop_oneof![
        any::<prop::sample::Index>().prop_map(Mutation::Truncate),
        flips().prop_map(Mutation::Flips),
        (any::<prop::sample::Index>(), flips()).prop_map(|(c, f)| Mutation::FlipsInChunk(c, f)),
        (size_value(), size_value(), prop_oneof![Just(8u8), Just(16), Just(1), Just(4), any::<u8>()], prop_oneof![Just(2u8), Just(6), Just(0), Just(3), any::<u8>()], 0u8..3, any::<bool>())
            .prop_map(|(w, h, d, c, i, disp)| Mutation::Header(w, h, d, c, i, disp)),
        (any::<prop::sample::Index>(), prop_oneof![any::<u64>(), Just(u64::MAX), Just(u32::MAX as u64 + 1), 0u64..4096]).prop_map(|(i, v)| Mutation::Length(i, v)),
        (proptest::collection::vec(any::<prop::sample::Index>(), 1..6), 0u8..3).prop_map(|(at, k)| Mutation::NonFinite(at, k)),
    ]
}

fn mutate(mut b: Vec<u8>, ext: &str, m: &Mutation) -> Vec<u8> {
    let png = ext == "png";
    match m {
        Mutation::Truncate(cut) => b.truncate(cut.index(b.len())),
        Mutation::Flips(flips) => flips.iter().for_each(|(at, v)| {
            let i = at.index(b.len());
            b[i] = *v;
        }),
        Mutation::FlipsInChunk(chunk, flips) => {
            if png {
                let chunks = png_chunks(&b);
                let (at, len) = chunks[chunk.index(chunks.len())];
                for (i, v) in flips {
                    if len > 0 {
                        b[at + 8 + i.index(len)] = *v;
                    }
                }
                fix_crc(&mut b, at, len);
            } else {
                let n = b.len().min(400);
                flips.iter().for_each(|(at, v)| b[at.index(n)] = *v);
            }
        }
        Mutation::Header(w, h, depth, colour, interlace, display) => {
            if png {
                b[16..20].copy_from_slice(&w.to_be_bytes());
                b[20..24].copy_from_slice(&h.to_be_bytes());
                b[24] = *depth;
                b[25] = *colour;
                b[28] = *interlace;
                fix_crc(&mut b, 8, 13);
            } else if let Some(at) = exr_box(&b, if *display { b"displayWindow" } else { b"dataWindow" }) {
                // xmin ymin xmax ymax: a window from a small origin to any corner, or anywhere.
                let vals = [(*depth as i32) - 128, (*colour as i32) - 128, *w as i32, *h as i32];
                for (k, v) in vals.iter().enumerate() {
                    b[at + 4 * k..at + 4 * k + 4].copy_from_slice(&v.to_le_bytes());
                }
            }
        }
        Mutation::Length(which, v) => {
            if png {
                let chunks = png_chunks(&b);
                let (at, _) = chunks[which.index(chunks.len())];
                b[at..at + 4].copy_from_slice(&(*v as u32).to_be_bytes());
            } else if let Some(end) = b.windows(2).rposition(|w| w == [0, 0]).filter(|_| b.len() > 16) {
                // Somewhere in the offset table or the chunks that follow the header.
                let at = (end + 8 * which.index(4)).min(b.len() - 8);
                b[at..at + 8].copy_from_slice(&v.to_le_bytes());
            }
        }
        Mutation::NonFinite(at, k) => {
            if !png && b.len() > 64 {
                let v = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY][*k as usize % 3];
                for a in at {
                    // Pixels are at the end of the file; float and half NaN bit patterns.
                    let i = b.len() - 4 - a.index(b.len() / 3).min(b.len() - 4);
                    b[i..i + 4].copy_from_slice(&v.to_le_bytes());
                    b[i..i + 2].copy_from_slice(&[0x00, 0x7e]);
                }
            }
        }
    }
    b
}

/// Reads `bytes` as an image file: an error naming the file, or an image as large as it says.
fn exercise(bytes: &[u8], ext: &str) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("fuzzed.{ext}"));
    std::fs::write(&path, bytes).unwrap();
    match read_image(&path) {
        Err(e) => assert!(e.to_string().contains("fuzzed."), "error does not name the file: {e}"),
        Ok(img) => {
            assert_eq!(img.data.len(), img.width * img.height * 3);
            assert!(img.width * img.height <= MAX_IMAGE_PIXELS);
            let _ = to_srgb8(&img);
        }
    }
    if ext == "png" {
        if let Ok((img, srgb8)) = read_png_with_srgb8(&path) {
            assert_eq!(srgb8.len(), img.data.len());
        }
        let _ = png_dimensions(&path);
    }
}

proptest! {
    #![proptest_config(cases(256))]

    #[test]
    fn mutated_png_and_exr_files_never_panic(kind in 0usize..5, m in mutation()) {
        let (bytes, ext) = valid(kind);
        exercise(&mutate(bytes, ext, &m), ext);
    }

    #[test]
    fn random_bytes_as_png_and_exr(bytes in proptest::collection::vec(any::<u8>(), 0..256), exr in any::<bool>()) {
        // Behind a real signature, so the decoders look past the first bytes.
        let (magic, ext): (&[u8], _) = if exr { (&[0x76, 0x2f, 0x31, 0x01, 2, 0, 0, 0], "exr") } else { (b"\x89PNG\r\n\x1a\n", "png") };
        exercise(&[magic, &bytes].concat(), ext);
    }
}

#[test]
fn huge_header_sizes_are_rejected_before_decoding() {
    for kind in [0, 3, 4] {
        let (bytes, ext) = valid(kind);
        let m = Mutation::Header(1 << 20, 1 << 20, if ext == "png" { 8 } else { 128 }, if ext == "png" { 2 } else { 128 }, 0, false);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(format!("huge.{ext}"));
        std::fs::write(&path, mutate(bytes, ext, &m)).unwrap();
        let e = read_image(&path).unwrap_err().to_string();
        assert!(e.contains("huge.") && e.contains("pixels"), "{e}");
    }
}

/// A valid float EXR of `img`, with where its offset table starts and how many chunks it has.
fn exr_with_table(img: &Rgb32Image) -> (Vec<u8>, usize, usize) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.exr");
    write_exr(&p, img, ExrPrecision::Float).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    let mut c = std::io::Cursor::new(&bytes[..]);
    let meta = exr::meta::MetaData::read_from_buffered(&mut c, false).unwrap();
    (bytes.clone(), c.position() as usize, meta.headers[0].chunk_count)
}

fn exr_error(bytes: &[u8]) -> String {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("crafted.exr");
    std::fs::write(&path, bytes).unwrap();
    read_exr(&path).unwrap_err().to_string()
}

/// Issue 37: an offset table whose entries repeat or overlap (every row pointing at one block
/// decoded as that row repeated) is refused naming the chunks; a table out of order is legal.
#[test]
fn exr_offset_tables_that_overlap_are_refused() {
    let img = gradient(9, 256);
    let (good, table, chunks) = exr_with_table(&img);
    assert!(chunks > 2, "{chunks} chunks");
    let offset = |b: &[u8], k: usize| u64::from_le_bytes(b[table + 8 * k..table + 8 * k + 8].try_into().unwrap());
    let set = |b: &mut Vec<u8>, k: usize, v: u64| b[table + 8 * k..table + 8 * k + 8].copy_from_slice(&v.to_le_bytes());
    let first = offset(&good, 0);
    assert_eq!(first as usize, table + 8 * chunks, "the table ends where the first chunk starts");

    let mut one_block = good.clone();
    (1..chunks).for_each(|k| set(&mut one_block, k, first));
    let e = exr_error(&one_block);
    assert!(e.contains("crafted.exr") && e.contains("offset table, chunk 0") && e.contains(&format!("points at the same byte {first} as chunk 1")), "{e}");

    let mut overlapping = good.clone();
    set(&mut overlapping, 1, offset(&good, 1) - 1);
    let e = exr_error(&overlapping);
    assert!(e.contains("offset table, chunk 0") && e.contains("overlaps chunk 1"), "{e}");

    let mut outside = good.clone();
    set(&mut outside, 2, good.len() as u64 + 10);
    let e = exr_error(&outside);
    assert!(e.contains("offset table, chunk 2") && e.contains("outside the chunk data"), "{e}");

    // Chunks in the file in another order than rows (a line order the format allows): read.
    let mut swapped = good.clone();
    let [a, b, c] = [0, 1, 2].map(|k| offset(&good, k) as usize);
    let (chunk0, chunk1) = (good[a..b].to_vec(), good[b..c].to_vec());
    swapped[a..a + chunk1.len()].copy_from_slice(&chunk1);
    swapped[a + chunk1.len()..c].copy_from_slice(&chunk0);
    set(&mut swapped, 1, a as u64);
    set(&mut swapped, 0, (a + chunk1.len()) as u64);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("swapped.exr");
    std::fs::write(&path, &swapped).unwrap();
    assert_eq!(read_exr(&path).unwrap(), img);
}

/// Issue 37: samples that are not finite or beyond ±EXR_VALUE_BOUND (3e38: finite but absurd)
/// are refused naming the pixel, channel and value; a bright HDR value within it reads.
#[test]
fn exr_values_beyond_the_bound_or_not_finite_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("values.exr");
    for (v, says) in [(3e38f32, "(pixel (4, 2) G): value 3e38 is beyond ±1e4"), (-2e4, "value -2e4 is beyond"), (f32::NAN, "value NaN is not finite"), (f32::INFINITY, "value inf is not finite")] {
        let mut img = gradient(9, 7);
        img.set_pixel(4, 2, [0.5, v, 0.5]);
        write_exr(&path, &img, ExrPrecision::Float).unwrap();
        let e = read_exr(&path).unwrap_err().to_string();
        assert!(e.contains("values.exr") && e.contains(says), "{v}: {e}");
    }
    let mut img = gradient(9, 7);
    img.set_pixel(1, 1, [EXR_VALUE_BOUND, 16.0, -0.01]);
    write_exr(&path, &img, ExrPrecision::Float).unwrap();
    assert_eq!(read_exr(&path).unwrap(), img);
}
