//! # PPO
//!
//! Proximal policy optimisation (Schulman et al. 2017, *Proximal policy optimization
//! algorithms*) as Stable-Baselines3 runs it by default: `PPO("MlpPolicy", env)` with the envs
//! inside `VecNormalize(norm_obs=True, norm_reward=False)` ([`PpoConfig`] lists every setting).
//! It trains on the env's true reward or on a learned one — a PTR reward model — and always
//! logs the true return of every episode, so a learned reward is judged by what it makes the
//! agent do.
//!
//! A training iteration collects `n_steps` steps from each of `n_envs` envs with the inference
//! net (no autodiff; one forward per step over all envs), computes GAE(γ, λ) advantages
//! ([`gae()`]), then takes `n_epochs` passes of shuffled minibatches of clipped-surrogate steps on
//! the autodiff device ([`update`]). Like SB3 it clips box actions to the bounds only when they
//! are sent to the env (the buffer and the log-probabilities keep the Gaussian sample), and
//! bootstraps `γ V(s_final)` into the last reward of an episode cut by a time limit.
//!
//! **Rewards.** [`Ppo::learn`] takes `Option<&dyn RewardModel>`. `None` trains on the env's
//! reward. `Some(model)` trains on `r̂_t = model(s_{t+1})`: the model's reward of the raw (not
//! normalised) observation after step t — for the last step of an episode, its final
//! observation, not the next start state. That is the state reward PTR learns (a frame is
//! better or worse than another). The model is called once per rollout on all
//! `n_steps × n_envs` next observations, so a neural model runs as one batch.
//! [`Ppo::learn_with`] takes any [`RolloutReward`] instead, which sees each rollout's whole
//! transitions `(s, a, s', done)` once, before the update: a state reward scoring either state
//! ([`StateReward`], [`RewardTiming`]: `r_t = R(s_t)` is what the PTR authors' Table 3 runs and
//! the control study use), a normalised one ([`NormalizedReward`]) or an adversarial imitation
//! learner that trains its discriminator between rollouts.
//!
//! **Reproducibility.** The initial weights come from [`ptrank_nn::params::seeded`] with the
//! seed; env resets, action noise and minibatch order from ChaCha streams keyed by
//! (seed, purpose, counter), the counters saved in checkpoints. The envs are stepped in a loop
//! in index order, so nothing depends on the number of threads.
//!
//! **Deviations from SB3** (all documented at the settings): observation normalisation is an
//! option of PPO itself ([`PpoConfig::normalize_obs`], on by default) rather than a wrapper,
//! and its reward normalisation is off by default; the weights are drawn by burn's generator
//! rather than PyTorch's, so a seed gives other (equally distributed) initial weights;
//! `target_kl`, `clip_range_vf`, gSDE and learning-rate schedules are not offered.
//!
//! ```no_run
//! use ptrank_core::Silent;
//! use ptrank_envs::control;
//! use ptrank_rl::ppo::{Ppo, PpoConfig};
//!
//! let config = PpoConfig { total_timesteps: 50_000, ..PpoConfig::default() };
//! let env = control::pendulum();
//! let mut ppo = Ppo::new(config, env.obs_dim(), env.action_space(), 0).unwrap();
//! let log = ppo.learn(vec![env], None, &mut Silent).unwrap();
//! println!("{} episodes", log.episodes.len());
//! let (mean, std) = ppo.evaluate(control::pendulum().as_mut(), 10, 1).unwrap();
//! println!("deterministic return {mean:.0} ± {std:.0}");
//! ```

mod checkpoint;
pub mod config;
pub mod distribution;
pub mod gae;
pub mod net;
pub mod normalize;
pub mod reward;
mod rollout;
pub mod update;

use std::collections::BTreeMap;
use std::collections::VecDeque;
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::tensor::{Device, Tensor};
use ptrank_core::{Control, Error, Observer, Progress, Result, RewardModel};
use ptrank_nn::data::stream;
use ptrank_nn::params::{self, NamedArray};
use rand::Rng;
use rand::seq::SliceRandom;

