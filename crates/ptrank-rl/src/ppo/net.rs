//! The actor-critic of SB3's `MlpPolicy`: separate tanh MLPs for the policy and the value
//! (64-64 by default), a linear action head (Gaussian means or categorical logits), a linear
//! value head and, for box actions, a state-independent `log σ` initialised to
//! [`crate::ppo::PpoConfig::log_std_init`].
//!
//! Initialisation follows SB3's `ortho_init`: orthogonal weights (burn's `Orthogonal`
//! initializer, PyTorch's algorithm: QR of a Gaussian matrix with the signs of R's diagonal)
//! with gain √2 in the hidden layers, 0.01 in the action head and 1 in the value head, and zero
//! biases. burn stores a layer's weight as `[in, out]`, PyTorch as `[out, in]`; either way the
//! matrix is a uniformly random semi-orthogonal one. Checkpoint keys read `pi.layers.0.weight`,
//! `action_net.bias`, `log_std`.

use burn::module::{Module, Param};
use burn::nn::{Initializer, Linear};
use burn::tensor::{Device, Tensor};
use ptrank_nn::mlp::linear_stack;

use super::distribution::{categorical_entropy, categorical_log_prob, gaussian_entropy, gaussian_log_prob};

/// A stack of `Linear → tanh` layers.
#[derive(Module, Debug)]
pub struct TanhMlp {
    /// The layers, input first.
    pub layers: Vec<Linear>,
}

fn orthogonal_linear(inputs: usize, outputs: usize, gain: f64, device: &Device) -> Linear {
    Linear {
        weight: Initializer::Orthogonal { gain }.init_with([inputs, outputs], Some(inputs), Some(outputs), device),
        bias: Some(Initializer::Zeros.init([outputs], device)),
    }
}

impl TanhMlp {
    fn new(inputs: usize, widths: &[usize], device: &Device) -> Self {
        Self { layers: linear_stack(inputs, widths, |i, o| orthogonal_linear(i, o, std::f64::consts::SQRT_2, device)) }
    }

    /// Features `[batch, last width]` of inputs `[batch, inputs]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.layers.iter().fold(x, |h, layer| layer.forward(h).tanh())
    }
}

/// Policy and value nets.
#[derive(Module, Debug)]
pub struct ActorCritic {
    /// The policy's hidden layers.
    pub pi: TanhMlp,
    /// The value function's hidden layers.
    pub vf: TanhMlp,
    /// Gaussian means or categorical logits.
    pub action_net: Linear,
    /// The value head.
    pub value_net: Linear,
    /// `log σ` per action dimension (box actions only).
    pub log_std: Option<Param<Tensor<1>>>,
}

/// What the nets say about a batch of states, for the PPO loss.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// `V(s)`, `[batch]`.
    pub values: Tensor<1>,
    /// `ln π(a | s)`, `[batch]`.
    pub log_prob: Tensor<1>,
    /// Entropy of `π(· | s)`, `[batch]` (or `[1]` when it is the same for every state).
    pub entropy: Tensor<1>,
}

impl ActorCritic {
    /// Nets for `obs_dim` inputs and `outputs` action-head outputs; `continuous` adds `log σ`.
    /// Weights are drawn lazily from burn's generator: build inside [`ptrank_nn::params::seeded`].
    pub fn new(
        obs_dim: usize,
        outputs: usize,
        continuous: bool,
        policy_layers: &[usize],
        value_layers: &[usize],
        log_std_init: f64,
        device: &Device,
    ) -> Self {
        let pi = TanhMlp::new(obs_dim, policy_layers, device);
        let vf = TanhMlp::new(obs_dim, value_layers, device);
        let pi_out = policy_layers.last().copied().unwrap_or(obs_dim);
        let vf_out = value_layers.last().copied().unwrap_or(obs_dim);
        Self {
            pi,
            vf,
            action_net: orthogonal_linear(pi_out, outputs, 0.01, device),
            value_net: orthogonal_linear(vf_out, 1, 1.0, device),
            log_std: continuous.then(|| Initializer::Constant { value: log_std_init }.init([outputs], device)),
        }
    }

    /// Gaussian means or logits, `[batch, outputs]`.
    pub fn policy_head(&self, obs: Tensor<2>) -> Tensor<2> {
        self.action_net.forward(self.pi.forward(obs))
    }

    /// `V(s)`, `[batch]`.
    pub fn value(&self, obs: Tensor<2>) -> Tensor<1> {
        self.value_net.forward(self.vf.forward(obs)).squeeze_dim::<1>(1)
    }

    /// The policy head and the value side by side, `[batch, outputs + 1]`: what a rollout step
    /// needs, in one read.
    pub fn act_and_value(&self, obs: Tensor<2>) -> Tensor<2> {
        let v = self.value_net.forward(self.vf.forward(obs.clone()));
        Tensor::cat(vec![self.policy_head(obs), v], 1)
    }

    /// Values, log-probabilities and entropies (SB3's `evaluate_actions`). `actions` holds the
    /// sampled vectors (box) or one-hot rows (discrete), `[batch, outputs]`.
    pub fn evaluate(&self, obs: Tensor<2>, actions: Tensor<2>) -> Evaluation {
        let values = self.value(obs.clone());
        let head = self.policy_head(obs);
        match &self.log_std {
            Some(log_std) => Evaluation {
                values,
                log_prob: gaussian_log_prob(head, log_std.val(), actions),
                entropy: gaussian_entropy(log_std.val()),
            },
            None => Evaluation {
                values,
                log_prob: categorical_log_prob(head.clone(), actions),
                entropy: categorical_entropy(head),
            },
        }
    }
}
