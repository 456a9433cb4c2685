//! GP-PTR: the latent Gaussian-process reward with a pairwise-logit likelihood, fitted by ADVI.

mod fit;
mod model;
mod predict;

pub use fit::{AdviConfig, PtrPosterior, RewardCov, fit_ptr};
pub use model::{Family, PtrElbo, PtrPriors, PtrProblem, StatePair, merge_duplicates};
pub use predict::PtrPredictor;

#[cfg(test)]
mod tests;
