//! Branch-free `exp` and `log1p` for the GP-PTR inner loops, written so that the compiler
//! vectorises loops over them (libm's calls are scalar and opaque to it).
//!
//! Both are accurate to a few units in the last place over their whole domain (the tests check
//! them against libm, subnormal results included), and neither uses fused multiply-adds, so a
//! vectorised loop gives bit-for-bit the same numbers as a scalar one on any x86-64 or other
//! machine: the same seed still gives the same fit everywhere.
//!
//! - [`exp_nonpositive`]: `eˣ` for `x ≤ 0` (Cody–Waite reduction `x = k ln 2 + r`, `|r| ≤ ln2/2`,
//!   then the degree-13 Taylor polynomial of `eʳ`, truncation error < 1e-17, and `2ᵏ` built from
//!   its bits; a 2⁶⁴ offset keeps that power normal so results deep in the subnormal range round
//!   once, as libm's do).
//! - [`log1p_unit`]: `ln(1 + e)` for `0 ≤ e ≤ 1` through `ln y = 2 atanh((y − 1)/(y + 1))`,
//!   with `y = 1 + e` halved above √2 so that `|s| ≤ 0.1716` and ten odd terms of the series
//!   suffice (truncation < 1e-18); `s = e / (2 + e)` keeps full relative accuracy for tiny `e`.
//!
//! NaN propagates through both.

const LOG2E: f64 = std::f64::consts::LOG2_E;
/// `ln 2` split so that `k · LN2_HI` is exact for `|k| < 2²⁰` (fdlibm's constants, as bits).
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
/// `1.5 · 2⁵²`: adding it rounds to an integer held in the low mantissa bits.
const SHIFT: f64 = 6_755_399_441_055_744.0;
/// Below this `eˣ` rounds to zero in f64.
const EXP_MIN_ARG: f64 = -746.0;
/// `2⁻⁶⁴`.
const TWO_M64: f64 = 5.421_010_862_427_522e-20;

/// `eˣ` for `x ≤ 0` (and NaN); for `x > 0` the result is wrong: callers pass `−|d|`.
#[inline(always)]
pub(crate) fn exp_nonpositive(x: f64) -> f64 {
    // A comparison, not `max`: NaN must stay NaN.
    let x = if x < EXP_MIN_ARG { EXP_MIN_ARG } else { x };
    let t = x * LOG2E + SHIFT;
    let kf = t - SHIFT;
    let k = (t.to_bits() as i64).wrapping_sub(SHIFT.to_bits() as i64);
    let r = (x - kf * LN2_HI) - kf * LN2_LO;
    // Taylor coefficients 1/j!, j = 13 … 0, by Horner.
    let mut p = 1.0 / 6_227_020_800.0;
    p = p * r + 1.0 / 479_001_600.0;
    p = p * r + 1.0 / 39_916_800.0;
    p = p * r + 1.0 / 3_628_800.0;
    p = p * r + 1.0 / 362_880.0;
    p = p * r + 1.0 / 40_320.0;
    p = p * r + 1.0 / 5_040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    // k ∈ [−1077, 0]: k + 64 + 1023 is a normal exponent.
    let scale = f64::from_bits((k.wrapping_add(1023 + 64) as u64) << 52);
    p * scale * TWO_M64
}

/// Above this `eˣ` overflows f64.
const EXP_MAX_ARG: f64 = 709.782_712_893_384;

/// `eˣ` for every `x` (NaN propagates): [`exp_nonpositive`] of `−|x|`, inverted for `x > 0`
/// (one more rounding: within a few ulp of libm), `+∞` above the overflow threshold.
#[inline(always)]
pub(crate) fn exp(x: f64) -> f64 {
    let e = exp_nonpositive(-x.abs());
    let v = if x > 0.0 { 1.0 / e } else { e };
    if x > EXP_MAX_ARG { f64::INFINITY } else { v }
}

/// `ln(1 + e^x)` (softplus) for every `x`, from one [`exp_nonpositive`] and [`log1p_unit`].
#[inline(always)]
pub(crate) fn softplus(x: f64) -> f64 {
    let pos = if x > 0.0 { x } else { 0.0 };
    pos + log1p_unit(exp_nonpositive(-x.abs()))
}

/// `ln(1 + e)` for `0 ≤ e ≤ 1` (and NaN).
#[inline(always)]
pub(crate) fn log1p_unit(e: f64) -> f64 {
    let (num, den, offset) = atanh_split(e);
    atanh_series(num / den, offset)
}

