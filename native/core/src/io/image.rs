//! Images: PNG (8-bit sRGB) and EXR (linear, half or float) to and from linear RGB in memory, and
//! the one place rows flip between UV space (v = 0 at the bottom) and storage (top row first).

use crate::{Error, Result};
use std::io::Cursor;
use std::path::Path;

/// A linear-RGB float image, stored like files store it: row 0 is the top row.
#[derive(Clone, Debug, PartialEq)]
pub struct Rgb32Image {
    pub width: usize,
    pub height: usize,
    /// `height × width × 3` linear RGB values, row-major, top row first.
    pub data: Vec<f32>,
}

impl Rgb32Image {
    pub fn new(width: usize, height: usize) -> Self {
        Rgb32Image { width, height, data: vec![0.0; width * height * 3] }
    }

    pub fn from_data(width: usize, height: usize, data: Vec<f32>) -> Result<Self> {
        if data.len() != width * height * 3 {
            return Err(Error::invalid(
                "image data",
                format!("{} floats", data.len()),
                format!("expected {width}×{height}×3 = {}", width * height * 3),
            ));
        }
        Ok(Rgb32Image { width, height, data })
    }

    pub fn pixel(&self, x: usize, y: usize) -> [f32; 3] {
        let i = (y * self.width + x) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    pub fn set_pixel(&mut self, x: usize, y: usize, rgb: [f32; 3]) {
        let i = (y * self.width + x) * 3;
        self.data[i..i + 3].copy_from_slice(&rgb);
    }

    /// The `w × h` window whose top-left corner is (`x0`, `y0`); must lie inside the image.
    pub fn crop(&self, x0: usize, y0: usize, w: usize, h: usize) -> Result<Self> {
        if x0 + w > self.width || y0 + h > self.height {
            return Err(Error::invalid(
                "crop",
                format!("{w}×{h} at ({x0}, {y0})"),
                format!("outside the {}×{} image", self.width, self.height),
            ));
        }
        let mut out = Rgb32Image::new(w, h);
        for y in 0..h {
            let src = ((y0 + y) * self.width + x0) * 3;
            out.data[y * w * 3..(y + 1) * w * 3].copy_from_slice(&self.data[src..src + w * 3]);
        }
        Ok(out)
    }

    /// Images side by side (same height), left to right.
    pub fn hstack(images: &[&Rgb32Image]) -> Result<Self> {
        let h = images.first().map(|i| i.height).unwrap_or(0);
        if let Some(bad) = images.iter().find(|i| i.height != h) {
            return Err(Error::invalid("hstack height", bad.height, format!("all images must be {h} rows high")));
        }
        let w: usize = images.iter().map(|i| i.width).sum();
        let mut out = Rgb32Image::new(w, h);
        for y in 0..h {
            let mut x0 = 0;
            for img in images {
                let dst = (y * w + x0) * 3;
                out.data[dst..dst + img.width * 3].copy_from_slice(&img.data[y * img.width * 3..(y + 1) * img.width * 3]);
                x0 += img.width;
            }
        }
        Ok(out)
    }
}

/// The storage row holding UV row `v_row` (UV rows counted from the bottom), and back: the flip
/// between UV space (v = 0 at the bottom, OBJ/Blender) and images (top row first). Every
/// conversion between the two goes through here.
pub fn uv_row_to_image_row(v_row: usize, height: usize) -> usize {
    height - 1 - v_row
}

/// The continuous storage y (pixel centres at 0.5, 1.5, …, top row first) of texture coordinate `v`.
pub fn v_to_image_y(v: f32, height: usize) -> f32 {
    (1.0 - v) * height as f32
}

/// sRGB transfer function (IEC 61966-2-1), linear → encoded, for values in [0, 1].
pub fn linear_to_srgb(c: f32) -> f32 {
    let c = c.clamp(0.0, 1.0);
    if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// Inverse of [`linear_to_srgb`].
pub fn srgb_to_linear(c: f32) -> f32 {
    let c = c.clamp(0.0, 1.0);
    if c <= 0.040_45 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// [`srgb_to_linear`] per channel: mesh files' per-vertex colours (OBJ `v x y z r g b`, PLY
/// red/green/blue) are sRGB-encoded like PNGs.
pub fn srgb_to_linear3(c: [f32; 3]) -> [f32; 3] {
    c.map(srgb_to_linear)
}

/// [`linear_to_srgb`] per channel.
pub fn linear_to_srgb3(c: [f32; 3]) -> [f32; 3] {
    c.map(linear_to_srgb)
}

/// Linear → sRGB 8-bit, rounded.
pub fn linear_to_srgb8(c: f32) -> u8 {
    (linear_to_srgb(c) * 255.0).round() as u8
}

/// sRGB 8-bit → linear, through a table (the decode runs per texel of 1024² textures).
pub fn srgb8_to_linear(c: u8) -> f32 {
    static TABLE: std::sync::OnceLock<[f32; 256]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| std::array::from_fn(|i| srgb_to_linear(i as f32 / 255.0)))[c as usize]
}

/// `image` as sRGB 8-bit bytes (H×W×3, top row first).
pub fn to_srgb8(image: &Rgb32Image) -> Vec<u8> {
    image.data.iter().map(|&c| linear_to_srgb8(c)).collect()
}

/// sRGB 8-bit bytes (H×W×3, top row first) as a linear image.
pub fn from_srgb8(width: usize, height: usize, bytes: &[u8]) -> Result<Rgb32Image> {
    if bytes.len() != width * height * 3 {
        return Err(Error::invalid("sRGB bytes", bytes.len(), format!("expected {width}×{height}×3")));
    }
    Rgb32Image::from_data(width, height, bytes.iter().map(|&b| srgb8_to_linear(b)).collect())
}

/// Writes `image` (linear) as an 8-bit sRGB PNG.
pub fn write_png(path: &Path, image: &Rgb32Image) -> Result<()> {
    write_png_srgb8(path, image.width, image.height, &to_srgb8(image))
}

/// Writes 8-bit sRGB bytes (H×W×3, top row first) as a PNG, as they are.
pub fn write_png_srgb8(path: &Path, width: usize, height: usize, bytes: &[u8]) -> Result<()> {
    use image::ImageEncoder;
    if bytes.len() != width * height * 3 {
        return Err(Error::invalid("sRGB bytes", bytes.len(), format!("expected {width}×{height}×3 for {}", path.display())));
    }
    write_atomic_encoded(path, |w| {
        image::codecs::png::PngEncoder::new(w)
            .write_image(bytes, width as u32, height as u32, image::ExtendedColorType::Rgb8)
            .map_err(|e| Error::format(path, None, format!("PNG encoding: {e}")))
    })
}

/// The largest image the readers decode (8192² pixels: 805 MB as linear RGB floats): a header
/// may claim any size, and neither decoder bounds what it allocates from it on its own terms.
pub const MAX_IMAGE_PIXELS: usize = 8192 * 8192;

/// Rejects a header's claimed size before anything is allocated for it.
fn check_size(path: &Path, width: usize, height: usize) -> Result<()> {
    if width.checked_mul(height).is_none_or(|n| n > MAX_IMAGE_PIXELS) {
        return Err(Error::format(path, None, format!("image of {width}×{height} pixels: more than the {MAX_IMAGE_PIXELS} pixels sdfm reads")));
    }
    Ok(())
}

fn decode_png(path: &Path) -> Result<image::DynamicImage> {
    use image::ImageDecoder;
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let bad = |e: image::ImageError| Error::format(path, None, format!("not a readable PNG: {e}"));
    let decoder = image::ImageReader::with_format(Cursor::new(bytes), image::ImageFormat::Png).into_decoder().map_err(bad)?;
    let (w, h) = decoder.dimensions();
    check_size(path, w as usize, h as usize)?;
    image::DynamicImage::from_decoder(decoder).map_err(bad)
}

fn is_8bit(decoded: &image::DynamicImage) -> bool {
    use image::DynamicImage::*;
    matches!(decoded, ImageRgb8(_) | ImageRgba8(_) | ImageLuma8(_) | ImageLumaA8(_))
}

fn png_linear(decoded: &image::DynamicImage, srgb8: Option<&[u8]>) -> Result<Rgb32Image> {
    let (w, h) = (decoded.width() as usize, decoded.height() as usize);
    let data = match srgb8 {
        Some(bytes) if is_8bit(decoded) => bytes.iter().map(|&c| srgb8_to_linear(c)).collect(),
        _ if is_8bit(decoded) => decoded.to_rgb8().into_raw().into_iter().map(srgb8_to_linear).collect(),
        _ => decoded.to_rgb16().into_raw().into_iter().map(|c| srgb_to_linear(c as f32 / 65535.0)).collect(),
    };
    Rgb32Image::from_data(w, h, data)
}

/// Reads a PNG (assumed sRGB, as PNGs without colour metadata are) into linear RGB; 16-bit and
/// alpha channels are accepted (alpha is dropped).
pub fn read_png(path: &Path) -> Result<Rgb32Image> {
    png_linear(&decode_png(path)?, None)
}

/// [`read_png`] plus the file's pixels as 8-bit sRGB bytes (H×W×3, top row first; 16-bit files
/// rounded to 8 bits), for storing a texture as it was given.
pub fn read_png_with_srgb8(path: &Path) -> Result<(Rgb32Image, Vec<u8>)> {
    let decoded = decode_png(path)?;
    let srgb8 = decoded.to_rgb8().into_raw();
    Ok((png_linear(&decoded, Some(&srgb8))?, srgb8))
}

/// Width and height of a PNG from its header, without decoding the pixels.
pub fn png_dimensions(path: &Path) -> Result<(usize, usize)> {
    let reader = image::ImageReader::with_format(std::io::BufReader::new(std::fs::File::open(path).map_err(|e| Error::io(path, e))?), image::ImageFormat::Png);
    let (w, h) = reader.into_dimensions().map_err(|e| Error::format(path, None, format!("not a readable PNG: {e}")))?;
    Ok((w as usize, h as usize))
}

/// Sample type of an EXR file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ExrPrecision {
    #[default]
    Half,
    Float,
}

impl std::str::FromStr for ExrPrecision {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "half" | "f16" => Ok(Self::Half),
            "float" | "f32" => Ok(Self::Float),
            _ => Err(Error::invalid("EXR precision", s, "expected half or float")),
        }
    }
}

