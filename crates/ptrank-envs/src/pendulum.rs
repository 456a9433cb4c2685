//! The inverted-pendulum swing-up task, gymnasium's `Pendulum-v1` (gymnasium 1.x,
//! `gymnasium/envs/classic_control/pendulum.py`, wrapped in `TimeLimit(200)` by `gym.make`).
//!
//! Given a state and an action, a step is gymnasium's step in f64, in the same order of
//! operations: the torque is clipped to `[−2, 2]`, the reward
//! `−(θ̂² + 0.1 θ̇² + 0.001 u²)` (θ̂ = θ normalised to `[−π, π)`) is taken on the state before
//! the step, then `θ̇ ← clip(θ̇ + (3g/2l · sin θ + 3/(ml²) · u) · dt, −8, 8)` and `θ ← θ + θ̇ dt`
//! (semi-implicit Euler, dt = 0.05, m = l = 1). θ itself is not wrapped. Observations are
//! gymnasium's float32 `[cos θ, sin θ, θ̇]`. The episode never terminates; it is truncated
//! after [`Pendulum::max_episode_steps`] steps (200), which is why the state counts its steps.
//! `tests/control.rs` checks all of it against gymnasium's own transitions to 1e-9.
//!
//! Two things differ by necessity:
//! - Resets draw `θ ~ U(−π, π)`, `θ̇ ~ U(−1, 1)` from the caller's RNG, so a seed gives other
//!   start states than gymnasium's `reset(seed=…)` (NumPy's PCG64 stream is not reproduced).
//!   To follow a recorded gymnasium episode, start from its recorded state.
//! - gymnasium, fed float32 actions (its action space's dtype), computes the torque terms
//!   `3u` and `0.001u²` in float32 under NumPy 2's promotion rules, which moves θ̇ by up to
//!   ~2e-8 per step; everything here is f64, equal to gymnasium fed float64 actions.
//!
//! ```
//! use ptrank_envs::pendulum::{Pendulum, PendulumState};
//!
//! let env = Pendulum::default();
//! let hanging = PendulumState { theta: std::f64::consts::PI, theta_dot: 0.0, elapsed: 0 };
//! let step = env.transition(&hanging, 5.0); // clipped to the maximum torque, 2
//! assert!(step.state.theta_dot > 0.0);
//! assert!((step.reward + std::f64::consts::PI.powi(2) + 0.004).abs() < 1e-12);
//! ```

use std::f64::consts::PI;

use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use crate::check::Environment;

/// Bound of the angular velocity, rad/s.
pub const MAX_SPEED: f64 = 8.0;
/// Bound of the torque, N m; actions are clipped to `[−MAX_TORQUE, MAX_TORQUE]`.
pub const MAX_TORQUE: f64 = 2.0;
/// Time step, s.
pub const DT: f64 = 0.05;
/// Mass, kg.
pub const MASS: f64 = 1.0;
/// Length, m.
pub const LENGTH: f64 = 1.0;

/// `Pendulum-v1`'s parameters. [`Default`] is `gym.make("Pendulum-v1")`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Pendulum {
    /// Gravitational acceleration, m/s² (gymnasium's `g` argument); 10.0.
    pub g: f64,
    /// Steps after which an episode is truncated (gymnasium's `TimeLimit`); 200.
    pub max_episode_steps: usize,
    /// How many evenly spaced torques in `[−2, 2]` [`Environment::actions`] offers to
    /// planners that need a finite action set (1 offers only 0); 5. `step` takes any torque.
    pub torque_levels: usize,
}

impl Default for Pendulum {
    fn default() -> Self {
        Self { g: 10.0, max_episode_steps: 200, torque_levels: 5 }
    }
}

/// The pendulum's state: gymnasium's `env.unwrapped.state` and the steps taken so far.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PendulumState {
    /// Angle, rad; 0 is upright, counter-clockwise positive, not wrapped.
    pub theta: f64,
    /// Angular velocity, rad/s.
    pub theta_dot: f64,
    /// Steps taken since the reset (for truncation).
    pub elapsed: usize,
}

/// What one step returns, gymnasium's `(obs, reward, terminated, truncated)` with the state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PendulumStep {
    /// The state after the step.
    pub state: PendulumState,
    /// gymnasium's float32 observation of that state.
    pub observation: [f32; 3],
    /// The reward, computed on the state before the step and the clipped torque.
    pub reward: f64,
    /// Always false: the pendulum has no terminal states.
    pub terminated: bool,
    /// The step limit is reached.
    pub truncated: bool,
}

/// `θ` mapped to `[−π, π)` as gymnasium's `angle_normalize` does (a floored modulo).
pub fn angle_normalize(theta: f64) -> f64 {
    (theta + PI).rem_euclid(2.0 * PI) - PI
}

/// `low + (high − low) · U[0, 1)`, the formula of NumPy's `uniform`.
fn uniform(rng: &mut dyn Rng, low: f64, high: f64) -> f64 {
    low + (high - low) * rng.random::<f64>()
}

