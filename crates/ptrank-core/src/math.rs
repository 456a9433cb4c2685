//! The logistic function and its logarithms, written once for every `f64` learner: the PTR
//! likelihood `log σ(r₂ − r₁)` (GP-PTR, GP-LTR, T-REX) and GAIL's reward `softplus(L)`. Each is
//! stable for any finite input.

/// `σ(x) = 1 / (1 + e^{−x})`.
pub fn sigmoid(x: f64) -> f64 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// `log σ(x)`, the log-likelihood of a comparison with logit `x`.
pub fn log_sigmoid(x: f64) -> f64 {
    if x >= 0.0 { -(-x).exp().ln_1p() } else { x - x.exp().ln_1p() }
}

/// `softplus(x) = ln(1 + eˣ) = −log σ(−x)`, the binary cross-entropy of logit `x` against label 0.
pub fn softplus(x: f64) -> f64 {
    -log_sigmoid(-x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agree_with_the_naive_formulas_and_stay_finite() {
        for x in [-40.0, -3.0, -0.5, 0.0, 0.7, 5.0, 40.0] {
            let naive = 1.0 / (1.0 + f64::exp(-x));
            assert!((sigmoid(x) - naive).abs() < 1e-15, "{x}");
            assert!((log_sigmoid(x) - naive.ln()).abs() < 1e-12, "{x}");
            assert!((softplus(x) - f64::exp(x).ln_1p()).abs() < 1e-12, "{x}");
        }
        assert_eq!(log_sigmoid(-800.0), -800.0);
        assert_eq!(softplus(800.0), 800.0);
        assert!(sigmoid(-800.0) >= 0.0 && sigmoid(800.0) == 1.0);
    }
}
