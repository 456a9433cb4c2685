//! Predictions at new states by conditioning the GP on the inferred training rewards (paper,
//! eq. for the joint of `r'` and `r_t`).
//!
//! With plug-in hyperparameters `l̂ = exp(E_q[log l])`, `σ̂²ᵢ = exp(E_q[log σ²ᵢ])` (the
//! variational medians — stable under the heavy-tailed HalfCauchy, unlike means) and
//! `C = K(X', X') + diag(σ̂²)`, the predictive distribution of the noise-free reward at `x` is
//!
//! ```text
//! mean(x) = k(x)ᵀ C⁻¹ μ
//! var(x)  = k(x, x) − k(x)ᵀ C⁻¹ k(x) + k(x)ᵀ C⁻¹ S C⁻¹ k(x)
//! ```
//!
//! where `q(r') = N(μ, S)`: the last term carries the variational uncertainty of the training
//! rewards into the prediction.
//!
//! At a training state this gives the smooth part `k(xᵢ)ᵀ C⁻¹ μ`, not the state's own `μᵢ`: the
//! heteroscedastic slack `σ²ᵢ` that let one state's reward sit off the smooth GP is conditioned
//! away. [`AtTrainingStates::Posterior`] keeps it: at a state the model was fitted on, the
//! prediction is that state's posterior reward, `q(rᵢ) = N(μᵢ, Sᵢᵢ)`.

use std::collections::HashMap;

use faer::Mat;
#[cfg(test)]
use ndarray::Array2;
use ndarray::{Array1, ArrayView2};
use serde::{Deserialize, Serialize};

use super::fit::{PtrPosterior, RewardCov};
use super::model::state_key;
use crate::kernel::Kernel;
use crate::linalg::{Cholesky, distances};
use crate::{Error, Result};

/// What a prediction gives at a state the model was fitted on (`at_training_states` in a
/// GP-PTR configuration).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AtTrainingStates {
    /// The paper's predictor at every state, seen or not: the noise-free reward given the
    /// training rewards (`k(x)ᵀ C⁻¹ μ` at a training state too).
    #[default]
    Smooth,
    /// At a training state its own posterior reward (dense: `q(rᵢ)`; inducing points: `fᵢ + εᵢ`),
    /// the smooth prediction elsewhere. A state matches when its values are bit-equal to a
    /// training state's (`+0.0` and `−0.0` alike), as duplicates are merged for the fit.
    Posterior,
}

impl AtTrainingStates {
    /// The name in config files.
    pub fn name(self) -> &'static str {
        match self {
            AtTrainingStates::Smooth => "smooth",
            AtTrainingStates::Posterior => "posterior",
        }
    }
}

/// Replaces the moments of every row of `xs` that is one of `train`'s rows by
/// `at_training(index)`.
pub(crate) fn override_training_states(
    xs: ArrayView2<'_, f64>,
    train: ArrayView2<'_, f64>,
    moments: &mut (Array1<f64>, Array1<f64>),
    mut at_training: impl FnMut(usize, f64, f64) -> (f64, f64),
) {
    if train.nrows() == 0 {
        return;
    }
    let index: HashMap<Vec<u64>, usize> =
        train.rows().into_iter().enumerate().map(|(i, row)| (state_key(row), i)).collect();
    for (r, row) in xs.rows().into_iter().enumerate() {
        if let Some(&i) = index.get(&state_key(row)) {
            let (m, v) = at_training(i, moments.0[r], moments.1[r]);
            moments.0[r] = m;
            moments.1[r] = v;
        }
    }
}

/// A posterior ready to predict: the factorised training covariance and `C⁻¹ μ`.
#[derive(Debug, Clone)]
pub struct PtrPredictor {
    posterior: PtrPosterior,
    kernel: Kernel,
    chol: Cholesky,
    alpha: Vec<f64>,
}

