//! # ptrank-envs
//!
//! Environments where demonstrations are made and policies act, behind one [`Environment`]
//! interface that [`check_environment`] verifies. For now: [`GridWorld`], the paper's
//! Gaussian-attractor grid world (sections "Grid world — optimal demonstrations" and
//! "— exploratory demonstrations"): 10 × 10 cells by default in the study, peak 1, width 1.5.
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

pub mod check;
pub mod grid;

pub use check::{Environment, check_environment};
pub use grid::{Cell, GridAction, GridWorld};
