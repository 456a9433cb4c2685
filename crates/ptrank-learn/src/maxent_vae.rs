//! Maximum-entropy IRL without known dynamics, for image latents: the paper's GP-ME-VAE*
//! (Levine et al. 2011's GP reward) and Deep-ME-VAE* (Wulfmeier et al. 2015's network reward).
//!
//! Each demonstration ζ_d is one data point with likelihood p(ζ_d) = exp(R(ζ_d)) / Z_d,
//! R(ζ) = Σ_t r(x_t). With no dynamics to run soft value iteration on, the partition function is
//! estimated by importance sampling over background trajectories, as relative-entropy IRL
//! (Boularias et al. 2011) and guided cost learning (Finn et al. 2016) do: K trajectories of the
//! demonstration's length whose frames are drawn uniformly from the pool of all demonstrated
//! frames (a uniform proposal, so log Ẑ_d = logsumexp_k R(τ_dk) − log K). The objective is
//! Σ_d [R(ζ_d) − log Ẑ_d] plus the reward's prior: the GP's log-density of its inducing values
//! (with the length scale chosen by that same objective over a log grid), or the network's weight
//! decay. Every reward is a function of the pooled frames only, so a step costs one pass over the
//! pool plus O(K·T) additions per demonstration.
//!
//! A property worth knowing: when the proposal is the pool of the demonstrated frames themselves,
//! the background's expected frame counts equal the demonstrations' pooled counts, so at r = 0 the
//! gradient vanishes in expectation; what the reward learns comes from how each demonstration
//! differs from the pool, one trajectory per data point, against the prior. This is the weakness
//! the paper points to (10 data points, and frequent search frames mistaken for good ones).

use ndarray::{Array1, Array2, ArrayView2, Axis};
use ptrank_core::{Demonstrations, Error, Result, RewardLearner, RewardModel};
use ptrank_gp::linalg::{Cholesky, distances, to_faer};
use ptrank_gp::optim::{Optimizer, OptimizerKind};
use ptrank_gp::ptr::kmeans_inducing;
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use crate::mlp::{Dense, Mlp, MlpAdam};
use crate::trex::Standardizer;

/// Background trajectories and the demonstrations, by pool index.
struct SampledPartition {
    /// For each demonstration: its frames (pool indices) and K background trajectories.
    demos: Vec<(Vec<usize>, Vec<Vec<usize>>)>,
    pool: usize,
}

impl SampledPartition {
    fn new(demos: &Demonstrations, k: usize, rng: &mut dyn Rng) -> Self {
        let pool = demos.total_frames();
        let list = demos
            .trajectories()
            .iter()
            .enumerate()
            .map(|(d, t)| {
                let own: Vec<usize> = (0..t.len()).map(|i| demos.global_index(d, i)).collect();
                let bg = (0..k).map(|_| (0..t.len()).map(|_| rng.random_range(0..pool)).collect()).collect();
                (own, bg)
            })
            .collect();
        Self { demos: list, pool }
    }

    /// Σ_d [R(ζ_d) − log Ẑ_d] and its gradient with respect to the reward of each pooled frame.
    fn objective(&self, r: &[f64]) -> (f64, Vec<f64>) {
        let mut value = 0.0;
        let mut grad = vec![0.0; self.pool];
        for (own, bg) in &self.demos {
            for &i in own {
                value += r[i];
                grad[i] += 1.0;
            }
            let returns: Vec<f64> = bg.iter().map(|tau| tau.iter().map(|&i| r[i]).sum()).collect();
            let top = returns.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let weights: Vec<f64> = returns.iter().map(|v| (v - top).exp()).collect();
            let total: f64 = weights.iter().sum();
            value -= top + total.ln() - (bg.len() as f64).ln();
            for (tau, w) in bg.iter().zip(&weights) {
                let w = w / total;
                for &i in tau {
                    grad[i] -= w;
                }
            }
        }
        (value, grad)
    }
}

/// Maximises `f` (value and gradient) over `x` by Adam ([`Optimizer`], the one Adam of the f64
/// code); returns the last value.
fn adam_ascent(x: &mut [f64], lr: f64, iterations: usize, mut f: impl FnMut(&[f64]) -> (f64, Vec<f64>)) -> f64 {
    let mut adam = Optimizer::new(OptimizerKind::Adam, lr, x.len());
    let mut last = f64::NEG_INFINITY;
    for _ in 0..iterations {
        let (value, g) = f(x);
        last = value;
        adam.step(x, &g);
    }
    last
}

