//! The step interface of every environment: a gymnasium-like [`ControlEnv`] with an
//! [`ActionSpace`] of discrete choices or a box, stepped in place. Reinforcement learning
//! (`ptrank_rl::ppo`) and recorded episodes drive it. It is implemented by the classic-control
//! tasks ([`pendulum`], [`acrobot`]), the MuJoCo tasks (`mujoco`, with the `mujoco` feature), the
//! ultrasound phantom ([`ScanEpisode`]: the action is the pose the probe moves to), and, through
//! [`Stepped`], by every explicit-state [`Environment`] (the grid world, and the pendulum and
//! acrobot with discrete actions). [`check_control_env`] checks the contract.
//!
//! An env steps in place, like a gymnasium env inside `gym.make`'s `TimeLimit`: a step reports
//! `terminated` (a terminal state was reached) apart from `truncated` (the step limit was hit),
//! because a learner bootstraps the value of the last state only in the second case. Every
//! random draw (start states, actuator noise) comes from the caller's RNG.
//!
//! ```
//! use ptrank_core::rng_from_seed;
//! use ptrank_envs::control::{Action, ActionSpace, pendulum};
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

use crate::check::Environment;
use crate::{
    Acrobot, AcrobotAction, AcrobotEpisode, AcrobotState, Frame, Pendulum, PendulumEpisode, PendulumState,
    UltrasoundPhantom, pendulum::MAX_TORQUE,
};
use ptrank_core::{Error, Result};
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

/// Any explicit-state [`Environment`] as a [`ControlEnv`]: discrete actions (the index into
/// [`Environment::actions`]), the episode truncated after `max_steps` steps.
#[derive(Debug, Clone)]
pub struct Stepped<E: Environment> {
    env: E,
    state: E::State,
    actions: Vec<E::Action>,
    max_steps: usize,
    elapsed: usize,
}

impl<E: Environment> Stepped<E> {
    /// Wraps `env` for episodes of at most `max_steps` steps (≥ 1; the env's own time limit, if
    /// shorter, also truncates); `start` is the state until the first [`ControlEnv::reset`].
    pub fn new(env: E, start: E::State, max_steps: usize) -> Result<Self> {
        if max_steps == 0 {
            return Err(Error::InvalidConfig("an episode needs max_steps ≥ 1".into()));
        }
        let actions = env.actions();
        Ok(Self { env, state: start, actions, max_steps, elapsed: 0 })
    }

    /// The current state.
    pub fn state(&self) -> &E::State {
        &self.state
    }
}

impl<E: Environment + Send> ControlEnv for Stepped<E>
where
    E::State: Send,
    E::Action: Send,
{
    fn obs_dim(&self) -> usize {
        self.env.obs_dim()
    }

    fn action_space(&self) -> ActionSpace {
        ActionSpace::Discrete(self.actions.len())
    }

    fn reset(&mut self, rng: &mut dyn Rng) -> Vec<f32> {
        self.state = self.env.reset(rng);
        self.elapsed = 0;
        self.env.observe(&self.state)
    }

    fn step(&mut self, action: &Action, _rng: &mut dyn Rng) -> Result<ControlStep> {
        let a = match action {
            Action::Discrete(i) if *i < self.actions.len() => self.actions[*i],
            other => {
                return Err(Error::InvalidData(format!(
                    "this environment takes an action index below {}, not {other:?}",
                    self.actions.len()
                )));
            }
        };
        let (next, reward, done) = self.env.step(&self.state, a);
        let terminated = done && !self.env.time_limit_reached(&next);
        self.state = next;
        self.elapsed += 1;
        Ok(ControlStep {
            obs: self.env.observe(&self.state),
            reward,
            terminated,
            truncated: !terminated && (done || self.elapsed >= self.max_steps),
        })
    }
}

/// The ultrasound phantom as a [`ControlEnv`], the set-up of the paper's scanning policy: the
/// action is the pose (x, y, z in metres) the probe moves to, inside the phantom's
/// [`UltrasoundPhantom::search_volume`] (a pose outside it is clamped to it); the observation is
/// the B-mode image seen there (`image_size²` pixels) and the reward the ground-truth
/// [`Frame::quality`]. No state is terminal; an episode is truncated after `max_steps` poses.
/// A reset puts the probe at a uniformly drawn pose of the search volume.
#[derive(Debug, Clone)]
pub struct ScanEpisode {
    phantom: UltrasoundPhantom,
    max_steps: usize,
    elapsed: usize,
    pose: [f64; 3],
}

