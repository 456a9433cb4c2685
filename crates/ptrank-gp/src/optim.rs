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

/// What [`lbfgs_maximise`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct LbfgsReport {
    /// The objective at the returned point.
    pub value: f64,
    /// Iterations (accepted steps).
    pub iterations: usize,
    /// Objective evaluations, line-search trials included.
    pub evaluations: usize,
}

/// Maximises a smooth deterministic objective from `x` (updated in place) by limited-memory BFGS
/// (Nocedal & Wright 2006, algorithm 7.4: the two-loop recursion over the last `history`
/// steps, the initial inverse Hessian scaled by `sᵀy / yᵀy`) with a backtracking Armijo line
/// search (c₁ = 1e-4; a trial whose value is not finite counts as a failed one). `f` returns the
/// objective and writes its gradient. Stops after `max_iterations`, when an iteration raises
/// the objective by less than `tolerance × (|f| + 1)`, when the largest gradient entry is below
/// 1e-10, or when no step along the search direction (or, after a reset, the gradient) raises
/// it. The value at `x` never decreases.
pub(crate) fn lbfgs_maximise(
    x: &mut [f64],
    max_iterations: usize,
    history: usize,
    tolerance: f64,
    mut f: impl FnMut(&[f64], &mut [f64]) -> crate::Result<f64>,
) -> crate::Result<LbfgsReport> {
    let n = x.len();
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(a, b)| a * b).sum::<f64>();
    let mut g = vec![0.0; n];
    let mut value = f(x, &mut g)?;
    let mut evaluations = 1;
    if !value.is_finite() {
        return Err(crate::Error::Diverged("L-BFGS: the objective is not finite at its start".into()));
    }
    // Pairs (s, y, 1 / yᵀs) of the ascent problem written as descent on −f: y = −(g' − g).
    let mut pairs: std::collections::VecDeque<(Vec<f64>, Vec<f64>, f64)> = std::collections::VecDeque::new();
    let (mut trial, mut g_trial) = (vec![0.0; n], vec![0.0; n]);
    let mut iterations = 0;
    while iterations < max_iterations {
        if g.iter().all(|v| v.abs() < 1e-10) {
            break;
        }
        // Direction d = H·g (ascent), by the two-loop recursion on q = g.
        let mut d = g.clone();
        let mut alphas = Vec::with_capacity(pairs.len());
        for (s, y, rho) in pairs.iter().rev() {
            let a = rho * dot(s, &d);
            d.iter_mut().zip(y).for_each(|(d, y)| *d -= a * y);
            alphas.push(a);
        }
        let first_step = pairs.is_empty();
        if let Some((s, y, _)) = pairs.back() {
            let gamma = dot(s, y) / dot(y, y);
            d.iter_mut().for_each(|d| *d *= gamma);
        }
        for ((s, y, rho), a) in pairs.iter().zip(alphas.iter().rev()) {
            let b = rho * dot(y, &d);
            d.iter_mut().zip(s).for_each(|(d, s)| *d += (a - b) * s);
        }
        let mut slope = dot(&g, &d);
        if slope.is_nan() || slope <= 0.0 {
            // Not an ascent direction (rounding in the curvature pairs): restart from the gradient.
            pairs.clear();
            d.clone_from(&g);
            slope = dot(&g, &d);
        }
        // Without curvature information, a first step of unit length in the largest entry.
        let mut step = if first_step { 1.0 / d.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1.0) } else { 1.0 };
        let mut accepted = None;
        for _ in 0..40 {
            trial.iter_mut().zip(x.iter()).zip(&d).for_each(|((t, x), d)| *t = x + step * d);
            let v = f(&trial, &mut g_trial)?;
            evaluations += 1;
            if v.is_finite() && v >= value + 1e-4 * step * slope {
                accepted = Some(v);
                break;
            }
            step *= 0.5;
        }
        let Some(next) = accepted else { break };
        iterations += 1;
        let s: Vec<f64> = trial.iter().zip(x.iter()).map(|(t, x)| t - x).collect();
        let y: Vec<f64> = g.iter().zip(&g_trial).map(|(g, gt)| g - gt).collect();
        let sy = dot(&s, &y);
        x.copy_from_slice(&trial);
        g.clone_from(&g_trial);
        let rise = next - value;
        value = next;
        if sy > 1e-12 * dot(&y, &y).sqrt() * dot(&s, &s).sqrt() {
            if pairs.len() == history {
                pairs.pop_front();
            }
            pairs.push_back((s, y, 1.0 / sy));
        }
        if rise < tolerance * (value.abs() + 1.0) {
            break;
        }
    }
    Ok(LbfgsReport { value, iterations, evaluations })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lbfgs_finds_the_maximum_of_rosenbrock_and_of_a_coupled_quadratic() {
        // −Rosenbrock from the classic start (−1.2, 1): maximum 0 at (1, 1).
        let mut x = vec![-1.2, 1.0];
        let report = lbfgs_maximise(&mut x, 500, 6, 0.0, |x, g| {
            let (a, b) = (x[0], x[1]);
            g[0] = -(-2.0 * (1.0 - a) - 400.0 * a * (b - a * a));
            g[1] = -(200.0 * (b - a * a));
            Ok(-((1.0 - a).powi(2) + 100.0 * (b - a * a).powi(2)))
        })
        .unwrap();
        assert!((x[0] - 1.0).abs() < 1e-6 && (x[1] - 1.0).abs() < 1e-6, "{x:?} after {report:?}");
        // −½ (x − c)ᵀ A (x − c) with A tridiagonal (2 on, −0.9 off the diagonal), n = 50.
        let n = 50;
        let c: Vec<f64> = (0..n).map(|i| (i as f64 * 0.3).sin()).collect();
        let mut x = vec![0.0; n];
        let report = lbfgs_maximise(&mut x, 500, 6, 0.0, |x, g| {
            let d: Vec<f64> = x.iter().zip(&c).map(|(x, c)| x - c).collect();
            let mut value = 0.0;
            for i in 0..n {
                let ad =
                    2.0 * d[i] - 0.9 * (if i > 0 { d[i - 1] } else { 0.0 } + if i + 1 < n { d[i + 1] } else { 0.0 });
                g[i] = -ad;
                value -= 0.5 * d[i] * ad;
            }
            Ok(value)
        })
        .unwrap();
        let err = x.iter().zip(&c).map(|(x, c)| (x - c).abs()).fold(0.0, f64::max);
        assert!(err < 1e-6, "largest error {err} after {report:?}");
        assert!(report.iterations < 100, "{report:?}");
    }
}