/// GP-ME on latents (Levine et al. 2011 with a sampled partition function).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GpMeVaeConfig {
    /// Inducing points (k-means of the pooled latents).
    pub inducing: usize,
    /// Background trajectories per demonstration.
    pub background: usize,
    /// Adam iterations per length scale.
    pub iterations: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Length scales, as multiples of the median distance between inducing points (the median
    /// heuristic: 1). With several, the one with the highest penalised likelihood
    /// Σ_d [R_d − log Ẑ_d] − ½ uᵀK⁻¹u wins; the GP's −½ log|K| is left out because it rewards a
    /// near-singular K far more than ten demonstrations can outweigh.
    pub lengthscale_grid: Vec<f64>,
    /// Diagonal jitter of K_uu.
    pub jitter: f64,
}

impl Default for GpMeVaeConfig {
    fn default() -> Self {
        Self {
            inducing: 64,
            background: 200,
            iterations: 400,
            learning_rate: 0.05,
            lengthscale_grid: vec![1.0],
            jitter: 1e-6,
        }
    }
}

/// Deep-ME on latents (Wulfmeier et al. 2015 with a sampled partition function).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeepMeVaeConfig {
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
    /// Background trajectories per demonstration.
    pub background: usize,
    /// Adam iterations.
    pub iterations: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Decoupled weight decay (the network's prior).
    pub weight_decay: f64,
}

impl Default for DeepMeVaeConfig {
    fn default() -> Self {
        Self { hidden: vec![32, 32], background: 200, iterations: 400, learning_rate: 1e-3, weight_decay: 1e-2 }
    }
}

/// A sampled max-ent reward on state vectors.
#[derive(Debug, Clone)]
pub enum MaxEntVae {
    /// r(x) = k(x, U) α.
    Gp {
        /// Inducing states U.
        inducing: Array2<f64>,
        /// Weights α = K_uu⁻¹ u.
        alpha: Array1<f64>,
        /// RBF length scale.
        lengthscale: f64,
        /// Objective reached.
        objective: f64,
    },
    /// r(x) = MLP(standardised x).
    Deep {
        /// The network.
        net: Mlp,
        /// Input standardisation.
        norm: Standardizer,
        /// Objective reached.
        objective: f64,
    },
}

fn rbf(a: ArrayView2<'_, f64>, b: ArrayView2<'_, f64>, l: f64) -> Array2<f64> {
    let d = distances(a, b);
    Array2::from_shape_fn((a.nrows(), b.nrows()), |(i, j)| {
        let r = d[(i, j)] / l;
        (-0.5 * r * r).exp()
    })
}

fn check_demos(demos: &Demonstrations, background: usize) -> Result<Array2<f64>> {
    if background == 0 {
        return Err(Error::InvalidConfig("background must be at least 1".into()));
    }
    let x = demos.stacked_obs().mapv(f64::from);
    if x.iter().any(|v| !v.is_finite()) {
        return Err(Error::InvalidData("states hold a non-finite value".into()));
    }
    Ok(x)
}

impl RewardLearner for GpMeVaeConfig {
    type Model = MaxEntVae;

    fn fit(&self, demos: &Demonstrations, rng: &mut dyn Rng) -> Result<MaxEntVae> {
        if self.inducing == 0 || self.lengthscale_grid.iter().any(|l| !(l.is_finite() && *l > 0.0)) {
            return Err(Error::InvalidConfig("inducing ≥ 1 and positive length-scale multiples".into()));
        }
        let x = check_demos(demos, self.background)?;
        let u = kmeans_inducing(x.view(), self.inducing, 10, rng);
        let part = SampledPartition::new(demos, self.background, rng);
        let du = distances(u.view(), u.view());
        let mut ds: Vec<f64> =
            (0..u.nrows()).flat_map(|i| (i + 1..u.nrows()).map(move |j| (i, j))).map(|(i, j)| du[(i, j)]).collect();
        ds.sort_by(f64::total_cmp);
        let median = ds.get(ds.len() / 2).copied().filter(|v| *v > 0.0).unwrap_or(1.0);
        let mut best: Option<(f64, f64, Array1<f64>)> = None;
        for &mult in &self.lengthscale_grid {
            let l = mult * median;
            let mut kuu = rbf(u.view(), u.view(), l);
            for i in 0..kuu.nrows() {
                kuu[(i, i)] += self.jitter;
            }
            // K_uu must factorise for the prior to be proper.
            Cholesky::new(&to_faer(kuu.view()), "K_uu").map_err(|e| Error::Numerical(e.to_string()))?;
            let phi = rbf(x.view(), u.view(), l);
            let mut alpha = vec![0.0; u.nrows()];
            // log p(D | α) + log N(u = K α; 0, K) = Σ_d [R_d − log Ẑ_d] − ½ αᵀKα − ½ log|K|.
            let value = adam_ascent(&mut alpha, self.learning_rate, self.iterations, |a| {
                let a = Array1::from(a.to_vec());
                let r = phi.dot(&a);
                let (v, g) = part.objective(r.as_slice().unwrap_or(&[]));
                let ka = kuu.dot(&a);
                let grad = phi.t().dot(&Array1::from(g)) - &ka;
                (v - 0.5 * a.dot(&ka), grad.to_vec())
            });
            if best.as_ref().is_none_or(|b| value > b.0) {
                best = Some((value, l, Array1::from(alpha)));
            }
        }
        let (objective, lengthscale, alpha) =
            best.ok_or_else(|| Error::InvalidConfig("empty length-scale grid".into()))?;
        Ok(MaxEntVae::Gp { inducing: u, alpha, lengthscale, objective })
    }
}

