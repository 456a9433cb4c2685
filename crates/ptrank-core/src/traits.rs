//! The traits that connect learners, models and long-running loops.

use ndarray::{Array1, ArrayView2};
use rand::Rng;

use crate::{Demonstrations, Result};

/// A learned (or true) reward: one value per observation.
///
/// Rows of `x` are flattened observations (see [`crate::Trajectory::obs`]).
pub trait RewardModel {
    /// Rewards for each row of `x`.
    fn reward_batch(&self, x: ArrayView2<'_, f32>) -> Result<Array1<f64>>;
}

/// A reward model that also knows how unsure it is.
pub trait UncertainReward: RewardModel {
    /// Predictive mean and variance for each row of `x`.
    fn reward_moments(&self, x: ArrayView2<'_, f32>) -> Result<(Array1<f64>, Array1<f64>)>;
}

/// A configuration that fits a reward model to demonstrations (linfa's `Fit` idea: the config
/// is the learner, the model is a separate value).
pub trait RewardLearner {
    /// The fitted model.
    type Model: RewardModel;
    /// Fits the model; every random draw comes from `rng`.
    fn fit(&self, demos: &Demonstrations, rng: &mut dyn Rng) -> Result<Self::Model>;
}

/// One report from a long loop.
#[derive(Debug, Clone)]
pub struct Progress<'a> {
    /// Iterations done so far.
    pub iteration: usize,
    /// Iterations planned (the loop may stop early).
    pub total: usize,
    /// Named scalars to show, e.g. `("elbo", -1234.5)`.
    pub values: &'a [(&'static str, f64)],
}

/// What an observer asks the loop to do next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    /// Keep going.
    Continue,
    /// Stop now and return what has been reached.
    Stop,
}

/// Receives progress from long loops: a progress bar in the CLI, silence in tests, or an early
/// stop (argmin's `Observe` idea).
pub trait Observer {
    /// Called every few iterations.
    fn observe(&mut self, progress: &Progress<'_>) -> Control;
    /// Called once when the loop ends, with a one-line summary.
    fn finish(&mut self, _summary: &str) {}
}

/// An observer that shows nothing and never stops a loop.
#[derive(Debug, Default, Clone, Copy)]
pub struct Silent;

impl Observer for Silent {
    fn observe(&mut self, _progress: &Progress<'_>) -> Control {
        Control::Continue
    }
}
