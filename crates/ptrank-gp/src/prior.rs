//! Priors for positive hyperparameters: log densities and their gradients.
//!
//! The paper's PTR priors (section "Fully probabilistic model"): length scale
//! `l ~ Gamma(α = 2, β = 0.5)` (shape/rate) and noise variances `σ²ₙ ~ HalfCauchy(β = 1)`.

use serde::{Deserialize, Serialize};

/// A prior density over a scalar.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Prior {
    /// `Gamma(shape, rate)`, support `x > 0`.
    Gamma {
        /// Shape `α`.
        shape: f64,
        /// Rate `β` (1 / scale).
        rate: f64,
    },
    /// `HalfCauchy(scale)`, support `x ≥ 0`: density `2 / (π β (1 + (x/β)²))`.
    HalfCauchy {
        /// Scale `β`.
        scale: f64,
    },
    /// `Normal(mean, sd)`.
    Normal {
        /// Mean.
        mean: f64,
        /// Standard deviation.
        sd: f64,
    },
}

impl Prior {
    /// `log p(x)`.
    pub fn log_density(&self, x: f64) -> f64 {
        match *self {
            Prior::Gamma { shape, rate } => {
                if x <= 0.0 {
                    return f64::NEG_INFINITY;
                }
                shape * rate.ln() - ln_gamma(shape) + (shape - 1.0) * x.ln() - rate * x
            }
            Prior::HalfCauchy { scale } => {
                if x < 0.0 {
                    return f64::NEG_INFINITY;
                }
                (2.0 / (std::f64::consts::PI * scale)).ln() - (x / scale).powi(2).ln_1p()
            }
            Prior::Normal { mean, sd } => {
                let z = (x - mean) / sd;
                -0.5 * z * z - sd.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln()
            }
        }
    }

    /// `d log p(x) / dx`.
    pub fn grad(&self, x: f64) -> f64 {
        match *self {
            Prior::Gamma { shape, rate } => (shape - 1.0) / x - rate,
            Prior::HalfCauchy { scale } => -2.0 * x / (scale * scale + x * x),
            Prior::Normal { mean, sd } => -(x - mean) / (sd * sd),
        }
    }

    /// Log density of `u = log x` (change of variables, `+ u`) and its derivative in `u`.
    pub fn log_density_of_log(&self, u: f64) -> (f64, f64) {
        let x = u.exp();
        (self.log_density(x) + u, self.grad(x) * x + 1.0)
    }

    /// [`Prior::log_density_of_log`] as a function for many points, without libm for the
    /// half-Cauchy (the paper's noise prior, evaluated for every state): with `v = 2(u − ln β)`,
    /// `log p(e^u) + u = ln(2/(πβ)) − softplus(v) + u`, whose derivative is `1 − 2σ(v)`; agrees
    /// with the libm form to ~1e-15 relative. Other priors call [`Prior::log_density_of_log`].
    pub fn log_density_of_log_fn(&self) -> impl Fn(f64) -> (f64, f64) + '_ {
        let (ln_scale, norm) = match *self {
            Prior::HalfCauchy { scale } => (scale.ln(), (2.0 / (std::f64::consts::PI * scale)).ln()),
            _ => (0.0, 0.0),
        };
        move |u| {
            if let Prior::HalfCauchy { .. } = *self {
                let v = 2.0 * (u - ln_scale);
                let e = crate::fastmath::exp_nonpositive(-v.abs());
                let sig = if v >= 0.0 { 1.0 } else { e } / (1.0 + e);
                (norm - crate::fastmath::softplus(v) + u, 1.0 - 2.0 * sig)
            } else {
                self.log_density_of_log(u)
            }
        }
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), String> {
        let ok = match *self {
            Prior::Gamma { shape, rate } => shape > 0.0 && rate > 0.0 && shape.is_finite() && rate.is_finite(),
            Prior::HalfCauchy { scale } => scale > 0.0 && scale.is_finite(),
            Prior::Normal { mean, sd } => sd > 0.0 && sd.is_finite() && mean.is_finite(),
        };
        if ok { Ok(()) } else { Err(format!("prior {self:?} has parameters out of range")) }
    }
}

/// `ln Γ(x)` for `x > 0` (Lanczos, g = 7, 9 terms; relative error ~1e-15).
pub fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Γ(x) Γ(1 − x) = π / sin(πx).
        return (std::f64::consts::PI / (std::f64::consts::PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + G + 0.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_densities() {
        // Gamma(2, 0.5): p(x) = 0.25 x e^{−x/2}.
        let g = Prior::Gamma { shape: 2.0, rate: 0.5 };
        assert!((g.log_density(3.0) - (0.25 * 3.0 * (-1.5f64).exp()).ln()).abs() < 1e-12);
        // HalfCauchy(1) at 0: 2/π.
        let h = Prior::HalfCauchy { scale: 1.0 };
        assert!((h.log_density(0.0) - (2.0 / std::f64::consts::PI).ln()).abs() < 1e-15);
        let n = Prior::Normal { mean: 1.0, sd: 2.0 };
        assert!((n.log_density(1.0) + (2.0 * (2.0 * std::f64::consts::PI).sqrt()).ln()).abs() < 1e-12);
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-12);
        assert!((ln_gamma(0.5) - std::f64::consts::PI.sqrt().ln()).abs() < 1e-12);
    }

    #[test]
    fn gradients_match_finite_differences() {
        let priors = [
            Prior::Gamma { shape: 2.0, rate: 0.5 },
            Prior::HalfCauchy { scale: 1.0 },
            Prior::Normal { mean: 0.3, sd: 1.5 },
        ];
        for p in priors {
            for x in [0.2, 1.0, 3.7] {
                let h = 1e-6;
                let fd = (p.log_density(x + h) - p.log_density(x - h)) / (2.0 * h);
                assert!((p.grad(x) - fd).abs() < 1e-7, "{p:?} at {x}");
                let u = f64::ln(x);
                let fdu = (p.log_density_of_log(u + h).0 - p.log_density_of_log(u - h).0) / (2.0 * h);
                assert!((p.log_density_of_log(u).1 - fdu).abs() < 1e-7, "{p:?} at log {x}");
            }
        }
    }
}
