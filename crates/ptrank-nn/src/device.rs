//! Where the nets run: burn's `flex` CPU backend, or CUDA when built with the `cuda` feature.
//!
//! burn 0.22 picks the backend from the device at run time. `Device::default()` would prefer
//! CUDA whenever the feature is compiled in, so ptrank always names the device it wants.

use burn::tensor::Device;
use ptrank_core::{Error, Result};
use serde::{Deserialize, Serialize};

/// A compute device, as a user names it (`cpu`, `cuda`, `cuda:1`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Compute {
    /// burn's `flex` CPU backend (threads from rayon's pool; `RAYON_NUM_THREADS` sets them).
    #[default]
    Cpu,
    /// burn's CUDA backend, GPU index (needs the `cuda` feature).
    Cuda(usize),
}

impl Compute {
    /// Parses `cpu`, `cuda` or `cuda:N`.
    pub fn parse(text: &str) -> Result<Self> {
        match text {
            "cpu" => Ok(Compute::Cpu),
            "cuda" => Ok(Compute::Cuda(0)),
            t => t
                .strip_prefix("cuda:")
                .and_then(|i| i.parse().ok())
                .map(Compute::Cuda)
                .ok_or_else(|| Error::InvalidConfig(format!("unknown device `{t}` (expected cpu, cuda or cuda:N)"))),
        }
    }

    /// The burn device for inference.
    pub fn device(self) -> Result<Device> {
        match self {
            Compute::Cpu => Ok(Device::flex()),
            #[cfg(feature = "cuda")]
            Compute::Cuda(i) => Ok(Device::cuda(i)),
            #[cfg(not(feature = "cuda"))]
            Compute::Cuda(_) => {
                Err(Error::InvalidConfig("this build has no CUDA support (rebuild with `--features cuda`)".into()))
            }
        }
    }

    /// The burn device for training (with autodiff).
    pub fn training_device(self) -> Result<Device> {
        Ok(self.device()?.autodiff())
    }
}
