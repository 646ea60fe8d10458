//! What libtorch this process runs on: the facts behind `sdfm doctor` and `sdfm.doctor()`.

use serde::Serialize;

/// The torch version next to the libtorch this crate was linked against (build.rs).
pub const BUILT_TORCH_VERSION: &str = env!("SDFM_BUILT_TORCH_VERSION");
/// The folder holding that libtorch; also an rpath entry of every sdfm artifact.
pub const BUILT_TORCH_LIB: &str = env!("SDFM_BUILT_TORCH_LIB");

pub fn built_with_cuda() -> bool {
    env!("SDFM_BUILT_WITH_CUDA") == "1"
}

#[derive(Debug, Clone, Serialize)]
pub struct Problem {
    pub what: String,
    pub fix: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct RuntimeInfo {
    pub sdfm_version: String,
    pub torch_version: String,
    /// Path of the libtorch_cpu.so mapped into this process (Linux), if found.
    pub libtorch_loaded: Option<String>,
    pub cuda_linked: bool,
    pub cuda_available: bool,
    pub cuda_devices: i64,
    pub auto_device: String,
    pub threads: i32,
    pub problems: Vec<Problem>,
}

/// The path of the libtorch_cpu actually loaded, read from /proc/self/maps.
pub fn loaded_libtorch() -> Option<String> {
    let maps = std::fs::read_to_string("/proc/self/maps").ok()?;
    maps.lines()
        .filter_map(|l| l.split_whitespace().nth(5))
        .find(|p| p.ends_with("libtorch_cpu.so"))
        .map(str::to_string)
}

pub fn info() -> RuntimeInfo {
    let cuda_available = tch::Cuda::is_available();
    let cuda_devices = if cuda_available { tch::Cuda::device_count() } else { 0 };
    let libtorch_loaded = loaded_libtorch();
    let mut problems = Vec::new();
    if let Some(loaded) = &libtorch_loaded {
        if !loaded.starts_with(BUILT_TORCH_LIB) {
            problems.push(Problem {
                what: format!("libtorch loaded from {loaded}, but sdfm was built against {BUILT_TORCH_LIB}"),
                fix: "rebuild in the environment you run in: bash scripts/setup.sh".into(),
            });
        }
    }
    if !built_with_cuda() {
        problems.push(Problem {
            what: "this libtorch has no CUDA libraries; GPUs will not be used".into(),
            fix: "pip install torch==2.15.0 (PyPI's x86_64 build ships CUDA) and rebuild: bash scripts/setup.sh".into(),
        });
    }
    let auto = crate::device::DeviceChoice::Auto
        .resolve()
        .map(crate::device::device_name)
        .unwrap_or_else(|e| e.to_string());
    RuntimeInfo {
        sdfm_version: crate::VERSION.into(),
        torch_version: BUILT_TORCH_VERSION.into(),
        libtorch_loaded,
        cuda_linked: built_with_cuda(),
        cuda_available,
        cuda_devices,
        auto_device: auto,
        threads: tch::get_num_threads(),
        problems,
    }
}
