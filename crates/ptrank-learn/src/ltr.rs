//! GP-LTR, linear temporal ranking (Angelov et al. 2019, as the paper describes it): the reward
//! is regressed to the normalised time `t / (T − 1) ∈ [0, 1]` along each demonstration, with a
//! GP on the state. The baseline PTR is compared with; it assumes progress is linear in time.

use std::path::Path;

use ndarray::{Array1, ArrayView2};
use ptrank_core::{Demonstrations, Error, Result, RewardLearner, RewardModel, UncertainReward};
use ptrank_gp::{ExactGp, ExactGpConfig, KernelKind};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::catalogue::{
    FitData, Fitted, LearnedModel, LearnerEntry, Overrides, Resolve, Run, SavedModel, Setting, fit_plain, resolve_toml,
};
use crate::model_file::{ArrayStore, Manifest, WEIGHTS, config_of, manifest, mat, to_json, vec1};

/// Learner name of GP-LTR model folders.
pub const LEARNER: &str = "gp-ltr";

/// GP-LTR's row of the catalogue.
pub const ENTRY: LearnerEntry = LearnerEntry {
    name: LEARNER,
    aliases: &[],
    about: "Baseline: GP regression of the reward to normalised time t/(T−1)",
    settings: &[Setting::Color],
    resolve: resolve_toml::<GpLtrConfig>,
    fit: fit_entry,
    load: load_entry,
};

impl Resolve for GpLtrConfig {
    fn apply(&mut self, _: &Overrides, _: &FitData<'_>) -> Result<()> {
        Ok(())
    }
}

fn fit_entry(text: Option<&str>, o: &Overrides, data: &FitData<'_>, seed: u64, _: &mut Run<'_>) -> Result<Fitted> {
    fit_plain::<GpLtrConfig, _>(LEARNER, text, o, data, seed, |m, _, demos| {
        Ok(SavedGpLtr { model: m, obs_shape: demos.obs_shape().to_vec() })
    })
}

fn load_entry(m: &Manifest, store: ArrayStore, dir: &Path) -> Result<SavedModel> {
    Ok(SavedGpLtr { model: gp_ltr_from_files(m, store, dir)?, obs_shape: m.obs_shape.clone() }.into())
}

/// A GP-LTR model with the observation shape it was fitted on.
#[derive(Debug, Clone)]
pub struct SavedGpLtr {
    /// The model.
    pub model: GpLtr,
    /// Shape of one observation.
    pub obs_shape: Vec<usize>,
}

impl LearnedModel for SavedGpLtr {
    fn learner(&self) -> &'static str {
        LEARNER
    }

    fn obs_shape(&self) -> &[usize] {
        &self.obs_shape
    }

    fn to_files(&self, seed: Option<u64>) -> Result<(Manifest, ArrayStore)> {
        gp_ltr_to_files(&self.model, seed, &self.obs_shape)
    }
}

impl RewardModel for SavedGpLtr {
    fn reward_batch(&self, x: ArrayView2<'_, f32>) -> Result<Array1<f64>> {
        self.model.reward_batch(x)
    }
}

impl UncertainReward for SavedGpLtr {
    fn reward_moments(&self, x: ArrayView2<'_, f32>) -> Result<(Array1<f64>, Array1<f64>)> {
        self.model.reward_moments(x)
    }
}

/// GP-LTR's model folder: its distinct training states and targets (loading refits the
/// deterministic GP).
pub fn gp_ltr_to_files(model: &GpLtr, seed: Option<u64>, obs_shape: &[usize]) -> Result<(Manifest, ArrayStore)> {
    let (x, y) = model.training();
    let mut store = ArrayStore::default();
    store.insert("states", x.clone().into_dyn());
    store.insert("targets", y.clone().into_dyn());
    let fit = serde_json::json!({ "unique_states": x.nrows() });
    Ok((manifest(LEARNER, seed, obs_shape, to_json(model.config())?, fit), store))
}

/// Loads a GP-LTR model folder.
pub fn gp_ltr_from_files(m: &Manifest, mut store: ArrayStore, dir: &Path) -> Result<GpLtr> {
    let w = dir.join(WEIGHTS);
    let config: GpLtrConfig = config_of(m, dir)?;
    let dim = m.obs_shape.iter().product();
    let x = mat(store.take("states", &[None, Some(dim)], &w)?, &w)?;
    let y = vec1(store.take("targets", &[Some(x.nrows())], &w)?, &w)?;
    GpLtr::from_training(config, x, y).map_err(|e| Error::format(&w, e.to_string()))
}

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
