//! Gauss–Hermite quadrature for Gaussian expectations of `log sigmoid`.

/// Nodes `x_k` and weights `w_k` with `∫ e^{−x²} f(x) dx ≈ Σ w_k f(x_k)`.
#[derive(Debug, Clone, PartialEq)]
pub struct GaussHermite {
    /// Nodes.
    pub nodes: Vec<f64>,
    /// Weights (they sum to √π).
    pub weights: Vec<f64>,
}

impl GaussHermite {
    /// An `n`-point rule (Newton's method on the orthonormal Hermite recurrence).
    pub fn new(n: usize) -> Self {
        let n = n.max(1);
        let mut nodes = vec![0.0; n];
        let mut weights = vec![0.0; n];
        let pim4 = std::f64::consts::PI.powf(-0.25);
        let m = n.div_ceil(2);
        let mut z = 0.0;
        for i in 0..m {
            // Initial guesses for the largest roots first (Szegő's asymptotics).
            z = match i {
                0 => (2.0 * n as f64 + 1.0).sqrt() - 1.85575 * (2.0 * n as f64 + 1.0).powf(-1.0 / 6.0),
                1 => z - 1.14 * (n as f64).powf(0.426) / z,
                2 => 1.86 * z - 0.86 * nodes[0],
                3 => 1.91 * z - 0.91 * nodes[1],
                _ => 2.0 * z - nodes[i - 2],
            };
            let mut pp = 0.0;
            for _ in 0..100 {
                let (mut p1, mut p2) = (pim4, 0.0);
                for j in 1..=n {
                    let p3 = p2;
                    p2 = p1;
                    p1 = z * (2.0 / j as f64).sqrt() * p2 - ((j - 1) as f64 / j as f64).sqrt() * p3;
                }
                pp = (2.0 * n as f64).sqrt() * p2;
                let dz = p1 / pp;
                z -= dz;
                if dz.abs() < 1e-15 {
                    break;
                }
            }
            nodes[i] = z;
            nodes[n - 1 - i] = -z;
            weights[i] = 2.0 / (pp * pp);
            weights[n - 1 - i] = weights[i];
        }
        Self { nodes, weights }
    }

    /// `E[log σ(d)]` for `d ~ N(mean, var)` and its derivatives in `mean` and `var`.
    pub fn expected_log_sigmoid(&self, mean: f64, var: f64) -> (f64, f64, f64) {
        let sd = (2.0 * var.max(0.0)).sqrt();
        let norm = std::f64::consts::PI.sqrt().recip();
        let (mut value, mut d_mean, mut d_var) = (0.0, 0.0, 0.0);
        for (&x, &w) in self.nodes.iter().zip(&self.weights) {
            let d = mean + sd * x;
            let w = w * norm;
            // log σ(d) and σ(−d) from one exponential.
            let e = (-d.abs()).exp();
            value += w * (d.min(0.0) - e.ln_1p());
            let s = if d >= 0.0 { e / (1.0 + e) } else { 1.0 / (1.0 + e) };
            d_mean += w * s;
            if sd > 0.0 {
                d_var += w * s * x / sd;
            }
        }
        (value, d_mean, d_var)
    }
}

pub use ptrank_core::math::{log_sigmoid, sigmoid};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rule_integrates_polynomials_exactly() {
        let gh = GaussHermite::new(20);
        let sp = std::f64::consts::PI.sqrt();
        let m0: f64 = gh.weights.iter().sum();
        let m2: f64 = gh.nodes.iter().zip(&gh.weights).map(|(x, w)| w * x * x).sum();
        let m4: f64 = gh.nodes.iter().zip(&gh.weights).map(|(x, w)| w * x.powi(4)).sum();
        assert!((m0 - sp).abs() < 1e-12);
        assert!((m2 - sp / 2.0).abs() < 1e-12);
        assert!((m4 - 3.0 * sp / 4.0).abs() < 1e-11);
    }

    #[test]
    fn expectation_gradients_match_finite_differences() {
        let gh = GaussHermite::new(20);
        let (m, v, h) = (0.7, 1.3, 1e-6);
        let (_, gm, gv) = gh.expected_log_sigmoid(m, v);
        let fm = (gh.expected_log_sigmoid(m + h, v).0 - gh.expected_log_sigmoid(m - h, v).0) / (2.0 * h);
        let fv = (gh.expected_log_sigmoid(m, v + h).0 - gh.expected_log_sigmoid(m, v - h).0) / (2.0 * h);
        assert!((gm - fm).abs() < 1e-8 && (gv - fv).abs() < 1e-8);
        // Zero variance reduces to the plain function.
        assert!((gh.expected_log_sigmoid(0.4, 0.0).0 - log_sigmoid(0.4)).abs() < 1e-15);
    }
}
