//! The two-link acrobot, gymnasium's `Acrobot-v1` (gymnasium 1.x,
//! `gymnasium/envs/classic_control/acrobot.py`, wrapped in `TimeLimit(500)` by `gym.make`).
//!
//! Given a state and a torque, a step is gymnasium's step in f64, in the same order of
//! operations: one classical Runge–Kutta step of dt = 0.2 s (gymnasium's `rk4` over
//! `t = [0, dt]`) of the equations of motion in `_dsdt` — Sutton & Barto's book version by
//! default, the NeurIPS-paper version (which lacks a `θ̇₁² sin θ₂` term) as an option — then
//! both angles wrapped into `[−π, π]` by gymnasium's `wrap` and the velocities bounded to
//! `±4π` and `±9π`. The episode terminates when the tip is a link's length above the pivot,
//! `−cos θ₁ − cos(θ₁ + θ₂) > 1`; the reward is −1 per step, 0 on the terminating one. It is
//! truncated after [`Acrobot::max_episode_steps`] steps (500), which is why the state counts
//! its steps. Observations are gymnasium's float32
//! `[cos θ₁, sin θ₁, cos θ₂, sin θ₂, θ̇₁, θ̇₂]`. `tests/control.rs` checks single steps against
//! gymnasium's own to 1e-9 (whole episodes are chaotic: rounding differences grow, so they
//! are not compared).
//!
//! Resets draw the four state variables from `U(−0.1, 0.1)` and round them to f32, as
//! gymnasium does, but from the caller's RNG, so a seed gives other start states than
//! gymnasium's `reset(seed=…)` (NumPy's PCG64 stream is not reproduced). To follow a recorded
//! gymnasium episode, start from its recorded state.
//!
//! The actuator noise `torque_noise_max` (0 by default) needs a random draw per step, so only
//! [`AcrobotEpisode::step`], which takes an RNG, applies it; the pure
//! [`Environment::step`] is the noise-free model.
//!
//! ```
//! use ptrank_envs::acrobot::{Acrobot, AcrobotAction, AcrobotState};
//!
//! let env = Acrobot::default();
//! let rest = AcrobotState { theta1: 0.0, theta2: 0.0, dtheta1: 0.0, dtheta2: 0.0, elapsed: 0 };
//! let step = env.transition(&rest, AcrobotAction::PositiveTorque);
//! assert!(step.state.dtheta2 > 0.0 && !step.terminated);
//! assert_eq!(step.reward, -1.0);
//! ```

use std::f64::consts::PI;

use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use crate::check::Environment;

/// Time step, s.
pub const DT: f64 = 0.2;
/// Length of link 1, m.
pub const LINK_LENGTH_1: f64 = 1.0;
/// Length of link 2, m (it only sets the termination height).
pub const LINK_LENGTH_2: f64 = 1.0;
/// Mass of link 1, kg.
pub const LINK_MASS_1: f64 = 1.0;
/// Mass of link 2, kg.
pub const LINK_MASS_2: f64 = 1.0;
/// Position of link 1's centre of mass along it, m.
pub const LINK_COM_POS_1: f64 = 0.5;
/// Position of link 2's centre of mass along it, m.
pub const LINK_COM_POS_2: f64 = 0.5;
/// Moment of inertia of either link, kg m².
pub const LINK_MOI: f64 = 1.0;
/// Bound of `θ̇₁`, rad/s.
pub const MAX_VEL_1: f64 = 4.0 * PI;
/// Bound of `θ̇₂`, rad/s.
pub const MAX_VEL_2: f64 = 9.0 * PI;
/// Gravitational acceleration in `_dsdt`, m/s².
pub const GRAVITY: f64 = 9.8;

/// Which equations of motion `_dsdt` integrates (gymnasium's `book_or_nips`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AcrobotDynamics {
    /// Sutton & Barto, *Reinforcement Learning: An Introduction*; gymnasium's default.
    #[default]
    Book,
    /// Sutton (1996), NeurIPS 8, whose equation omits the `m₂ l₁ l_c2 θ̇₁² sin θ₂` term.
    Nips,
}

/// The three discrete actions, gymnasium's `Discrete(3)`: torque −1, 0 or +1 N m on the joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum AcrobotAction {
    /// Action 0, torque −1.
    NegativeTorque,
    /// Action 1, torque 0.
    NoTorque,
    /// Action 2, torque +1.
    PositiveTorque,
}

