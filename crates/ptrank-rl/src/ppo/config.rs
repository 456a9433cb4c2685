//! [`PpoConfig`]: PPO's settings, by default those of Stable-Baselines3's `PPO("MlpPolicy")`.

use ptrank_core::{Error, Result};
use serde::{Deserialize, Serialize};

/// PPO's settings. [`Default`] is SB3's `PPO("MlpPolicy", env)` (SB3 2.x `ppo.py`,
/// `policies.py`) with `VecNormalize(norm_obs=True, norm_reward=False)` around the envs; see the
/// field docs for the few that are ours.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Env steps to train for, summed over the envs; rounded up to whole rollouts of
    /// `n_steps × n_envs`, as SB3 does. SB3 has no default; ours is 1 000 000.
    pub total_timesteps: u64,
    /// Envs stepped side by side; [`crate::ppo::Ppo::learn`] needs exactly this many. 1.
    pub n_envs: usize,
    /// Steps per env per rollout. 2048.
    pub n_steps: usize,
    /// Minibatch size. 64.
    pub batch_size: usize,
    /// Passes over each rollout. 10.
    pub n_epochs: usize,
    /// Discount γ. 0.99.
    pub gamma: f64,
    /// GAE λ. 0.95.
    pub gae_lambda: f64,
    /// PPO's clip ε on the probability ratio. 0.2.
    pub clip_range: f64,
    /// Adam's learning rate (constant). 3e-4.
    pub learning_rate: f64,
    /// Adam's ε; SB3 sets 1e-5 for its policies (PyTorch's default is 1e-8).
    pub adam_epsilon: f64,
    /// Weight of the entropy bonus. 0.
    pub ent_coef: f64,
    /// Weight of the value loss. 0.5.
    pub vf_coef: f64,
    /// Bound of the global L2 norm of the gradient (PyTorch's `clip_grad_norm_`). 0.5.
    pub max_grad_norm: f64,
    /// Standardise advantages within each minibatch. true.
    pub normalize_advantage: bool,
    /// Hidden widths of the policy net (tanh). [64, 64].
    pub policy_layers: Vec<usize>,
    /// Hidden widths of the value net (tanh). [64, 64].
    pub value_layers: Vec<usize>,
    /// Initial `log σ` of the Gaussian policy. 0.
    pub log_std_init: f64,
    /// Standardise observations by running statistics (SB3's `VecNormalize(norm_obs=True)`;
    /// plain SB3 PPO has no normalisation unless the envs are wrapped). true.
    pub normalize_obs: bool,
    /// Scale rewards by the running std of the discounted return (`VecNormalize`'s
    /// `norm_reward`; SB3 turns it on by default, ours is off). false.
    pub normalize_reward: bool,
    /// Clip of normalised observations. 10.
    pub clip_obs: f64,
    /// Clip of normalised rewards. 10.
    pub clip_reward: f64,
    /// ε under the normaliser's square root. 1e-8.
    pub norm_epsilon: f64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            total_timesteps: 1_000_000,
            n_envs: 1,
            n_steps: 2048,
            batch_size: 64,
            n_epochs: 10,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip_range: 0.2,
            learning_rate: 3e-4,
            adam_epsilon: 1e-5,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            normalize_advantage: true,
            policy_layers: vec![64, 64],
            value_layers: vec![64, 64],
            log_std_init: 0.0,
            normalize_obs: true,
            normalize_reward: false,
            clip_obs: 10.0,
            clip_reward: 10.0,
            norm_epsilon: 1e-8,
        }
    }
}

impl PpoConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: &str| Err(Error::InvalidConfig(m.into()));
        if self.n_envs == 0 || self.n_steps == 0 || self.batch_size == 0 || self.n_epochs == 0 {
            return bad("n_envs, n_steps, batch_size and n_epochs must be at least 1");
        }
        if self.normalize_advantage && self.n_envs * self.n_steps < 2 {
            return bad("normalize_advantage needs rollouts of at least 2 steps (n_steps × n_envs)");
        }
        let unit = |v: f64| (0.0..=1.0).contains(&v);
        if !unit(self.gamma) || !unit(self.gae_lambda) {
            return bad("gamma and gae_lambda must lie in [0, 1]");
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        if ![self.clip_range, self.learning_rate, self.adam_epsilon, self.max_grad_norm].into_iter().all(positive) {
            return bad("clip_range, learning_rate, adam_epsilon and max_grad_norm must be positive");
        }
        if !non_negative(self.ent_coef) || !non_negative(self.vf_coef) {
            return bad("ent_coef and vf_coef must be non-negative");
        }
        if ![self.clip_obs, self.clip_reward, self.norm_epsilon].into_iter().all(positive) {
            return bad("clip_obs, clip_reward and norm_epsilon must be positive");
        }
        if !self.log_std_init.is_finite() {
            return bad("log_std_init must be finite");
        }
        if self.policy_layers.iter().chain(&self.value_layers).any(|&w| w == 0) {
            return bad("hidden layers need at least one unit");
        }
        Ok(())
    }

    /// Env steps per rollout, `n_steps × n_envs`.
    pub fn rollout_size(&self) -> usize {
        self.n_steps * self.n_envs
    }
}