/// `ln(1 + e) = offset + 2 atanh(num/den)`: with `y = 1 + e`, above √2 use `y/2` and add ln 2;
/// `num/den = (y − 1)/(y + 1)` in both cases.
#[inline(always)]
fn atanh_split(e: f64) -> (f64, f64, f64) {
    let big = e > std::f64::consts::SQRT_2 - 1.0;
    if big { (e - 1.0, e + 3.0, std::f64::consts::LN_2) } else { (e, e + 2.0, 0.0) }
}

/// `offset + 2 atanh(s)` by its odd series to `s²¹` — `ln(1 + e)` for the `s` and `offset`
/// of [`log1p_unit`] (`|s| ≤ 0.172`).
#[inline(always)]
fn atanh_series(s: f64, offset: f64) -> f64 {
    let s2 = s * s;
    let mut q = 1.0 / 21.0;
    q = q * s2 + 1.0 / 19.0;
    q = q * s2 + 1.0 / 17.0;
    q = q * s2 + 1.0 / 15.0;
    q = q * s2 + 1.0 / 13.0;
    q = q * s2 + 1.0 / 11.0;
    q = q * s2 + 1.0 / 9.0;
    q = q * s2 + 1.0 / 7.0;
    q = q * s2 + 1.0 / 5.0;
    q = q * s2 + 1.0 / 3.0;
    q = q * s2 + 1.0;
    offset + 2.0 * s * q
}

/// `(ln(1 + e), 1/(1 + e))` for `e` in `[0, 1]` with one division where [`log1p_unit`] and a
/// separate reciprocal take two: `r = 1/((1 + e)·den)` gives both the series argument
/// `num/den = num·(1 + e)·r` and `1/(1 + e) = den·r` (a division costs several times a product
/// in the vectorised quadrature loop). Within 1e-15 relative of libm (test below).
#[inline(always)]
pub(crate) fn log1p_and_recip_unit(e: f64) -> (f64, f64) {
    let (num, den, offset) = atanh_split(e);
    let b = 1.0 + e;
    let r = 1.0 / (b * den);
    (atanh_series(num * b * r, offset), den * r)
}

/// `log σ(x)` from `exp_nonpositive` and `log1p_unit` (the vectorisable form of
/// [`ptrank_core::math::log_sigmoid`]).
#[cfg(test)]
fn log_sigmoid(x: f64) -> f64 {
    log_sigmoid_from(x, exp_nonpositive(-x.abs()))
}