impl AcrobotAction {
    /// All actions, in gymnasium's order.
    pub const ALL: [AcrobotAction; 3] =
        [AcrobotAction::NegativeTorque, AcrobotAction::NoTorque, AcrobotAction::PositiveTorque];

    /// gymnasium's action index, 0, 1 or 2.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The action of a gymnasium action index; `None` past 2.
    pub fn from_index(index: usize) -> Option<Self> {
        Self::ALL.get(index).copied()
    }

    /// The torque, N m (gymnasium's `AVAIL_TORQUE`).
    pub fn torque(self) -> f64 {
        match self {
            AcrobotAction::NegativeTorque => -1.0,
            AcrobotAction::NoTorque => 0.0,
            AcrobotAction::PositiveTorque => 1.0,
        }
    }
}

/// `Acrobot-v1`'s parameters. [`Default`] is `gym.make("Acrobot-v1")`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Acrobot {
    /// The equations of motion; [`AcrobotDynamics::Book`].
    pub dynamics: AcrobotDynamics,
    /// Uniform noise `U(−n, n)` added to the torque by [`AcrobotEpisode::step`]; 0.
    pub torque_noise_max: f64,
    /// Steps after which an episode is truncated (gymnasium's `TimeLimit`); 500.
    pub max_episode_steps: usize,
}

impl Default for Acrobot {
    fn default() -> Self {
        Self { dynamics: AcrobotDynamics::Book, torque_noise_max: 0.0, max_episode_steps: 500 }
    }
}

/// The acrobot's state: gymnasium's `env.unwrapped.state` and the steps taken so far.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AcrobotState {
    /// Angle of link 1 from hanging straight down, rad.
    pub theta1: f64,
    /// Angle of link 2 relative to link 1, rad.
    pub theta2: f64,
    /// Angular velocity of link 1, rad/s.
    pub dtheta1: f64,
    /// Angular velocity of link 2 relative to link 1, rad/s.
    pub dtheta2: f64,
    /// Steps taken since the reset (for truncation).
    pub elapsed: usize,
}

/// What one step returns, gymnasium's `(obs, reward, terminated, truncated)` with the state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AcrobotStep {
    /// The state after the step.
    pub state: AcrobotState,
    /// gymnasium's float32 observation of that state.
    pub observation: [f32; 6],
    /// −1, or 0 on reaching the goal height.
    pub reward: f64,
    /// The tip is above the goal height.
    pub terminated: bool,
    /// The step limit is reached.
    pub truncated: bool,
}

/// `low + (high − low) · U[0, 1)`, the formula of NumPy's `uniform`.
fn uniform(rng: &mut dyn Rng, low: f64, high: f64) -> f64 {
    low + (high - low) * rng.random::<f64>()
}

/// gymnasium's `wrap`: shifts `x` by whole periods `high − low` into `[low, high]`, one
/// period at a time (so the rounding is gymnasium's). Values more than a thousand periods
/// out, where that loop would crawl or never end, are reduced by one modulo instead.
fn wrap(x: f64, low: f64, high: f64) -> f64 {
    let period = high - low;
    if !x.is_finite() || (x - low).abs() > 1e3 * period {
        return if x.is_finite() { low + (x - low).rem_euclid(period) } else { x };
    }
    let mut x = x;
    while x > high {
        x -= period;
    }
    while x < low {
        x += period;
    }
    x
}

/// gymnasium's `bound`, Python's `min(max(x, low), high)` (NaN passes through).
fn bound(x: f64, low: f64, high: f64) -> f64 {
    let x = if low > x { low } else { x };
    if high < x { high } else { x }
}

impl AcrobotState {
    fn to_array(self) -> [f64; 4] {
        [self.theta1, self.theta2, self.dtheta1, self.dtheta2]
    }
}

impl Acrobot {
    /// A start state: each variable `U(−0.1, 0.1)` rounded to f32, as gymnasium's `reset`
    /// draws them (from `rng`, not gymnasium's stream).
    pub fn reset_state(&self, rng: &mut dyn Rng) -> AcrobotState {
        let mut draw = || uniform(rng, -0.1, 0.1) as f32 as f64;
        AcrobotState { theta1: draw(), theta2: draw(), dtheta1: draw(), dtheta2: draw(), elapsed: 0 }
    }