impl PtrPredictor {
    /// Factorises the plug-in training covariance.
    pub fn new(posterior: PtrPosterior) -> Result<Self> {
        let kernel =
            Kernel { kind: posterior.priors.kernel, log_lengthscale: posterior.log_lengthscale.0, log_variance: 0.0 };
        let x = posterior.x.view();
        let d = distances(x, x);
        let n = x.nrows();
        let mut c = Mat::from_fn(n, n, |i, j| kernel.eval(d[(i, j)]));
        for i in 0..n {
            c[(i, i)] += posterior.log_noise_mean[i].exp();
        }
        let chol = Cholesky::new(&c, "the PTR training covariance K + Σ")?;
        let alpha = chol.solve_vec(posterior.reward_mean.as_slice().unwrap_or(&posterior.reward_mean.to_vec()));
        Ok(Self { posterior, kernel, chol, alpha })
    }

    /// The posterior this predictor conditions on.
    pub fn posterior(&self) -> &PtrPosterior {
        &self.posterior
    }

    /// Predictive mean and variance at the rows of `xs`.
    pub fn predict(&self, xs: ArrayView2<'_, f64>) -> Result<(Array1<f64>, Array1<f64>)> {
        let x = self.posterior.x.view();
        if xs.ncols() != x.ncols() {
            return Err(Error::InvalidInput(format!(
                "states have {} dimensions but the model was fitted on {}",
                xs.ncols(),
                x.ncols()
            )));
        }
        let n = x.nrows();
        let mut mean = Array1::zeros(xs.nrows());
        let mut var = Array1::zeros(xs.nrows());
        // Batches keep the N × batch solve small.
        const BATCH: usize = 512;
        let mut start = 0;
        while start < xs.nrows() {
            let end = (start + BATCH).min(xs.nrows());
            let block = xs.slice(ndarray::s![start..end, ..]);
            let d = distances(x, block);
            let kstar = Mat::from_fn(n, end - start, |i, j| self.kernel.eval(d[(i, j)]));
            let v = self.chol.solve_lower(&kstar);
            let b = self.chol.solve_mat(&kstar);
            for j in 0..end - start {
                let m: f64 = (0..n).map(|i| kstar[(i, j)] * self.alpha[i]).sum();
                let explained: f64 = (0..n).map(|i| v[(i, j)] * v[(i, j)]).sum();
                let carried = match &self.posterior.reward_cov {
                    RewardCov::Diagonal(s2) => (0..n).map(|i| s2[i] * b[(i, j)] * b[(i, j)]).sum::<f64>(),
                    RewardCov::Dense(s) => {
                        let mut acc = 0.0;
                        for i in 0..n {
                            let mut row = 0.0;
                            for k in 0..n {
                                row += s[[i, k]] * b[(k, j)];
                            }
                            acc += b[(i, j)] * row;
                        }
                        acc
                    }
                };
                mean[start + j] = m;
                var[start + j] = (self.kernel.eval(0.0) - explained + carried).max(0.0);
            }
            start = end;
        }
        Ok((mean, var))
    }

    /// Predictive mean and variance at the rows of `xs`, with `at` deciding what a training
    /// state gets.
    pub fn predict_with(&self, xs: ArrayView2<'_, f64>, at: AtTrainingStates) -> Result<(Array1<f64>, Array1<f64>)> {
        let mut moments = self.predict(xs)?;
        if at == AtTrainingStates::Posterior {
            let p = &self.posterior;
            override_training_states(xs, p.x.view(), &mut moments, |i, _, _| {
                let var = match &p.reward_cov {
                    RewardCov::Diagonal(s2) => s2[i],
                    RewardCov::Dense(s) => s[[i, i]],
                };
                (p.reward_mean[i], var)
            });
        }
        Ok(moments)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn training_states_match_bit_for_bit_with_signed_zeros_alike() {
        let train = array![[0.0, 1.0], [2.0, -0.5]];
        let xs = array![[-0.0, 1.0], [2.0, -0.5], [2.0, -0.5000000000000001], [0.0, 1.0]];
        let mut moments = (Array1::from(vec![9.0; 4]), Array1::from(vec![8.0; 4]));
        override_training_states(xs.view(), train.view(), &mut moments, |i, m, v| (i as f64, m + v));
        assert_eq!(moments.0.to_vec(), vec![0.0, 1.0, 9.0, 0.0]);
        assert_eq!(moments.1.to_vec(), vec![17.0, 17.0, 8.0, 17.0]);
        // No training states: nothing changes.
        let empty = Array2::<f64>::zeros((0, 2));
        override_training_states(xs.view(), empty.view(), &mut moments, |_, _, _| unreachable!());
    }
}
