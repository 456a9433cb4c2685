//! # ptrank-plan
//!
//! Planners and demonstrators — everything that acts by planning on a model rather than by
//! learning a policy: [`ValueIteration`] (greedy, finite-horizon or discounted, with a
//! risk-aware reward `mean + κ·std`), [`soft_value_iteration`] and [`visitation_frequencies`]
//! for maximum-entropy IRL, the [`optimal_demonstration`] of the grid world,
//! [`GpMpcExplorer`], the exploratory demonstrator of the paper's "Grid world — exploratory
//! demonstrations", and [`BayesOptUcb`], the Bayesian-optimisation (UCB) scanning policy of
//! "Active viewpoint selection", with an ask/tell interface for driving a robot.
//!
//! Deep reinforcement learning (PPO, GAIL, AIRL) lives in `ptrank-rl`.
//!
//! ```
//! use ptrank_core::rng_from_seed;
//! use ptrank_envs::GridWorld;
//! use ptrank_plan::GpMpcExplorer;
//!
//! let mut rng = rng_from_seed(1);
//! let world = GridWorld::random(8, &mut rng);
//! let path = GpMpcExplorer::default().demonstrate(&world, (0, 0), &mut rng).unwrap();
//! assert_eq!(path[0], (0, 0));
//! ```

pub mod bayes_opt;
pub mod explorer;
pub mod optimal;
pub mod value_iteration;

pub use bayes_opt::{BayesOptConfig, BayesOptUcb, Pose, Trace};
pub use explorer::GpMpcExplorer;
pub use optimal::optimal_demonstration;
pub use value_iteration::{
    Horizon, Plan, SoftPlan, TabularMdp, ValueIteration, grid_index, grid_rewards, grid_rewards_risk_aware, risk_aware,
    soft_value_iteration, visitation_frequencies,
};
