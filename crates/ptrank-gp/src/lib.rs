//! # ptrank-gp
//!
//! Gaussian-process maths in f64: kernels ([`Kernel`]: Matérn-3/2 and RBF with log-space
//! hyperparameters and gradients), priors ([`Prior`]: Gamma, HalfCauchy, Normal), a Cholesky with
//! jitter-and-retry ([`linalg::Cholesky`]), exact GP regression with bounded maximum likelihood
//! ([`ExactGpConfig`]), and the PTR latent GP with a pairwise-logit likelihood fitted by ADVI
//! ([`ptr`]).
//!
//! ```
//! use ndarray::array;
//! use ptrank_core::{Silent, rng_from_seed};
//! use ptrank_gp::ptr::{AdviConfig, PtrPredictor, PtrPriors, PtrProblem, fit_ptr};
//!
//! // Three states on a line; later states preferred.
//! let x = array![[0.0], [1.0], [2.0]];
//! let pairs = [(0, 1, true), (1, 2, true), (0, 2, true)];
//! let problem = PtrProblem::new(x.view(), &pairs).unwrap();
//! let cfg = AdviConfig { max_iterations: 300, ..Default::default() };
//! let post = fit_ptr(&problem, &PtrPriors::default(), &cfg, &mut rng_from_seed(0), &mut Silent).unwrap();
//! let (mean, _var) = PtrPredictor::new(post).unwrap().predict(x.view()).unwrap();
//! assert!(mean[0] < mean[2]);
//! ```
//!
//! # References
//! - Burke et al., *Learning rewards for robotic ultrasound scanning using probabilistic temporal
//!   ranking*, "Fully probabilistic model".
//! - Kucukelbir et al. (2017), *Automatic differentiation variational inference*, JMLR.
//! - Rasmussen & Williams (2006), *Gaussian processes for machine learning*.

pub mod error;
pub mod exact;
mod fastmath;
pub mod kernel;
pub mod linalg;
pub mod optim;
pub mod prior;
pub mod ptr;
pub mod quadrature;

pub use error::{Error, Result};
pub use exact::{ExactGp, ExactGpConfig};
pub use kernel::{Kernel, KernelKind};
pub use optim::OptimizerKind;
pub use prior::Prior;
