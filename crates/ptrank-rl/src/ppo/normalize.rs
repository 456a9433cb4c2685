//! Observation and reward normalisation as SB3's `VecNormalize` does it.
//!
//! Observations are standardised by a running mean and variance of every observation the envs
//! returned in training (start states included, final states of episodes not), then clipped:
//! `clip((o − μ) / √(σ² + ε), −c, c)`. Rewards, when enabled, are divided by the running
//! standard deviation of the discounted return `R ← γR + r` (reset at episode ends) and
//! clipped the same way. The statistics start at mean 0, variance 1 and a count of 1e-4, and
//! pool batches with Chan et al.'s parallel update, both as in SB3's `RunningMeanStd`. They are
//! frozen outside [`crate::ppo::Ppo::learn`] and saved with checkpoints.

use serde::{Deserialize, Serialize};

/// SB3's initial count, which keeps the first update from dividing by zero.
const INITIAL_COUNT: f64 = 1e-4;

/// Running mean and population variance per feature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunningMeanStd {
    /// Mean per feature.
    pub mean: Vec<f64>,
    /// Variance per feature.
    pub var: Vec<f64>,
    /// Rows pooled (plus the initial 1e-4).
    pub count: f64,
}

impl RunningMeanStd {
    /// Mean 0, variance 1, count 1e-4.
    pub fn new(dim: usize) -> Self {
        Self { mean: vec![0.0; dim], var: vec![1.0; dim], count: INITIAL_COUNT }
    }

    /// Pools the rows of `batch` (row-major, `self.mean.len()` columns; an empty batch is a no-op).
    pub fn update(&mut self, batch: &[f64]) {
        let dim = self.mean.len();
        if dim == 0 || batch.is_empty() {
            return;
        }
        let rows = batch.len() / dim;
        let n_b = rows as f64;
        let total = self.count + n_b;
        for j in 0..dim {
            let column = || batch.chunks_exact(dim).map(move |r| r[j]);
            let batch_mean = column().sum::<f64>() / n_b;
            let batch_var = column().map(|v| (v - batch_mean).powi(2)).sum::<f64>() / n_b;
            let delta = batch_mean - self.mean[j];
            let m2 = self.var[j] * self.count + batch_var * n_b + delta * delta * self.count * n_b / total;
            self.mean[j] += delta * n_b / total;
            self.var[j] = m2 / total;
        }
        self.count = total;
    }
}

/// The normaliser's settings and statistics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    /// Observation statistics (`None`: observations pass unchanged).
    pub obs: Option<RunningMeanStd>,
    /// Statistics of the discounted return (`None`: rewards pass unchanged).
    pub returns: Option<RunningMeanStd>,
    /// Observation clip.
    pub clip_obs: f64,
    /// Reward clip.
    pub clip_reward: f64,
    /// ε under the square root.
    pub epsilon: f64,
}

impl Normalizer {
    /// Pools a batch of raw observations (row-major, f32 as the envs return them).
    pub fn update_obs(&mut self, rows: &[f32]) {
        if let Some(rms) = &mut self.obs {
            let batch: Vec<f64> = rows.iter().map(|&v| f64::from(v)).collect();
            rms.update(&batch);
        }
    }

    /// The normalised observation of `raw`, appended to `out`.
    pub fn normalize_obs_into(&self, raw: &[f32], out: &mut Vec<f32>) {
        match &self.obs {
            Some(rms) => out.extend(raw.iter().zip(rms.mean.iter().zip(&rms.var)).map(|(&o, (m, v))| {
                ((f64::from(o) - m) / (v + self.epsilon).sqrt()).clamp(-self.clip_obs, self.clip_obs) as f32
            })),
            None => out.extend_from_slice(raw),
        }
    }

    /// Pools the current discounted returns of the envs (one per env).
    pub fn update_returns(&mut self, returns: &[f64]) {
        if let Some(rms) = &mut self.returns {
            rms.update(returns);
        }
    }

    /// `r` scaled by the return statistics and clipped (unchanged without them).
    pub fn normalize_reward(&self, r: f64) -> f64 {
        match &self.returns {
            Some(rms) => (r / (rms.var[0] + self.epsilon).sqrt()).clamp(-self.clip_reward, self.clip_reward),
            None => r,
        }
    }
}
