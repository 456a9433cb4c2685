//! `Hopper-v5` (gymnasium 1.4.0, `gymnasium/envs/mujoco/hopper_v5.py`).

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::{MujocoEnv, MujocoTask, RewardTerms, control_cost, uniform_around};

/// `Hopper-v5`'s keyword arguments; [`Default`] is `gym.make("Hopper-v5")`. The observation is
/// `qpos[1:] ++ clip(qvel, −10, 10)` (11 values; the x position is left out), the reward
/// `forward_reward_weight · ẋ + healthy_reward · healthy − ctrl_cost_weight · Σ aᵢ²`. Healthy
/// means every value of `(qpos ++ qvel)[2:]` inside `healthy_state_range`, the height `qpos[1]`
/// inside `healthy_z_range` and the angle `qpos[2]` inside `healthy_angle_range`, all open
/// intervals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Hopper {
    /// Simulation steps (of 0.002 s) per env step; 4.
    pub frame_skip: usize,
    /// Weight of the forward velocity; 1.
    pub forward_reward_weight: f64,
    /// Weight of the control cost; 1e-3.
    pub ctrl_cost_weight: f64,
    /// Reward per healthy step; 1.
    pub healthy_reward: f64,
    /// An unhealthy state ends the episode; true.
    pub terminate_when_unhealthy: bool,
    /// Open bounds of `(qpos ++ qvel)[2:]`; (−100, 100).
    pub healthy_state_range: [f64; 2],
    /// Open bounds of the height `qpos[1]`; (0.7, ∞).
    pub healthy_z_range: [f64; 2],
    /// Open bounds of the torso angle `qpos[2]`; (−0.2, 0.2).
    pub healthy_angle_range: [f64; 2],
    /// Resets add `U(−s, s)` to every position and velocity; 5e-3.
    pub reset_noise_scale: f64,
    /// Steps after which an episode is truncated; 1000.
    pub max_episode_steps: usize,
}

impl Default for Hopper {
    fn default() -> Self {
        Self {
            frame_skip: 4,
            forward_reward_weight: 1.0,
            ctrl_cost_weight: 1e-3,
            healthy_reward: 1.0,
            terminate_when_unhealthy: true,
            healthy_state_range: [-100.0, 100.0],
            healthy_z_range: [0.7, f64::INFINITY],
            healthy_angle_range: [-0.2, 0.2],
            reset_noise_scale: 5e-3,
            max_episode_steps: 1000,
        }
    }
}

/// `low < x < high` (false for NaN).
fn inside(x: f64, [low, high]: [f64; 2]) -> bool {
    low < x && x < high
}

impl MujocoTask for Hopper {
    const ID: &'static str = "Hopper-v5";
    const XML: &'static str = "hopper.xml";

    fn frame_skip(&self) -> usize {
        self.frame_skip
    }

    fn max_episode_steps(&self) -> usize {
        self.max_episode_steps
    }

    fn obs_dim(&self, sim: &MujocoEnv) -> usize {
        sim.nq() - 1 + sim.nv()
    }

    fn reset_state(&self, sim: &MujocoEnv, rng: &mut dyn Rng) -> (Vec<f64>, Vec<f64>) {
        let qpos = uniform_around(sim.init_qpos(), self.reset_noise_scale, rng);
        let qvel = uniform_around(sim.init_qvel(), self.reset_noise_scale, rng);
        (qpos, qvel)
    }

    fn observation(&self, sim: &MujocoEnv) -> Vec<f64> {
        let mut obs = sim.qpos()[1..].to_vec();
        obs.extend(sim.qvel().iter().map(|v| v.clamp(-10.0, 10.0)));
        obs
    }

    fn x_position(&self, sim: &MujocoEnv) -> f64 {
        sim.qpos()[0]
    }

    fn is_healthy(&self, sim: &MujocoEnv) -> bool {
        let (qpos, qvel) = (sim.qpos(), sim.qvel());
        let state_ok = qpos[2..].iter().chain(qvel).all(|&v| inside(v, self.healthy_state_range));
        state_ok && inside(qpos[1], self.healthy_z_range) && inside(qpos[2], self.healthy_angle_range)
    }

    fn terminate_when_unhealthy(&self) -> bool {
        self.terminate_when_unhealthy
    }

    fn reward_terms(&self, _sim: &MujocoEnv, x_velocity: f64, healthy: bool, action: &[f64]) -> RewardTerms {
        RewardTerms {
            forward: self.forward_reward_weight * x_velocity,
            healthy: if healthy { self.healthy_reward } else { 0.0 },
            ctrl_cost: control_cost(self.ctrl_cost_weight, action),
            contact_cost: 0.0,
        }
    }
}
