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
        /// The update and its step count.
        step: AdamStep,
        /// First moments.
        m: Vec<f64>,
        /// Second moments.
        v: Vec<f64>,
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

/// Adam's bias-corrected update (Kingma & Ba 2015; β₁ = 0.9, β₂ = 0.999, ε = 1e-8, written as
/// PyTorch writes it), one parameter at a time: the one Adam of the `f64` code — ADVI, the
/// inducing-point fit ([`Optimizer::Adam`]) and the small nets of `ptrank-learn` (which descend
/// by ascending along the negated gradient, exactly). The moments live with the caller.
#[derive(Debug, Clone)]
pub struct AdamStep {
    lr: f64,
    t: i32,
    c1: f64,
    c2: f64,
}

impl AdamStep {
    /// Adam at learning rate `lr`, before its first step.
    pub fn new(lr: f64) -> Self {
        Self { lr, t: 0, c1: 1.0, c2: 1.0 }
    }

    /// The learning rate.
    pub fn lr(&self) -> f64 {
        self.lr
    }

    /// Starts a step: advances the bias corrections. Call once per step, before
    /// [`AdamStep::ascend`].
    pub fn begin(&mut self) {
        self.t += 1;
        self.c1 = 1.0 - f64::powi(0.9, self.t);
        self.c2 = 1.0 - f64::powi(0.999, self.t);
    }

    /// Moves `p` up its gradient `g`, updating its moments `m` and `v`.
    #[inline]
    pub fn ascend(&self, p: &mut f64, m: &mut f64, v: &mut f64, g: f64) {
        let (b1, b2, eps) = (0.9, 0.999, 1e-8);
        *m = b1 * *m + (1.0 - b1) * g;
        *v = b2 * *v + (1.0 - b2) * g * g;
        *p += self.lr * (*m / self.c1) / ((*v / self.c2).sqrt() + eps);
    }
}

const ADAGRAD_WINDOW: usize = 10;
const ADAGRAD_EPS: f64 = 0.1;

impl Optimizer {
    /// Fresh state for `n` parameters.
    pub fn new(kind: OptimizerKind, lr: f64, n: usize) -> Self {
        match kind {
            OptimizerKind::Adam => Optimizer::Adam { step: AdamStep::new(lr), m: vec![0.0; n], v: vec![0.0; n] },
            OptimizerKind::AdagradWindow => Optimizer::AdagradWindow { lr, history: Vec::new(), next: 0 },
        }
    }

    /// One ascent step on `params` along `grad`.
    pub fn step(&mut self, params: &mut [f64], grad: &[f64]) {
        match self {
            Optimizer::Adam { step, m, v } => {
                step.begin();
                // Zipped, so that the loop has no bounds checks and vectorises (same arithmetic,
                // same bits as one `ascend` at a time).
                for (((p, m), v), g) in params.iter_mut().zip(m.iter_mut()).zip(v.iter_mut()).zip(grad) {
                    step.ascend(p, m, v, *g);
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