/// Writes `image` as a linear RGB OpenEXR file (values as they are, no transfer function).
pub fn write_exr(path: &Path, image: &Rgb32Image, precision: ExrPrecision) -> Result<()> {
    use exr::prelude::*;
    let (w, h) = (image.width, image.height);
    let px = |p: Vec2<usize>| image.pixel(p.0, p.1);
    let mut buf = Cursor::new(Vec::new());
    let result = match precision {
        ExrPrecision::Half => Image::from_channels(
            (w, h),
            SpecificChannels::rgb(|p: Vec2<usize>| {
                let [r, g, b] = px(p);
                (f16::from_f32(r), f16::from_f32(g), f16::from_f32(b))
            }),
        )
        .write()
        .to_buffered(&mut buf),
        ExrPrecision::Float => Image::from_channels(
            (w, h),
            SpecificChannels::rgb(|p: Vec2<usize>| {
                let [r, g, b] = px(p);
                (r, g, b)
            }),
        )
        .write()
        .to_buffered(&mut buf),
    };
    result.map_err(|e| crate::Error::format(path, None, format!("EXR encoding: {e}")))?;
    crate::io::write_atomic_bytes(path, buf.get_ref())
}

/// The largest magnitude an EXR sample may have (10⁴): every image sdfm reads is a linear colour
/// texture (albedo in [0, 1], a lit or HDR texture a few times above it), so 10 000× white leaves
/// headroom; a value beyond (3e38) is a corrupt or hostile file, and overflows to inf in the
/// first squared difference.
pub const EXR_VALUE_BOUND: f32 = 1e4;

