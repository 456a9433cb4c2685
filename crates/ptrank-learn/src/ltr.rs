//! GP-LTR, linear temporal ranking (Angelov et al. 2019, as the paper describes it): the reward
//! is regressed to the normalised time `t / (T − 1) ∈ [0, 1]` along each demonstration, with a
//! GP on the state. The baseline PTR is compared with; it assumes progress is linear in time.

use ndarray::{Array1, ArrayView2};
use ptrank_core::{Demonstrations, Error, Result, RewardLearner, RewardModel, UncertainReward};
use ptrank_gp::{ExactGp, ExactGpConfig, KernelKind};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Configuration of GP-LTR.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GpLtrConfig {
    /// The regression GP (kernel, bounded length scale, fixed noise).
    pub gp: ExactGpConfig,
}

impl Default for GpLtrConfig {
    fn default() -> Self {
        Self {
            gp: ExactGpConfig {
                kernel: KernelKind::Matern32,
                lengthscale_bounds: (1e-2, 1e2),
                noise: 1e-2,
                normalize_mean: true,
                ..ExactGpConfig::default()
            },
        }
    }
}

/// A fitted GP-LTR model.
#[derive(Debug, Clone)]
pub struct GpLtr {
    gp: ExactGp,
    dim: usize,
    config: GpLtrConfig,
    /// Distinct training states and their mean normalised times (saved; loading refits the
    /// deterministic GP on them).
    states: ndarray::Array2<f64>,
    targets: Array1<f64>,
}

impl GpLtr {
    /// The configuration it was fitted with.
    pub fn config(&self) -> &GpLtrConfig {
        &self.config
    }

    /// The distinct training states and their targets.
    pub fn training(&self) -> (&ndarray::Array2<f64>, &Array1<f64>) {
        (&self.states, &self.targets)
    }

    /// Refits on saved training data (the fit is deterministic, so predictions match).
    pub fn from_training(config: GpLtrConfig, states: ndarray::Array2<f64>, targets: Array1<f64>) -> Result<Self> {
        let gp = config.gp.fit(states.view(), targets.view())?;
        Ok(GpLtr { gp, dim: states.ncols(), config, states, targets })
    }
}

impl RewardLearner for GpLtrConfig {
    type Model = GpLtr;

    fn fit(&self, demos: &Demonstrations, _rng: &mut dyn Rng) -> Result<GpLtr> {
        let x = demos.stacked_obs().mapv(f64::from);
        let y: Array1<f64> = demos
            .trajectories()
            .iter()
            .flat_map(|t| (0..t.len()).map(move |i| i as f64 / (t.len() - 1) as f64))
            .collect();
        // Repeated states (a grid revisits cells) get the mean of their targets.
        let (unique, map) = ptrank_gp::ptr::merge_duplicates(x.view());
        let mut sums = vec![0.0; unique.len()];
        let mut counts = vec![0usize; unique.len()];
        for (row, &u) in map.iter().enumerate() {
            sums[u] += y[row];
            counts[u] += 1;
        }
        let ux = ndarray::Array2::from_shape_fn((unique.len(), x.ncols()), |(i, k)| x[[unique[i], k]]);
        let uy: Array1<f64> = sums.iter().zip(&counts).map(|(s, c)| s / *c as f64).collect();
        GpLtr::from_training(self.clone(), ux, uy)
    }
}

impl RewardModel for GpLtr {
    fn reward_batch(&self, x: ArrayView2<'_, f32>) -> Result<Array1<f64>> {
        Ok(self.reward_moments(x)?.0)
    }
}

impl UncertainReward for GpLtr {
    fn reward_moments(&self, x: ArrayView2<'_, f32>) -> Result<(Array1<f64>, Array1<f64>)> {
        if x.ncols() != self.dim {
            return Err(Error::InvalidData(format!("observations have {} values, the model {}", x.ncols(), self.dim)));
        }
        Ok(self.gp.predict(x.mapv(f64::from).view())?)
    }
}
