//! Rollout collection: the envs stepped side by side in a loop (env 0 first at every step, so
//! nothing depends on threads), the inference net run once per step on the batch of their
//! observations, and the buffer of what PPO trains on.
//!
//! Like SB3's `VecEnv` + `VecNormalize`, an env that ends an episode is reset at once; its
//! final observation is kept for the learned reward and, when the episode was truncated rather
//! than terminated, for bootstrapping `γ V(s_final)` into the last reward.

use burn::tensor::{Device, Tensor, TensorData};
use ptrank_core::{Error, Result, SeededRng};

use super::distribution::{sample_categorical, sample_gaussian};
use super::net::ActorCritic;
use super::normalize::Normalizer;
use ptrank_envs::control::{Action, ActionSpace, ControlEnv};

/// An env with its RNG and current observation.
pub(super) struct EnvSlot {
    pub env: Box<dyn ControlEnv>,
    pub rng: SeededRng,
    /// The observation the env last returned.
    pub raw_obs: Vec<f32>,
    /// It, normalised.
    pub obs: Vec<f32>,
}

/// One rollout, env-major: entry `env * n_steps + t` is env `env`'s step `t` (SB3's
/// `swap_and_flatten` order).
pub(super) struct Rollout {
    /// Normalised observations the actions were chosen on, `[n, obs_dim]`.
    pub obs: Vec<f32>,
    /// The same observations, raw, `[n, obs_dim]`.
    pub raw_obs: Vec<f32>,
    /// Sampled (unclipped) actions or one-hot choices, `[n, outputs]`.
    pub actions: Vec<f32>,
    pub log_probs: Vec<f64>,
    pub values: Vec<f64>,
    /// The envs' true rewards.
    pub env_rewards: Vec<f64>,
    /// Raw observations after each step (the final one when the episode ended), `[n, obs_dim]`.
    pub next_obs: Vec<f32>,
    pub dones: Vec<bool>,
    /// The episode ended in a terminal state (not by the time limit).
    pub terminated: Vec<bool>,
    /// `V(s_final)` where a step truncated its episode, else 0.
    pub truncated_values: Vec<f64>,
    /// `V(s_T)` of the observation after the last step, per env.
    pub last_values: Vec<f64>,
}

fn check_obs(obs: &[f32], dim: usize, env: usize) -> Result<()> {
    if obs.len() != dim {
        return Err(Error::InvalidData(format!(
            "env {env} returned an observation of length {}, not {dim}",
            obs.len()
        )));
    }
    if let Some(bad) = obs.iter().find(|v| !v.is_finite()) {
        return Err(Error::InvalidData(format!("env {env} returned the observation value {bad}")));
    }
    Ok(())
}

/// Resets env `index` from its RNG and checks the observation.
pub(super) fn reset_slot(slot: &mut EnvSlot, dim: usize, index: usize) -> Result<()> {
    let raw = slot.env.reset(&mut slot.rng);
    check_obs(&raw, dim, index)?;
    slot.raw_obs = raw;
    Ok(())
}

/// Runs `net` on rows of normalised observations; returns `[rows, outputs + 1]` (head, value).
pub(super) fn infer(net: &ActorCritic, obs: Vec<f32>, dim: usize, device: &Device) -> Result<Vec<f32>> {
    let rows = obs.len() / dim.max(1);
    let x = Tensor::<2>::from_data(TensorData::new(obs, [rows, dim]), device);
    read(net.act_and_value(x))
}

/// A tensor's values.
pub(super) fn read<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.try_into_vec_as::<f32>().map_err(|e| Error::Numerical(format!("cannot read a tensor of the policy ({e:?})")))
}

/// `log σ` of a Gaussian policy (empty for a categorical one).
pub(super) fn log_std(net: &ActorCritic) -> Result<Vec<f32>> {
    net.log_std.as_ref().map_or(Ok(Vec::new()), |p| read(p.val()))
}

/// The action sent to the env: the sample clipped to the box, or the choice.
pub(super) fn env_action(space: &ActionSpace, sample: &[f64], choice: usize) -> Action {
    match space {
        ActionSpace::Discrete(_) => Action::Discrete(choice),
        ActionSpace::Box { low, high } => {
            Action::Continuous(sample.iter().zip(low.iter().zip(high)).map(|(a, (l, h))| a.clamp(*l, *h)).collect())
        }
    }
}

/// What [`collect`] needs besides the envs.
pub(super) struct Collector<'a> {
    pub net: &'a ActorCritic,
    pub device: &'a Device,
    pub space: &'a ActionSpace,
    pub obs_dim: usize,
    pub n_steps: usize,
}

