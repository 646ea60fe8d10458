//! The slider path of the face model timed at a given vertex count for several widths of the
//! decoder's last layer, beside the floor that width implies (geometry-head bytes ÷ this
//! machine's read bandwidth, measured in the same run). Untrained weights: the time does not
//! depend on their values.

use super::timing::{time, Timing};
use crate::dataset::Unit;
use crate::model::face_model::{Normalisation, Template};
use crate::model::{Config, FaceModel};
use crate::Result;
use serde::Serialize;

#[derive(Clone, Debug, Serialize)]
pub struct DecodeRow {
    pub width: usize,
    /// Bytes of the geometry head's weights (width × 3V f32).
    pub head_bytes: usize,
    /// head_bytes ÷ read bandwidth.
    pub floor_s: f64,
    /// `FaceDecoder::vertices` for one frame (cached identity, geometry only, copied to host).
    pub geometry: Timing,
    /// `decode_blendweights` for one frame (identity part, geometry and albedo).
    pub full: Timing,
}

#[derive(Clone, Debug, Serialize)]
pub struct DecodeReport {
    pub vertices: usize,
    pub expressions: usize,
    pub device: String,
    pub read_bandwidth: f64,
    pub threads: i32,
    pub rows: Vec<DecodeRow>,
}

/// Times the decode for each last-layer width in `widths` (the trunk before it is the default
/// config's, the rest of the defaults too).
pub fn slider_decode(vertices: usize, expressions: usize, widths: &[usize], runs: usize, device: tch::Device) -> Result<DecodeReport> {
    let read_bandwidth = super::bandwidth::read_bandwidth(256, 3);
    let template = Template {
        reference: (0..vertices).map(|i| [i as f32 * 1e-3, 0.0, 0.0]).collect(),
        mean_albedo: Some(vec![[0.5; 3]; vertices]),
        triangles: Vec::new(),
        uvs: Vec::new(),
        triangle_uvs: Vec::new(),
    };
    let names: Vec<String> = (0..expressions).map(|k| format!("e{k}")).collect();
    let mut rows = Vec::new();
    for &width in widths {
        let mut cfg = Config::default();
        let trunk = cfg.architecture.decoder_widths.len() - 1;
        cfg.architecture.decoder_widths[trunk] = width;
        let cfg = crate::settings::Validated::new(cfg)?;
        let model = FaceModel::new(&cfg, names.clone(), Unit::Mm, template.clone(), Normalisation::default(), device)?;
        let z = model.sample_identity(0);
        let face = model.face(&z)?;
        let mut k = 0usize;
        // A different slider value each call, as when dragging.
        let mut weights = move || -> Vec<f32> {
            k += 1;
            (0..expressions).map(|e| if e == k % expressions { (k % 10) as f32 / 10.0 } else { 0.0 }).collect()
        };
        let geometry = time(3, runs, || face.vertices(&weights()).expect("decode"));
        let full = time(2, runs.div_ceil(2), || model.decode_blendweights(&z, &weights()).expect("decode"));
        let head_bytes = width * vertices * 3 * 4;
        rows.push(DecodeRow { width, head_bytes, floor_s: head_bytes as f64 / read_bandwidth, geometry, full });
    }
    Ok(DecodeReport { vertices, expressions, device: crate::device::device_name(device), read_bandwidth, threads: tch::get_num_threads(), rows })
}

#[cfg(test)]
mod tests {
    #[test]
    fn reports_one_row_per_width() {
        let r = super::slider_decode(500, 4, &[16, 32], 2, tch::Device::Cpu).unwrap();
        assert_eq!(r.rows.iter().map(|r| r.width).collect::<Vec<_>>(), vec![16, 32]);
        assert!(r.rows.iter().all(|r| r.geometry.median_s > 0.0 && r.floor_s > 0.0));
    }
}
