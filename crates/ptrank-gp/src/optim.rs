//! First-order stochastic optimisers for ADVI, as a step function separate from the loop.

use serde::{Deserialize, Serialize};

/// Which optimiser ADVI uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OptimizerKind {
    /// Adam (Kingma & Ba 2015), β₁ = 0.9, β₂ = 0.999, ε = 1e-8.
    Adam,
    /// PyMC's default `adagrad_window`: step `lr · g / sqrt(Σ_{last 10} g² + 0.1)`.
    AdagradWindow,
}

/// Optimiser state over a flat parameter vector; [`Optimizer::step`] *ascends*.
#[derive(Debug, Clone)]
pub enum Optimizer {
    /// Adam moments.
    Adam {
        /// Learning rate.
        lr: f64,
        /// First moments.
        m: Vec<f64>,
        /// Second moments.
        v: Vec<f64>,
        /// Steps taken.
        t: i32,
    },
    /// Adagrad over a window of the last squared gradients.
    AdagradWindow {
        /// Learning rate.
        lr: f64,
        /// Ring buffer of squared gradients, `window × n`.
        history: Vec<Vec<f64>>,
        /// Next slot of the ring.
        next: usize,
    },
}

const ADAGRAD_WINDOW: usize = 10;
const ADAGRAD_EPS: f64 = 0.1;

impl Optimizer {
    /// Fresh state for `n` parameters.
    pub fn new(kind: OptimizerKind, lr: f64, n: usize) -> Self {
        match kind {
            OptimizerKind::Adam => Optimizer::Adam { lr, m: vec![0.0; n], v: vec![0.0; n], t: 0 },
            OptimizerKind::AdagradWindow => Optimizer::AdagradWindow { lr, history: Vec::new(), next: 0 },
        }
    }

    /// One ascent step on `params` along `grad`.
    pub fn step(&mut self, params: &mut [f64], grad: &[f64]) {
        match self {
            Optimizer::Adam { lr, m, v, t } => {
                *t += 1;
                let (b1, b2, eps) = (0.9, 0.999, 1e-8);
                let c1 = 1.0 - f64::powi(b1, *t);
                let c2 = 1.0 - f64::powi(b2, *t);
                for i in 0..params.len() {
                    m[i] = b1 * m[i] + (1.0 - b1) * grad[i];
                    v[i] = b2 * v[i] + (1.0 - b2) * grad[i] * grad[i];
                    params[i] += *lr * (m[i] / c1) / ((v[i] / c2).sqrt() + eps);
                }
            }
            Optimizer::AdagradWindow { lr, history, next } => {
                let sq: Vec<f64> = grad.iter().map(|g| g * g).collect();
                if history.len() < ADAGRAD_WINDOW {
                    history.push(sq);
                } else {
                    history[*next] = sq;
                }
                *next = (*next + 1) % ADAGRAD_WINDOW;
                for i in 0..params.len() {
                    let acc: f64 = history.iter().map(|h| h[i]).sum();
                    params[i] += *lr * grad[i] / (acc + ADAGRAD_EPS).sqrt();
                }
            }
        }
    }
}
