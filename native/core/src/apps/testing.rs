//! A small analytic face rig with the structure the applications rely on (an identity code that
//! a neutral determines, a nonlinear expression code, identity-specific expression shapes) and a
//! dataset drawn from it with projected 68-point landmarks, for the applications' unit tests.

use super::rig::FaceRig;
use crate::dataset::testing::noise;
use crate::dataset::{DatasetHeader, DatasetMeta, DatasetWriter, Sample, Splits, Unit};
use crate::Result;
use std::path::Path;
use tch::{Device, Kind, Tensor};

fn filled(rows: usize, cols: usize, salt: usize, scale: f32) -> Tensor {
    let v: Vec<f32> = (0..rows * cols).map(|i| noise(i, salt) * scale).collect();
    Tensor::from_slice(&v).view([rows as i64, cols as i64])
}

pub struct TestRig {
    pub names: Vec<String>,
    pub reference: Tensor,
    /// (3V, n_id) orthonormal columns times `id_scale`.
    identity_basis: Tensor,
    id_scale: f64,
    exp_in: Tensor,
    exp_basis: Tensor,
    coupling: Tensor,
    pub v: usize,
}

pub const GRID: usize = 18;

impl TestRig {
    pub fn new(expressions: usize) -> Self {
        // Tiny matrices: torch's intra-op threads would only spin against the other tests.
        tch::set_num_threads(1);
        let (n_id, n_exp) = (4usize, 6usize);
        let v = GRID * GRID;
        let reference: Vec<f32> = (0..v)
            .flat_map(|i| {
                let (x, y) = ((i % GRID) as f32 / (GRID - 1) as f32 * 2.0 - 1.0, (i / GRID) as f32 / (GRID - 1) as f32 * 2.0 - 1.0);
                [60.0 * x, 80.0 * y, 30.0 * (1.0 - x * x - 0.5 * y * y)]
            })
            .collect();
        let (q, _) = Tensor::linalg_qr(&filled(3 * v, n_id, 1, 1.0), "reduced");
        TestRig {
            names: (0..expressions).map(|e| format!("expr{e}")).collect(),
            reference: Tensor::from_slice(&reference).view([1, -1]),
            identity_basis: q,
            id_scale: 40.0,
            exp_in: filled(expressions, n_exp, 2, 1.2),
            exp_basis: filled(n_exp, 3 * v, 3, 6.0),
            coupling: filled(n_id, 3 * v, 4, 0.3),
            v,
        }
    }

    /// A neutral of identity code `z_id`.
    pub fn neutral(&self, z_id: &[f32]) -> Vec<f32> {
        let z = Tensor::from_slice(z_id).view([1, -1]);
        let zero = Tensor::zeros([1, self.expression_dim()], (Kind::Float, Device::Cpu));
        crate::tensor_ops::to_host_f32(&self.decode(&z, &zero).unwrap()).unwrap()
    }
}

impl FaceRig for TestRig {
    fn expressions(&self) -> &[String] {
        &self.names
    }
    fn vertex_count(&self) -> usize {
        self.v
    }
    fn unit(&self) -> Unit {
        Unit::Mm
    }
    fn device(&self) -> Device {
        Device::Cpu
    }
    fn identity_dim(&self) -> i64 {
        self.identity_basis.size()[1]
    }
    fn expression_dim(&self) -> i64 {
        self.exp_in.size()[1]
    }
    fn identity_code(&self, neutral: &[f32]) -> Result<Tensor> {
        // decode(z, E_exp(0) = 0) = R + id_scale·Q z, so z = Qᵀ(n − R) / id_scale exactly.
        let n = Tensor::from_slice(neutral).view([1, -1]) - &self.reference;
        Ok(n.matmul(&self.identity_basis).view([-1]) / self.id_scale)
    }
    fn expression_code(&self, b: &Tensor) -> Result<Tensor> {
        Ok(b.matmul(&self.exp_in).tanh())
    }
    fn decode(&self, z_id: &Tensor, z_exp: &Tensor) -> Result<Tensor> {
        let identity = z_id.matmul(&self.identity_basis.tr()) * self.id_scale;
        let expression = z_exp.matmul(&self.exp_basis) * (z_id.matmul(&self.coupling).tanh() + 1.0);
        Ok(identity + expression + &self.reference)
    }
}

