//! `RewardMlp`: the paper's low-dimensional RewardNet (appendix, "Neural architecture parameters
//! (OpenAI Gym Environments)"): RunningNorm → Dense 32, ReLU → Dense 32, ReLU → Dense 1.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig, Relu};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::norm::RunningNorm;

/// Shape of a [`RewardMlp`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardMlpConfig {
    /// Width of the two hidden layers (the paper: 32).
    pub hidden: usize,
}

impl Default for RewardMlpConfig {
    fn default() -> Self {
        Self { hidden: 32 }
    }
}

/// A reward per state vector.
#[derive(Module, Debug)]
pub struct RewardMlp {
    /// Input standardisation.
    pub norm: RunningNorm,
    /// First hidden layer.
    pub fc1: Linear,
    /// Second hidden layer.
    pub fc2: Linear,
    /// Reward output.
    pub out: Linear,
    act: Relu,
}

impl RewardMlp {
    /// A net over `features` inputs (weights drawn lazily from burn's seeded generator; see
    /// [`crate::params::seeded`]).
    pub fn new(features: usize, config: &RewardMlpConfig, device: &Device) -> Self {
        Self {
            norm: RunningNorm::new(features, device),
            fc1: LinearConfig::new(features, config.hidden).init(device),
            fc2: LinearConfig::new(config.hidden, config.hidden).init(device),
            out: LinearConfig::new(config.hidden, 1).init(device),
            act: Relu::new(),
        }
    }

    /// Rewards `[batch]` for states `[batch, features]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<1> {
        let h = self.act.forward(self.fc1.forward(self.norm.forward(x)));
        let h = self.act.forward(self.fc2.forward(h));
        self.out.forward(h).squeeze_dim::<1>(1)
    }
}