pub use config::PpoConfig;
pub use gae::{Advantages, gae};
pub use net::ActorCritic;
pub use normalize::{Normalizer, RunningMeanStd};
pub use reward::{NormalizedReward, RewardTiming, RolloutReward, StateReward, Transitions};

use distribution::{sample_categorical, sample_gaussian};
use ptrank_envs::control::{Action, ActionSpace, ControlEnv};
use rollout::{Collector, EnvSlot, Rollout, env_action, infer, log_std, read, reset_slot};
use update::{Minibatch, STEP_STATS, StepSettings, ppo_step};

/// Stream purposes (see [`ptrank_nn::data::stream`]).
const ENV_STREAM: u64 = 11;
const ACTION_STREAM: u64 = 12;
const ORDER_STREAM: u64 = 13;

/// Episodes in the running mean the observer sees (SB3's `ep_info_buffer`).
const RECENT_EPISODES: usize = 100;

/// One finished training episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeLog {
    /// The agent's env steps (over all envs) when it ended.
    pub timestep: u64,
    /// Which env.
    pub env: usize,
    /// Steps.
    pub length: usize,
    /// Sum of the env's true rewards.
    pub true_return: f64,
    /// Sum of the learned rewards it was trained on (`None` when trained on the true reward).
    pub learned_return: Option<f64>,
}

/// Statistics of one training phase (means over its minibatch steps, as SB3 logs them).
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateLog {
    /// The agent's env steps after the rollout.
    pub timestep: u64,
    /// Clipped-surrogate loss.
    pub policy_loss: f64,
    /// Value loss `mean((R − V)²)`.
    pub value_loss: f64,
    /// Policy entropy.
    pub entropy: f64,
    /// Approximate KL divergence between the rollout's policy and the updated one.
    pub approx_kl: f64,
    /// Share of probability ratios outside `1 ± clip_range`.
    pub clip_fraction: f64,
    /// `1 − Var(R − V) / Var(R)` over the rollout (NaN when the returns do not vary).
    pub explained_variance: f64,
}

/// What [`Ppo::learn`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnLog {
    /// Every finished episode, in order of its end.
    pub episodes: Vec<EpisodeLog>,
    /// Every training phase.
    pub updates: Vec<UpdateLog>,
    /// Env steps taken in this call.
    pub timesteps: u64,
    /// An observer stopped the run before `total_timesteps`.
    pub stopped_early: bool,
}

/// A PPO agent: the actor-critic, its Adam state and the observation normaliser.
pub struct Ppo {
    config: PpoConfig,
    obs_dim: usize,
    action_space: ActionSpace,
    seed: u64,
    device: Device,
    infer_device: Device,
    /// On the autodiff device.
    net: ActorCritic,
    /// `net.valid()`, refreshed after every training phase.
    policy: ActorCritic,
    optim: ModuleOptimizer,
    normalizer: Normalizer,
    num_timesteps: u64,
    rollouts: u64,
    learn_calls: u64,
}

impl std::fmt::Debug for Ppo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ppo")
            .field("config", &self.config)
            .field("obs_dim", &self.obs_dim)
            .field("action_space", &self.action_space)
            .field("seed", &self.seed)
            .field("num_timesteps", &self.num_timesteps)
            .finish_non_exhaustive()
    }
}

fn optimizer(config: &PpoConfig) -> ModuleOptimizer {
    AdamConfig::new().with_epsilon(config.adam_epsilon as f32).init()
}

fn new_normalizer(config: &PpoConfig, obs_dim: usize) -> Normalizer {
    Normalizer {
        obs: config.normalize_obs.then(|| RunningMeanStd::new(obs_dim)),
        returns: config.normalize_reward.then(|| RunningMeanStd::new(1)),
        clip_obs: config.clip_obs,
        clip_reward: config.clip_reward,
        epsilon: config.norm_epsilon,
    }
}