/// Refuses an offset table whose chunks overlap or leave the file (every row pointing at one
/// block, say): the `exr` crate seeks to each offset and reads whatever is there, even pedantic
/// (which only bounds offsets), so such a file decoded as one row repeated, or a mosaic of blocks.
/// `table_start`: the byte after the headers. Deep files (which sdfm does not read) are left to
/// the decoder's error.
fn check_offset_table(path: &Path, bytes: &[u8], meta: &exr::meta::MetaData, table_start: usize) -> Result<()> {
    if meta.requirements.has_deep_data {
        return Ok(());
    }
    let chunks: usize = meta.headers.iter().map(|h| h.chunk_count).sum();
    let table_end = chunks.checked_mul(8).and_then(|n| n.checked_add(table_start)).filter(|&e| e <= bytes.len());
    let Some(table_end) = table_end else {
        return Err(Error::format(path, Some("offset table".into()), format!("{chunks} chunks do not fit in the file's {} bytes", bytes.len())));
    };
    let u64_at = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().expect("8 bytes"));
    // (offset, part, chunk within the part); sorted by offset, each must end before the next starts.
    let mut entries = Vec::with_capacity(chunks);
    let mut at = table_start;
    for (part, header) in meta.headers.iter().enumerate() {
        for chunk in 0..header.chunk_count {
            entries.push((u64_at(at), part, chunk));
            at += 8;
        }
    }
    entries.sort_unstable();
    let multipart = meta.requirements.has_multiple_layers;
    let entry = |(_, part, chunk): (u64, usize, usize)| if multipart { format!("part {part} chunk {chunk}") } else { format!("chunk {chunk}") };
    let at_entry = |e: (u64, usize, usize)| Some(format!("offset table, {}", entry(e)));
    for (k, &e) in entries.iter().enumerate() {
        let offset = e.0;
        let tiled = matches!(meta.headers[e.1].blocks, exr::meta::BlockDescription::Tiles(_));
        // The chunk's leader: part number (multi-part), tile coordinates and levels or the first
        // row, then the data's byte count.
        let leader = if multipart { 4 } else { 0 } + if tiled { 16 } else { 4 } + 4;
        let leader_end = usize::try_from(offset).ok().filter(|&o| o >= table_end).and_then(|o| o.checked_add(leader)).filter(|&end| end <= bytes.len());
        let Some(leader_end) = leader_end else {
            return Err(Error::format(path, at_entry(e), format!("offset {offset} is outside the chunk data (bytes {table_end} to {})", bytes.len())));
        };
        let size = i32::from_le_bytes(bytes[leader_end - 4..leader_end].try_into().expect("4 bytes"));
        let end = leader_end as u64 + size.max(0) as u64;
        let next = entries.get(k + 1).map_or(bytes.len() as u64, |n| n.0);
        if size < 0 || end > next {
            let what = match entries.get(k + 1) {
                Some(&n) if n.0 == offset => format!("points at the same byte {offset} as {}", entry(n)),
                Some(&n) if end > n.0 => format!("at byte {offset}, {size} bytes long, overlaps {} at byte {}", entry(n), n.0),
                _ => format!("at byte {offset} claims {size} bytes, past the file's end at {}", bytes.len()),
            };
            return Err(Error::format(path, at_entry(e), what));
        }
    }
    Ok(())
}