    /// gymnasium's observation `[cos θ₁, sin θ₁, cos θ₂, sin θ₂, θ̇₁, θ̇₂]`, in float32.
    pub fn observation(state: &AcrobotState) -> [f32; 6] {
        let s = state;
        [s.theta1.cos(), s.theta1.sin(), s.theta2.cos(), s.theta2.sin(), s.dtheta1, s.dtheta2].map(|v| v as f32)
    }

    /// Whether the tip is above the goal height, `−cos θ₁ − cos(θ₂ + θ₁) > 1`.
    pub fn is_terminal(state: &AcrobotState) -> bool {
        -state.theta1.cos() - (state.theta2 + state.theta1).cos() > 1.0
    }

    /// One noise-free step with `action`.
    pub fn transition(&self, state: &AcrobotState, action: AcrobotAction) -> AcrobotStep {
        self.transition_with_torque(state, action.torque())
    }

    /// One step with an arbitrary joint torque (an action's torque plus any noise).
    pub fn transition_with_torque(&self, state: &AcrobotState, torque: f64) -> AcrobotStep {
        let [t1, t2, v1, v2] = self.runge_kutta(state.to_array(), torque);
        let next = AcrobotState {
            theta1: wrap(t1, -PI, PI),
            theta2: wrap(t2, -PI, PI),
            dtheta1: bound(v1, -MAX_VEL_1, MAX_VEL_1),
            dtheta2: bound(v2, -MAX_VEL_2, MAX_VEL_2),
            elapsed: state.elapsed + 1,
        };
        let terminated = Self::is_terminal(&next);
        AcrobotStep {
            state: next,
            observation: Self::observation(&next),
            reward: if terminated { 0.0 } else { -1.0 },
            terminated,
            truncated: next.elapsed >= self.max_episode_steps,
        }
    }

    /// gymnasium's `rk4(_dsdt, s, [0, dt])`: one classical Runge–Kutta step. gymnasium carries
    /// the torque as a fifth state variable with zero derivative; here it is a constant.
    fn runge_kutta(&self, y0: [f64; 4], torque: f64) -> [f64; 4] {
        let dt = DT;
        let dt2 = dt / 2.0;
        let shifted = |k: [f64; 4], h: f64| std::array::from_fn(|i| y0[i] + h * k[i]);
        let k1 = self.derivatives(y0, torque);
        let k2 = self.derivatives(shifted(k1, dt2), torque);
        let k3 = self.derivatives(shifted(k2, dt2), torque);
        let k4 = self.derivatives(shifted(k3, dt), torque);
        let w = dt / 6.0;
        std::array::from_fn(|i| y0[i] + w * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
    }

    /// gymnasium's `_dsdt`: `[θ̇₁, θ̇₂, θ̈₁, θ̈₂]` with joint torque `a`, written as gymnasium
    /// writes it (same association of every sum and product, `cos(θ − π/2)` kept) so the f64
    /// results agree to the last bits.
    fn derivatives(&self, s: [f64; 4], a: f64) -> [f64; 4] {
        let (m1, m2, l1) = (LINK_MASS_1, LINK_MASS_2, LINK_LENGTH_1);
        let (lc1, lc2, i1, i2, g) = (LINK_COM_POS_1, LINK_COM_POS_2, LINK_MOI, LINK_MOI, GRAVITY);
        let [theta1, theta2, dtheta1, dtheta2] = s;
        let d1 = m1 * (lc1 * lc1) + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * theta2.cos()) + i1 + i2;
        let d2 = m2 * (lc2 * lc2 + l1 * lc2 * theta2.cos()) + i2;
        let phi2 = m2 * lc2 * g * (theta1 + theta2 - PI / 2.0).cos();
        let phi1 = -m2 * l1 * lc2 * (dtheta2 * dtheta2) * theta2.sin()
            - 2.0 * m2 * l1 * lc2 * dtheta2 * dtheta1 * theta2.sin()
            + (m1 * lc1 + m2 * l1) * g * (theta1 - PI / 2.0).cos()
            + phi2;
        let denominator = m2 * (lc2 * lc2) + i2 - (d2 * d2) / d1;
        let ddtheta2 = match self.dynamics {
            AcrobotDynamics::Nips => (a + d2 / d1 * phi1 - phi2) / denominator,
            AcrobotDynamics::Book => {
                (a + d2 / d1 * phi1 - m2 * l1 * lc2 * (dtheta1 * dtheta1) * theta2.sin() - phi2) / denominator
            }
        };
        let ddtheta1 = -(d2 * ddtheta2 + phi1) / d1;
        [dtheta1, dtheta2, ddtheta1, ddtheta2]
    }
}

