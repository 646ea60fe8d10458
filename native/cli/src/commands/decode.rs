//! `sdfm decode MODEL --weights name=value,… --out mesh.obj`: one face in one expression.

use sdfm::model::FaceModel;
use sdfm::{Error, Result};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    model: PathBuf,
    /// Identity sampled from this seed (a blend of training faces; z_id ~ N(0, I) for older models; default: the mean identity, z_id = 0).
    #[arg(long, conflicts_with = "identity_mesh")]
    identity_seed: Option<u64>,
    /// Identity encoded from this neutral OBJ in the model's topology.
    #[arg(long)]
    identity_mesh: Option<PathBuf>,
    /// Blendweights as name=value pairs, e.g. smile=0.8,jaw_open=0.3 (others 0).
    #[arg(long, value_delimiter = ',')]
    weights: Vec<String>,
    /// The OBJ to write (albedo as vertex colours when the model has it).
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value = "auto")]
    device: String,
}

pub fn run(args: Args) -> Result<()> {
    sdfm::io::overwrite::refuse_overwriting_inputs(&[("model", Some(&args.model)), ("--identity-mesh", args.identity_mesh.as_deref())], &[("--out", Some(&args.out))])?;
    let device = args.device.parse::<sdfm::device::DeviceChoice>()?.resolve()?;
    let model = FaceModel::load(&args.model, device)?;
    let pairs = args
        .weights
        .iter()
        .map(|w| {
            let (name, value) = w.split_once('=').ok_or_else(|| Error::invalid("weights", w, "expected name=value"))?;
            let value: f32 = value.trim().parse().map_err(|_| Error::invalid("weights", w, "the value is not a number"))?;
            Ok((name.trim().to_string(), value))
        })
        .collect::<Result<Vec<_>>>()?;
    let b = model.blendweights_from_names(&pairs)?;
    let z = match (&args.identity_mesh, args.identity_seed) {
        (Some(path), _) => {
            let mesh = sdfm::io::obj::read_obj(path)?;
            let flat: Vec<f32> = mesh.positions.iter().flatten().copied().collect();
            model.encode_identity(&flat, None).map_err(|e| Error::format(path, None, e.to_string()))?
        }
        (None, Some(seed)) => model.sample_identity(seed),
        (None, None) => vec![0.0; model.n_id()],
    };
    let out = model.decode_blendweights(&z, &b)?;
    sdfm::io::obj::write_obj(&args.out, &model.mesh(&out.vertices, out.albedo.as_deref()))?;
    println!("wrote {} ({} vertices)", args.out.display(), model.vertex_count());
    Ok(())
}
