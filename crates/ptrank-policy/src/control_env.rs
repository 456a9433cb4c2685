//! Control tasks for reinforcement learning ([`crate::ppo`]): a gymnasium-like [`ControlEnv`]
//! with an [`ActionSpace`] of discrete choices or a box of torques, and its implementations for
//! the classic-control tasks of `ptrank-envs` ([`pendulum`], [`acrobot`]).
//!
//! An env steps in place, like a gymnasium env inside `gym.make`'s `TimeLimit`: a step reports
//! `terminated` (a terminal state was reached) apart from `truncated` (the step limit was hit),
//! because a learner bootstraps the value of the last state only in the second case. Every
//! random draw (start states, actuator noise) comes from the caller's RNG.
//!
//! ```
//! use ptrank_core::rng_from_seed;
//! use ptrank_policy::control_env::{Action, ActionSpace, pendulum};
//!
//! let mut rng = rng_from_seed(0);
//! let mut env = pendulum();
//! assert_eq!(env.action_space(), ActionSpace::Box { low: vec![-2.0], high: vec![2.0] });
//! let obs = env.reset(&mut rng);
//! assert_eq!(obs.len(), env.obs_dim());
//! let step = env.step(&Action::Continuous(vec![1.0]), &mut rng).unwrap();
//! assert!(step.reward <= 0.0 && !step.terminated && !step.truncated);
//! ```

#[cfg(feature = "mujoco")]
pub mod mujoco;

use std::f64::consts::PI;

use ptrank_core::{Error, Result};
use ptrank_envs::{
    Acrobot, AcrobotAction, AcrobotEpisode, AcrobotState, Pendulum, PendulumEpisode, PendulumState,
    pendulum::MAX_TORQUE,
};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// The actions an env accepts (gymnasium's `Discrete(n)` and `Box(low, high)`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActionSpace {
    /// One of `n` choices, `0..n`.
    Discrete(usize),
    /// A real vector with `low[i] ≤ a[i] ≤ high[i]`.
    Box {
        /// Lower bounds.
        low: Vec<f64>,
        /// Upper bounds.
        high: Vec<f64>,
    },
}

impl ActionSpace {
    /// Checks the space: at least one choice, or equal-length finite bounds with `low ≤ high`.
    pub fn validate(&self) -> Result<()> {
        match self {
            ActionSpace::Discrete(0) => {
                Err(Error::InvalidData("a discrete action space needs at least one action".into()))
            }
            ActionSpace::Discrete(_) => Ok(()),
            ActionSpace::Box { low, high } => {
                let ok = !low.is_empty()
                    && low.len() == high.len()
                    && low.iter().zip(high).all(|(l, h)| l.is_finite() && h.is_finite() && l <= h);
                if ok {
                    Ok(())
                } else {
                    Err(Error::InvalidData(format!(
                        "a box action space needs finite bounds of one length with low ≤ high (low {low:?}, high {high:?})"
                    )))
                }
            }
        }
    }

    /// Outputs of a policy head: the number of choices, or the box's dimension.
    pub fn policy_outputs(&self) -> usize {
        match self {
            ActionSpace::Discrete(n) => *n,
            ActionSpace::Box { low, .. } => low.len(),
        }
    }

    /// Whether `action` is of this space and inside it.
    pub fn contains(&self, action: &Action) -> bool {
        match (self, action) {
            (ActionSpace::Discrete(n), Action::Discrete(i)) => i < n,
            (ActionSpace::Box { low, high }, Action::Continuous(a)) => {
                a.len() == low.len() && a.iter().zip(low.iter().zip(high)).all(|(v, (l, h))| *l <= *v && *v <= *h)
            }
            _ => false,
        }
    }
}

/// An action: an index into a [`ActionSpace::Discrete`] or a vector of an [`ActionSpace::Box`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Action {
    /// A discrete choice.
    Discrete(usize),
    /// A real vector.
    Continuous(Vec<f64>),
}

