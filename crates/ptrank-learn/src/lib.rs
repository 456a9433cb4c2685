//! # ptrank-learn
//!
//! Every reward learner of ptrank, each a `FooConfig` that [`RewardLearner::fit`]s into a `Foo`
//! model: [`GpPtrConfig`] → [`GpPtr`] (probabilistic temporal ranking with a GP reward) and the
//! baselines [`GpLtrConfig`] → [`GpLtr`] (reward regressed to normalised time),
//! [`GpMeIrlConfig`] → [`GpMeIrl`] (maximum-entropy IRL with a GP reward) and [`TrexConfig`] →
//! [`Trex`] (Bradley–Terry over ranked snippets; D-REX is T-REX on noise-ranked rollouts), the
//! neural learners ([`neural`]) and the VAE* learners on a pretrained VAE's latent ([`latent`]).
//!
//! The [`catalogue`] lists every learner once ([`LEARNERS`]): the CLI's `--learner`, model loading
//! ([`SavedModel::load`]) and the Python package read it, and each learner's row says which
//! settings it takes. Adding a learner is one module and one row (see [`catalogue`]). Models are
//! saved as a folder of `model.json` + `weights.safetensors` ([`model_file`]).
//!
//! ```
//! use ndarray::Array2;
//! use ptrank_core::{Demonstrations, RewardLearner, RewardModel, Trajectory, rng_from_seed};
//! use ptrank_learn::GpPtrConfig;
//!
//! let demo = Trajectory::from_states(Array2::from_shape_fn((8, 1), |(t, _)| t as f32)).unwrap();
//! let demos = Demonstrations::new(vec![demo]).unwrap();
//! let mut cfg = GpPtrConfig::default();
//! cfg.advi.max_iterations = 300;
//! let model = cfg.fit(&demos, &mut rng_from_seed(0)).unwrap();
//! let r = model.reward_batch(demos.stacked_obs().view()).unwrap();
//! assert!(r[7] > r[0]);
//! ```
//!
//! [`RewardLearner::fit`]: ptrank_core::RewardLearner::fit

pub mod catalogue;
pub mod drex;
pub mod encoder;
pub mod gp_ptr;
pub mod grid;
pub mod latent;
pub mod ltr;
pub mod maxent;
pub mod maxent_vae;
pub mod mlp;
pub mod model_file;
pub mod neural;
pub mod rating;
pub mod trex;

pub use catalogue::Run;
pub use catalogue::{LEARNERS, LearnerEntry, SavedModel};
pub use drex::DrexConfig;
pub use gp_ptr::{FitReport, GpPtr, GpPtrConfig};
pub use latent::{LatentConfig, LatentKind, LatentModel};
pub use ltr::{GpLtr, GpLtrConfig};
pub use maxent::{GpMeIrl, GpMeIrlConfig};
pub use neural::{MlPtrConfig, MlPtrVaeConfig, NeuralModel, VaeConfig, VaeEncoder};
pub use ptrank_core::RewardLearner;
pub use rating::{Preference, Rating, RatingConfig, RatingModel, Winner};
pub use trex::{Trex, TrexConfig};
