//! What PPO trains on besides the env's reward: a [`RolloutReward`] sees each rollout's
//! transitions once, before the update, and returns one reward per transition. A state reward
//! model ([`StateReward`]), a running-normalised one ([`NormalizedReward`]) and the adversarial
//! imitation learners (GAIL and AIRL, which also train their discriminator on each rollout) are
//! rollout rewards.

use ndarray::ArrayView2;
use ptrank_core::{Error, Result, RewardModel};
use serde::{Deserialize, Serialize};

use super::Ppo;
use super::normalize::RunningMeanStd;

/// One rollout's transitions, env-major (entry `env * n_steps + t`).
#[derive(Debug, Clone, Copy)]
pub struct Transitions<'a> {
    /// Length of an observation.
    pub obs_dim: usize,
    /// Width of an action row: the box's dimension, or the number of choices (one-hot).
    pub action_dim: usize,
    /// Raw (not normalised) observations `s_t` the actions were chosen on, `[n, obs_dim]`.
    pub obs: &'a [f32],
    /// Actions as sent to the env: box values clipped to the bounds, or one-hot choices,
    /// `[n, action_dim]`.
    pub actions: &'a [f32],
    /// Raw observations `s_{t+1}` after each step (the final one when an episode ended).
    pub next_obs: &'a [f32],
    /// The episode ended at this step (terminated or truncated).
    pub dones: &'a [bool],
    /// The episode ended in a terminal state (a time limit is not one).
    pub terminated: &'a [bool],
    /// The env's true rewards.
    pub env_rewards: &'a [f64],
}

impl Transitions<'_> {
    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.dones.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.dones.is_empty()
    }
}

/// A reward for PPO computed per rollout (see the module docs).
pub trait RolloutReward {
    /// One finite reward per transition of `transitions`. `agent` is the policy that collected
    /// them, before this rollout's update (AIRL needs its log-probabilities).
    fn rewards(&mut self, agent: &Ppo, transitions: &Transitions<'_>) -> Result<Vec<f64>>;
}

/// Which state of a transition `(s_t, a_t, s_{t+1})` a state reward scores. The type's default
/// is [`Ppo::learn`](super::Ppo::learn)'s `s_{t+1}`; `ptrank train-policy` and the control study
/// default to `s_t` (their `PolicyConfig`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum RewardTiming {
    /// `r_t = R(s_t)`, the state the action was chosen in: what imitation's
    /// `RewardVecEnvWrapper` gives a state-only reward net (the PTR authors' Table 3 runs).
    #[serde(rename = "s_t")]
    State,
    /// `r_t = R(s_{t+1})`, the state the action led to (for the last step of an episode its
    /// final observation): the reward credits the action that reached the state.
    #[default]
    #[serde(rename = "s_next")]
    NextState,
}

impl RewardTiming {
    /// The observations scored.
    fn scored<'a>(self, t: &Transitions<'a>) -> &'a [f32] {
        match self {
            RewardTiming::State => t.obs,
            RewardTiming::NextState => t.next_obs,
        }
    }
}

/// A state reward model as a rollout reward: `r_t = model(s_{t+1})` or `model(s_t)` by
/// `timing`, one batch per rollout.
pub struct StateReward<'a> {
    /// The reward model.
    pub model: &'a dyn RewardModel,
    /// Which state it scores.
    pub timing: RewardTiming,
}

impl<'a> StateReward<'a> {
    /// `model` scoring the states `timing` names.
    pub fn new(model: &'a dyn RewardModel, timing: RewardTiming) -> Self {
        Self { model, timing }
    }
}

impl RolloutReward for StateReward<'_> {
    fn rewards(&mut self, _agent: &Ppo, t: &Transitions<'_>) -> Result<Vec<f64>> {
        model_rewards(self.model, self.timing.scored(t), t.obs_dim)
    }
}

/// A state reward model whose outputs are standardised by the running mean and variance of
/// every reward it has given PPO so far: `(r − mean) / sqrt(var + ε)`, ε = 1e-5 — imitation's
/// `NormalizedRewardNet` (a `RunningNorm` output layer kept in training mode while the agent
/// learns). The PTR authors did not use this: their net's output norm was trained with the
/// reward and frozen while PPO ran (`[mlp] output = "relu-norm"` in ptrank-learn). One
/// deliberate difference from imitation: it normalises each env step's rewards with the
/// statistics from before them and then updates; here a whole rollout updates the statistics
/// (SB3-style, from a count of 1e-4) before it is normalised, so the first rollout is not scaled
/// by the variance of a handful of rewards.
pub struct NormalizedReward<'a> {
    model: &'a dyn RewardModel,
    timing: RewardTiming,
    stats: RunningMeanStd,
}

impl<'a> NormalizedReward<'a> {
    /// ε of imitation's `RunningNorm`.
    pub const EPS: f64 = 1e-5;

    /// Wraps `model`, scoring the states `timing` names, with empty statistics.
    pub fn new(model: &'a dyn RewardModel, timing: RewardTiming) -> Self {
        Self { model, timing, stats: RunningMeanStd::new(1) }
    }

    /// The statistics so far (mean, variance, count).
    pub fn stats(&self) -> &RunningMeanStd {
        &self.stats
    }
}

impl RolloutReward for NormalizedReward<'_> {
    fn rewards(&mut self, _agent: &Ppo, t: &Transitions<'_>) -> Result<Vec<f64>> {
        let mut r = model_rewards(self.model, self.timing.scored(t), t.obs_dim)?;
        self.stats.update(&r);
        let (mean, var) = (self.stats.mean[0], self.stats.var[0]);
        let scale = (var + Self::EPS).sqrt();
        r.iter_mut().for_each(|v| *v = (*v - mean) / scale);
        Ok(r)
    }
}

/// `model`'s rewards for rows of `obs` (`dim` wide), checked to be one finite value per row.
pub fn model_rewards(model: &dyn RewardModel, obs: &[f32], dim: usize) -> Result<Vec<f64>> {
    let rows = obs.len() / dim.max(1);
    let view = ArrayView2::from_shape((rows, dim), obs).map_err(|e| Error::InvalidData(e.to_string()))?;
    let r = model.reward_batch(view)?;
    if r.len() != rows {
        return Err(Error::InvalidData(format!(
            "the reward model returned {} rewards for {rows} observations",
            r.len()
        )));
    }
    if let Some(bad) = r.iter().find(|v| !v.is_finite()) {
        return Err(Error::InvalidData(format!("the reward model returned the reward {bad}")));
    }
    Ok(r.to_vec())
}