impl Collector<'_> {
    /// Steps every env `n_steps` times; `normalizer` pools the observations they return.
    pub fn collect(
        &self,
        slots: &mut [EnvSlot],
        normalizer: &mut Normalizer,
        action_rng: &mut SeededRng,
    ) -> Result<Rollout> {
        let (d, n_steps, n_envs) = (self.obs_dim, self.n_steps, slots.len());
        let outputs = self.space.policy_outputs();
        let n = n_envs * n_steps;
        let mut r = Rollout {
            obs: vec![0.0; n * d],
            raw_obs: vec![0.0; n * d],
            actions: vec![0.0; n * outputs],
            log_probs: vec![0.0; n],
            values: vec![0.0; n],
            env_rewards: vec![0.0; n],
            next_obs: vec![0.0; n * d],
            dones: vec![false; n],
            terminated: vec![false; n],
            truncated_values: vec![0.0; n],
            last_values: vec![0.0; n_envs],
        };
        let log_std = log_std(self.net)?;
        let width = outputs + 1;
        let mut batch = Vec::with_capacity(n_envs * d);
        let mut truncated: Vec<(usize, Vec<f32>)> = Vec::new();
        for t in 0..n_steps {
            batch.clear();
            for s in slots.iter() {
                batch.extend_from_slice(&s.obs);
            }
            let out = infer(self.net, batch.clone(), d, self.device)?;
            truncated.clear();
            for (i, slot) in slots.iter_mut().enumerate() {
                let k = i * n_steps + t;
                let row = &out[i * width..(i + 1) * width];
                let (head, value) = (&row[..outputs], row[outputs]);
                let (sample, choice, log_prob) = match self.space {
                    ActionSpace::Discrete(_) => {
                        let (c, lp) = sample_categorical(head, false, action_rng);
                        (Vec::new(), c, lp)
                    }
                    ActionSpace::Box { .. } => {
                        let (a, lp) = sample_gaussian(head, &log_std, false, action_rng);
                        (a, 0, lp)
                    }
                };
                let step = slot.env.step(&env_action(self.space, &sample, choice), &mut slot.rng)?;
                check_obs(&step.obs, d, i)?;
                if !step.reward.is_finite() {
                    return Err(Error::InvalidData(format!("env {i} returned the reward {}", step.reward)));
                }
                r.obs[k * d..(k + 1) * d].copy_from_slice(&slot.obs);
                r.raw_obs[k * d..(k + 1) * d].copy_from_slice(&slot.raw_obs);
                let a = &mut r.actions[k * outputs..(k + 1) * outputs];
                match self.space {
                    ActionSpace::Discrete(_) => a[choice] = 1.0,
                    ActionSpace::Box { .. } => a.iter_mut().zip(&sample).for_each(|(dst, v)| *dst = *v as f32),
                }
                r.log_probs[k] = log_prob;
                r.values[k] = f64::from(value);
                r.env_rewards[k] = step.reward;
                r.next_obs[k * d..(k + 1) * d].copy_from_slice(&step.obs);
                let done = step.terminated || step.truncated;
                r.dones[k] = done;
                r.terminated[k] = step.terminated;
                if done {
                    if step.truncated && !step.terminated {
                        truncated.push((i, step.obs));
                    }
                    reset_slot(slot, d, i)?;
                } else {
                    slot.raw_obs = step.obs;
                }
            }
            // VecNormalize pools the observations the envs return (start states after resets),
            // then normalises them and any final observations with the updated statistics.
            batch.clear();
            for s in slots.iter() {
                batch.extend_from_slice(&s.raw_obs);
            }
            normalizer.update_obs(&batch);
            for s in slots.iter_mut() {
                s.obs.clear();
                normalizer.normalize_obs_into(&s.raw_obs, &mut s.obs);
            }
            if !truncated.is_empty() {
                let mut rows = Vec::with_capacity(truncated.len() * d);
                for (_, o) in &truncated {
                    normalizer.normalize_obs_into(o, &mut rows);
                }
                let out = infer(self.net, rows, d, self.device)?;
                for (j, (i, _)) in truncated.iter().enumerate() {
                    r.truncated_values[i * n_steps + t] = f64::from(out[j * width + outputs]);
                }
            }
        }
        batch.clear();
        for s in slots.iter() {
            batch.extend_from_slice(&s.obs);
        }
        let out = infer(self.net, batch, d, self.device)?;
        for (i, v) in r.last_values.iter_mut().enumerate() {
            *v = f64::from(out[i * width + outputs]);
        }
        Ok(r)
    }
}
