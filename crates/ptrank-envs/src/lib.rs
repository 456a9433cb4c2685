//! # ptrank-envs
//!
//! Environments where demonstrations are made and policies act. For now: [`GridWorld`], the
//! paper's Gaussian-attractor grid world (sections "Grid world — optimal demonstrations" and
//! "— exploratory demonstrations").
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

pub mod grid;

pub use grid::{Cell, GridAction, GridWorld};
