//! GP-PTR: the latent Gaussian-process reward with a pairwise-logit likelihood, fitted by ADVI.

mod fit;
mod model;
mod predict;
mod sparse;

pub use fit::{AdviConfig, PtrPosterior, RewardCov, fit_ptr};
pub use model::{Family, PtrElbo, PtrPriors, PtrProblem, StatePair, merge_duplicates};
pub use predict::PtrPredictor;
pub use sparse::{SparseConfig, SparseElbo, SparsePosterior, SparsePredictor, fit_sparse, kmeans_inducing};

#[cfg(test)]
mod tests;
