//! # ptrank-policy
//!
//! Demonstrators and planners. For now: [`GpMpcExplorer`], the exploratory grid-world
//! demonstrator of the paper's "Grid world — exploratory demonstrations".
//!
//! ```
//! use ptrank_core::rng_from_seed;
//! use ptrank_envs::GridWorld;
//! use ptrank_policy::GpMpcExplorer;
//!
//! let mut rng = rng_from_seed(1);
//! let world = GridWorld::random(8, &mut rng);
//! let path = GpMpcExplorer::default().demonstrate(&world, (0, 0), &mut rng).unwrap();
//! assert_eq!(path[0], (0, 0));
//! ```

pub mod explorer;

pub use explorer::GpMpcExplorer;
