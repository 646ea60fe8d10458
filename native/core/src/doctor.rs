//! `sdfm doctor` and `sdfm.doctor()`: what libtorch, CUDA and device this process has, and what
//! to fix. Above `runtime` (which finds and loads libtorch's parts) and `device` (which picks one).

use crate::device::{device_name, DeviceChoice};
use crate::runtime::{cuda, cuda_available, loaded_libtorch, torch_version_loaded, BUILT_TORCH_LIB, BUILT_TORCH_VERSION};
use serde::Serialize;
use std::path::Path;

#[derive(Debug, Clone, Serialize)]
pub struct Problem {
    pub what: String,
    pub fix: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct RuntimeInfo {
    pub sdfm_version: String,
    /// The torch version sdfm was built against.
    pub torch_version: String,
    /// The torch version next to the libtorch in use (its torch/version.py), if found.
    pub torch_version_loaded: Option<String>,
    /// Path of the libtorch_cpu.so mapped into this process (Linux), if found.
    pub libtorch_loaded: Option<String>,
    /// Path of the libtorch_cuda.so loaded at run time, or None.
    pub cuda_library: Option<String>,
    /// Why libtorch_cuda was or was not loaded.
    pub cuda_reason: String,
    pub cuda_available: bool,
    pub cuda_devices: i64,
    pub auto_device: String,
    pub threads: i32,
    pub problems: Vec<Problem>,
}

/// The report: versions, paths, CUDA, the device `auto` picks, threads, and problems with fixes.
pub fn info() -> RuntimeInfo {
    let load = cuda().clone();
    let cuda_available = cuda_available();
    let cuda_devices = if cuda_available { tch::Cuda::device_count() } else { 0 };
    let libtorch_loaded = loaded_libtorch();
    let torch_version_loaded = torch_version_loaded();
    let mut problems = Vec::new();
    // Only where the build's libtorch exists (a development checkout) is another one a mistake;
    // an installed wheel always runs on the user's own torch, checked by version below.
    if let Some(loaded) = libtorch_loaded.as_ref().filter(|_| Path::new(BUILT_TORCH_LIB).exists()) {
        if !loaded.starts_with(BUILT_TORCH_LIB) {
            problems.push(Problem {
                what: format!("libtorch loaded from {loaded}, but sdfm was built against {BUILT_TORCH_LIB}"),
                fix: "rebuild in the environment you run in: bash scripts/setup.sh".into(),
            });
        }
    }
    if let Some(loaded) = &torch_version_loaded {
        if loaded != BUILT_TORCH_VERSION {
            problems.push(Problem {
                what: format!("PyTorch {loaded} is loaded, but sdfm was built for PyTorch {BUILT_TORCH_VERSION}"),
                fix: format!("python -m pip install torch=={}", BUILT_TORCH_VERSION.split('+').next().unwrap_or(BUILT_TORCH_VERSION)),
            });
        }
    }
    let auto = DeviceChoice::Auto.resolve().map(device_name).unwrap_or_else(|e| e.to_string());
    RuntimeInfo {
        sdfm_version: crate::VERSION.into(),
        torch_version: BUILT_TORCH_VERSION.into(),
        torch_version_loaded,
        libtorch_loaded,
        cuda_library: load.library,
        cuda_reason: load.reason,
        cuda_available,
        cuda_devices,
        auto_device: auto,
        threads: tch::get_num_threads(),
        problems,
    }
}
