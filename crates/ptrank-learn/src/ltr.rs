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
        let gp = self.gp.fit(ux.view(), uy.view())?;
        Ok(GpLtr { gp, dim: demos.obs_dim() })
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
