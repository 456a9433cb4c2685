//! One PPO optimiser step on a minibatch (Schulman et al. 2017, *Proximal policy optimization
//! algorithms*, eq. 9 with the clipped surrogate of eq. 7), and the global gradient-norm clip.
//!
//! The loss is SB3's: `−mean(min(r Â, clip(r, 1 ± ε) Â)) + c_v · mean((R − V)²) − c_e · mean(H)`
//! with `r = exp(ln π − ln π_old)`, advantages standardised per minibatch (unbiased std + 1e-8)
//! when asked, no value clipping and no KL early stop (SB3's `clip_range_vf = target_kl = None`).
//!
//! burn's `GradientClipping::Norm` clips each parameter tensor by its own norm; SB3 calls
//! PyTorch's `clip_grad_norm_`, which scales *all* gradients by `min(1, m / (‖g‖ + 1e-6))` with
//! `‖g‖` the L2 norm over every parameter at once. [`clip_global_grad_norm`] does the latter,
//! without reading the norm back: the factor stays a tensor.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};

use super::net::ActorCritic;

/// A minibatch, gathered from the rollout.
#[derive(Debug, Clone)]
pub struct Minibatch {
    /// Normalised observations, row-major `[len, obs_dim]`.
    pub obs: Vec<f32>,
    /// Actions (box) or one-hot rows (discrete), `[len, outputs]`.
    pub actions: Vec<f32>,
    /// `ln π_old(a | s)`.
    pub old_log_prob: Vec<f32>,
    /// Advantages (standardised already when asked).
    pub advantages: Vec<f32>,
    /// Value targets.
    pub returns: Vec<f32>,
}

/// Shapes and coefficients of a step.
#[derive(Debug, Clone, Copy)]
pub struct StepSettings {
    /// Observation length.
    pub obs_dim: usize,
    /// Columns of the action rows (box dimension or number of choices).
    pub outputs: usize,
    /// ε of the clipped ratio.
    pub clip_range: f64,
    /// Entropy weight.
    pub ent_coef: f64,
    /// Value-loss weight.
    pub vf_coef: f64,
    /// Adam's learning rate.
    pub learning_rate: f64,
    /// Bound of the global gradient norm.
    pub max_grad_norm: f64,
}

/// Number of values [`ppo_step`] reports: policy loss, value loss, entropy, approximate KL,
/// clip fraction.
pub const STEP_STATS: usize = 5;

/// One clipped-surrogate step; returns the net and the step's statistics as a `[5]` tensor
/// (detached, still on the device, so the caller can sum them without a read per step).
pub fn ppo_step(
    net: ActorCritic,
    optim: &mut ModuleOptimizer,
    batch: &Minibatch,
    settings: &StepSettings,
    device: &Device,
) -> (ActorCritic, Tensor<1>) {
    let (obs_dim, outputs, weights) = (settings.obs_dim, settings.outputs, settings);
    let len = batch.advantages.len();
    let obs = Tensor::<2>::from_data(TensorData::new(batch.obs.clone(), [len, obs_dim]), device);
    let actions = Tensor::<2>::from_data(TensorData::new(batch.actions.clone(), [len, outputs]), device);
    let vector = |v: &[f32]| Tensor::<1>::from_data(TensorData::new(v.to_vec(), [len]), device);
    let old_log_prob = vector(&batch.old_log_prob);
    let advantages = vector(&batch.advantages);
    let returns = vector(&batch.returns);

    let eval = net.evaluate(obs, actions);
    let log_ratio = eval.log_prob - old_log_prob;
    let ratio = log_ratio.clone().exp();
    let (lo, hi) = (1.0 - weights.clip_range, 1.0 + weights.clip_range);
    let surrogate = (advantages.clone() * ratio.clone()).min_pair(advantages * ratio.clone().clamp(lo, hi));
    let policy_loss = surrogate.mean().neg();
    let value_loss = (returns - eval.values).square().mean();
    let entropy = eval.entropy.mean();
    let loss = policy_loss.clone() + value_loss.clone().mul_scalar(weights.vf_coef)
        - entropy.clone().mul_scalar(weights.ent_coef);

    // SB3's diagnostics: approx KL = mean((r − 1) − ln r) (Schulman's k3 estimator), and the
    // share of ratios outside the clip.
    let ratio = ratio.detach();
    let approx_kl = (ratio.clone().sub_scalar(1.0) - log_ratio.detach()).mean();
    let clipped = ratio.sub_scalar(1.0).abs().greater_elem(weights.clip_range).float().mean();
    let stats = Tensor::cat(vec![policy_loss.detach(), value_loss.detach(), entropy.detach(), approx_kl, clipped], 0);

    let mut grads = GradientsParams::from_grads(loss.backward(), &net);
    clip_global_grad_norm(&net, &mut grads, settings.max_grad_norm);
    let net = optim.step(settings.learning_rate, net, grads);
    (net, stats)
}

struct SquaredNorm<'a> {
    grads: &'a GradientsParams,
    total: Option<Tensor<1>>,
}

impl ModuleVisitor for SquaredNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            let s = g.square().sum();
            self.total = Some(match self.total.take() {
                Some(t) => t + s,
                None => s,
            });
        }
    }
}

struct Scale<'a> {
    grads: &'a mut GradientsParams,
    factor: Tensor<1>,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            let factor = self.factor.clone().reshape([1; D]);
            self.grads.register(param.id, g * factor);
        }
    }
}

/// Scales every gradient of `net` in `grads` by `min(1, max_norm / (‖g‖₂ + 1e-6))`, `‖g‖₂` taken
/// over all of them together (PyTorch's `clip_grad_norm_`).
pub fn clip_global_grad_norm<M: Module>(net: &M, grads: &mut GradientsParams, max_norm: f64) {
    let mut norm = SquaredNorm { grads, total: None };
    net.visit(&mut norm);
    let Some(total) = norm.total else { return };
    let factor = total.sqrt().add_scalar(1e-6).recip().mul_scalar(max_norm).clamp_max(1.0);
    net.visit(&mut Scale { grads, factor });
}
