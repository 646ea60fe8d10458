//! Extra training samples drawn from the built-in database's rig: for each training subject,
//! poses of random expression combinations evaluated by that subject's ground-truth rig, so the
//! network sees combinations of many expressions at once that the stored frames barely hold (the
//! bar's 5,760 dynamic training frames hold 808 poses of three or more expressions above 0.3, 18
//! of five). Only training subjects are drawn; datasets without a rig (captures, imports) train
//! on their own samples alone.

use crate::dataset::Dataset;
use crate::progress::{check, Progress};
use crate::random::{SplitMix64, GOLDEN_GAMMA};
use crate::synth::SynthDatabase;
use crate::Result;

/// A pose activates 1 to this many expressions (uniformly), each at a weight uniform in
/// [`WEIGHT_RANGE`]: singles at intermediate intensities, pairs and sets of three to six, the
/// range an animator's sliders cover (training never sees weights outside [0, 1]).
pub const MAX_ACTIVE: usize = 6;
pub const WEIGHT_RANGE: (f32, f32) = (0.1, 1.0);
/// The poses' memory is capped (geometry and albedo, f32): on a larger mesh fewer poses per
/// subject are drawn, and the log says so.
pub const MAX_BYTES: usize = 2 << 30;

/// Poses for the training subjects, redrawn every epoch (the rig has no end of them, and a
/// draw costs about a sixth of an epoch's steps on the bar: 23,040 poses in 3 s on 2 cores):
/// sample `first + k` of the trainer's numbering is pose `k` of the current epoch's draw.
pub struct RigPoses {
    db: SynthDatabase,
    subjects: Vec<u32>,
    per_subject: usize,
    seed: u64,
    /// The dataset's sample count: pose numbers follow the dataset's samples.
    first: usize,
    reference: Vec<f32>,
    /// The dataset's mean albedo, where the poses carry albedo.
    mean_albedo: Option<Vec<f32>>,
    /// Each subject's neutral albedo delta (V·3, in `subjects`' order), where the poses carry
    /// albedo and the rig gives none: the ICT head's albedo does not change with expression.
    neutral_albedo_deltas: Vec<Vec<f32>>,
    /// The epoch whose poses are held.
    epoch: Option<usize>,
    /// E per pose, in the dataset's expression order (the rig's).
    blendweights: Vec<f32>,
    /// V·3 per pose, against the dataset's reference (as the dataset's own displacements).
    displacements: Vec<f32>,
    /// V·3 per pose, against the dataset's mean albedo; with albedo only.
    albedo_deltas: Vec<f32>,
    v3: usize,
    /// The rig's expressions.
    expressions: usize,
}

/// One pose's blendweights over `e` expressions (the rig's order).
pub fn random_pose(rng: &mut SplitMix64, e: usize) -> Vec<f32> {
    let mut b = vec![0.0f32; e];
    let active = 1 + rng.below(MAX_ACTIVE.min(e));
    let mut chosen = 0;
    while chosen < active {
        let k = rng.below(e);
        if b[k] == 0.0 {
            b[k] = WEIGHT_RANGE.0 + (WEIGHT_RANGE.1 - WEIGHT_RANGE.0) * rng.uniform();
            chosen += 1;
        }
    }
    b
}

impl RigPoses {
    /// `per_subject` poses for each of `subjects` (fewer where [`MAX_BYTES`] says), drawn by
    /// [`Self::draw`]; `Err(why)` when the dataset has no rig this sdfm can rebuild, or its
    /// expressions are not the rig's.
    pub fn new(dataset: &Dataset, subjects: &[u32], per_subject: usize, seed: u64, albedo: bool) -> std::result::Result<RigPoses, String> {
        let db = SynthDatabase::from_dataset(dataset).map_err(|e| format!("no ground-truth rig ({e})"))?;
        if dataset.meta().expressions != db.expression_names() {
            return Err("the dataset's expressions are not the rig's".into());
        }
        let mean_albedo: Option<Vec<f32>> = dataset.mean_albedo().filter(|_| albedo).map(|a| bytemuck::cast_slice(a).to_vec());
        let mut neutral_albedo_deltas = Vec::new();
        if mean_albedo.is_some() && !db.rig_gives_albedo() {
            for &s in subjects {
                let delta = dataset.neutral_of(s).and_then(|i| dataset.albedo_delta(i)).ok_or_else(|| format!("training subject {s} has no neutral with albedo"))?;
                neutral_albedo_deltas.push(bytemuck::cast_slice(delta).to_vec());
            }
        }
        let v3 = dataset.vertex_count() * 3;
        let bytes_per_pose = v3 * 4 * if mean_albedo.is_some() { 2 } else { 1 };
        Ok(RigPoses {
            subjects: subjects.to_vec(),
            per_subject: per_subject.min(MAX_BYTES / (bytes_per_pose * subjects.len().max(1))),
            seed,
            first: dataset.sample_count(),
            reference: bytemuck::cast_slice(dataset.reference()).to_vec(),
            mean_albedo,
            neutral_albedo_deltas,
            epoch: None,
            blendweights: Vec::new(),
            displacements: Vec::new(),
            albedo_deltas: Vec::new(),
            v3,
            expressions: db.expression_names().len(),
            db,
        })
    }

