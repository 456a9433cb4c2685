//! # ptrank-core
//!
//! The data layer of ptrank: validated demonstrations ([`Trajectory`], [`Demonstrations`]),
//! temporal comparisons ([`PairSampler`], [`Comparisons`]), readers and writers for every input
//! format ([`io`]), rank-agreement metrics ([`metrics`]) and the traits that connect learners,
//! reward models and progress reporting ([`RewardModel`], [`UncertainReward`], [`RewardLearner`],
//! [`Observer`]).
//!
//! ```
//! use ndarray::array;
//! use ptrank_core::{Demonstrations, PairSampler, Trajectory, rng_from_seed};
//!
//! let demo = Trajectory::from_states(array![[0.0f32], [0.5], [1.0]]).unwrap();
//! let demos = Demonstrations::new(vec![demo]).unwrap();
//! let pairs = PairSampler { count: Some(10), ..Default::default() }
//!     .sample(&demos, &mut rng_from_seed(0))
//!     .unwrap();
//! assert_eq!(pairs.len(), 10);
//! assert!(pairs.iter().all(|c| c.t1 < c.t2 && c.g));
//! ```
//!
//! # References
//! Burke, Lu, Mayer, Rubinstein, Grimm & Ramamoorthy, *Learning rewards for robotic ultrasound
//! scanning using probabilistic temporal ranking* — section "Reward inference using temporal
//! observation ranking" defines the comparisons sampled here.

pub mod error;
pub mod io;
pub mod math;
pub mod metrics;
pub mod pairs;
pub mod traits;
pub mod trajectory;

pub use error::{Error, Result};
pub use pairs::{Comparison, Comparisons, PairSampler, PairScheme, RowComparison};
pub use traits::{Control, Observer, Progress, RewardLearner, RewardModel, Silent, UncertainReward};
pub use trajectory::{Demonstrations, Trajectory};

/// The one RNG type of ptrank: ChaCha8, seeded explicitly. Same seed ⇒ same stream on every
/// platform.
pub type SeededRng = rand_chacha::ChaCha8Rng;

/// A [`SeededRng`] from a `u64` seed.
pub fn rng_from_seed(seed: u64) -> SeededRng {
    use rand::SeedableRng;
    SeededRng::seed_from_u64(seed)
}

/// The version of ptrank written into model files and results.
pub const PTRANK_VERSION: &str = env!("CARGO_PKG_VERSION");
