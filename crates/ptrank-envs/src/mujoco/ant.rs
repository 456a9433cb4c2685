//! `Ant-v5` (gymnasium 1.4.0, `gymnasium/envs/mujoco/ant_v5.py`).

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::{MujocoEnv, MujocoTask, RewardTerms, control_cost, normal_around, uniform_around};

/// The body whose x position gives the forward velocity, gymnasium's `main_body = 1` (the torso).
const MAIN_BODY: usize = 1;

/// `Ant-v5`'s keyword arguments; [`Default`] is `gym.make("Ant-v5")`. The observation is
/// `qpos[2:] ++ qvel ++ clip(cfrc_ext[1:], contact_force_range)` (13 + 14 + 13 · 6 = 105
/// values; the x, y position and the world body's forces are left out), the reward
/// `forward_reward_weight · ẋ + healthy_reward · healthy − ctrl_cost_weight · Σ aᵢ² −
/// contact_cost_weight · Σ clip(cfrc_ext)²`, ẋ being the torso frame's (`data.xpos[1]`). Healthy
/// means every position and velocity finite and the torso height `qpos[2]` inside the closed
/// `healthy_z_range`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ant {
    /// Simulation steps (of 0.01 s) per env step; 5.
    pub frame_skip: usize,
    /// Weight of the forward velocity; 1.
    pub forward_reward_weight: f64,
    /// Weight of the control cost; 0.5.
    pub ctrl_cost_weight: f64,
    /// Weight of the contact cost; 5e-4.
    pub contact_cost_weight: f64,
    /// Reward per healthy step; 1.
    pub healthy_reward: f64,
    /// An unhealthy state ends the episode; true.
    pub terminate_when_unhealthy: bool,
    /// Closed bounds of the torso height `qpos[2]`; [0.2, 1.0].
    pub healthy_z_range: [f64; 2],
    /// Every `cfrc_ext` value is clipped to this range, for the observation and the contact
    /// cost; [−1, 1].
    pub contact_force_range: [f64; 2],
    /// Resets add `U(−s, s)` to every position and `s · N(0, 1)` to every velocity; 0.1.
    pub reset_noise_scale: f64,
    /// Steps after which an episode is truncated; 1000.
    pub max_episode_steps: usize,
}

impl Default for Ant {
    fn default() -> Self {
        Self {
            frame_skip: 5,
            forward_reward_weight: 1.0,
            ctrl_cost_weight: 0.5,
            contact_cost_weight: 5e-4,
            healthy_reward: 1.0,
            terminate_when_unhealthy: true,
            healthy_z_range: [0.2, 1.0],
            contact_force_range: [-1.0, 1.0],
            reset_noise_scale: 0.1,
            max_episode_steps: 1000,
        }
    }
}

impl Ant {
    /// NumPy's `clip(x, low, high)` (NaN stays NaN).
    fn clip_force(&self, x: f64) -> f64 {
        let [low, high] = self.contact_force_range;
        if x.is_nan() { x } else { x.max(low).min(high) }
    }
}

impl MujocoTask for Ant {
    const ID: &'static str = "Ant-v5";
    const XML: &'static str = "ant.xml";

    fn frame_skip(&self) -> usize {
        self.frame_skip
    }

    fn max_episode_steps(&self) -> usize {
        self.max_episode_steps
    }

    fn obs_dim(&self, sim: &MujocoEnv) -> usize {
        sim.nq() - 2 + sim.nv() + 6 * (sim.nbody() - 1)
    }

    fn reset_state(&self, sim: &MujocoEnv, rng: &mut dyn Rng) -> (Vec<f64>, Vec<f64>) {
        let qpos = uniform_around(sim.init_qpos(), self.reset_noise_scale, rng);
        let qvel = normal_around(sim.init_qvel(), self.reset_noise_scale, rng);
        (qpos, qvel)
    }

    fn observation(&self, sim: &MujocoEnv) -> Vec<f64> {
        let mut obs = sim.qpos()[2..].to_vec();
        obs.extend_from_slice(sim.qvel());
        obs.extend(sim.cfrc_ext()[1..].iter().flatten().map(|&f| self.clip_force(f)));
        obs
    }

    fn x_position(&self, sim: &MujocoEnv) -> f64 {
        sim.xpos(MAIN_BODY)[0]
    }

    fn is_healthy(&self, sim: &MujocoEnv) -> bool {
        let [low, high] = self.healthy_z_range;
        let finite = sim.qpos().iter().chain(sim.qvel()).all(|v| v.is_finite());
        finite && low <= sim.qpos()[2] && sim.qpos()[2] <= high
    }

    fn terminate_when_unhealthy(&self) -> bool {
        self.terminate_when_unhealthy
    }

    fn reward_terms(&self, sim: &MujocoEnv, x_velocity: f64, healthy: bool, action: &[f64]) -> RewardTerms {
        let contact: f64 = sim
            .cfrc_ext()
            .iter()
            .flatten()
            .map(|&f| {
                let c = self.clip_force(f);
                c * c
            })
            .sum();
        RewardTerms {
            forward: x_velocity * self.forward_reward_weight,
            healthy: if healthy { self.healthy_reward } else { 0.0 },
            ctrl_cost: control_cost(self.ctrl_cost_weight, action),
            contact_cost: self.contact_cost_weight * contact,
        }
    }
}
