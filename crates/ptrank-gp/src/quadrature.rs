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

/// The default number of Gauss–Hermite nodes of the GP-PTR likelihood: the smallest rule whose
/// worst error in `E[log σ(d)]` and both derivatives, over `|mean| ≤ 30` and `var ≤ 4` (the
/// difference of two rewards with posterior variance up to 2 each), is at most
/// [`QUADRATURE_TOLERANCE`] — a bias far below the Monte-Carlo noise of a one-draw ELBO gradient
/// (a unit or more per state). The test `default_rule_is_the_smallest_accurate_one` re-derives
/// it. The error falls smoothly with the node count (measured: 12 nodes 1.1e-4, 16 nodes 2.2e-5,
/// 20 nodes 4.8e-6 over that domain; at `var ≤ 1`, 12 nodes 1.2e-7), so a tighter tolerance
/// only costs time: `quadrature_nodes = 20` (the earlier default) stays available in the config.
pub const DEFAULT_QUADRATURE_NODES: usize = 13;

/// The accuracy [`DEFAULT_QUADRATURE_NODES`] is chosen for.
pub const QUADRATURE_TOLERANCE: f64 = 1e-4;

/// Adaptive quadrature (`[advi] adaptive_quadrature`): `(largest variance, nodes)` — a
/// Gaussian of variance up to the first entry gets the second entry's rule, the smallest whose
/// worst error over |mean| ≤ 30 and variances up to that bound is at most
/// [`QUADRATURE_TOLERANCE`], the accuracy [`DEFAULT_QUADRATURE_NODES`] guarantees up to variance
/// 4 (the test `adaptive_classes_are_the_smallest_accurate_rules` re-derives them). Larger
/// variances get the configured rule. A comparison's variance is the sum of its two rewards'
/// posterior variances, well below 1 for most once the fit has moved off its start, so most
/// comparisons need 5–6 nodes instead of 13.
pub const ADAPTIVE_CLASSES: [(f64, usize); 5] = [(0.1, 3), (0.25, 4), (0.5, 5), (1.0, 6), (2.0, 8)];

/// Comparisons per block of [`GaussHermite::expected_log_sigmoid_batch`]: the block's inputs
/// and accumulators (5 × 2 KiB) stay in L1 across the pass over the nodes.
const BLOCK: usize = 256;

impl GaussHermite {
    /// [`GaussHermite::expected_log_sigmoid`] for many Gaussians at once: for every `i`,
    /// `value[i] = E[log σ(d)]` with `d ~ N(mean[i], var[i])`, and its derivatives in the mean
    /// and the variance. The loop over the comparisons is vectorised (AVX2 where the CPU has it,
    /// SSE2 otherwise) with the branch-free `exp`/`log1p` of `fastmath`; the numbers are the same
    /// bit for bit on either path, and agree with the scalar libm version to ~1e-15 relative.
    ///
    /// # Panics
    /// If the five slices differ in length.
    pub fn expected_log_sigmoid_batch(
        &self,
        mean: &[f64],
        var: &[f64],
        value: &mut [f64],
        d_mean: &mut [f64],
        d_var: &mut [f64],
    ) {
        let n = mean.len();
        assert!(
            var.len() == n && value.len() == n && d_mean.len() == n && d_var.len() == n,
            "expected_log_sigmoid_batch: slices of different lengths"
        );
        let rule = Rule { nodes: &self.nodes, weights: &self.weights };
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            batch_avx2(rule, mean, var, value, d_mean, d_var);
            return;
        }
        batch(rule, mean, var, value, d_mean, d_var);
    }
}

/// Nodes and weights of a rule.
#[derive(Clone, Copy)]
struct Rule<'a> {
    nodes: &'a [f64],
    weights: &'a [f64],
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
fn batch_avx2(rule: Rule<'_>, mean: &[f64], var: &[f64], value: &mut [f64], d_mean: &mut [f64], d_var: &mut [f64]) {
    #[target_feature(enable = "avx2")]
    fn with_avx2(rule: Rule<'_>, mean: &[f64], var: &[f64], value: &mut [f64], d_mean: &mut [f64], d_var: &mut [f64]) {
        batch(rule, mean, var, value, d_mean, d_var);
    }
    // SAFETY: only called after `is_x86_feature_detected!("avx2")`; the body is safe code
    // compiled with AVX2 enabled (no fused multiply-adds, so the results equal the SSE2 path's).
    unsafe { with_avx2(rule, mean, var, value, d_mean, d_var) }
}

#[inline(always)]
fn batch(rule: Rule<'_>, mean: &[f64], var: &[f64], value: &mut [f64], d_mean: &mut [f64], d_var: &mut [f64]) {
    let mut start = 0;
    while start < mean.len() {
        let end = (start + BLOCK).min(mean.len());
        block(
            rule,
            &mean[start..end],
            &var[start..end],
            &mut value[start..end],
            &mut d_mean[start..end],
            &mut d_var[start..end],
        );
        start = end;
    }
}