impl ScanEpisode {
    /// Scans `phantom` for episodes of `max_steps` poses (≥ 1); the probe starts at the centre
    /// of the search volume.
    pub fn new(phantom: UltrasoundPhantom, max_steps: usize) -> Result<Self> {
        if max_steps == 0 {
            return Err(Error::InvalidConfig("a scan needs max_steps ≥ 1".into()));
        }
        let (lo, hi) = phantom.search_volume();
        let pose = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.5 * (lo[2] + hi[2])];
        Ok(Self { phantom, max_steps, elapsed: 0, pose })
    }

    /// The probe's pose.
    pub fn pose(&self) -> [f64; 3] {
        self.pose
    }

    fn frame(&self) -> Frame {
        self.phantom.render(self.pose)
    }
}

impl ControlEnv for ScanEpisode {
    fn obs_dim(&self) -> usize {
        self.phantom.config().image_size * self.phantom.config().image_size
    }

    fn action_space(&self) -> ActionSpace {
        let (low, high) = self.phantom.search_volume();
        ActionSpace::Box { low: low.to_vec(), high: high.to_vec() }
    }

    fn reset(&mut self, rng: &mut dyn Rng) -> Vec<f32> {
        let (lo, hi) = self.phantom.search_volume();
        self.pose = std::array::from_fn(|k| lo[k] + (hi[k] - lo[k]) * rand::RngExt::random::<f64>(rng));
        self.elapsed = 0;
        self.frame().pixels
    }

    fn step(&mut self, action: &Action, _rng: &mut dyn Rng) -> Result<ControlStep> {
        let (lo, hi) = self.phantom.search_volume();
        match action {
            Action::Continuous(a) if a.len() == 3 && a.iter().all(|v| v.is_finite()) => {
                self.pose = std::array::from_fn(|k| a[k].clamp(lo[k], hi[k]));
            }
            other => {
                return Err(Error::InvalidData(format!(
                    "the scanner takes a finite probe pose (x, y, z in metres), not {other:?}"
                )));
            }
        }
        self.elapsed += 1;
        let frame = self.frame();
        Ok(ControlStep {
            obs: frame.pixels,
            reward: frame.quality,
            terminated: false,
            truncated: self.elapsed >= self.max_steps,
        })
    }
}

/// Checks a [`ControlEnv`] against its contract (in the spirit of gymnasium's `check_env`); the
/// error names the first property that fails: a valid action space; resets reproducible from
/// one seed; observations of `obs_dim` finite values; finite rewards; actions drawn from the
/// space accepted, an action of the other kind refused; every episode (two are run, each after
/// a reset) ends within `max_steps` steps, by termination or truncation. Steps are numbered from 1.
pub fn check_control_env(env: &mut dyn ControlEnv, seed: u64, max_steps: usize) -> std::result::Result<(), String> {
    use rand::RngExt;
    let space = env.action_space();
    space.validate().map_err(|e| e.to_string())?;
    let a = env.reset(&mut ptrank_core::rng_from_seed(seed));
    let b = env.reset(&mut ptrank_core::rng_from_seed(seed));
    if a != b {
        return Err("reset is not reproducible from one seed".into());
    }
    let wrong = match &space {
        ActionSpace::Discrete(_) => Action::Continuous(vec![0.0]),
        ActionSpace::Box { .. } => Action::Discrete(0),
    };
    if env.step(&wrong, &mut ptrank_core::rng_from_seed(seed)).is_ok() {
        return Err(format!("an action of the wrong kind ({wrong:?}) was accepted"));
    }
    let mut rng = ptrank_core::rng_from_seed(seed ^ 0x5EED);
    for episode in 0..2 {
        let obs = env.reset(&mut rng);
        let dim = env.obs_dim();
        if obs.len() != dim || obs.iter().any(|v| !v.is_finite()) {
            return Err(format!("episode {episode}: the reset observation is not {dim} finite values"));
        }
        let mut t = 0;
        loop {
            let action = match &space {
                ActionSpace::Discrete(n) => Action::Discrete(rng.random_range(0..*n)),
                ActionSpace::Box { low, high } => {
                    Action::Continuous(low.iter().zip(high).map(|(l, h)| l + (h - l) * rng.random::<f64>()).collect())
                }
            };
            t += 1;
            let step = env.step(&action, &mut rng).map_err(|e| format!("episode {episode} step {t}: {e}"))?;
            if step.obs.len() != dim || step.obs.iter().any(|v| !v.is_finite()) {
                return Err(format!("episode {episode} step {t}: the observation is not {dim} finite values"));
            }
            if !step.reward.is_finite() {
                return Err(format!("episode {episode} step {t}: reward {} is not finite", step.reward));
            }
            if step.terminated || step.truncated {
                break;
            }
            if t >= max_steps {
                return Err(format!("episode {episode} did not end within {max_steps} steps"));
            }
        }
    }
    Ok(())
}