fn build_net(config: &PpoConfig, obs_dim: usize, space: &ActionSpace, device: &Device) -> ActorCritic {
    let continuous = matches!(space, ActionSpace::Box { .. });
    ActorCritic::new(
        obs_dim,
        space.policy_outputs(),
        continuous,
        &config.policy_layers,
        &config.value_layers,
        config.log_std_init,
        device,
    )
}

/// Population mean and standard deviation.
fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

fn explained_variance(values: &[f64], returns: &[f64]) -> f64 {
    let (_, std_r) = mean_std(returns);
    let residual: Vec<f64> = returns.iter().zip(values).map(|(r, v)| r - v).collect();
    let (_, std_e) = mean_std(&residual);
    if std_r == 0.0 { f64::NAN } else { 1.0 - (std_e * std_e) / (std_r * std_r) }
}

/// Running totals of an episode in progress.
#[derive(Debug, Clone, Copy, Default)]
struct EpisodeSums {
    true_return: f64,
    learned_return: f64,
    length: usize,
}

impl Ppo {
    /// A fresh agent for observations of length `obs_dim` and actions of `action_space`, its
    /// weights drawn from `seed`.
    pub fn new(config: PpoConfig, obs_dim: usize, action_space: ActionSpace, seed: u64) -> Result<Self> {
        config.validate()?;
        action_space.validate()?;
        if obs_dim == 0 {
            return Err(Error::InvalidData("observations need at least one value".into()));
        }
        let device = Device::flex().autodiff();
        let net = params::seeded(seed, &device, |d| build_net(&config, obs_dim, &action_space, d));
        let normalizer = new_normalizer(&config, obs_dim);
        Ok(Self {
            policy: net.valid(),
            net,
            optim: optimizer(&config),
            normalizer,
            config,
            obs_dim,
            action_space,
            seed,
            device,
            infer_device: Device::flex(),
            num_timesteps: 0,
            rollouts: 0,
            learn_calls: 0,
        })
    }

