//! `RewardMlp`: the paper's low-dimensional RewardNet (appendix, "Neural architecture parameters
//! (OpenAI Gym Environments)"): RunningNorm → Dense 32, ReLU → Dense 32, ReLU → Dense 1.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig, Relu};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::norm::RunningNorm;

/// The layers of an MLP: `Linear` maps `inputs → widths[0] → widths[1] → …`, each made by
/// `layer(inputs, outputs)` in order (so weights are drawn in the same order whatever the
/// initialiser). The one MLP builder of the burn nets: [`RewardMlp`], the PPO actor-critic
/// (orthogonal initialisation) and the adversarial discriminators build their layers with it.
pub fn linear_stack(inputs: usize, widths: &[usize], mut layer: impl FnMut(usize, usize) -> Linear) -> Vec<Linear> {
    let mut prev = inputs;
    widths
        .iter()
        .map(|&w| {
            let l = layer(prev, w);
            prev = w;
            l
        })
        .collect()
}

/// [`linear_stack`]'s layer with burn's default initialisation (PyTorch's `nn.Linear`: Kaiming
/// uniform weights, uniform biases).
pub fn default_linear(device: &Device) -> impl FnMut(usize, usize) -> Linear + '_ {
    move |i, o| LinearConfig::new(i, o).init(device)
}

/// Shape of a [`RewardMlp`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardMlpConfig {
    /// Width of the two hidden layers (the paper: 32).
    pub hidden: usize,
}

impl RewardMlpConfig {
    /// Checks the width.
    pub fn validate(&self) -> ptrank_core::Result<()> {
        if self.hidden == 0 || self.hidden > crate::vae::MAX_WIDTH {
            return Err(ptrank_core::Error::InvalidConfig(format!(
                "[mlp] hidden = {} must be between 1 and {}",
                self.hidden,
                crate::vae::MAX_WIDTH
            )));
        }
        Ok(())
    }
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
        let norm = RunningNorm::new(features, device);
        let mut layers = linear_stack(features, &[config.hidden, config.hidden, 1], default_linear(device)).into_iter();
        let (Some(fc1), Some(fc2), Some(out)) = (layers.next(), layers.next(), layers.next()) else {
            unreachable!("linear_stack makes one layer per width")
        };
        Self { norm, fc1, fc2, out, act: Relu::new() }
    }

    /// Rewards `[batch]` for states `[batch, features]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<1> {
        let h = self.act.forward(self.fc1.forward(self.norm.forward(x)));
        let h = self.act.forward(self.fc2.forward(h));
        self.out.forward(h).squeeze_dim::<1>(1)
    }
}
