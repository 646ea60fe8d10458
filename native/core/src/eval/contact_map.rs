//! A picture of the contact loss's pairs (`sdfm dataset contacts --png`): the dataset's reference
//! face with every vertex in a touching pair drawn red, whole and framed on the pairs, so a reader
//! sees whether the search found the lips and lids or skin that is merely close.

use super::render::{render, save_png, sheet, View};
use crate::dataset::Dataset;
use crate::train::contact::ContactPairs;
use crate::Result;
use std::path::Path;

const SKIN: [f32; 3] = [0.6, 0.6, 0.6];
const TOUCHING: [f32; 3] = [0.8, 0.02, 0.02];

/// Writes the picture to `path` (PNG, two `size`² tiles side by side).
pub fn contact_picture(dataset: &Dataset, pairs: &ContactPairs, path: &Path, size: u32) -> Result<()> {
    let reference: &[f32] = bytemuck::cast_slice(dataset.reference());
    let mut colors = vec![SKIN; dataset.vertex_count()];
    for &i in pairs.first.iter().chain(&pairs.second) {
        colors[i as usize] = TOUCHING;
    }
    let whole = render(reference, dataset.triangles(), Some(&colors), View::fit(reference), size);
    let touching: Vec<f32> = pairs.first.iter().chain(&pairs.second).flat_map(|&i| dataset.reference()[i as usize]).collect();
    let framed = if touching.is_empty() { View::fit(reference) } else { View::fit(&touching) };
    let zoomed = render(reference, dataset.triangles(), Some(&colors), View { half_extent: framed.half_extent * 1.2, ..framed }, size);
    save_png(path, &sheet(&[whole, zoomed], 2))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pairs_are_drawn_red_on_the_face() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.sdfmdata");
        let config = crate::synth::SynthConfig { subjects: 3, vertices: 800, texture_size: 0, dynamic_subjects: 0, ..Default::default() };
        crate::synth::generate(&config, &path, &crate::progress::Silent).unwrap();
        let d = Dataset::open(&path).unwrap();
        let pairs = crate::train::contact::dataset_contact_pairs(&d, &d.samples_in(crate::dataset::Split::Train));
        assert!(!pairs.is_empty());
        let path = dir.path().join("contacts.png");
        contact_picture(&d, &pairs, &path, 128).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (256, 128));
        assert!(img.pixels().any(|p| p[0] > 150 && p[1] < 60), "no red pixel");
    }
}
