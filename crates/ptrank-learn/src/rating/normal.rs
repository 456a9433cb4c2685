//! The standard normal (φ, Φ) and the truncated-Gaussian corrections `v`, `w` of the rating
//! model's ADF update, written to stay accurate deep in the lower tail, where a win by the item
//! believed far worse makes `φ(t)` and `Φ(t)` both underflow.

const FRAC_1_SQRT_2PI: f64 = 0.398_942_280_401_432_7;
const SQRT_2_OVER_PI: f64 = 0.797_884_560_802_865_4;

/// The standard normal density φ.
pub fn normal_pdf(x: f64) -> f64 {
    FRAC_1_SQRT_2PI * (-0.5 * x * x).exp()
}

/// The standard normal distribution function Φ, to about 1e-13 relative accuracy in both tails.
pub fn normal_cdf(x: f64) -> f64 {
    let z = x / std::f64::consts::SQRT_2;
    if z < 0.0 { 0.5 * erfc(-z) } else { 1.0 - 0.5 * erfc(z) }
}

/// ADF's mean correction `v(t) = φ(t)/Φ(t)` for a win at normalised margin `t`. For `t < 0`
/// it is `√(2/π) / erfcx(−t/√2)`, which stays accurate where φ and Φ both underflow.
pub fn truncation_v(t: f64) -> f64 {
    if t >= 0.0 { normal_pdf(t) / normal_cdf(t) } else { SQRT_2_OVER_PI / erfcx(-t / std::f64::consts::SQRT_2) }
}

/// ADF's variance correction `w(t) = v(t) (v(t) + t)`, in `[0, 1]`. Far in the lower tail
/// `v + t` cancels, so there it is the asymptotic series `1 − 1/t² + 6/t⁴ − 50/t⁶`.
pub fn truncation_w(t: f64) -> f64 {
    let w = if t < -50.0 {
        let u2 = t * t;
        1.0 - 1.0 / u2 + 6.0 / (u2 * u2) - 50.0 / (u2 * u2 * u2)
    } else {
        let v = truncation_v(t);
        v * (v + t)
    };
    w.clamp(0.0, 1.0)
}

/// `erfc(x)` for `x ≥ 0`.
fn erfc(x: f64) -> f64 {
    if x < 2.0 { 1.0 - erf_series(x) } else { (-x * x).exp() * erfcx_continued_fraction(x) }
}

/// The scaled complement `erfcx(x) = exp(x²) erfc(x)` for `x ≥ 0`.
fn erfcx(x: f64) -> f64 {
    if x < 2.0 { (x * x).exp() * (1.0 - erf_series(x)) } else { erfcx_continued_fraction(x) }
}

/// Maclaurin series `erf(x) = 2/√π Σ (−1)ⁿ x^(2n+1) / (n! (2n+1))`; used for `x < 2`, where it
/// loses at most a digit to cancellation.
fn erf_series(x: f64) -> f64 {
    let x2 = x * x;
    let (mut power, mut sum) = (x, x);
    for n in 1..200 {
        power *= -x2 / n as f64;
        let term = power / (2 * n + 1) as f64;
        sum += term;
        if term.abs() < 1e-17 * sum.abs() {
            break;
        }
    }
    std::f64::consts::FRAC_2_SQRT_PI * sum
}

/// Laplace's continued fraction `erfcx(x) = 1/√π · 1/(x + (1/2)/(x + 1/(x + (3/2)/(x + …))))`,
/// evaluated bottom-up; 80 levels reach double precision for `x ≥ 2`.
fn erfcx_continued_fraction(x: f64) -> f64 {
    let mut tail = x;
    for k in (1..=80).rev() {
        tail = x + 0.5 * k as f64 / tail;
    }
    0.5 * std::f64::consts::FRAC_2_SQRT_PI / tail
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_cdf_matches_libm_in_both_tails() {
        // Reference values: Python's `0.5 * math.erfc(-t / math.sqrt(2))` (C libm).
        for (t, want) in [
            (-37.0, 5.725571222525139e-300),
            (-10.0, 7.619853024160593e-24),
            (-5.0, 2.866515718791946e-07),
            (-1.0, 0.15865525393145707),
            (0.0, 0.5),
            (1.96, 0.9750021048517795),
        ] {
            let got = normal_cdf(t);
            assert!(((got - want) / want).abs() < 1e-12, "Φ({t}) = {got}, want {want}");
        }
    }

    #[test]
    fn erfcx_is_continuous_and_matches_libm() {
        // Python: `math.erfc(x) * math.exp(x * x)`.
        for (x, want) in [
            (0.5, 0.6156903441929259),
            (1.9, 0.2665093736616727),
            (2.0, 0.2553956763105057),
            (2.1, 0.24511912334517225),
            (3.0, 0.17900115118138993),
            (10.0, 0.056140992743822594),
        ] {
            assert!(((erfcx(x) - want) / want).abs() < 1e-13, "erfcx({x}) = {}, want {want}", erfcx(x));
        }
        let (below, above) = (erfcx(2.0 - 1e-12), erfcx(2.0));
        assert!((below - above).abs() < 1e-12);
    }

    #[test]
    fn truncation_corrections_are_stable_in_the_lower_tail() {
        // Python: `math.exp(-u*u/2) / math.sqrt(2*math.pi) / (0.5 * math.erfc(u / math.sqrt(2)))`;
        // rounding `u/√2` alone moves erfc there by ~u²·1e-16 relative, hence the tolerance.
        for (u, want) in [(3.0, 3.283098654930434), (5.0, 5.18650396712583), (30.0, 30.033259667430148)] {
            assert!((truncation_v(-u) / want - 1.0).abs() < 1e-12, "v(−{u}) = {}", truncation_v(-u));
        }
        // Beyond libm's range, the Mills-ratio asymptotics v(−u) = u + 1/u − 2/u³ + 10/u⁵ − …
        for u in [1e4f64, 1e8] {
            let want = u + 1.0 / u - 2.0 / u.powi(3);
            assert!((truncation_v(-u) / want - 1.0).abs() < 1e-14, "v(−{u})");
        }
        for u in [30.0f64, 100.0, 1e4] {
            let w = truncation_w(-u);
            assert!((w - (1.0 - 1.0 / (u * u))).abs() < 7.0 / u.powi(4), "w(−{u}) = {w}");
        }
        // Continuity where w switches to its series.
        assert!((truncation_w(-50.0 + 1e-9) - truncation_w(-50.0 - 1e-9)).abs() < 1e-10);
        for t in [-8.0, -2.0, 0.0, 3.0, 40.0] {
            let w = truncation_w(t);
            assert!((0.0..=1.0).contains(&w));
        }
    }
}
