//! Static shapes of a set of subjects as one tensor (S, E + 1, 3V): index 0 is each subject's
//! neutral, index e + 1 the static sample whose blendweights are one-hot on expression e.

use crate::dataset::Dataset;
use crate::{Error, Result};
use tch::{Kind, Tensor};

pub struct StaticShapes {
    pub subjects: Vec<u32>,
    /// (S, E + 1, 3V), f64, absolute positions.
    pub data: Tensor,
}

pub fn flat_positions(dataset: &Dataset, sample: usize) -> Vec<f32> {
    dataset.positions(sample).into_iter().flatten().collect()
}

impl StaticShapes {
    pub fn from_dataset(dataset: &Dataset, subjects: &[u32]) -> Result<Self> {
        let e = dataset.expression_count();
        let d = dataset.vertex_count() * 3;
        let mut flat = Vec::with_capacity(subjects.len() * (e + 1) * d);
        for &s in subjects {
            let name = &dataset.meta().subjects[s as usize];
            let neutral = dataset
                .neutral_of(s)
                .ok_or_else(|| Error::format(dataset.path(), Some(format!("subject '{name}'")), "has no neutral (all-zero blendweights) sample"))?;
            flat.extend(flat_positions(dataset, neutral));
            for k in 0..e {
                let i = dataset.one_hot_sample(s, k).ok_or_else(|| {
                    Error::format(dataset.path(), Some(format!("subject '{name}'")), format!("has no static sample of expression '{}'", dataset.meta().expressions[k]))
                })?;
                flat.extend(flat_positions(dataset, i));
            }
        }
        let data = Tensor::from_slice(&flat).to_kind(Kind::Double).view([subjects.len() as i64, e as i64 + 1, d as i64]);
        Ok(StaticShapes { subjects: subjects.to_vec(), data })
    }
}