/// The first sample beyond ±[`EXR_VALUE_BOUND`] or not finite, as an error naming the pixel.
fn check_exr_values(path: &Path, image: &Rgb32Image) -> Result<()> {
    match image.data.iter().position(|v| !(v.abs() <= EXR_VALUE_BOUND)) {
        None => Ok(()),
        Some(k) => {
            let (pixel, channel) = (k / 3, ["R", "G", "B"][k % 3]);
            let v = image.data[k];
            let why = if v.is_finite() { format!("is beyond ±{EXR_VALUE_BOUND:e}, the bound for a linear colour") } else { "is not finite".to_string() };
            Err(Error::format(path, Some(format!("pixel ({}, {}) {channel}", pixel % image.width.max(1), pixel / image.width.max(1))), format!("value {v:e} {why}")))
        }
    }
}

/// Reads the first RGB layer of an OpenEXR file as linear RGB (half, float or uint samples);
/// an offset table whose chunks overlap, and a sample that is not finite or beyond
/// ±[`EXR_VALUE_BOUND`], are errors naming the file and the chunk or pixel.
pub fn read_exr(path: &Path) -> Result<Rgb32Image> {
    use exr::prelude::*;
    let bytes = std::fs::read(path).map_err(|e| crate::Error::io(path, e))?;
    let bad = |e: exr::error::Error| crate::Error::format(path, None, format!("not a readable RGB EXR: {e}"));
    let mut headers = Cursor::new(&bytes[..]);
    let meta = exr::meta::MetaData::read_from_buffered(&mut headers, false).map_err(bad)?;
    for header in meta.headers.iter() {
        check_size(path, header.layer_size.width(), header.layer_size.height())?;
    }
    // The reader stops right after the headers' last null byte: the offset table starts there.
    check_offset_table(path, &bytes, &meta, headers.position() as usize)?;
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .rgb_channels(
            |res: Vec2<usize>, _: &RgbChannels| Rgb32Image::new(res.width(), res.height()),
            |img: &mut Rgb32Image, p: Vec2<usize>, (r, g, b): (f32, f32, f32)| img.set_pixel(p.0, p.1, [r, g, b]),
        )
        .first_valid_layer()
        .all_attributes()
        .from_buffered(Cursor::new(bytes))
        .map_err(bad)?;
    let pixels = image.layer_data.channel_data.pixels;
    check_exr_values(path, &pixels)?;
    Ok(pixels)
}

/// Writes `image` by its extension: `.png` (sRGB 8-bit) or `.exr` (linear, `precision`).
pub fn write_image(path: &Path, image: &Rgb32Image, precision: ExrPrecision) -> Result<()> {
    match extension(path).as_str() {
        "png" => write_png(path, image),
        "exr" => write_exr(path, image, precision),
        other => Err(Error::invalid("image extension", other, format!("{}: expected .png or .exr", path.display()))),
    }
}