/// Vertices standing in for the iBUG 68 landmarks; 36 and 45 (outer eye corners) far apart.
pub fn landmark_vertices(v: usize) -> Vec<u32> {
    let mut lv: Vec<u32> = (0..68).map(|i| ((i * 37 + 11) % v) as u32).collect();
    lv[36] = (GRID * (GRID * 2 / 3) + 2) as u32;
    lv[45] = (GRID * (GRID * 2 / 3) + GRID - 3) as u32;
    lv
}

/// Orthographic pixels of the landmark vertices, with a per-sample image offset and zoom (what
/// normalisation must factor out).
pub fn project(positions: &[f32], lv: &[u32], sample: usize) -> Vec<[f32; 2]> {
    let (dx, dy, zoom) = (320.0 + 40.0 * noise(sample, 7), 240.0 + 30.0 * noise(sample, 8), 3.0 * (1.0 + 0.2 * noise(sample, 9)));
    lv.iter().map(|&i| [dx + zoom * positions[3 * i as usize], dy - zoom * positions[3 * i as usize + 1]]).collect()
}

pub fn subject_code(s: usize) -> Vec<f32> {
    (0..4).map(|k| noise(s, 20 + k)).collect()
}

/// `subjects` identities of `rig`: neutral, each one-hot expression and `mixes` random mixes
/// (a dynamic sequence), with landmarks. The last subject is the test split.
pub fn dataset(path: &Path, rig: &TestRig, subjects: usize, mixes: usize) -> Result<()> {
    let e = rig.names.len();
    let lv = landmark_vertices(rig.v);
    let mut meta = DatasetMeta::new(
        Unit::Mm,
        rig.names.clone(),
        (0..subjects).map(|s| format!("s{s}")).collect(),
        Splits { train: (0..subjects as u32 - 1).collect(), validation: vec![], test: vec![subjects as u32 - 1] },
    );
    meta.sequences = vec!["mixes".into()];
    meta.landmark_layout = Some("ibug68".into());
    let header = DatasetHeader {
        meta,
        reference: bytemuck::cast_slice(&crate::tensor_ops::to_host_f32(&rig.reference)?).to_vec(),
        mean_albedo: None,
        triangles: (0..(GRID - 1) * (GRID - 1))
            .flat_map(|c| {
                let (x, y) = (c % (GRID - 1), c / (GRID - 1));
                let i = (y * GRID + x) as u32;
                [[i, i + 1, i + GRID as u32], [i + 1, i + 1 + GRID as u32, i + GRID as u32]]
            })
            .collect(),
        uvs: vec![],
        triangle_uvs: vec![],
        landmark_vertices: Some(lv.clone()),
        sample_count: subjects * (1 + e + mixes),
        texture_count: 0,
        texture_size: 0,
    };
    let mut w = DatasetWriter::create(path, header)?;
    let mut index = 0;
    for s in 0..subjects {
        let z = Tensor::from_slice(&subject_code(s)).view([1, -1]);
        for k in 0..1 + e + mixes {
            let b: Vec<f32> = match k {
                0 => vec![0.0; e],
                k if k <= e => (0..e).map(|j| if j + 1 == k { 1.0 } else { 0.0 }).collect(),
                _ => (0..e).map(|j| 0.5 + 0.5 * noise(index, 30 + j)).collect(),
            };
            let bt = Tensor::from_slice(&b).view([1, -1]);
            let positions = crate::tensor_ops::to_host_f32(&rig.decode(&z, &rig.expression_code(&bt)?)?)?;
            let landmarks = project(&positions, &lv, index);
            w.push(&Sample {
                subject: s as u32,
                sequence: if k > e { 0 } else { -1 },
                frame: if k > e { (k - e - 1) as i32 } else { -1 },
                blendweights: &b,
                positions: bytemuck::cast_slice(&positions),
                albedo: None,
                linear_fit_residual: 0.0,
                landmarks: Some(&landmarks),
                camera: None,
                texture: None,
            })?;
            index += 1;
        }
    }
    w.finish()
}