/// What a step returns, gymnasium's `(obs, reward, terminated, truncated)`.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlStep {
    /// The observation after the step (the last one of the episode when it ended).
    pub obs: Vec<f32>,
    /// The env's true reward.
    pub reward: f64,
    /// A terminal state was reached (no value beyond it).
    pub terminated: bool,
    /// The step limit was reached (the state has a value; a learner should bootstrap it).
    pub truncated: bool,
}

/// A control task stepped in place. The episode ends when a step reports `terminated` or
/// `truncated`; the caller then calls [`ControlEnv::reset`].
pub trait ControlEnv: Send {
    /// Length of an observation.
    fn obs_dim(&self) -> usize;
    /// The actions [`ControlEnv::step`] accepts.
    fn action_space(&self) -> ActionSpace;
    /// Starts an episode from a state drawn from `rng`; returns its observation.
    fn reset(&mut self, rng: &mut dyn Rng) -> Vec<f32>;
    /// Applies `action`. An action of the wrong kind or shape is an error; a box action outside
    /// the bounds is handled as the env handles it (the pendulum clips its torque).
    fn step(&mut self, action: &Action, rng: &mut dyn Rng) -> Result<ControlStep>;
}

impl ControlEnv for PendulumEpisode {
    fn obs_dim(&self) -> usize {
        3
    }

    fn action_space(&self) -> ActionSpace {
        ActionSpace::Box { low: vec![-MAX_TORQUE], high: vec![MAX_TORQUE] }
    }

    fn reset(&mut self, rng: &mut dyn Rng) -> Vec<f32> {
        PendulumEpisode::reset(self, rng).to_vec()
    }

    fn step(&mut self, action: &Action, _rng: &mut dyn Rng) -> Result<ControlStep> {
        let torque = match action {
            Action::Continuous(a) if a.len() == 1 && a[0].is_finite() => a[0],
            other => {
                return Err(Error::InvalidData(format!("the pendulum takes one finite torque, not {other:?}")));
            }
        };
        let s = PendulumEpisode::step(self, torque);
        Ok(ControlStep {
            obs: s.observation.to_vec(),
            reward: s.reward,
            terminated: s.terminated,
            truncated: s.truncated,
        })
    }
}

impl ControlEnv for AcrobotEpisode {
    fn obs_dim(&self) -> usize {
        6
    }

    fn action_space(&self) -> ActionSpace {
        ActionSpace::Discrete(AcrobotAction::ALL.len())
    }

    fn reset(&mut self, rng: &mut dyn Rng) -> Vec<f32> {
        AcrobotEpisode::reset(self, rng).to_vec()
    }

    fn step(&mut self, action: &Action, rng: &mut dyn Rng) -> Result<ControlStep> {
        let Some(a) = (match action {
            Action::Discrete(i) => AcrobotAction::from_index(*i),
            Action::Continuous(_) => None,
        }) else {
            return Err(Error::InvalidData(format!("the acrobot takes action 0, 1 or 2, not {action:?}")));
        };
        let s = AcrobotEpisode::step(self, a, rng);
        Ok(ControlStep {
            obs: s.observation.to_vec(),
            reward: s.reward,
            terminated: s.terminated,
            truncated: s.truncated,
        })
    }
}

/// gymnasium's `Pendulum-v1` (torque in `[−2, 2]`, 200 steps), hanging still until the first
/// [`ControlEnv::reset`].
pub fn pendulum() -> Box<dyn ControlEnv> {
    Box::new(PendulumEpisode::new(Pendulum::default(), PendulumState { theta: PI, theta_dot: 0.0, elapsed: 0 }))
}

/// gymnasium's `Acrobot-v1` (three torques, 500 steps), at rest until the first
/// [`ControlEnv::reset`].
pub fn acrobot() -> Box<dyn ControlEnv> {
    let rest = AcrobotState { theta1: 0.0, theta2: 0.0, dtheta1: 0.0, dtheta2: 0.0, elapsed: 0 };
    Box::new(AcrobotEpisode::new(Acrobot::default(), rest))
}
