//! # ptrank-envs
//!
//! Environments where demonstrations are made and policies act, behind one trait family:
//! - [`ControlEnv`] ([`control`]), the step interface of a gymnasium env, stepped in place, that
//!   **every** environment implements and [`check_control_env`] verifies — what PPO, recorded
//!   episodes and scanning loops drive;
//! - [`Environment`] ([`check`]), explicit state with a pure `step(state, action)`, for the
//!   planners that branch from any state (value iteration, the GP-MPC explorer), verified by
//!   [`check_environment`]; [`control::Stepped`] turns one into a [`ControlEnv`].
//!
//! | environment | [`Environment`] | [`ControlEnv`] |
//! |---|---|---|
//! | [`GridWorld`] | yes | [`control::Stepped`] |
//! | [`Pendulum`], [`Acrobot`] | yes (discrete torques) | [`control::pendulum`], [`control::acrobot`] (gymnasium's spaces) |
//! | [`UltrasoundPhantom`] | — (continuous poses) | [`control::ScanEpisode`] |
//! | MuJoCo Hopper, HalfCheetah, Ant | — (simulator state) | `control::mujoco` |
//!
//! The environments: [`GridWorld`], the paper's Gaussian-attractor
//! grid world (sections "Grid world — optimal demonstrations" and "— exploratory
//! demonstrations"): 10 × 10 cells by default in the study, peak 1, width 1.5;
//! [`UltrasoundPhantom`], a simulated B-mode imaging phantom for the ultrasound study; and
//! [`Pendulum`] and [`Acrobot`], gymnasium's Pendulum-v1 and Acrobot-v1, step for step.
//! With the `mujoco` feature, the module `mujoco` adds gymnasium's Hopper-v5, HalfCheetah-v5 and Ant-v5 on MuJoCo 3.17.0.
//!
//! ```
//! use ptrank_envs::{GridAction, GridWorld};
//! use ptrank_core::rng_from_seed;
//!
//! let world = GridWorld::random(10, &mut rng_from_seed(0));
//! let next = world.step((0, 0), GridAction::Left);
//! assert_eq!(next, (0, 0)); // walls clamp
//! assert!(world.reward(world.goal) >= world.reward(next));
//! ```

pub mod acrobot;
pub mod check;
pub mod control;
pub mod grid;
#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod pendulum;
pub mod ultrasound;

pub use acrobot::{Acrobot, AcrobotAction, AcrobotDynamics, AcrobotEpisode, AcrobotState, AcrobotStep};
pub use check::{Environment, check_environment};
pub use control::{Action, ActionSpace, ControlEnv, ControlStep, ScanEpisode, Stepped, check_control_env};
pub use grid::{Cell, GridAction, GridWorld};
pub use pendulum::{Pendulum, PendulumEpisode, PendulumState, PendulumStep};
pub use ultrasound::{Contact, Frame, PhantomConfig, UltrasoundPhantom};
