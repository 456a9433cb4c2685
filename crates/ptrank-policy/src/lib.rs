//! # ptrank-policy
//!
//! Demonstrators and planners: [`ValueIteration`] (greedy, finite-horizon or discounted, with a
//! risk-aware reward `mean + κ·std`), [`soft_value_iteration`] and [`visitation_frequencies`]
//! for maximum-entropy IRL, the [`optimal_demonstration`] of the grid world,
//! [`GpMpcExplorer`], the exploratory demonstrator of the paper's "Grid world — exploratory
//! demonstrations", and [`BayesOptUcb`], the Bayesian-optimisation (UCB) scanning policy of
//! "Active viewpoint selection", with an ask/tell interface for driving a robot.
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

pub mod bayes_opt;
pub mod control_env;
pub mod episodes;
pub mod explorer;
pub mod optimal;
pub mod ppo;
pub mod value_iteration;

pub use bayes_opt::{BayesOptConfig, BayesOptUcb, Pose, Trace};
pub use control_env::{Action, ActionSpace, ControlEnv, ControlStep};
pub use episodes::{ControlEpisode, record_episodes};
pub use explorer::GpMpcExplorer;
pub use optimal::optimal_demonstration;
pub use ppo::{LearnLog, Ppo, PpoConfig};
pub use value_iteration::{
    Horizon, Plan, SoftPlan, TabularMdp, ValueIteration, grid_index, grid_rewards, grid_rewards_risk_aware, risk_aware,
    soft_value_iteration, visitation_frequencies,
};