/// `log σ(x)` given `e = e^{−|x|}`.
#[inline(always)]
pub(crate) fn log_sigmoid_from(x: f64, e: f64) -> f64 {
    let neg = if x < 0.0 { x } else { 0.0 };
    neg - log1p_unit(e)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Relative error, with an absolute floor at the bottom of the subnormal range.
    fn err(got: f64, want: f64) -> f64 {
        (got - want).abs() / want.abs().max(f64::MIN_POSITIVE)
    }

    /// Every 2⁻ⁱ and a dense sweep: ULP-scale agreement with libm's `exp` wherever the result is
    /// normal, and correct rounding to libm's value (to one subnormal step) below that.
    #[test]
    fn exp_agrees_with_libm_over_the_whole_range() {
        let mut worst: f64 = 0.0;
        let mut xs: Vec<f64> = (0..=800_000).map(|i| -(i as f64) * 1e-3).collect();
        xs.extend((0..60).map(|i| -(2f64).powi(-i)));
        xs.extend([
            0.0,
            -0.0,
            -1e-300,
            -708.3,
            -708.4,
            -744.0,
            -745.1,
            -745.2,
            -746.0,
            -800.0,
            -1e300,
            f64::NEG_INFINITY,
        ]);
        for &x in &xs {
            let (got, want) = (exp_nonpositive(x), x.exp());
            if want >= f64::MIN_POSITIVE {
                worst = worst.max(err(got, want));
            } else {
                // Subnormal or zero: within one step of the smallest subnormal.
                assert!((got - want).abs() <= 5e-324, "exp({x}) = {got:e}, libm {want:e}");
            }
        }
        assert!(worst < 4e-16, "worst relative error {worst:e}");
        assert!(exp_nonpositive(f64::NAN).is_nan());
        assert_eq!(exp_nonpositive(0.0), 1.0);
    }

    #[test]
    fn exp_and_softplus_agree_with_libm_on_both_signs() {
        let (mut worst_exp, mut worst_sp): (f64, f64) = (0.0, 0.0);
        for i in -745_000..=709_000 {
            let x = i as f64 * 1e-3;
            let want = x.exp();
            if want >= f64::MIN_POSITIVE {
                worst_exp = worst_exp.max(err(exp(x), want));
            }
            let sp = if x > 0.0 { x + (-x).exp().ln_1p() } else { x.exp().ln_1p() };
            if sp >= f64::MIN_POSITIVE {
                worst_sp = worst_sp.max(err(softplus(x), sp));
            }
        }
        assert!(worst_exp < 9e-16, "exp: worst relative error {worst_exp:e}");
        assert!(worst_sp < 1e-15, "softplus: worst relative error {worst_sp:e}");
        assert_eq!(exp(709.79), f64::INFINITY);
        assert_eq!(exp(f64::INFINITY), f64::INFINITY);
        assert_eq!(exp(f64::NEG_INFINITY), 0.0);
        assert_eq!(exp(0.0), 1.0);
        assert!(exp(f64::NAN).is_nan() && softplus(f64::NAN).is_nan());
    }

    #[test]
    fn fused_log1p_and_reciprocal_agree_with_libm_on_the_unit_interval() {
        let (mut worst_log, mut worst_inv): (f64, f64) = (0.0, 0.0);
        let mut es: Vec<f64> = (0..=1_000_000).map(|i| i as f64 * 1e-6).collect();
        es.extend((1..1075).map(|i| (2f64).powi(-i)));
        es.extend([std::f64::consts::SQRT_2 - 1.0, 0.414_213_562_373_095_2, 5e-324, 1.0]);
        for &e in &es {
            let (l, inv) = log1p_and_recip_unit(e);
            let want = e.ln_1p();
            if want >= f64::MIN_POSITIVE {
                worst_log = worst_log.max(err(l, want));
            } else {
                assert!((l - want).abs() <= 5e-324, "log1p({e:e}) = {l:e}, libm {want:e}");
            }
            worst_inv = worst_inv.max(err(inv, 1.0 / (1.0 + e)));
        }
        assert!(worst_log < 1e-15, "log1p: worst relative error {worst_log:e}");
        assert!(worst_inv < 5e-16, "1/(1+e): worst relative error {worst_inv:e}");
        let (l, inv) = log1p_and_recip_unit(f64::NAN);
        assert!(l.is_nan() && inv.is_nan());
    }

    #[test]
    fn log1p_agrees_with_libm_on_the_unit_interval() {
        let mut worst: f64 = 0.0;
        let mut es: Vec<f64> = (0..=1_000_000).map(|i| i as f64 * 1e-6).collect();
        es.extend((1..1075).map(|i| (2f64).powi(-i)));
        es.extend([std::f64::consts::SQRT_2 - 1.0, 0.414_213_562_373_095_2, 5e-324, 1.0]);
        for &e in &es {
            let (got, want) = (log1p_unit(e), e.ln_1p());
            // Relative, down to the smallest normal number (e/(2+e) rounds in the subnormals).
            worst = worst.max(err(got, want));
        }
        // Three units in the last place (libm's own is within one).
        assert!(worst < 6.7e-16, "worst relative error {worst:e}");
        assert!(log1p_unit(f64::NAN).is_nan());
    }

    /// `log σ(x)` against libm's formula, |x| up to 800 (beyond 30 the value is −e⁻ˣ-small
    /// or ≈ x: relative accuracy must hold there too).
    #[test]
    fn log_sigmoid_agrees_with_libm_including_large_arguments() {
        let mut worst: f64 = 0.0;
        for i in -800_000..=800_000 {
            let x = i as f64 * 1e-3;
            let (got, want) = (log_sigmoid(x), ptrank_core::math::log_sigmoid(x));
            if want.abs() >= f64::MIN_POSITIVE {
                worst = worst.max(err(got, want));
            } else {
                assert!((got - want).abs() <= 5e-324, "log σ({x}) = {got:e}, libm {want:e}");
            }
        }
        assert!(worst < 1e-15, "worst relative error {worst:e}");
        assert_eq!(log_sigmoid(f64::NEG_INFINITY), f64::NEG_INFINITY);
        assert_eq!(log_sigmoid(f64::INFINITY), 0.0);
        assert!(log_sigmoid(f64::NAN).is_nan());
    }
}