    /// Draws `epoch`'s poses (from (seed, epoch) alone: a resumed run trains on the same ones);
    /// nothing to do when they are held. With `own_stage` the draw is a stage of `progress`
    /// (at the start); inside an epoch it only checks for cancelling.
    pub fn draw(&mut self, epoch: usize, progress: &dyn Progress, own_stage: bool) -> Result<()> {
        if self.epoch == Some(epoch) {
            return Ok(());
        }
        self.epoch = None;
        self.blendweights.clear();
        self.displacements.clear();
        self.albedo_deltas.clear();
        if own_stage {
            progress.start("rig poses", self.subjects.len() as u64);
        }
        let mut rng = SplitMix64((self.seed ^ 0x7269_675f_706f_7365).wrapping_add(epoch as u64).wrapping_mul(GOLDEN_GAMMA | 1));
        for (n, &s) in self.subjects.iter().enumerate() {
            check(progress)?;
            let weights: Vec<f32> = (0..self.per_subject).flat_map(|_| random_pose(&mut rng, self.expressions)).collect();
            let (positions, albedos) = self.db.shapes_of(s as usize, &weights, self.mean_albedo.is_some())?;
            for row in positions.chunks_exact(self.v3) {
                self.displacements.extend(row.iter().zip(&self.reference).map(|(p, r)| p - r));
            }
            match (albedos, &self.mean_albedo) {
                (Some(a), Some(mean)) => {
                    for row in a.chunks_exact(self.v3) {
                        self.albedo_deltas.extend(row.iter().zip(mean).map(|(x, m)| x - m));
                    }
                }
                (None, Some(_)) => {
                    for _ in 0..self.per_subject {
                        self.albedo_deltas.extend_from_slice(&self.neutral_albedo_deltas[n]);
                    }
                }
                _ => {}
            }
            self.blendweights.extend(weights);
            if own_stage {
                progress.advance(1);
            }
        }
        self.epoch = Some(epoch);
        Ok(())
    }

    /// Poses per subject (after the memory cap).
    pub fn per_subject(&self) -> usize {
        self.per_subject
    }
    pub fn len(&self) -> usize {
        self.subjects.len() * self.per_subject
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The poses' sample numbers.
    pub fn samples(&self) -> std::ops::Range<usize> {
        self.first..self.first + self.len()
    }

    /// Sample `i`'s pose in the held draw: its subject, displacement, albedo delta (with albedo)
    /// and blendweights; `None` for a number that is not a pose's, or before the first draw.
    pub fn get(&self, i: usize) -> Option<Pose<'_>> {
        let k = i.checked_sub(self.first).filter(|&k| k < self.len() && self.epoch.is_some())?;
        let (rows, e) = (k * self.v3..(k + 1) * self.v3, self.expressions);
        Some(Pose {
            subject: self.subjects[k / self.per_subject],
            displacement: &self.displacements[rows.clone()],
            albedo_delta: self.mean_albedo.is_some().then(|| &self.albedo_deltas[rows]),
            blendweights: &self.blendweights[k * e..(k + 1) * e],
        })
    }
}

/// One drawn pose, as [`RigPoses::get`] gives it.
pub struct Pose<'a> {
    pub subject: u32,
    pub displacement: &'a [f32],
    pub albedo_delta: Option<&'a [f32]>,
    pub blendweights: &'a [f32],
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_hold_one_to_six_expressions_inside_the_weight_range() {
        let mut rng = SplitMix64(3);
        let mut seen = [0usize; MAX_ACTIVE + 1];
        for _ in 0..2000 {
            let b = random_pose(&mut rng, crate::synth::EXPRESSIONS.len());
            let active: Vec<f32> = b.iter().copied().filter(|&w| w != 0.0).collect();
            assert!((1..=MAX_ACTIVE).contains(&active.len()), "{b:?}");
            assert!(active.iter().all(|w| (WEIGHT_RANGE.0..=WEIGHT_RANGE.1).contains(w)), "{b:?}");
            seen[active.len()] += 1;
        }
        assert!(seen[1..].iter().all(|&c| c > 250), "every count is drawn about equally: {seen:?}");
    }

    #[test]
    fn poses_on_the_ict_head_carry_each_subjects_albedo() {
        use crate::progress::Silent;
        use crate::synth::SynthConfig;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ict.sdfmdata");
        let config = SynthConfig { subjects: 3, seed: 7, dynamic_subjects: 0, texture_size: 0, head: "ict".into(), ..SynthConfig::default() };
        crate::synth::head_database::generate(&config, &path, &Silent).unwrap();
        let d = Dataset::open(&path).unwrap();
        let mut poses = RigPoses::new(&d, &[0, 2], 2, 1, true).unwrap();
        poses.draw(0, &Silent, false).unwrap();
        assert_eq!(poses.len(), 4);
        for (k, subject) in [(0, 0), (3, 2)] {
            let pose = poses.get(poses.samples().start + k).unwrap();
            assert_eq!(pose.subject, subject);
            let neutral: &[f32] = bytemuck::cast_slice(d.albedo_delta(d.neutral_of(subject).unwrap()).unwrap());
            assert_eq!(pose.albedo_delta, Some(neutral), "the ICT head's albedo is its identity's in every expression");
        }
    }
}
