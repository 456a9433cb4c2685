//! [`ControlEnv`] for gymnasium's MuJoCo tasks Hopper-v5, HalfCheetah-v5 and Ant-v5
//! ([`crate::mujoco`], `mujoco` feature). The action space is the box of the actuators'
//! control ranges (gymnasium's; `[−1, 1]` per actuator for all three); an action outside it is
//! clamped by MuJoCo while the control cost takes it as it is, as in gymnasium. Observations are
//! gymnasium's f64 observations rounded to f32, as for the other envs. The models load from
//! [`crate::mujoco::assets_dir`] (run `scripts/setup-mujoco.sh` first).
//!
//! ```no_run
//! use ptrank_core::rng_from_seed;
//! use ptrank_envs::control::{Action, mujoco};
//!
//! let mut rng = rng_from_seed(0);
//! let mut env = mujoco::hopper()?;
//! assert_eq!(env.reset(&mut rng).len(), 11);
//! let step = env.step(&Action::Continuous(vec![0.0; 3]), &mut rng)?;
//! assert!(!step.truncated);
//! # Ok::<(), ptrank_core::Error>(())
//! ```

use crate::mujoco::{Ant, HalfCheetah, Hopper, MujocoEpisode, MujocoTask};
use ptrank_core::{Error, Result};
use rand::Rng;

use super::{Action, ActionSpace, ControlEnv, ControlStep};

fn to_f32(obs: &[f64]) -> Vec<f32> {
    obs.iter().map(|&v| v as f32).collect()
}

impl<T: MujocoTask> ControlEnv for MujocoEpisode<T> {
    fn obs_dim(&self) -> usize {
        MujocoEpisode::obs_dim(self)
    }

    fn action_space(&self) -> ActionSpace {
        let (low, high) = self.action_bounds();
        ActionSpace::Box { low, high }
    }

    fn reset(&mut self, rng: &mut dyn Rng) -> Vec<f32> {
        to_f32(&MujocoEpisode::reset(self, rng))
    }

    fn step(&mut self, action: &Action, _rng: &mut dyn Rng) -> Result<ControlStep> {
        let a = match action {
            Action::Continuous(a) if a.len() == self.action_dim() && a.iter().all(|v| v.is_finite()) => a,
            other => {
                return Err(Error::InvalidData(format!(
                    "{} takes {} finite torques, not {other:?}",
                    T::ID,
                    self.action_dim()
                )));
            }
        };
        let s = MujocoEpisode::step(self, a)?;
        Ok(ControlStep {
            obs: to_f32(&s.observation),
            reward: s.reward,
            terminated: s.terminated,
            truncated: s.truncated,
        })
    }
}

/// gymnasium's `Hopper-v5` (3 torques in `[−1, 1]`, 11 observations, 1000 steps), at the
/// model's default pose until the first [`ControlEnv::reset`]. Fails when the model is missing.
pub fn hopper() -> Result<Box<dyn ControlEnv>> {
    Ok(Box::new(MujocoEpisode::new(Hopper::default())?))
}

/// gymnasium's `HalfCheetah-v5` (6 torques in `[−1, 1]`, 17 observations, 1000 steps), at the
/// model's default pose until the first [`ControlEnv::reset`]. Fails when the model is missing.
pub fn half_cheetah() -> Result<Box<dyn ControlEnv>> {
    Ok(Box::new(MujocoEpisode::new(HalfCheetah::default())?))
}

/// gymnasium's `Ant-v5` (8 torques in `[−1, 1]`, 105 observations, 1000 steps), at the model's
/// default pose until the first [`ControlEnv::reset`]. Fails when the model is missing.
pub fn ant() -> Result<Box<dyn ControlEnv>> {
    Ok(Box::new(MujocoEpisode::new(Ant::default())?))
}

#[cfg(test)]
mod tests {
    use ptrank_core::rng_from_seed;

    use super::*;

    /// Needs `libmujoco.so` at run time: an rpath (a build script) or `LD_LIBRARY_PATH`.
    #[test]
    fn mujoco_envs_step_through_the_trait() {
        let mut rng = rng_from_seed(0);
        type Make = fn() -> Result<Box<dyn ControlEnv>>;
        let makers: [(Make, usize, usize); 3] = [(hopper, 11, 3), (half_cheetah, 17, 6), (ant, 105, 8)];
        for (make, dim, nu) in makers {
            let mut env = make().unwrap();
            assert_eq!(env.obs_dim(), dim);
            assert_eq!(env.action_space(), ActionSpace::Box { low: vec![-1.0; nu], high: vec![1.0; nu] });
            env.action_space().validate().unwrap();
            assert_eq!(env.reset(&mut rng).len(), dim);
            let step = env.step(&Action::Continuous(vec![0.1; nu]), &mut rng).unwrap();
            assert_eq!(step.obs.len(), dim);
            assert!(step.reward.is_finite() && !step.truncated);
            assert!(env.step(&Action::Discrete(0), &mut rng).is_err());
            assert!(env.step(&Action::Continuous(vec![0.0; nu + 1]), &mut rng).is_err());
            assert!(env.step(&Action::Continuous(vec![f64::INFINITY; nu]), &mut rng).is_err());
        }
    }
}
