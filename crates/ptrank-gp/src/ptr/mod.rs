//! GP-PTR: the latent Gaussian-process reward with a pairwise-logit likelihood, fitted by ADVI.

mod fit;
mod inducing;
mod model;
mod predict;

pub use fit::{AdviConfig, PtrPosterior, RewardCov, fit_ptr};
pub use inducing::{
    InducingConfig, InducingElbo, InducingPosterior, InducingPredictor, StateOffsets, fit_inducing, kmeans_inducing,
};
pub use model::{Family, PtrElbo, PtrPriors, PtrProblem, merge_duplicates};
pub use predict::PtrPredictor;

#[cfg(test)]
mod tests;
