//! Albedo training and evaluation pairs: per-vertex albedo beside the ground-truth texture it
//! should become, from memory or from a dataset file.

use super::UvLayout;
use crate::dataset::{Dataset, Split};
use crate::io::image::{from_srgb8, Rgb32Image};
use crate::{Error, Result};

/// Training pairs: per-vertex albedo (the low-resolution input's source) and the ground-truth
/// texture it should become, read on demand so paper-scale textures never all sit in memory.
pub trait AlbedoPairs: Sync {
    fn len(&self) -> usize;
    /// Linear per-vertex albedo of pair `i`, V×3 flattened.
    fn albedo(&self, i: usize) -> Result<Vec<f32>>;
    /// Linear ground-truth texture of pair `i` (square, top row first).
    fn texture(&self, i: usize) -> Result<Rgb32Image>;
}

/// Pairs held in memory (tests, procedural data, Python callers).
pub struct InMemoryPairs {
    pub pairs: Vec<(Vec<f32>, Rgb32Image)>,
}

impl AlbedoPairs for InMemoryPairs {
    fn len(&self) -> usize {
        self.pairs.len()
    }
    fn albedo(&self, i: usize) -> Result<Vec<f32>> {
        Ok(self.pairs[i].0.clone())
    }
    fn texture(&self, i: usize) -> Result<Rgb32Image> {
        Ok(self.pairs[i].1.clone())
    }
}

/// The samples of a dataset file that carry both per-vertex albedo and a texture.
pub struct DatasetPairs<'a> {
    pub dataset: &'a Dataset,
    /// Dataset sample index of each pair.
    pub samples: Vec<usize>,
}

impl<'a> DatasetPairs<'a> {
    /// The pairs reports use: the test subjects', else the validation subjects' (a subset of the
    /// held-out subjects, which are both: docs/CONVENTIONS.md).
    pub fn test_else_validation(dataset: &'a Dataset) -> Result<Self> {
        let test = DatasetPairs::new(dataset, Split::Test)?;
        if test.len() > 0 {
            return Ok(test);
        }
        DatasetPairs::new(dataset, Split::Validation)
    }

    /// The textured samples of `split`.
    pub fn new(dataset: &'a Dataset, split: Split) -> Result<Self> {
        if !dataset.has_albedo() || dataset.texture_size().is_none() {
            return Err(Error::format(dataset.path(), None, "dataset has no per-vertex albedo or no textures: nothing to train the albedo super-resolution on"));
        }
        let samples = dataset.samples_in(split).into_iter().filter(|&i| dataset.texture(i).is_some()).collect();
        Ok(DatasetPairs { dataset, samples })
    }

    /// The template's UV layout.
    pub fn layout(&self) -> Result<UvLayout> {
        dataset_layout(self.dataset)
    }
}

/// The UV layout of a dataset's template, validated.
pub fn dataset_layout(dataset: &Dataset) -> Result<UvLayout> {
    let layout = UvLayout { uvs: dataset.uvs().to_vec(), triangle_uvs: dataset.triangle_uvs().to_vec(), triangles: dataset.triangles().to_vec() };
    layout.validate(dataset.vertex_count()).map_err(|e| Error::format(dataset.path(), Some("UV layout".into()), e.to_string()))?;
    Ok(layout)
}

impl AlbedoPairs for DatasetPairs<'_> {
    fn len(&self) -> usize {
        self.samples.len()
    }
    fn albedo(&self, i: usize) -> Result<Vec<f32>> {
        let s = self.samples[i];
        let a = self.dataset.albedo(s).ok_or_else(|| Error::format(self.dataset.path(), Some(format!("sample {s}")), "no albedo"))?;
        Ok(a.into_iter().flatten().collect())
    }
    fn texture(&self, i: usize) -> Result<Rgb32Image> {
        let s = self.samples[i];
        let t = self.dataset.texture(s).ok_or_else(|| Error::format(self.dataset.path(), Some(format!("sample {s}")), "no texture"))?;
        let k = self.dataset.texture_size().unwrap_or(0);
        from_srgb8(k, k, t)
    }
}