impl RewardLearner for DeepMeVaeConfig {
    type Model = MaxEntVae;

    fn fit(&self, demos: &Demonstrations, rng: &mut dyn Rng) -> Result<MaxEntVae> {
        let x = check_demos(demos, self.background)?;
        let norm = Standardizer::fit(&x);
        let xs = norm.apply(x.view());
        let mut sizes = vec![x.ncols()];
        sizes.extend(&self.hidden);
        sizes.push(1);
        let mut net = Mlp::new(&sizes, rng);
        let part = SampledPartition::new(demos, self.background, rng);
        let mut opt = MlpAdam::new(&net, self.learning_rate, self.weight_decay);
        let mut objective = f64::NEG_INFINITY;
        for _ in 0..self.iterations {
            let (out, cache) = net.forward(xs.view());
            let r: Vec<f64> = out.column(0).to_vec();
            let (v, g) = part.objective(&r);
            objective = v;
            // Descent on the negative objective.
            let d_out = Array2::from_shape_fn((r.len(), 1), |(i, _)| -g[i]);
            let grads: Vec<Dense> = net.backward(&cache, &d_out);
            opt.step(&mut net, &grads);
        }
        Ok(MaxEntVae::Deep { net, norm, objective })
    }
}

impl RewardModel for MaxEntVae {
    fn reward_batch(&self, x: ArrayView2<'_, f32>) -> Result<Array1<f64>> {
        let x = x.mapv(f64::from);
        Ok(match self {
            MaxEntVae::Gp { inducing, alpha, lengthscale, .. } => {
                rbf(x.view(), inducing.view(), *lengthscale).dot(alpha)
            }
            MaxEntVae::Deep { net, norm, .. } => {
                net.predict(norm.apply(x.view()).view()).index_axis(Axis(1), 0).to_owned()
            }
        })
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use ptrank_core::{Trajectory, rng_from_seed};

    fn demos() -> Demonstrations {
        let t = |n: usize, s: f32| {
            Trajectory::from_states(Array2::from_shape_fn((n, 2), |(i, j)| i as f32 * 0.1 + s * j as f32)).unwrap()
        };
        Demonstrations::new(vec![t(6, 0.3), t(8, -0.2)]).unwrap()
    }

    #[test]
    fn sampled_objective_gradient_matches_finite_differences() {
        let d = demos();
        let part = SampledPartition::new(&d, 7, &mut rng_from_seed(3));
        let r: Vec<f64> = (0..d.total_frames()).map(|i| (i as f64 * 0.37).sin()).collect();
        let (_, g) = part.objective(&r);
        for i in 0..r.len() {
            let h = 1e-6;
            let (mut a, mut b) = (r.clone(), r.clone());
            a[i] += h;
            b[i] -= h;
            let fd = (part.objective(&a).0 - part.objective(&b).0) / (2.0 * h);
            assert!((fd - g[i]).abs() < 1e-6, "frame {i}: {fd} vs {}", g[i]);
        }
        // A demonstration's own return enters with weight 1, so a constant reward shift cancels.
        let shifted: Vec<f64> = r.iter().map(|v| v + 2.5).collect();
        assert!((part.objective(&shifted).0 - part.objective(&r).0).abs() < 1e-9);
    }
}