impl Environment for Acrobot {
    type State = AcrobotState;
    type Action = AcrobotAction;

    fn reset(&self, rng: &mut dyn Rng) -> AcrobotState {
        self.reset_state(rng)
    }

    fn actions(&self) -> Vec<AcrobotAction> {
        AcrobotAction::ALL.to_vec()
    }

    /// The noise-free step; the episode ends on termination or truncation.
    fn step(&self, state: &AcrobotState, action: AcrobotAction) -> (AcrobotState, f64, bool) {
        let s = self.transition(state, action);
        (s.state, s.reward, s.terminated || s.truncated)
    }

    /// The step limit without the tip above the bar.
    fn time_limit_reached(&self, state: &AcrobotState) -> bool {
        state.elapsed >= self.max_episode_steps && !Self::is_terminal(state)
    }

    fn observe(&self, state: &AcrobotState) -> Vec<f32> {
        Self::observation(state).to_vec()
    }

    fn obs_dim(&self) -> usize {
        6
    }
}

/// An acrobot episode stepped in place, like a gymnasium env: [`AcrobotEpisode::state`] and
/// [`AcrobotEpisode::set_state`] are `env.unwrapped.state`, so a recorded state can be
/// replayed from.
#[derive(Debug, Clone, PartialEq)]
pub struct AcrobotEpisode {
    env: Acrobot,
    state: AcrobotState,
}

impl AcrobotEpisode {
    /// An episode of `env` at `state`.
    pub fn new(env: Acrobot, state: AcrobotState) -> Self {
        Self { env, state }
    }

    /// Starts over from a state drawn from `rng`; returns its observation.
    pub fn reset(&mut self, rng: &mut dyn Rng) -> [f32; 6] {
        self.state = self.env.reset_state(rng);
        Acrobot::observation(&self.state)
    }

    /// Applies `action`, with torque noise `U(−n, n)` drawn from `rng` when
    /// [`Acrobot::torque_noise_max`] `n > 0` (nothing is drawn otherwise).
    pub fn step(&mut self, action: AcrobotAction, rng: &mut dyn Rng) -> AcrobotStep {
        let mut torque = action.torque();
        let noise = self.env.torque_noise_max;
        if noise > 0.0 {
            torque += uniform(rng, -noise, noise);
        }
        let step = self.env.transition_with_torque(&self.state, torque);
        self.state = step.state;
        step
    }

    /// The current state.
    pub fn state(&self) -> &AcrobotState {
        &self.state
    }

    /// Moves the episode to `state` (a recorded one, say).
    pub fn set_state(&mut self, state: AcrobotState) {
        self.state = state;
    }

    /// The environment's parameters.
    pub fn env(&self) -> &Acrobot {
        &self.env
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_shifts_by_whole_periods_and_bound_clamps() {
        assert_eq!(wrap(0.5, -PI, PI), 0.5);
        assert_eq!(wrap(PI, -PI, PI), PI);
        assert!((wrap(4.0, -PI, PI) - (4.0 - 2.0 * PI)).abs() < 1e-15);
        assert!((wrap(-10.0, -PI, PI) - (-10.0 + 4.0 * PI)).abs() < 1e-14);
        assert!(wrap(1e300, -PI, PI).abs() <= PI);
        assert!(wrap(f64::NAN, -PI, PI).is_nan());
        assert_eq!(bound(20.0, -MAX_VEL_1, MAX_VEL_1), MAX_VEL_1);
        assert_eq!(bound(-1.0, -MAX_VEL_1, MAX_VEL_1), -1.0);
        assert!(bound(f64::NAN, -1.0, 1.0).is_nan());
    }

    #[test]
    fn action_indices_round_trip() {
        for a in AcrobotAction::ALL {
            assert_eq!(AcrobotAction::from_index(a.index()), Some(a));
        }
        assert_eq!(AcrobotAction::from_index(3), None);
        assert_eq!(AcrobotAction::ALL.map(AcrobotAction::torque), [-1.0, 0.0, 1.0]);
    }
}