/// Reads a `.png` or `.exr` by its extension, into linear RGB.
pub fn read_image(path: &Path) -> Result<Rgb32Image> {
    match extension(path).as_str() {
        "png" => read_png(path),
        "exr" => read_exr(path),
        other => Err(Error::invalid("image extension", other, format!("{}: expected .png or .exr", path.display()))),
    }
}

fn extension(path: &Path) -> String {
    path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase()
}

fn write_atomic_encoded(path: &Path, encode: impl FnOnce(&mut Vec<u8>) -> Result<()>) -> Result<()> {
    let mut buf = Vec::new();
    encode(&mut buf)?;
    crate::io::write_atomic_bytes(path, &buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(w: usize, h: usize) -> Rgb32Image {
        let mut img = Rgb32Image::new(w, h);
        for y in 0..h {
            for x in 0..w {
                img.set_pixel(x, y, [x as f32 / (w - 1) as f32, y as f32 / (h - 1) as f32, 0.18]);
            }
        }
        img
    }

    #[test]
    fn srgb_round_trip_and_known_values() {
        assert!((linear_to_srgb(0.18) - 0.4614).abs() < 1e-3, "mid grey encodes to ~0.46");
        for i in 0..=255u8 {
            assert_eq!(linear_to_srgb8(srgb8_to_linear(i)), i);
        }
        for i in 0..=100 {
            let c = i as f32 / 100.0;
            assert!((linear_to_srgb(srgb_to_linear(c)) - c).abs() < 1e-5);
        }
        assert!((srgb_to_linear(0.5) - 0.21404).abs() < 1e-4);
        assert_eq!(srgb_to_linear3([0.5, 0.0, 1.0]), [srgb_to_linear(0.5), 0.0, 1.0]);
    }

    #[test]
    fn png_stores_srgb_encoded_values() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("g.png");
        let img = gradient(17, 9);
        write_png(&path, &img).unwrap();
        // The raw file bytes are sRGB-encoded: linear 0.18 is stored as 118, not 46.
        let raw = image::open(&path).unwrap().to_rgb8();
        assert_eq!(raw.get_pixel(0, 0).0[2], 118);
        assert_eq!(raw.get_pixel(16, 0).0[0], 255);
        let back = read_png(&path).unwrap();
        assert_eq!((back.width, back.height), (17, 9));
        for (a, b) in img.data.iter().zip(&back.data) {
            // 8-bit sRGB quantisation: at most half a step in encoded space.
            assert!((linear_to_srgb(*a) - linear_to_srgb(*b)).abs() <= 0.5 / 255.0 + 1e-6);
        }
    }

    #[test]
    fn exr_stores_linear_values_in_half_and_float() {
        let dir = tempfile::tempdir().unwrap();
        let img = gradient(13, 7);
        let f = dir.path().join("f.exr");
        write_exr(&f, &img, ExrPrecision::Float).unwrap();
        assert_eq!(read_exr(&f).unwrap(), img, "float EXR round-trips exactly");
        let h = dir.path().join("h.exr");
        write_image(&h, &img, ExrPrecision::Half).unwrap();
        let back = read_image(&h).unwrap();
        // Linear (no transfer function): 0.18 stays 0.18 up to half precision.
        assert!((back.pixel(3, 2)[2] - 0.18).abs() < 1e-3);
        for (a, b) in img.data.iter().zip(&back.data) {
            assert!((a - b).abs() <= 1e-3 * a.abs().max(1e-2));
        }
        assert!(std::fs::metadata(&h).unwrap().len() < std::fs::metadata(&f).unwrap().len());
    }

    #[test]
    fn rows_flip_between_uv_and_storage() {
        assert_eq!(uv_row_to_image_row(0, 8), 7);
        assert_eq!(uv_row_to_image_row(7, 8), 0);
        assert_eq!(v_to_image_y(1.0, 8), 0.0);
        assert_eq!(v_to_image_y(0.0, 8), 8.0);
    }

    #[test]
    fn bad_inputs_name_the_problem() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.png");
        std::fs::write(&p, b"not a png").unwrap();
        assert!(read_png(&p).unwrap_err().to_string().contains("x.png"));
        assert!(write_image(&dir.path().join("x.bmp"), &gradient(2, 2), ExrPrecision::Half).unwrap_err().to_string().contains("bmp"));
        assert!(Rgb32Image::from_data(2, 2, vec![0.0; 5]).is_err());
    }
}
