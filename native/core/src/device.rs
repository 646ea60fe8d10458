//! `--device auto|cpu|cuda`, resolved in one place.

use crate::{Error, Result};
use std::str::FromStr;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeviceChoice {
    /// CUDA device 0 when libtorch sees one, otherwise the CPU.
    #[default]
    Auto,
    Cpu,
    Cuda,
}

impl FromStr for DeviceChoice {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(Self::Auto),
            "cpu" => Ok(Self::Cpu),
            "cuda" | "gpu" => Ok(Self::Cuda),
            _ => Err(Error::invalid("device", s, "expected auto, cpu or cuda")),
        }
    }
}

impl std::fmt::Display for DeviceChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Auto => "auto",
            Self::Cpu => "cpu",
            Self::Cuda => "cuda",
        })
    }
}

impl DeviceChoice {
    pub fn resolve(self) -> Result<tch::Device> {
        match self {
            Self::Cpu => Ok(tch::Device::Cpu),
            Self::Auto => Ok(if crate::runtime::cuda_available() { tch::Device::Cuda(0) } else { tch::Device::Cpu }),
            Self::Cuda if crate::runtime::cuda_available() => Ok(tch::Device::Cuda(0)),
            Self::Cuda => Err(Error::invalid("device", "cuda", Self::no_cuda_reason())),
        }
    }

    fn no_cuda_reason() -> String {
        let load = crate::runtime::cuda();
        match load.library {
            Some(_) => "PyTorch's CUDA libraries are loaded but see no GPU on this machine; use --device cpu or auto".into(),
            None => format!("{}; for GPUs install PyTorch's NVIDIA packages (pip install torch==2.15.0 with its dependencies)", load.reason),
        }
    }
}

/// Short name for logs and metadata: "cpu" or "cuda:0".
pub fn device_name(device: tch::Device) -> String {
    match device {
        tch::Device::Cpu => "cpu".to_string(),
        tch::Device::Cuda(i) => format!("cuda:{i}"),
        other => format!("{other:?}").to_lowercase(),
    }
}
