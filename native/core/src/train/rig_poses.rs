//! Extra training samples drawn from the built-in database's rig: for each training subject,
//! poses of random expression combinations evaluated by that subject's ground-truth rig, so the
//! network sees combinations of many expressions at once that the stored frames barely hold (the
//! bar's 5,760 dynamic training frames hold 808 poses of three or more expressions above 0.3, 18
//! of five). Only training subjects are drawn; datasets without a rig (captures, imports) train
//! on their own samples alone.

use crate::dataset::Dataset;
use crate::random::{SplitMix64, GOLDEN_GAMMA};
use crate::synth::SynthDatabase;
use crate::Result;
use rayon::prelude::*;
use std::collections::HashSet;

/// A pose activates 1 to this many expressions (uniformly), each at a weight uniform in
/// [`WEIGHT_RANGE`]: singles at intermediate intensities, pairs and sets of three to six, the
/// range an animator's sliders cover (training never sees weights outside [0, 1]).
pub const MAX_ACTIVE: usize = 6;
pub const WEIGHT_RANGE: (f32, f32) = (0.1, 1.0);
/// The evaluated poses held at once (geometry and albedo, f32): the trainer asks for a batch's
/// poses and gets them evaluated with those of the next batches of the epoch's order up to this
/// size, so a subject's rig is built once for many of its poses while memory stays bounded
/// whatever the mesh and the subjects (the whole epoch's draw was 0.83 GB at 3k vertices × 240
/// subjects, and had to drop poses at 26,719 vertices).
pub const CHUNK_BYTES: usize = 256 << 20;