    /// The settings.
    pub fn config(&self) -> &PpoConfig {
        &self.config
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The action space.
    pub fn action_space(&self) -> &ActionSpace {
        &self.action_space
    }

    /// Env steps trained on so far, over every [`Ppo::learn`] call.
    pub fn num_timesteps(&self) -> u64 {
        self.num_timesteps
    }

    /// The observation (and reward) statistics.
    pub fn normalizer(&self) -> &Normalizer {
        &self.normalizer
    }

    /// The nets for inference.
    pub fn policy(&self) -> &ActorCritic {
        &self.policy
    }

    /// Every weight by checkpoint key (`pi.layers.0.weight`, `log_std`, …).
    pub fn weights(&self) -> BTreeMap<String, NamedArray> {
        params::export(&self.policy)
    }

    fn check_envs(&self, envs: &[Box<dyn ControlEnv>]) -> Result<()> {
        if envs.len() != self.config.n_envs {
            return Err(Error::InvalidConfig(format!(
                "n_envs is {} but {} envs were given",
                self.config.n_envs,
                envs.len()
            )));
        }
        for (i, env) in envs.iter().enumerate() {
            if env.obs_dim() != self.obs_dim || env.action_space() != self.action_space {
                return Err(Error::InvalidData(format!(
                    "env {i} has observations of length {} and actions {:?}; the agent was made for {} and {:?}",
                    env.obs_dim(),
                    env.action_space(),
                    self.obs_dim,
                    self.action_space
                )));
            }
        }
        Ok(())
    }

    /// Trains for [`PpoConfig::total_timesteps`] more env steps (whole rollouts) on `envs`
    /// (exactly [`PpoConfig::n_envs`] of them, reset first), on the true reward when `reward`
    /// is `None` and on `reward(s_{t+1})` otherwise (see the module docs). Reports to `observer`
    /// after every training phase, with the running mean of the last 100 true returns; stops
    /// early when it asks. Normalisation statistics are updated only here.
    pub fn learn(
        &mut self,
        envs: Vec<Box<dyn ControlEnv>>,
        reward: Option<&dyn RewardModel>,
        observer: &mut dyn Observer,
    ) -> Result<LearnLog> {
        match reward {
            Some(model) => self.learn_with(envs, Some(&mut StateReward::new(model, RewardTiming::NextState)), observer),
            None => self.learn_with(envs, None, observer),
        }
    }

    /// [`Ppo::learn`] on any [`RolloutReward`] (`None`: the env's reward). The episode logs'
    /// `learned_return` sums the rewards it gave.
    pub fn learn_with(
        &mut self,
        envs: Vec<Box<dyn ControlEnv>>,
        mut reward: Option<&mut dyn RolloutReward>,
        observer: &mut dyn Observer,
    ) -> Result<LearnLog> {
        self.check_envs(&envs)?;
        let (d, n_envs, n_steps) = (self.obs_dim, self.config.n_envs, self.config.n_steps);
        let call = self.learn_calls;
        self.learn_calls += 1;
        let mut slots = Vec::with_capacity(n_envs);
        for (i, env) in envs.into_iter().enumerate() {
            let rng = stream(self.seed, ENV_STREAM, (call << 20) + i as u64);
            let mut slot = EnvSlot { env, rng, raw_obs: Vec::new(), obs: Vec::with_capacity(d) };
            reset_slot(&mut slot, d, i)?;
            slots.push(slot);
        }
        let first: Vec<f32> = slots.iter().flat_map(|s| s.raw_obs.iter().copied()).collect();
        self.normalizer.update_obs(&first);
        for s in &mut slots {
            self.normalizer.normalize_obs_into(&s.raw_obs, &mut s.obs);
        }

        let rollout_size = self.config.rollout_size() as u64;
        let planned = self.config.total_timesteps.div_ceil(rollout_size) * rollout_size;
        let mut log = LearnLog { episodes: Vec::new(), updates: Vec::new(), timesteps: 0, stopped_early: false };
        let mut sums = vec![EpisodeSums::default(); n_envs];
        let mut discounted = vec![0.0; n_envs];
        let mut recent: VecDeque<f64> = VecDeque::with_capacity(RECENT_EPISODES);
        let mut recent_learned: VecDeque<f64> = VecDeque::with_capacity(RECENT_EPISODES);
        let started = Instant::now();
        while log.timesteps < planned {
            let base = self.num_timesteps;
            let mut action_rng = stream(self.seed, ACTION_STREAM, self.rollouts);
            let collector = Collector {
                net: &self.policy,
                device: &self.infer_device,
                space: &self.action_space,
                obs_dim: d,
                n_steps,
            };
            let rollout = collector.collect(&mut slots, &mut self.normalizer, &mut action_rng)?;
            let learned = match reward.as_deref_mut() {
                Some(r) => Some(self.rollout_rewards(r, &rollout)?),
                None => None,
            };

            // Rewards in time order, as VecNormalize sees them step by step.
            let mut rewards = vec![0.0; rollout.dones.len()];
            for t in 0..n_steps {
                for (i, ret) in discounted.iter_mut().enumerate() {
                    let k = i * n_steps + t;
                    let r = learned.as_ref().map_or(rollout.env_rewards[k], |l| l[k]);
                    *ret = *ret * self.config.gamma + r;
                    rewards[k] = r;
                }
                self.normalizer.update_returns(&discounted);
                for i in 0..n_envs {
                    let k = i * n_steps + t;
                    rewards[k] =
                        self.normalizer.normalize_reward(rewards[k]) + self.config.gamma * rollout.truncated_values[k];
                    let s = &mut sums[i];
                    s.true_return += rollout.env_rewards[k];
                    s.learned_return += learned.as_ref().map_or(0.0, |l| l[k]);
                    s.length += 1;
                    if rollout.dones[k] {
                        discounted[i] = 0.0;
                        let episode = EpisodeLog {
                            timestep: base + ((t + 1) * n_envs) as u64,
                            env: i,
                            length: s.length,
                            true_return: s.true_return,
                            learned_return: learned.as_ref().map(|_| s.learned_return),
                        };
                        push_recent(&mut recent, episode.true_return);
                        if let Some(l) = episode.learned_return {
                            push_recent(&mut recent_learned, l);
                        }
                        log.episodes.push(episode);
                        *s = EpisodeSums::default();
                    }
                }
            }

            let mut advantages = Vec::with_capacity(rewards.len());
            let mut returns = Vec::with_capacity(rewards.len());
            for i in 0..n_envs {
                let span = i * n_steps..(i + 1) * n_steps;
                let a = gae(
                    &rewards[span.clone()],
                    &rollout.values[span.clone()],
                    &rollout.dones[span],
                    rollout.last_values[i],
                    self.config.gamma,
                    self.config.gae_lambda,
                )?;
                advantages.extend(a.advantages);
                returns.extend(a.returns);
            }
            self.num_timesteps += rollout_size;
            log.timesteps += rollout_size;
            let update = self.train(&rollout, &advantages, &returns)?;
            self.rollouts += 1;

            let mut values = vec![
                ("timesteps", self.num_timesteps as f64),
                ("ep_true_return", recent.iter().sum::<f64>() / recent.len().max(1) as f64),
            ];
            if reward.is_some() {
                values.push((
                    "ep_learned_return",
                    recent_learned.iter().sum::<f64>() / recent_learned.len().max(1) as f64,
                ));
            }
            values.extend([
                ("policy_loss", update.policy_loss),
                ("value_loss", update.value_loss),
                ("entropy", update.entropy),
                ("approx_kl", update.approx_kl),
                ("clip_fraction", update.clip_fraction),
                ("explained_variance", update.explained_variance),
                ("steps_per_s", log.timesteps as f64 / started.elapsed().as_secs_f64().max(1e-9)),
            ]);
            log.updates.push(update);
            let progress = Progress { iteration: log.timesteps as usize, total: planned as usize, values: &values };
            if observer.observe(&progress) == Control::Stop {
                log.stopped_early = log.timesteps < planned;
                break;
            }
        }
        observer.finish(&format!("{} env steps, {} episodes", log.timesteps, log.episodes.len()));
        Ok(log)
    }

    /// The rollout's transitions handed to `reward`, its rewards checked.
    fn rollout_rewards(&self, reward: &mut dyn RolloutReward, rollout: &Rollout) -> Result<Vec<f64>> {
        let actions = match &self.action_space {
            ActionSpace::Discrete(_) => rollout.actions.clone(),
            ActionSpace::Box { low, high } => rollout
                .actions
                .chunks_exact(low.len())
                .flat_map(|row| {
                    row.iter().zip(low.iter().zip(high)).map(|(a, (l, h))| (f64::from(*a).clamp(*l, *h)) as f32)
                })
                .collect(),
        };
        let transitions = Transitions {
            obs_dim: self.obs_dim,
            action_dim: self.action_space.policy_outputs(),
            obs: &rollout.raw_obs,
            actions: &actions,
            next_obs: &rollout.next_obs,
            dones: &rollout.dones,
            terminated: &rollout.terminated,
            env_rewards: &rollout.env_rewards,
        };
        let r = reward.rewards(self, &transitions)?;
        if r.len() != transitions.len() {
            return Err(Error::InvalidData(format!(
                "the learned reward gave {} rewards for {} transitions",
                r.len(),
                transitions.len()
            )));
        }
        if let Some(bad) = r.iter().find(|v| !v.is_finite()) {
            return Err(Error::InvalidData(format!("the learned reward gave the reward {bad}")));
        }
        Ok(r)
    }

    /// `ln π(a | s)` under the current policy for rows of raw observations and actions in the
    /// form [`Transitions::actions`] has (box values, or one-hot choices). AIRL's discriminator
    /// needs it for both the agent's and the expert's transitions.
    pub fn log_prob(&self, obs: &[f32], actions: &[f32]) -> Result<Vec<f64>> {
        let (d, k) = (self.obs_dim, self.action_space.policy_outputs());
        let rows = obs.len() / d;
        if obs.len() != rows * d || actions.len() != rows * k {
            return Err(Error::InvalidData(format!(
                "log_prob needs rows of {d} observation and {k} action values, got {} and {}",
                obs.len(),
                actions.len()
            )));
        }
        let mut x = Vec::with_capacity(obs.len());
        for row in obs.chunks_exact(d) {
            self.normalizer.normalize_obs_into(row, &mut x);
        }
        let out = infer(&self.policy, x, d, &self.infer_device)?;
        let width = k + 1;
        let log_std: Vec<f64> = log_std(&self.policy)?.into_iter().map(f64::from).collect();
        let mut result = Vec::with_capacity(rows);
        for (r, a) in actions.chunks_exact(k).enumerate() {
            let head = &out[r * width..r * width + k];
            result.push(match &self.action_space {
                ActionSpace::Discrete(_) => {
                    let max = head.iter().fold(f64::NEG_INFINITY, |m, &l| m.max(f64::from(l)));
                    let log_z = max + head.iter().map(|&l| (f64::from(l) - max).exp()).sum::<f64>().ln();
                    head.iter().zip(a).map(|(&l, &w)| f64::from(w) * (f64::from(l) - log_z)).sum()
                }
                ActionSpace::Box { .. } => distribution::gaussian_log_density(head, &log_std, a),
            });
        }
        Ok(result)
    }

    /// `n_epochs` passes of shuffled minibatches over the rollout.
    fn train(&mut self, rollout: &Rollout, advantages: &[f64], returns: &[f64]) -> Result<UpdateLog> {
        let (d, outputs) = (self.obs_dim, self.action_space.policy_outputs());
        let n = advantages.len();
        let settings = StepSettings {
            obs_dim: d,
            outputs,
            clip_range: self.config.clip_range,
            ent_coef: self.config.ent_coef,
            vf_coef: self.config.vf_coef,
            learning_rate: self.config.learning_rate,
            max_grad_norm: self.config.max_grad_norm,
        };
        let mut net = self.net.clone();
        let mut totals: Option<Tensor<1>> = None;
        let mut steps = 0usize;
        let mut order: Vec<usize> = (0..n).collect();
        for epoch in 0..self.config.n_epochs as u64 {
            order.sort_unstable();
            order.shuffle(&mut stream(self.seed, ORDER_STREAM, self.rollouts * self.config.n_epochs as u64 + epoch));
            for idx in order.chunks(self.config.batch_size) {
                let batch = self.minibatch(rollout, advantages, returns, idx);
                let (next, stats) = ppo_step(net, &mut self.optim, &batch, &settings, &self.device);
                net = next;
                totals = Some(match totals {
                    Some(t) => t + stats,
                    None => stats,
                });
                steps += 1;
            }
        }
        let sums = match totals {
            Some(t) => read(t)?,
            None => vec![0.0; STEP_STATS],
        };
        let mean = |i: usize| f64::from(sums[i]) / steps.max(1) as f64;
        if sums.iter().any(|v| !v.is_finite()) {
            return Err(Error::Numerical(format!(
                "the PPO loss became non-finite after {} env steps (lower the learning rate)",
                self.num_timesteps
            )));
        }
        self.net = net;
        self.policy = self.net.valid();
        Ok(UpdateLog {
            timestep: self.num_timesteps,
            policy_loss: mean(0),
            value_loss: mean(1),
            entropy: mean(2),
            approx_kl: mean(3),
            clip_fraction: mean(4),
            explained_variance: explained_variance(&rollout.values, returns),
        })
    }

    fn minibatch(&self, rollout: &Rollout, advantages: &[f64], returns: &[f64], idx: &[usize]) -> Minibatch {
        let (d, outputs) = (self.obs_dim, self.action_space.policy_outputs());
        let mut b = Minibatch {
            obs: Vec::with_capacity(idx.len() * d),
            actions: Vec::with_capacity(idx.len() * outputs),
            old_log_prob: Vec::with_capacity(idx.len()),
            advantages: Vec::with_capacity(idx.len()),
            returns: Vec::with_capacity(idx.len()),
        };
        let adv: Vec<f64> = idx.iter().map(|&k| advantages[k]).collect();
        // SB3: (A − mean) / (std + 1e-8), PyTorch's unbiased std, only for minibatches of 2+.
        let (shift, scale) = if self.config.normalize_advantage && adv.len() > 1 {
            let m = adv.iter().sum::<f64>() / adv.len() as f64;
            let var = adv.iter().map(|a| (a - m).powi(2)).sum::<f64>() / (adv.len() - 1) as f64;
            (m, var.sqrt() + 1e-8)
        } else {
            (0.0, 1.0)
        };
        for (&k, a) in idx.iter().zip(adv) {
            b.obs.extend_from_slice(&rollout.obs[k * d..(k + 1) * d]);
            b.actions.extend_from_slice(&rollout.actions[k * outputs..(k + 1) * outputs]);
            b.old_log_prob.push(rollout.log_probs[k] as f32);
            b.advantages.push(((a - shift) / scale) as f32);
            b.returns.push(returns[k] as f32);
        }
        b
    }

    /// The action for a raw observation: the Gaussian mean (clipped to the box) or the most
    /// probable choice when `deterministic`, else a draw from `rng` (clipped likewise).
    pub fn act(&self, obs: &[f32], deterministic: bool, rng: &mut dyn Rng) -> Result<Action> {
        if obs.len() != self.obs_dim || obs.iter().any(|v| !v.is_finite()) {
            return Err(Error::InvalidData(format!(
                "the policy needs {} finite observation values, got {:?}",
                self.obs_dim, obs
            )));
        }
        let mut x = Vec::with_capacity(self.obs_dim);
        self.normalizer.normalize_obs_into(obs, &mut x);
        let out = infer(&self.policy, x, self.obs_dim, &self.infer_device)?;
        let head = &out[..self.action_space.policy_outputs()];
        Ok(match &self.action_space {
            ActionSpace::Discrete(_) => {
                env_action(&self.action_space, &[], sample_categorical(head, deterministic, rng).0)
            }
            ActionSpace::Box { .. } => {
                let log_std = log_std(&self.policy)?;
                env_action(&self.action_space, &sample_gaussian(head, &log_std, deterministic, rng).0, 0)
            }
        })
    }

    /// Mean and population standard deviation of the true return over `episodes` episodes of
    /// `env` with deterministic actions (SB3's `evaluate_policy`), start states drawn from
    /// `seed`. The env must end its episodes (a time limit does).
    pub fn evaluate(&self, env: &mut dyn ControlEnv, episodes: usize, seed: u64) -> Result<(f64, f64)> {
        Ok(mean_std(&self.test_returns(env, episodes, seed)?))
    }

    /// The true return of each of [`Ppo::evaluate`]'s episodes, in order.
    pub fn test_returns(&self, env: &mut dyn ControlEnv, episodes: usize, seed: u64) -> Result<Vec<f64>> {
        let mut rng = ptrank_core::rng_from_seed(seed);
        let mut returns = Vec::with_capacity(episodes);
        for _ in 0..episodes {
            let mut obs = env.reset(&mut rng);
            let mut total = 0.0;
            loop {
                let action = self.act(&obs, true, &mut rng)?;
                let step = env.step(&action, &mut rng)?;
                total += step.reward;
                if step.terminated || step.truncated {
                    break;
                }
                obs = step.obs;
            }
            returns.push(total);
        }
        Ok(returns)
    }
}

fn push_recent(buffer: &mut VecDeque<f64>, value: f64) {
    if buffer.len() == RECENT_EPISODES {
        buffer.pop_front();
    }
    buffer.push_back(value);
}