/// One block: nodes in the outer loop, comparisons in the inner one (no reduction inside the
/// vectorised loop, so every comparison sums its nodes in order, as the scalar version does).
#[inline(always)]
fn block(rule: Rule<'_>, mean: &[f64], var: &[f64], value: &mut [f64], d_mean: &mut [f64], d_var: &mut [f64]) {
    use crate::fastmath::{exp_nonpositive, log1p_and_recip_unit};
    let n = mean.len();
    let (var, value, d_mean, d_var) = (&var[..n], &mut value[..n], &mut d_mean[..n], &mut d_var[..n]);
    let mut sd = [0.0; BLOCK];
    let sd = &mut sd[..n];
    for i in 0..n {
        // `max` as in the scalar version: a NaN variance counts as 0 there too.
        sd[i] = (2.0 * var[i].max(0.0)).sqrt();
        value[i] = 0.0;
        d_mean[i] = 0.0;
        d_var[i] = 0.0;
    }
    let norm = std::f64::consts::PI.sqrt().recip();
    for (&x, &w) in rule.nodes.iter().zip(rule.weights) {
        let w = w * norm;
        for i in 0..n {
            let d = mean[i] + sd[i] * x;
            let e = exp_nonpositive(-d.abs());
            let neg = if d < 0.0 { d } else { 0.0 };
            let (log1p, recip) = log1p_and_recip_unit(e);
            value[i] += w * (neg - log1p);
            // σ(−d) = e/(1+e) for d ≥ 0, 1/(1+e) otherwise.
            let s = if d >= 0.0 { e * recip } else { recip };
            d_mean[i] += w * s;
            // Σ w s x, divided by sd below.
            d_var[i] += w * s * x;
        }
    }
    for i in 0..n {
        d_var[i] = if sd[i] > 0.0 { d_var[i] / sd[i] } else { 0.0 };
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

    /// The batched, vectorised expectation against the scalar libm one over means far into the
    /// tails (|m| up to 60) and variances from 0 to 400, ties of sign included.
    #[test]
    fn batch_agrees_with_the_scalar_version() {
        for nodes in [2, 7, 20, 64] {
            let gh = GaussHermite::new(nodes);
            let mut mean = Vec::new();
            let mut var = Vec::new();
            for i in -120..=120 {
                for v in [0.0, 1e-12, 1e-4, 0.3, 1.0, 2.7, 10.0, 60.0, 400.0] {
                    mean.push(i as f64 * 0.5);
                    var.push(v);
                }
            }
            // More than one block, and a ragged last one.
            assert!(mean.len() > 2 * BLOCK && mean.len() % BLOCK != 0);
            let n = mean.len();
            let (mut v, mut gm, mut gv) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
            gh.expected_log_sigmoid_batch(&mean, &var, &mut v, &mut gm, &mut gv);
            // Relative, with an absolute floor of 1e-14 (where the derivative in the variance is a
            // cancellation of exponentially small terms, both versions return rounding noise).
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-14 * b.abs().max(1.0);
            for i in 0..n {
                let (rv, rm, rvar) = gh.expected_log_sigmoid(mean[i], var[i]);
                assert!(close(v[i], rv), "{nodes} nodes, m={} v={}: {} vs {rv}", mean[i], var[i], v[i]);
                assert!(close(gm[i], rm), "{nodes} nodes, m={} v={}: {} vs {rm}", mean[i], var[i], gm[i]);
                // The variance derivative divides a sum that cancels (Σ w x = 0) by sd: both
                // versions carry ~1e-17/sd of rounding noise.
                let sd = (2.0 * var[i]).sqrt();
                let tol = 1e-14 * rvar.abs().max(1.0) / sd.min(1.0);
                assert!((gv[i] - rvar).abs() <= tol, "{nodes} nodes, m={} v={}: {} vs {rvar}", mean[i], var[i], gv[i]);
            }
        }
    }

    /// Worst absolute error of an `n`-point rule in value and both derivatives against a
    /// 160-point one, over |mean| ≤ 30 and variances from 0 to `var_max`.
    fn worst_error(n: usize, var_max: f64) -> f64 {
        let (rule, reference) = (GaussHermite::new(n), GaussHermite::new(160));
        let mut worst: f64 = 0.0;
        for i in -120..=120 {
            let m = i as f64 * 0.25;
            for k in 0..=60 {
                let var = if k == 0 { 0.0 } else { var_max * (1e-4f64).powf(1.0 - k as f64 / 60.0) };
                let (a, b) = (rule.expected_log_sigmoid(m, var), reference.expected_log_sigmoid(m, var));
                worst = worst.max((a.0 - b.0).abs()).max((a.1 - b.1).abs()).max((a.2 - b.2).abs());
            }
        }
        worst
    }

    #[test]
    fn default_rule_is_the_smallest_accurate_one() {
        let smallest = (2..=40).find(|&n| worst_error(n, 4.0) <= QUADRATURE_TOLERANCE).unwrap();
        assert_eq!(DEFAULT_QUADRATURE_NODES, smallest);
        // The reference itself has converged: 100 and 160 nodes agree far below the tolerance.
        assert!(worst_error(100, 4.0) < 1e-9);
        // The former default, still available, is more accurate.
        assert!(worst_error(20, 4.0) < 1e-5);
    }

    #[test]
    fn adaptive_classes_are_the_smallest_accurate_rules() {
        let mut last = 0.0;
        for (var_max, nodes) in ADAPTIVE_CLASSES {
            assert!(var_max > last && nodes < DEFAULT_QUADRATURE_NODES);
            last = var_max;
            let smallest = (2..=40).find(|&n| worst_error(n, var_max) <= QUADRATURE_TOLERANCE).unwrap();
            assert_eq!(nodes, smallest, "variance ≤ {var_max}");
        }
        // The last class ends where the default rule's guarantee starts to be needed.
        assert!(worst_error(ADAPTIVE_CLASSES[4].1, 4.0) > QUADRATURE_TOLERANCE);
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
