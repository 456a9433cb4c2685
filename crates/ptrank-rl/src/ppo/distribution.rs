//! The action distributions of SB3's `MlpPolicy`: a diagonal Gaussian with a state-independent
//! `log σ` for box actions, a categorical over logits for discrete ones.
//!
//! Training evaluates them on tensors (with gradients); rollouts sample them row by row in f64
//! from the inference net's outputs, which is cheaper than tensor ops for a handful of numbers.

use burn::tensor::Tensor;
use burn::tensor::activation::log_softmax;
use rand::{Rng, RngExt};
use rand_distr::{Distribution, StandardNormal};

/// `½ ln 2π`.
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

/// `ln N(a; μ, diag σ²)` per row: `Σ_j −(a_j − μ_j)²/(2σ_j²) − ln σ_j − ½ ln 2π`.
/// `mean` and `actions` are `[batch, dim]`, `log_std` is `[dim]`; the result is `[batch]`.
pub fn gaussian_log_prob(mean: Tensor<2>, log_std: Tensor<1>, actions: Tensor<2>) -> Tensor<1> {
    let log_std = log_std.unsqueeze_dim::<2>(0);
    let z = (actions - mean) / log_std.clone().exp();
    let per_dim = z.square().mul_scalar(-0.5) - log_std - HALF_LN_2PI;
    per_dim.sum_dim(1).squeeze_dim::<1>(1)
}

/// Entropy of the diagonal Gaussian, `Σ_j ½ + ½ ln 2π + ln σ_j`, the same for every state
/// (shape `[1]`).
pub fn gaussian_entropy(log_std: Tensor<1>) -> Tensor<1> {
    log_std.add_scalar(0.5 + HALF_LN_2PI).sum()
}

/// `ln softmax(logits)[a]` per row; `one_hot` is `[batch, n]` with a single 1 per row.
pub fn categorical_log_prob(logits: Tensor<2>, one_hot: Tensor<2>) -> Tensor<1> {
    (log_softmax(logits, 1) * one_hot).sum_dim(1).squeeze_dim::<1>(1)
}

/// Entropy `−Σ_k p_k ln p_k` of `softmax(logits)` per row (`[batch]`).
pub fn categorical_entropy(logits: Tensor<2>) -> Tensor<1> {
    let log_p = log_softmax(logits, 1);
    (log_p.clone().exp() * log_p).sum_dim(1).squeeze_dim::<1>(1).neg()
}

/// `ln N(a; μ, diag σ²)` of one action in f64.
pub fn gaussian_log_density(mean: &[f32], log_std: &[f64], action: &[f32]) -> f64 {
    mean.iter()
        .zip(log_std)
        .zip(action)
        .map(|((&m, &s), &a)| {
            let z = (f64::from(a) - f64::from(m)) / s.exp();
            -0.5 * z * z - s - HALF_LN_2PI
        })
        .sum()
}

/// A draw from a diagonal Gaussian, `a = μ + σ ε` with `ε ~ N(0, I)` from `rng`, and its
/// log-density. Deterministic: `a = μ`.
pub fn sample_gaussian(mean: &[f32], log_std: &[f32], deterministic: bool, rng: &mut dyn Rng) -> (Vec<f64>, f64) {
    let mut action = Vec::with_capacity(mean.len());
    let mut log_prob = 0.0;
    for (&m, &s) in mean.iter().zip(log_std) {
        let eps: f64 = if deterministic { 0.0 } else { StandardNormal.sample(rng) };
        let s = f64::from(s);
        action.push(f64::from(m) + s.exp() * eps);
        log_prob += -0.5 * eps * eps - s - HALF_LN_2PI;
    }
    (action, log_prob)
}

/// A draw from `softmax(logits)` by inverting the CDF at `u ~ U[0, 1)` from `rng`, and its
/// log-probability. Deterministic: the most probable choice (the first of ties).
pub fn sample_categorical(logits: &[f32], deterministic: bool, rng: &mut dyn Rng) -> (usize, f64) {
    let max = logits.iter().fold(f64::NEG_INFINITY, |m, &l| m.max(f64::from(l)));
    let weights: Vec<f64> = logits.iter().map(|&l| (f64::from(l) - max).exp()).collect();
    let total: f64 = weights.iter().sum();
    let choice = if deterministic {
        weights.iter().enumerate().fold(0, |best, (i, w)| if *w > weights[best] { i } else { best })
    } else {
        let u = rng.random::<f64>() * total;
        let mut acc = 0.0;
        let mut pick = weights.len() - 1;
        for (i, w) in weights.iter().enumerate() {
            acc += w;
            if u < acc {
                pick = i;
                break;
            }
        }
        pick
    };
    (choice, (weights[choice] / total).ln())
}
