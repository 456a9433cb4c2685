//! Stationary kernels with log-space hyperparameters and their gradients.

use serde::{Deserialize, Serialize};

/// Kernel family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum KernelKind {
    /// Matérn ν = 3/2: `σ² (1 + √3 r/l) exp(−√3 r/l)` (the paper's PTR kernel).
    Matern32,
    /// Squared exponential: `σ² exp(−r² / (2 l²))`.
    Rbf,
}

/// A stationary kernel of distance `r`, parameterised by `log l` and `log σ²`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Kernel {
    /// Family.
    pub kind: KernelKind,
    /// `log` of the length scale `l`.
    pub log_lengthscale: f64,
    /// `log` of the amplitude `σ²` (0 for unit amplitude, as in the paper's PTR model).
    pub log_variance: f64,
}

impl Kernel {
    /// A kernel with length scale `l` and unit amplitude.
    pub fn new(kind: KernelKind, lengthscale: f64) -> Self {
        Self { kind, log_lengthscale: lengthscale.ln(), log_variance: 0.0 }
    }

    /// Length scale `l`.
    pub fn lengthscale(&self) -> f64 {
        self.log_lengthscale.exp()
    }

    /// `k(r)`.
    pub fn eval(&self, r: f64) -> f64 {
        self.eval_with_grad(r).0
    }

    /// `(k(r), ∂k/∂log l)`; `∂k/∂log σ² = k`.
    pub fn eval_with_grad(&self, r: f64) -> (f64, f64) {
        let var = self.log_variance.exp();
        let l = self.lengthscale();
        match self.kind {
            KernelKind::Matern32 => {
                let a = 3f64.sqrt() * r / l;
                let e = (-a).exp();
                (var * (1.0 + a) * e, var * a * a * e)
            }
            KernelKind::Rbf => {
                let q = (r / l).powi(2);
                let k = var * (-0.5 * q).exp();
                (k, k * q)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lengthscale_gradient_matches_finite_differences() {
        for kind in [KernelKind::Matern32, KernelKind::Rbf] {
            for r in [0.0, 0.3, 1.0, 2.5] {
                let k = Kernel { kind, log_lengthscale: 0.2, log_variance: 0.3 };
                let h = 1e-6;
                let up = Kernel { log_lengthscale: 0.2 + h, ..k }.eval(r);
                let down = Kernel { log_lengthscale: 0.2 - h, ..k }.eval(r);
                let (_, g) = k.eval_with_grad(r);
                assert!((g - (up - down) / (2.0 * h)).abs() < 1e-8, "{kind:?} r={r}");
            }
        }
    }

    #[test]
    fn closed_form_values() {
        let m = Kernel::new(KernelKind::Matern32, 2.0);
        let a = 3f64.sqrt() * 0.5;
        assert!((m.eval(1.0) - (1.0 + a) * (-a).exp()).abs() < 1e-15);
        assert_eq!(m.eval(0.0), 1.0);
        let r = Kernel::new(KernelKind::Rbf, 1.0);
        assert!((r.eval(1.0) - (-0.5f64).exp()).abs() < 1e-15);
    }
}