/// Poses for the training subjects, redrawn every epoch (the rig has no end of them): sample
/// `first + k` of the trainer's numbering is pose `k` of the current epoch's draw. The epoch's
/// blendweights are drawn at once from (seed, epoch) alone (E floats a pose); the shapes are
/// evaluated as training reaches them ([`Self::hold`]), each row from its own weights alone, so
/// neither the chunks nor the batch order change a pose.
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
    /// The epoch whose blendweights are drawn.
    epoch: Option<usize>,
    /// E per pose, in the dataset's expression order (the rig's): the whole epoch's.
    blendweights: Vec<f32>,
    /// The evaluated poses (numbers `k`, ascending) and their rows in `displacements` and
    /// `albedo_deltas`.
    held: Vec<usize>,
    /// V·3 per held pose, against the dataset's reference (as the dataset's own displacements).
    displacements: Vec<f32>,
    /// V·3 per held pose, against the dataset's mean albedo; with albedo only.
    albedo_deltas: Vec<f32>,
    /// The most bytes of evaluated poses held ([`CHUNK_BYTES`]; at least a batch's).
    chunk_bytes: usize,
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
    /// `per_subject` poses for each of `subjects`, drawn by [`Self::draw`]; `Err(why)` when the
    /// dataset has no rig this sdfm can rebuild, or its expressions are not the rig's.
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
        Ok(RigPoses {
            subjects: subjects.to_vec(),
            per_subject,
            seed,
            first: dataset.sample_count(),
            reference: bytemuck::cast_slice(dataset.reference()).to_vec(),
            mean_albedo,
            neutral_albedo_deltas,
            epoch: None,
            blendweights: Vec::new(),
            held: Vec::new(),
            displacements: Vec::new(),
            albedo_deltas: Vec::new(),
            chunk_bytes: CHUNK_BYTES,
            v3: dataset.vertex_count() * 3,
            expressions: db.expression_names().len(),
            db,
        })
    }

    /// Draws `epoch`'s blendweights (from (seed, epoch) alone: a resumed run trains on the same
    /// poses) and drops the evaluated poses of another epoch; nothing to do when they are drawn.
    pub fn draw(&mut self, epoch: usize) {
        if self.epoch == Some(epoch) {
            return;
        }
        self.held.clear();
        self.displacements.clear();
        self.albedo_deltas.clear();
        let mut rng = SplitMix64((self.seed ^ 0x7269_675f_706f_7365).wrapping_add(epoch as u64).wrapping_mul(GOLDEN_GAMMA | 1));
        self.blendweights = (0..self.len()).flat_map(|_| random_pose(&mut rng, self.expressions)).collect();
        self.epoch = Some(epoch);
    }

    /// Makes every pose among `needed` (sample numbers; others are skipped) held for
    /// [`Self::get`]. When one is not, the held poses are dropped and `needed`'s are evaluated
    /// with those of `ahead` (the epoch's order from here on), up to [`CHUNK_BYTES`], each
    /// subject's rig built once for its poses in the chunk.
    pub fn hold(&mut self, needed: &[usize], ahead: &[usize]) -> Result<()> {
        let pose = |i: usize| i.checked_sub(self.first).filter(|&k| k < self.len());
        if self.epoch.is_none() || needed.iter().filter_map(|&i| pose(i)).all(|k| self.held.binary_search(&k).is_ok()) {
            return Ok(());
        }
        let most = (self.chunk_bytes / self.bytes_per_pose()).max(needed.len());
        // `needed`'s poses first, then `ahead`'s in order, each once.
        let mut seen = HashSet::new();
        let mut chunk: Vec<usize> = needed.iter().chain(ahead).filter_map(|&i| pose(i)).filter(|&k| seen.insert(k)).take(most).collect();
        chunk.sort_unstable();
        let by_subject: Vec<&[usize]> = chunk.chunk_by(|a, b| a / self.per_subject == b / self.per_subject).collect();
        let e = self.expressions;
        let evaluated: Vec<(Vec<f32>, Option<Vec<f32>>)> = by_subject
            .par_iter()
            .map(|poses| {
                let weights: Vec<f32> = poses.iter().flat_map(|&k| self.blendweights[k * e..(k + 1) * e].iter().copied()).collect();
                self.db.shapes_of(self.subjects[poses[0] / self.per_subject] as usize, &weights, self.mean_albedo.is_some())
            })
            .collect::<Result<_>>()?;
        self.held.clear();
        self.displacements.clear();
        self.albedo_deltas.clear();
        for (poses, (positions, albedos)) in by_subject.iter().zip(evaluated) {
            let n = poses[0] / self.per_subject;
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
                    for _ in 0..poses.len() {
                        self.albedo_deltas.extend_from_slice(&self.neutral_albedo_deltas[n]);
                    }
                }
                _ => {}
            }
            self.held.extend_from_slice(poses);
        }
        Ok(())
    }

    fn bytes_per_pose(&self) -> usize {
        self.v3 * 4 * if self.mean_albedo.is_some() { 2 } else { 1 }
    }

    /// Bytes of the evaluated poses and the epoch's blendweights now held.
    pub fn held_bytes(&self) -> usize {
        (self.displacements.len() + self.albedo_deltas.len() + self.blendweights.len()) * 4
    }

    /// Poses per subject.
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

    /// The subject of sample `i`'s pose; `None` for a number that is not a pose's.
    pub fn subject_of(&self, i: usize) -> Option<u32> {
        let k = i.checked_sub(self.first).filter(|&k| k < self.len())?;
        Some(self.subjects[k / self.per_subject])
    }

    /// Sample `i`'s pose: its subject, displacement, albedo delta (with albedo) and
    /// blendweights; `None` for a number that is not a pose's or a pose not held ([`Self::hold`]).
    pub fn get(&self, i: usize) -> Option<Pose<'_>> {
        let k = i.checked_sub(self.first).filter(|&k| k < self.len() && self.epoch.is_some())?;
        let row = self.held.binary_search(&k).ok()?;
        let (rows, e) = (row * self.v3..(row + 1) * self.v3, self.expressions);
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
        poses.draw(0);
        assert_eq!(poses.len(), 4);
        let all: Vec<usize> = poses.samples().collect();
        poses.hold(&all, &[]).unwrap();
        for (k, subject) in [(0, 0), (3, 2)] {
            let pose = poses.get(poses.samples().start + k).unwrap();
            assert_eq!(pose.subject, subject);
            let neutral: &[f32] = bytemuck::cast_slice(d.albedo_delta(d.neutral_of(subject).unwrap()).unwrap());
            assert_eq!(pose.albedo_delta, Some(neutral), "the ICT head's albedo is its identity's in every expression");
        }
    }

    #[test]
    fn a_pose_is_the_same_whichever_chunk_evaluates_it_and_the_held_memory_stays_within_a_chunk() {
        use crate::progress::Silent;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.sdfmdata");
        let config = crate::synth::SynthConfig { subjects: 6, vertices: 500, texture_size: 0, dynamic_subjects: 0, seed: 3, ..Default::default() };
        crate::synth::generate(&config, &path, &Silent).unwrap();
        let d = Dataset::open(&path).unwrap();
        let subjects = d.meta().splits.train.clone();
        assert!(subjects.len() >= 3 && d.has_albedo());
        // The whole epoch at once, as the poses were before they were streamed.
        let mut whole = RigPoses::new(&d, &subjects, 8, 1, true).unwrap();
        whole.draw(2);
        let all: Vec<usize> = whole.samples().collect();
        whole.hold(&all, &[]).unwrap();
        let rows = |p: &RigPoses, i: usize| {
            let pose = p.get(i).unwrap();
            (pose.subject, pose.displacement.to_vec(), pose.albedo_delta.unwrap().to_vec(), pose.blendweights.to_vec())
        };
        // Streamed in a shuffled order, batches of 2, at most 3 poses held.
        let mut order = all.clone();
        SplitMix64(9).shuffle(&mut order);
        let mut streamed = RigPoses::new(&d, &subjects, 8, 1, true).unwrap();
        streamed.chunk_bytes = 3 * streamed.bytes_per_pose();
        streamed.draw(2);
        let weights_bytes = all.len() * streamed.expressions * 4;
        for (b, batch) in order.chunks(2).enumerate() {
            streamed.hold(batch, &order[b * 2..]).unwrap();
            for &i in batch {
                assert!(rows(&streamed, i) == rows(&whole, i), "pose {i} differs when streamed");
            }
            assert!(streamed.held_bytes() <= streamed.chunk_bytes + weights_bytes, "{} held", streamed.held_bytes());
        }
        // The held bytes follow the chunk, not the subjects × poses × vertices.
        assert!(whole.held_bytes() > 10 * streamed.chunk_bytes);
        let mut fewer = RigPoses::new(&d, &subjects[..1], 8, 1, true).unwrap();
        fewer.chunk_bytes = streamed.chunk_bytes;
        fewer.draw(2);
        let fewer_all: Vec<usize> = fewer.samples().collect();
        fewer.hold(&fewer_all[..2], &fewer_all).unwrap();
        assert_eq!(fewer.held_bytes() - 8 * fewer.expressions * 4, streamed.chunk_bytes);
        // A resumed run draws the same epoch; another epoch draws other poses.
        let mut resumed = RigPoses::new(&d, &subjects, 8, 1, true).unwrap();
        resumed.draw(2);
        resumed.hold(&[all[5]], &[]).unwrap();
        assert!(rows(&resumed, all[5]) == rows(&whole, all[5]));
        resumed.draw(3);
        assert!(resumed.get(all[5]).is_none(), "a new epoch drops the held poses");
        resumed.hold(&[all[5]], &[]).unwrap();
        assert_ne!(rows(&resumed, all[5]).3, rows(&whole, all[5]).3);
    }
}