impl Pendulum {
    /// A start state: `θ ~ U(−π, π)`, `θ̇ ~ U(−1, 1)`, as gymnasium's `reset` draws them (from
    /// `rng`, not gymnasium's stream).
    pub fn reset_state(&self, rng: &mut dyn Rng) -> PendulumState {
        let theta = uniform(rng, -PI, PI);
        let theta_dot = uniform(rng, -1.0, 1.0);
        PendulumState { theta, theta_dot, elapsed: 0 }
    }

    /// gymnasium's observation `[cos θ, sin θ, θ̇]`, in float32 as gymnasium returns it.
    pub fn observation(state: &PendulumState) -> [f32; 3] {
        [state.theta.cos() as f32, state.theta.sin() as f32, state.theta_dot as f32]
    }

    /// One step with torque `u` (clipped to `[−2, 2]`).
    pub fn transition(&self, state: &PendulumState, u: f64) -> PendulumStep {
        let (th, thdot) = (state.theta, state.theta_dot);
        let u = u.clamp(-MAX_TORQUE, MAX_TORQUE);
        // Same expressions, same order as gymnasium, so the f64 results agree to the last bits.
        let cost = angle_normalize(th).powi(2) + 0.1 * (thdot * thdot) + 0.001 * (u * u);
        let accel = 3.0 * self.g / (2.0 * LENGTH) * th.sin() + 3.0 / (MASS * LENGTH * LENGTH) * u;
        let theta_dot = (thdot + accel * DT).clamp(-MAX_SPEED, MAX_SPEED);
        let theta = th + theta_dot * DT;
        let next = PendulumState { theta, theta_dot, elapsed: state.elapsed + 1 };
        PendulumStep {
            state: next,
            observation: Self::observation(&next),
            reward: -cost,
            terminated: false,
            truncated: next.elapsed >= self.max_episode_steps,
        }
    }
}

impl Environment for Pendulum {
    type State = PendulumState;
    /// The torque, N m; clipped to `[−2, 2]`.
    type Action = f64;

    fn reset(&self, rng: &mut dyn Rng) -> PendulumState {
        self.reset_state(rng)
    }

    /// [`Pendulum::torque_levels`] torques evenly spaced over `[−2, 2]`.
    fn actions(&self) -> Vec<f64> {
        match self.torque_levels {
            0 => Vec::new(),
            1 => vec![0.0],
            n => (0..n).map(|i| -MAX_TORQUE + 2.0 * MAX_TORQUE * i as f64 / (n - 1) as f64).collect(),
        }
    }

    /// The episode ends only by truncation.
    fn step(&self, state: &PendulumState, action: f64) -> (PendulumState, f64, bool) {
        let s = self.transition(state, action);
        (s.state, s.reward, s.terminated || s.truncated)
    }

    fn observe(&self, state: &PendulumState) -> Vec<f32> {
        Self::observation(state).to_vec()
    }

    fn obs_dim(&self) -> usize {
        3
    }

    /// Every end is a time limit: the pendulum never terminates.
    fn time_limit_reached(&self, state: &PendulumState) -> bool {
        state.elapsed >= self.max_episode_steps
    }
}

/// A pendulum episode stepped in place, like a gymnasium env: [`PendulumEpisode::state`] and
/// [`PendulumEpisode::set_state`] are `env.unwrapped.state`, so a recorded state can be
/// replayed from.
#[derive(Debug, Clone, PartialEq)]
pub struct PendulumEpisode {
    env: Pendulum,
    state: PendulumState,
}

impl PendulumEpisode {
    /// An episode of `env` at `state`.
    pub fn new(env: Pendulum, state: PendulumState) -> Self {
        Self { env, state }
    }

    /// Starts over from a state drawn from `rng`; returns its observation.
    pub fn reset(&mut self, rng: &mut dyn Rng) -> [f32; 3] {
        self.state = self.env.reset_state(rng);
        Pendulum::observation(&self.state)
    }

    /// Applies torque `u` (clipped to `[−2, 2]`).
    pub fn step(&mut self, u: f64) -> PendulumStep {
        let step = self.env.transition(&self.state, u);
        self.state = step.state;
        step
    }

    /// The current state.
    pub fn state(&self) -> &PendulumState {
        &self.state
    }

    /// Moves the episode to `state` (a recorded one, say).
    pub fn set_state(&mut self, state: PendulumState) {
        self.state = state;
    }

    /// The environment's parameters.
    pub fn env(&self) -> &Pendulum {
        &self.env
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angle_normalize_is_a_floored_modulo() {
        assert_eq!(angle_normalize(0.0), 0.0);
        assert_eq!(angle_normalize(PI), -PI);
        assert!((angle_normalize(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-15);
        assert!((angle_normalize(7.0) - (7.0 - 2.0 * PI)).abs() < 1e-15);
    }

    #[test]
    fn actions_span_the_torque_range() {
        let env = Pendulum::default();
        assert_eq!(env.actions(), vec![-2.0, -1.0, 0.0, 1.0, 2.0]);
        assert_eq!(Pendulum { torque_levels: 1, ..Pendulum::default() }.actions(), vec![0.0]);
    }
}
