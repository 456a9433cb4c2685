//! `HalfCheetah-v5` (gymnasium 1.4.0, `gymnasium/envs/mujoco/half_cheetah_v5.py`).

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::{MujocoEnv, MujocoTask, RewardTerms, control_cost, normal_around, uniform_around};

/// `HalfCheetah-v5`'s keyword arguments; [`Default`] is `gym.make("HalfCheetah-v5")`. The
/// observation is `qpos[1:] ++ qvel` (17 values; the x position is left out), the reward
/// `forward_reward_weight · ẋ − ctrl_cost_weight · Σ aᵢ²`. It never terminates; episodes end by
/// truncation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HalfCheetah {
    /// Simulation steps (of 0.01 s) per env step; 5.
    pub frame_skip: usize,
    /// Weight of the forward velocity; 1.
    pub forward_reward_weight: f64,
    /// Weight of the control cost; 0.1.
    pub ctrl_cost_weight: f64,
    /// Resets add `U(−s, s)` to every position and `s · N(0, 1)` to every velocity; 0.1.
    pub reset_noise_scale: f64,
    /// Steps after which an episode is truncated; 1000.
    pub max_episode_steps: usize,
}

impl Default for HalfCheetah {
    fn default() -> Self {
        Self {
            frame_skip: 5,
            forward_reward_weight: 1.0,
            ctrl_cost_weight: 0.1,
            reset_noise_scale: 0.1,
            max_episode_steps: 1000,
        }
    }
}

impl MujocoTask for HalfCheetah {
    const ID: &'static str = "HalfCheetah-v5";
    const XML: &'static str = "half_cheetah.xml";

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
        let qvel = normal_around(sim.init_qvel(), self.reset_noise_scale, rng);
        (qpos, qvel)
    }

    fn observation(&self, sim: &MujocoEnv) -> Vec<f64> {
        let mut obs = sim.qpos()[1..].to_vec();
        obs.extend_from_slice(sim.qvel());
        obs
    }

    fn x_position(&self, sim: &MujocoEnv) -> f64 {
        sim.qpos()[0]
    }

    fn is_healthy(&self, _sim: &MujocoEnv) -> bool {
        true
    }

    fn terminate_when_unhealthy(&self) -> bool {
        false
    }

    fn reward_terms(&self, _sim: &MujocoEnv, x_velocity: f64, _healthy: bool, action: &[f64]) -> RewardTerms {
        RewardTerms {
            forward: self.forward_reward_weight * x_velocity,
            healthy: 0.0,
            ctrl_cost: control_cost(self.ctrl_cost_weight, action),
            contact_cost: 0.0,
        }
    }
}
