//! # ptrank-rl
//!
//! Deep reinforcement learning on the control tasks of [`ptrank_envs::control`]: [`Ppo`]
//! (proximal policy optimisation with Stable-Baselines3's defaults, on the env's true reward or
//! a learned [`ptrank_core::RewardModel`] through a [`RolloutReward`](ppo::RolloutReward)), recorded
//! [`ControlEpisode`]s (an expert's demonstrations, [`record_episodes`]), and the adversarial
//! imitation learners the paper compares against, GAIL and AIRL ([`adversarial`], after the
//! Python library `imitation`), which drive PPO as their generator.
//!
//! The planners of the grid world and the scanning policy live in `ptrank-plan`; the reward
//! learners in `ptrank-learn`. This crate depends on neither.

pub mod adversarial;
pub mod episodes;
pub mod ppo;

pub use adversarial::{AdversarialConfig, AdversarialKind, AdversarialTrainer};
pub use episodes::{ControlEpisode, record_episodes};
pub use ppo::{LearnLog, Ppo, PpoConfig};
