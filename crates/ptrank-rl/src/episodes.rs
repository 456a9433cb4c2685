//! Recorded episodes of a control task: what an expert's demonstrations are made of, and what
//! the imitation learners (ML-PTR on states, GAIL and AIRL on transitions) read.

use ptrank_core::{Error, Result};

use crate::ppo::Ppo;
use ptrank_envs::control::{Action, ActionSpace, ControlEnv};

/// One episode: `T + 1` observations `o_0 … o_T`, `T` actions and rewards, and how it ended.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlEpisode {
    /// Length of an observation.
    pub obs_dim: usize,
    /// Width of an action row (the box's dimension, or the number of choices).
    pub action_dim: usize,
    /// `o_0 … o_T`, row-major `[(T + 1), obs_dim]`.
    pub obs: Vec<f32>,
    /// `a_0 … a_{T−1}` as sent to the env: box values (clipped) or one-hot choices,
    /// `[T, action_dim]`.
    pub actions: Vec<f32>,
    /// `r_0 … r_{T−1}`, the env's rewards for the steps.
    pub rewards: Vec<f64>,
    /// The last step reached a terminal state (false: the time limit ended it).
    pub terminated: bool,
}

impl ControlEpisode {
    /// Steps `T`.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether the episode has no steps.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// The return `Σ r_t`.
    pub fn total_reward(&self) -> f64 {
        self.rewards.iter().sum()
    }

    /// Observation `o_t`, `t ≤ T`.
    pub fn observation(&self, t: usize) -> &[f32] {
        &self.obs[t * self.obs_dim..(t + 1) * self.obs_dim]
    }

    /// Action `a_t`, `t < T`.
    pub fn action(&self, t: usize) -> &[f32] {
        &self.actions[t * self.action_dim..(t + 1) * self.action_dim]
    }

    /// Checks the shapes and that every value is finite.
    pub fn validate(&self) -> Result<()> {
        let t = self.rewards.len();
        if t == 0 || self.obs_dim == 0 || self.action_dim == 0 {
            return Err(Error::InvalidData("an episode needs at least one step".into()));
        }
        if self.obs.len() != (t + 1) * self.obs_dim || self.actions.len() != t * self.action_dim {
            return Err(Error::InvalidData(format!(
                "an episode of {t} steps needs {} observation and {} action values, not {} and {}",
                (t + 1) * self.obs_dim,
                t * self.action_dim,
                self.obs.len(),
                self.actions.len()
            )));
        }
        if self.obs.iter().chain(&self.actions).any(|v| !v.is_finite()) || self.rewards.iter().any(|v| !v.is_finite()) {
            return Err(Error::InvalidData("an episode holds a NaN or infinite value".into()));
        }
        Ok(())
    }
}

/// An action in the row form of [`ControlEpisode::actions`].
pub fn action_row(space: &ActionSpace, action: &Action) -> Result<Vec<f32>> {
    match (space, action) {
        (ActionSpace::Discrete(n), Action::Discrete(i)) if i < n => {
            let mut row = vec![0.0; *n];
            row[*i] = 1.0;
            Ok(row)
        }
        (ActionSpace::Box { low, high }, Action::Continuous(a)) if a.len() == low.len() => {
            Ok(a.iter().zip(low.iter().zip(high)).map(|(v, (l, h))| v.clamp(*l, *h) as f32).collect())
        }
        _ => Err(Error::InvalidData(format!("the action {action:?} is not of the space {space:?}"))),
    }
}

/// Runs `episodes` episodes of `agent` on `env` — sampled actions unless `deterministic`, start
/// states and action noise from `seed` — and records them.
pub fn record_episodes(
    agent: &Ppo,
    env: &mut dyn ControlEnv,
    episodes: usize,
    deterministic: bool,
    seed: u64,
) -> Result<Vec<ControlEpisode>> {
    let space = env.action_space();
    let (obs_dim, action_dim) = (env.obs_dim(), space.policy_outputs());
    let mut rng = ptrank_core::rng_from_seed(seed);
    let mut out = Vec::with_capacity(episodes);
    for _ in 0..episodes {
        let mut obs = env.reset(&mut rng);
        let mut ep = ControlEpisode {
            obs_dim,
            action_dim,
            obs: obs.clone(),
            actions: Vec::new(),
            rewards: Vec::new(),
            terminated: false,
        };
        loop {
            let action = agent.act(&obs, deterministic, &mut rng)?;
            ep.actions.extend(action_row(&space, &action)?);
            let step = env.step(&action, &mut rng)?;
            ep.obs.extend_from_slice(&step.obs);
            ep.rewards.push(step.reward);
            if step.terminated || step.truncated {
                ep.terminated = step.terminated;
                break;
            }
            obs = step.obs;
        }
        ep.validate()?;
        out.push(ep);
    }
    Ok(out)
}
