//! `RewardMlp`: the paper's low-dimensional RewardNet (appendix, "Neural architecture parameters
//! (OpenAI Gym Environments)"): RunningNorm → Dense 32, ReLU → Dense 32, ReLU → Dense 1, and
//! optionally the authors' output head: a ReLU on the output, then a running normalisation of it
//! ([`MlpOutput::ReluNorm`]).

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

/// What follows the last dense layer of a [`RewardMlp`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MlpOutput {
    /// The dense layer's output as the reward.
    #[default]
    Linear,
    /// The authors' control-task net (PTR_RL, behind Table 3): `RunningNorm(1)(ReLU(out))` — the
    /// appendix table's "Dense FC 32×1, relu", then the output standardised by the pooled
    /// statistics of every output seen in training. Like the input norm the statistics change
    /// only in training, so a saved model's rewards are a fixed function of the state.
    ReluNorm,
}

/// Shape of a [`RewardMlp`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardMlpConfig {
    /// Width of the two hidden layers (the paper: 32).
    pub hidden: usize,
    /// The output head (`linear`, or the authors' `relu-norm`).
    pub output: MlpOutput,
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
        Self { hidden: 32, output: MlpOutput::Linear }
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
    /// Output standardisation of the `relu-norm` head.
    pub out_norm: Option<RunningNorm>,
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
        let out_norm = (config.output == MlpOutput::ReluNorm).then(|| RunningNorm::new(1, device));
        Self { norm, fc1, fc2, out, out_norm, act: Relu::new() }
    }

    /// Rewards `[batch]` for states `[batch, features]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<1> {
        let h = self.act.forward(self.fc1.forward(self.norm.forward(x)));
        let h = self.act.forward(self.fc2.forward(h));
        let r = self.out.forward(h);
        match &self.out_norm {
            Some(norm) => norm.forward(self.act.forward(r)).squeeze_dim::<1>(1),
            None => r.squeeze_dim::<1>(1),
        }
    }
}
