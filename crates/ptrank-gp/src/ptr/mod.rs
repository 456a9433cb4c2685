//! GP-PTR: the latent Gaussian-process reward with a pairwise-logit likelihood, fitted by ADVI.

mod collapsed;
mod fit;
mod inducing;
mod model;
mod predict;

pub use collapsed::{CollapsedElbo, fit_collapsed};
pub use fit::{AdviConfig, PtrPosterior, RewardCov, fit_ptr};
pub use inducing::{
    InducingConfig, InducingElbo, InducingMethod, InducingPosterior, InducingPredictor, StateOffsets, fit_inducing,
    kmeans_inducing,
};
pub use model::{Family, PtrElbo, PtrPriors, PtrProblem, merge_duplicates};
pub use predict::{AtTrainingStates, PtrPredictor};

#[cfg(test)]
mod tests;
