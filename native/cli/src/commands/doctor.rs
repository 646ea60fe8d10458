use sdfm::Result;

#[derive(clap::Args)]
pub struct Args {
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<()> {
    let info = sdfm::doctor::info();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&info).expect("RuntimeInfo serialises"));
        return Ok(());
    }
    println!("sdfm {}", info.sdfm_version);
    println!("torch {} (linked from {})", info.torch_version, sdfm::runtime::BUILT_TORCH_LIB);
    println!("libtorch loaded: {}", info.libtorch_loaded.as_deref().unwrap_or("unknown"));
    if let Some(loaded) = &info.torch_version_loaded {
        println!("torch in use: {loaded}");
    }
    println!("CUDA: {}", info.cuda_reason);
    println!("CUDA devices: {} (available: {})", info.cuda_devices, info.cuda_available);
    println!("device for --device auto: {}", info.auto_device);
    println!("threads: {}", info.threads);
    if info.problems.is_empty() {
        println!("nothing missing");
    }
    for p in &info.problems {
        println!("missing: {}\n  fix: {}", p.what, p.fix);
    }
    Ok(())
}
