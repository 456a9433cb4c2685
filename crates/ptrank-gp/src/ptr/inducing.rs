//! Inducing-point GP-PTR for 10⁴–10⁵ states: the stochastic variational GP of Hensman et al.
//! (2013, 2015) with the PTR likelihood, fitted on minibatches of comparisons.
//!
//! # Model
//! The same model as the dense variant, written as `r = f(x) + ε`: `f ~ GP(0, k_l)` (unit-amplitude
//! kernel, `l ~ Gamma(2, 0.5)`), `εᵢ ~ N(0, σ²ᵢ)` with `σ²ᵢ ~ HalfCauchy(1)` per state, and
//! `g ~ Bernoulli(sigmoid(r_j − r_i))`. Marginally `r ~ N(0, K_l + Σ)`, the dense model.
//!
//! # Variational family
//! - `M` inducing inputs `Z` (k-means++ and Lloyd iterations on the states), **whitened**
//!   inducing values `u = L_z v` with `L_z L_zᵀ = K_zz` and `q(v) = N(m, S Sᵀ)`, `S` lower
//!   triangular (full rank over M). Then `q(f_i) = N(a_iᵀ m, k_ii − a_iᵀ a_i + ‖Sᵀ a_i‖²)` with
//!   `a_i = L_z⁻¹ k_z(x_i)`, and the KL to the prior is `KL(N(m, SSᵀ) ‖ N(0, I))`, free of `l`.
//!   Whitening makes that KL simple and conditions the optimisation far better than `q(u)`.
//! - **Per-state offsets** `q(εᵢ) = N(eᵢ, tᵢ²)`, the paper's "additional slack" for a state
//!   that sits off the smooth reward: `r_j − r_i` is Gaussian under q with mean
//!   `E[f_j − f_i] + e_j − e_i` and variance `Var(f_j − f_i) + t²_i + t²_j`, and its expected
//!   log-sigmoid is a 1-D Gauss–Hermite integral, as in the dense variant. Each offset adds
//!   `E_q[log N(εᵢ; 0, σ²ᵢ)] + H(q(εᵢ)) = −½ log σ²ᵢ − (eᵢ² + tᵢ²)/(2σ²ᵢ) + log tᵢ + ½`, zero when
//!   `q(εᵢ)` is its prior. (Before, `ε` was integrated inside each comparison with
//!   `q(εᵢ) = p(εᵢ | σ²ᵢ)`: the same bound with `eᵢ = 0, tᵢ² = σ²ᵢ` held fixed, so large noise
//!   could only flatten a state's comparisons, never move its reward.) At the training states,
//!   `f(xᵢ) + eᵢ` is the counterpart of the dense fit's `q(r)` mean.
//! - **Per-state noise at large N**: `q(log σ²ᵢ) = N(mᵢ, sᵢ²)` for every state, sampled by
//!   reparameterisation. With the offsets that is `4N` parameters and `O(N)` work per step —
//!   linear, small next to the `O(B·M² + M³)` of the comparisons. The prior, offset and entropy
//!   terms of all `N` states are computed every step (the first two at the step's draw of each
//!   `log σ²ᵢ`, the entropies exactly); only the likelihood is minibatched.
//! - `q(log l) = N(m_l, s_l²)`, one reparameterised draw per step. Its gradient goes through the
//!   Cholesky of `K_zz` and every `a_i`; we take it by a central difference of the minibatch
//!   likelihood at the same draws (two more evaluations per step, `h = 1e-4`), which is exact
//!   to `O(h²)` and far simpler than differentiating a Cholesky. Every other block has analytic
//!   gradients (checked against finite differences in the tests).
//!
//! # The estimator
//! The value leaves out the constant `½(1 + ln 2π)` of each of the `N + 1` hyperparameter
//! Gaussians' entropies (the dense ELBO includes it): add `(N + 1)·½(1 + ln 2π)` to compare the two
//! (the test `at_m_equal_n_with_inducing_inputs_at_the_states_the_elbo_is_the_dense_one` does).
//!
//! Comparisons are drawn uniformly with replacement, `B` per step; the likelihood sum is scaled
//! by `P / B`, which makes the ELBO estimate unbiased for any `B` (tested). One step costs one
//! `M × M` Cholesky, one triangular solve with `B` right-hand sides and two `M × M × B`
//! products — `O(M³ + B·M²)`, independent of `N`.

use faer::Mat;
use ndarray::{Array1, Array2, ArrayView2};
use rand::{Rng, RngExt};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::fit::{Schedule, lengthscale_start, stochastic_ascent};
use super::model::{PtrPriors, PtrProblem};
use crate::kernel::Kernel;
use crate::linalg::Cholesky;
use crate::optim::OptimizerKind;
use crate::quadrature::GaussHermite;
use crate::{Error, Result};
use ptrank_core::Observer;

/// Settings of the inducing-point fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InducingConfig {
    /// Number of inducing points `M` (capped at the number of distinct states); `inducing` in
    /// model folders written before the rename.
    #[serde(alias = "inducing")]
    pub points: usize,
    /// Comparisons per step `B`.
    pub batch: usize,
    /// Lloyd iterations after k-means++ seeding of the inducing inputs.
    pub kmeans_iterations: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Most steps: a bound on time, since the full-data check stops most fits first (at 10⁵
    /// states the full-data ELBO still rises after 20 000 steps; docs/PERFORMANCE.md).
    pub max_iterations: usize,
    /// Gauss–Hermite nodes.
    pub quadrature_nodes: usize,
    /// Fewest steps per convergence window; a window is also at least one pass over the
    /// comparisons in expectation (`⌈P / B⌉` steps), so that every state's parameters have
    /// moved between two checks.
    pub window: usize,
    /// Relative tolerance of the convergence check: stop after two windows in a row that raise
    /// the full-data ELBO (all comparisons, at the window's averaged parameters, one draw of the
    /// hyperparameters fixed for the whole fit) by less than `tolerance × (|ELBO| + 1)`; 0
    /// disables it (every step runs; the full-data ELBO is still evaluated at every window).
    pub tolerance: f64,
    /// Jitter added to the diagonal of `K_zz`.
    pub jitter: f64,
}

impl Default for InducingConfig {
    fn default() -> Self {
        Self {
            points: 256,
            batch: 256,
            kmeans_iterations: 10,
            learning_rate: 0.02,
            max_iterations: 20_000,
            quadrature_nodes: crate::quadrature::DEFAULT_QUADRATURE_NODES,
            window: 100,
            tolerance: 1e-4,
            jitter: 1e-6,
        }
    }
}

/// Most inducing points: an `M × M` covariance of 20 000 points is 3.2 GB, and every step
/// factors it.
pub const MAX_INDUCING_POINTS: usize = 20_000;

impl InducingConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: &str| Err(Error::InvalidConfig(format!("inducing-point GP-PTR: {m}")));
        if self.points == 0 || self.batch == 0 || self.max_iterations == 0 || self.window == 0 {
            return bad("points, batch, max_iterations and window must be at least 1");
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return bad("learning_rate must be positive");
        }
        if !(2..=super::fit::MAX_QUADRATURE_NODES).contains(&self.quadrature_nodes) {
            return Err(Error::InvalidConfig(format!(
                "inducing-point GP-PTR: quadrature_nodes = {} must be between 2 and {}",
                self.quadrature_nodes,
                super::fit::MAX_QUADRATURE_NODES
            )));
        }
        if self.points > MAX_INDUCING_POINTS {
            return Err(Error::InvalidConfig(format!(
                "inducing-point GP-PTR: points = {} is over {MAX_INDUCING_POINTS} (the M × M covariance alone would need {:.1} GiB)",
                self.points,
                (self.points as f64).powi(2) * 8.0 / f64::from(1u32 << 30)
            )));
        }
        if self.tolerance.is_nan() || self.tolerance < 0.0 || self.jitter.is_nan() || self.jitter <= 0.0 {
            return bad("tolerance must be non-negative and jitter positive");
        }
        Ok(())
    }
}

/// Parameter layout: `[m_l, w_l, m (M), S packed lower by rows (diagonal as log), m_s (N), w_s (N),
/// e (N), w_e (N)]` — the last two the per-state offsets `q(εᵢ) = N(eᵢ, e^{2 w_eᵢ})`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Layout {
    m: usize,
    n: usize,
}

impl Layout {
    const M_L: usize = 0;
    const W_L: usize = 1;
    fn mean(&self) -> std::ops::Range<usize> {
        2..2 + self.m
    }
    fn s_start(&self) -> usize {
        2 + self.m
    }
    /// Index of `S[k][l]`, `l ≤ k`.
    fn s(&self, k: usize, l: usize) -> usize {
        self.s_start() + k * (k + 1) / 2 + l
    }
    fn m_s(&self) -> std::ops::Range<usize> {
        let a = self.s_start() + self.m * (self.m + 1) / 2;
        a..a + self.n
    }
    fn w_s(&self) -> std::ops::Range<usize> {
        let a = self.m_s().end;
        a..a + self.n
    }
    fn e(&self) -> std::ops::Range<usize> {
        let a = self.w_s().end;
        a..a + self.n
    }
    fn w_e(&self) -> std::ops::Range<usize> {
        let a = self.e().end;
        a..a + self.n
    }
    fn len(&self) -> usize {
        self.w_e().end
    }
}

/// The inducing-point ELBO of a problem: inducing inputs, priors, quadrature.
pub struct InducingElbo<'a> {
    problem: &'a PtrProblem,
    priors: PtrPriors,
    z: Array2<f64>,
    quadrature: GaussHermite,
    jitter: f64,
    lay: Layout,
}

/// Gradients of the minibatch likelihood: in `m`, in `S` (dense lower), and per state
/// `(state, ∂/∂eᵢ, ∂/∂tᵢ²)` for the offsets' means and variances.
type LikGrad = (Vec<f64>, Mat<f64>, Vec<(usize, f64, f64)>);

/// The random draws of one step: the length-scale and noise normals, and the comparison batch.
pub struct Draws {
    eps_l: f64,
    eps_s: Vec<f64>,
    batch: Vec<usize>,
}

fn sq_dist(a: ndarray::ArrayView1<'_, f64>, b: ndarray::ArrayView1<'_, f64>) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum()
}

impl<'a> InducingElbo<'a> {
    /// An ELBO with inducing inputs `z` (`M × d`).
    pub fn new(problem: &'a PtrProblem, priors: PtrPriors, z: Array2<f64>, nodes: usize, jitter: f64) -> Self {
        let lay = Layout { m: z.nrows(), n: problem.n() };
        Self { problem, priors, z, quadrature: GaussHermite::new(nodes), jitter, lay }
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.lay.len()
    }

    /// Whether there are no parameters (never: the layout has at least the length scale).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Draws one step's randomness with `batch` comparisons.
    pub fn draw(&self, batch: usize, rng: &mut dyn Rng) -> Draws {
        let p = self.problem.pairs.len();
        Draws {
            eps_l: StandardNormal.sample(&mut *rng),
            eps_s: (0..self.lay.n).map(|_| StandardNormal.sample(&mut *rng)).collect(),
            batch: (0..batch).map(|_| rng.random_range(0..p)).collect(),
        }
    }

    /// Draws that use every comparison once (the full ELBO, for checks).
    pub fn draw_full(&self, rng: &mut dyn Rng) -> Draws {
        let mut d = self.draw(0, rng);
        d.batch = (0..self.problem.pairs.len()).collect();
        d
    }

    fn kernel(&self, ul: f64) -> Kernel {
        Kernel { kind: self.priors.kernel, log_lengthscale: ul, log_variance: 0.0 }
    }

    fn kzz_chol(&self, ul: f64) -> Result<Cholesky> {
        kzz_cholesky(&self.z, self.kernel(ul), self.jitter)
    }

    /// `S` as a dense lower-triangular matrix.
    fn s_matrix(&self, p: &[f64]) -> Mat<f64> {
        let m = self.lay.m;
        Mat::from_fn(m, m, |k, l| {
            if l > k {
                0.0
            } else if l == k {
                p[self.lay.s(k, k)].exp()
            } else {
                p[self.lay.s(k, l)]
            }
        })
    }

    /// The minibatch likelihood `(P/B) Σ E[log σ(sign·(r_j − r_i))]` at length scale `e^{ul}`,
    /// with `r = f + ε` and the offsets `q(εᵢ) = N(eᵢ, t2ᵢ)`; gradients in `m`, `S` (dense lower)
    /// and the offsets when `grad`.
    #[allow(clippy::too_many_arguments)]
    fn likelihood(
        &self,
        ul: f64,
        p: &[f64],
        s: &Mat<f64>,
        offset: &[f64],
        t2: &[f64],
        batch: &[usize],
        grad: bool,
    ) -> Result<(f64, Option<LikGrad>)> {
        let m = self.lay.m;
        let b = batch.len();
        if b == 0 {
            return Ok((0.0, grad.then(|| (vec![0.0; m], Mat::zeros(m, m), Vec::new()))));
        }
        let k = self.kernel(ul);
        let chol = self.kzz_chol(ul)?;
        let x = &self.problem.x;
        // Columns k_z(x_j) − k_z(x_i), and the prior variance of f_j − f_i.
        let mut da = Mat::<f64>::zeros(m, b);
        let mut prior_var = vec![0.0; b];
        for (c, &q) in batch.iter().enumerate() {
            let pr = &self.problem.pairs[q];
            for r in 0..m {
                let kj = k.eval(sq_dist(self.z.row(r), x.row(pr.second)).sqrt());
                let ki = k.eval(sq_dist(self.z.row(r), x.row(pr.first)).sqrt());
                da[(r, c)] = kj - ki;
            }
            let kij = k.eval(sq_dist(x.row(pr.first), x.row(pr.second)).sqrt());
            prior_var[c] = 2.0 - 2.0 * kij;
        }
        // Δa = L⁻¹ (k_zj − k_zi), Δb = Sᵀ Δa.
        let da = chol.solve_lower(&da);
        let db = s.transpose() * &da;
        let mean = &p[self.lay.mean()];
        let scale = self.problem.pairs.len() as f64 / b as f64;
        let mut value = 0.0;
        let mut gm_col = vec![0.0; b];
        let mut gv_col = vec![0.0; b];
        let mut g_offset = Vec::with_capacity(if grad { 2 * b } else { 0 });
        // Means and variances of f_j − f_i + ε_j − ε_i for the comparisons that are not ties,
        // integrated in one vectorised batch.
        let (mut q_mean, mut q_var, mut cols) = (Vec::with_capacity(b), Vec::with_capacity(b), Vec::with_capacity(b));
        for (c, &q) in batch.iter().enumerate() {
            let pr = &self.problem.pairs[q];
            if pr.first == pr.second {
                value += scale * crate::quadrature::log_sigmoid(0.0);
                continue;
            }
            let (mut a2, mut b2, mut mu) = (0.0, 0.0, 0.0);
            for r in 0..m {
                a2 += da[(r, c)] * da[(r, c)];
                b2 += db[(r, c)] * db[(r, c)];
                mu += da[(r, c)] * mean[r];
            }
            q_mean.push(pr.sign() * (mu + offset[pr.second] - offset[pr.first]));
            q_var.push((prior_var[c] - a2).max(0.0) + b2 + t2[pr.first] + t2[pr.second]);
            cols.push(c);
        }
        let k = q_mean.len();
        let (mut v, mut gm, mut gv) = (vec![0.0; k], vec![0.0; k], vec![0.0; k]);
        self.quadrature.expected_log_sigmoid_batch(&q_mean, &q_var, &mut v, &mut gm, &mut gv);
        value += scale * v.iter().sum::<f64>();
        if grad {
            for (j, &c) in cols.iter().enumerate() {
                let pr = &self.problem.pairs[batch[c]];
                gm_col[c] = scale * gm[j] * pr.sign();
                gv_col[c] = scale * gv[j];
                g_offset.push((pr.first, -gm_col[c], scale * gv[j]));
                g_offset.push((pr.second, gm_col[c], scale * gv[j]));
            }
        }
        if !grad {
            return Ok((value, None));
        }
        let g_mean: Vec<f64> = (0..m).map(|r| (0..b).map(|c| da[(r, c)] * gm_col[c]).sum()).collect();
        // ∂‖SᵀΔa‖²/∂S = 2 Δa Δbᵀ, summed with weights gv.
        let weighted = Mat::from_fn(m, b, |r, c| 2.0 * gv_col[c] * da[(r, c)]);
        let g_s = &weighted * db.transpose();
        Ok((value, Some((g_mean, g_s, g_offset))))
    }

    /// ELBO estimate and gradient at `p` for the draws `d`.
    pub fn eval(&self, p: &[f64], d: &Draws) -> Result<(f64, Vec<f64>)> {
        let lay = self.lay;
        let mut grad = vec![0.0; lay.len()];
        let (m_l, w_l) = (p[Layout::M_L], p[Layout::W_L]);
        let ul = m_l + w_l.exp() * d.eps_l;
        if !ul.is_finite() {
            return Err(Error::Diverged("the length-scale draw is not finite".into()));
        }
        let m_s = &p[lay.m_s()];
        let w_s = &p[lay.w_s()];
        let us: Vec<f64> = (0..lay.n).map(|i| m_s[i] + w_s[i].exp() * d.eps_s[i]).collect();
        let sigma2: Vec<f64> = us.iter().map(|u| u.exp()).collect();
        let offset = &p[lay.e()];
        let w_e = &p[lay.w_e()];
        let t2: Vec<f64> = w_e.iter().map(|w| (2.0 * w).exp()).collect();
        let s = self.s_matrix(p);
        let (lik, g) = self.likelihood(ul, p, &s, offset, &t2, &d.batch, true)?;
        let mut value = lik;
        let Some((g_mean, g_s, g_offset)) = g else { unreachable!("gradients were requested") };
        // Length scale: central difference of the likelihood at the same draws.
        let h = 1e-4;
        let up = self.likelihood(ul + h, p, &s, offset, &t2, &d.batch, false)?.0;
        let dn = self.likelihood(ul - h, p, &s, offset, &t2, &d.batch, false)?.0;
        let (lp, glp) = self.priors.lengthscale.log_density_of_log(ul);
        value += lp;
        let g_ul = (up - dn) / (2.0 * h) + glp;
        grad[Layout::M_L] = g_ul;
        grad[Layout::W_L] = g_ul * d.eps_l * w_l.exp() + 1.0;
        value += w_l;
        // KL(N(m, SSᵀ) ‖ N(0, I)) = ½(‖S‖² + ‖m‖² − M) − Σ log S_kk.
        let mut kl = -0.5 * lay.m as f64;
        for (r, g) in lay.mean().zip(&g_mean) {
            kl += 0.5 * p[r] * p[r];
            grad[r] = g - p[r];
        }
        for k in 0..lay.m {
            for l in 0..=k {
                let idx = lay.s(k, l);
                let skl = s[(k, l)];
                kl += 0.5 * skl * skl;
                let mut gk = g_s[(k, l)] - skl;
                if k == l {
                    kl -= p[idx];
                    gk = gk * skl + 1.0;
                }
                grad[idx] = gk;
            }
        }
        value -= kl;
        // Offsets: the likelihood's gradients in eᵢ and tᵢ² (= e^{2 w_eᵢ}), and per state
        // E_q[log N(εᵢ; 0, σ²ᵢ)] + H(q(εᵢ)) = −½ uᵢ − (eᵢ² + tᵢ²)/(2σ²ᵢ) + w_eᵢ + ½ (zero when
        // q(εᵢ) is the prior).
        let (mut g_e, mut g_t2) = (vec![0.0; lay.n], vec![0.0; lay.n]);
        for (i, ge, gt) in g_offset {
            g_e[i] += ge;
            g_t2[i] += gt;
        }
        // Noise: the offsets' prior term through σ² = e^u, the HalfCauchy prior (with Jacobian)
        // and the entropy of every state's q(log σ²).
        let (ms0, ws0, e0, we0) = (lay.m_s().start, lay.w_s().start, lay.e().start, lay.w_e().start);
        for i in 0..lay.n {
            let second_moment = offset[i] * offset[i] + t2[i];
            value += -0.5 * us[i] - 0.5 * second_moment / sigma2[i] + w_e[i] + 0.5;
            grad[e0 + i] = g_e[i] - offset[i] / sigma2[i];
            grad[we0 + i] = (g_t2[i] - 0.5 / sigma2[i]) * 2.0 * t2[i] + 1.0;
            let (pv, pg) = self.priors.noise.log_density_of_log(us[i]);
            value += pv + w_s[i];
            let gu = -0.5 + 0.5 * second_moment / sigma2[i] + pg;
            grad[ms0 + i] = gu;
            grad[ws0 + i] = gu * d.eps_s[i] * w_s[i].exp() + 1.0;
        }
        Ok((value, grad))
    }

    /// The ELBO on every comparison at `p`, at the hyperparameter draws of `d` (its batch
    /// unused), without gradients: the likelihood in chunks of [`FULL_VALUE_CHUNK`]
    /// comparisons, so memory stays `O(chunk · M)`. Its value is [`InducingElbo::eval`]'s with
    /// all comparisons as the batch.
    pub fn full_value(&self, p: &[f64], d: &Draws) -> Result<f64> {
        let lay = self.lay;
        let rest = Draws { eps_l: d.eps_l, eps_s: d.eps_s.clone(), batch: Vec::new() };
        let mut value = self.eval(p, &rest)?.0;
        let ul = p[Layout::M_L] + p[Layout::W_L].exp() * d.eps_l;
        let s = self.s_matrix(p);
        let t2: Vec<f64> = p[lay.w_e()].iter().map(|w| (2.0 * w).exp()).collect();
        let all: Vec<usize> = (0..self.problem.pairs.len()).collect();
        let share = 1.0 / all.len().max(1) as f64;
        for chunk in all.chunks(FULL_VALUE_CHUNK) {
            // `likelihood` scales a batch by P / B; undo it so the chunks add to the full sum.
            value += self.likelihood(ul, p, &s, &p[lay.e()], &t2, chunk, false)?.0 * chunk.len() as f64 * share;
        }
        Ok(value)
    }

    /// Starting parameters: `l` at its prior mode, noise 1, `q(v)` at the prior scaled by 0.1,
    /// the offsets at their prior given noise 1 (`eᵢ = 0`, `tᵢ = 1`).
    fn initial(&self) -> Vec<f64> {
        let lay = self.lay;
        let mut p = vec![0.0; lay.len()];
        p[Layout::M_L] = lengthscale_start(self.priors.lengthscale).ln();
        p[Layout::W_L] = 0.1f64.ln();
        for k in 0..lay.m {
            p[lay.s(k, k)] = 0.1f64.ln();
        }
        for i in lay.w_s() {
            p[i] = 0.1f64.ln();
        }
        p
    }
}

/// States per block of [`InducingPredictor::predict`].
const PREDICT_BLOCK: usize = 4096;

/// Comparisons per chunk of [`InducingElbo::full_value`].
const FULL_VALUE_CHUNK: usize = 2048;

/// The Cholesky factor of `K_zz + jitter·I`.
fn kzz_cholesky(z: &Array2<f64>, k: Kernel, jitter: f64) -> Result<Cholesky> {
    let m = z.nrows();
    let mut kzz = Mat::<f64>::zeros(m, m);
    for i in 0..m {
        for j in 0..=i {
            let v = k.eval(sq_dist(z.row(i), z.row(j)).sqrt());
            kzz[(i, j)] = v;
            kzz[(j, i)] = v;
        }
        kzz[(i, i)] += jitter;
    }
    Cholesky::new(&kzz, "the inducing covariance K_zz")
}

/// Inducing inputs: k-means++ seeding then Lloyd iterations on the rows of `x` (seeded).
pub fn kmeans_inducing(x: ArrayView2<'_, f64>, m: usize, iterations: usize, rng: &mut dyn Rng) -> Array2<f64> {
    let n = x.nrows();
    let m = m.min(n).max(1);
    if m == n {
        return x.to_owned();
    }
    let mut centres: Vec<usize> = vec![rng.random_range(0..n)];
    let mut d2: Vec<f64> = (0..n).map(|i| sq_dist(x.row(i), x.row(centres[0]))).collect();
    while centres.len() < m {
        let total: f64 = d2.iter().sum();
        let next = if total > 0.0 {
            let mut u = rng.random::<f64>() * total;
            // Rounding can run past the end: fall back to the last state not yet a centre.
            let mut pick = d2.iter().rposition(|v| *v > 0.0).unwrap_or(n - 1);
            for (i, v) in d2.iter().enumerate() {
                if *v > 0.0 && u < *v {
                    pick = i;
                    break;
                }
                u -= v;
            }
            pick
        } else {
            rng.random_range(0..n)
        };
        centres.push(next);
        for (i, v) in d2.iter_mut().enumerate() {
            *v = v.min(sq_dist(x.row(i), x.row(next)));
        }
    }
    let mut z = Array2::from_shape_fn((m, x.ncols()), |(c, k)| x[[centres[c], k]]);
    for _ in 0..iterations {
        let mut sums = Array2::<f64>::zeros(z.raw_dim());
        let mut counts = vec![0usize; m];
        for i in 0..n {
            let best = (0..m)
                .map(|c| (c, sq_dist(x.row(i), z.row(c))))
                .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a })
                .0;
            counts[best] += 1;
            let mut row = sums.row_mut(best);
            row += &x.row(i);
        }
        for (c, &count) in counts.iter().enumerate() {
            if count > 0 {
                let mut row = z.row_mut(c);
                row.assign(&(&sums.row(c) / count as f64));
            }
        }
    }
    z
}

/// A fitted inducing-point posterior.
#[derive(Debug, Clone, PartialEq)]
pub struct InducingPosterior {
    /// The model's kernel and priors.
    pub priors: PtrPriors,
    /// Inducing inputs, `M × d`.
    pub z: Array2<f64>,
    /// Variational mean and sd of `log l`.
    pub log_lengthscale: (f64, f64),
    /// Whitened inducing mean `m`.
    pub mean: Array1<f64>,
    /// Lower-triangular `S` of `q(v) = N(m, SSᵀ)`.
    pub scale: Array2<f64>,
    /// Variational means of `log σ²ᵢ` at the distinct training states.
    pub log_noise_mean: Array1<f64>,
    /// The per-state offsets `q(εᵢ)` at the distinct training states.
    pub offsets: StateOffsets,
    /// ELBO estimate at every step.
    pub elbo_trace: Vec<f64>,
    /// `(steps, full-data ELBO)` at the end of every convergence window (empty in model
    /// folders: not stored).
    pub full_elbo_trace: Vec<(usize, f64)>,
    /// Whether the convergence check stopped the fit.
    pub converged: bool,
}

/// The per-state offsets of an inducing-point fit, `q(εᵢ) = N(meanᵢ, sdᵢ²)`, at the distinct
/// training states (`states`, one row each). Empty (no rows) in model folders written before
/// the offsets existed.
#[derive(Debug, Clone, PartialEq)]
pub struct StateOffsets {
    /// The distinct training states, `N × d`.
    pub states: Array2<f64>,
    /// Offset means `eᵢ`.
    pub mean: Array1<f64>,
    /// Offset standard deviations `tᵢ`.
    pub sd: Array1<f64>,
}

impl StateOffsets {
    /// No offsets (states of dimension `d`).
    pub fn none(d: usize) -> Self {
        Self { states: Array2::zeros((0, d)), mean: Array1::zeros(0), sd: Array1::zeros(0) }
    }
}

/// Fits inducing-point GP-PTR.
pub fn fit_inducing(
    problem: &PtrProblem,
    priors: &PtrPriors,
    config: &InducingConfig,
    rng: &mut dyn Rng,
    observer: &mut dyn Observer,
) -> Result<InducingPosterior> {
    config.validate()?;
    for p in [priors.lengthscale, priors.noise] {
        p.validate().map_err(Error::InvalidConfig)?;
    }
    let z = kmeans_inducing(problem.x.view(), config.points, config.kmeans_iterations, rng);
    let elbo = InducingElbo::new(problem, *priors, z, config.quadrature_nodes, config.jitter);
    let batch = config.batch.min(problem.pairs.len().max(1));
    let schedule = Schedule {
        optimizer: OptimizerKind::Adam,
        learning_rate: config.learning_rate,
        max_iterations: config.max_iterations,
        window: config.window.max(problem.pairs.len().div_ceil(batch)),
        tolerance: config.tolerance,
        label: "inducing-point ADVI",
    };
    // The convergence check's draws, fixed for the whole fit: between two checks only the
    // parameters change, so a rise is the ELBO's, not the draws' noise.
    let fixed = elbo.draw(0, rng);
    let mut check = |params: &[f64]| elbo.full_value(params, &fixed);
    let run = stochastic_ascent(elbo.initial(), &schedule, observer, Some(&mut check), |params| {
        let d = elbo.draw(batch, rng);
        elbo.eval(params, &d)
    })?;
    let (p, trace, converged) = (run.params, run.trace, run.converged);
    let lay = elbo.lay;
    let s = elbo.s_matrix(&p);
    Ok(InducingPosterior {
        priors: *priors,
        z: elbo.z.clone(),
        log_lengthscale: (p[Layout::M_L], p[Layout::W_L].exp()),
        mean: p[lay.mean()].iter().copied().collect(),
        scale: Array2::from_shape_fn((lay.m, lay.m), |(k, l)| s[(k, l)]),
        log_noise_mean: p[lay.m_s()].iter().copied().collect(),
        offsets: StateOffsets {
            states: problem.x.clone(),
            mean: p[lay.e()].iter().copied().collect(),
            sd: p[lay.w_e()].iter().map(|w| w.exp()).collect(),
        },
        elbo_trace: trace,
        full_elbo_trace: run.checks,
        converged,
    })
}

/// Predictions of an inducing-point posterior: the noise-free reward `f(x)` given `q(v)`,
/// hyperparameters at their variational medians — what the dense predictor gives, at training
/// states too (there `k(x)ᵀ C⁻¹ μ`, not the state's own `μᵢ`). The per-state offsets are the
/// posterior's ([`InducingPosterior::offsets`]): `f(xᵢ) + eᵢ` is the counterpart of the dense
/// fit's `q(r)` mean at a training state.
#[derive(Debug, Clone)]
pub struct InducingPredictor {
    post: InducingPosterior,
    chol: Cholesky,
    jitter: f64,
}

impl InducingPredictor {
    /// Prepares the Cholesky of `K_zz`.
    pub fn new(post: InducingPosterior, jitter: f64) -> Result<Self> {
        let k = Kernel { kind: post.priors.kernel, log_lengthscale: post.log_lengthscale.0, log_variance: 0.0 };
        let chol = kzz_cholesky(&post.z, k, jitter)?;
        let off = &post.offsets;
        let n = off.states.nrows();
        if off.mean.len() != n || off.sd.len() != n || (n > 0 && off.states.ncols() != post.z.ncols()) {
            return Err(Error::InvalidInput(format!(
                "the offsets have {} states, {} means and {} sds of dimension {} (inducing inputs: {})",
                n,
                off.mean.len(),
                off.sd.len(),
                off.states.ncols(),
                post.z.ncols()
            )));
        }
        Ok(Self { post, chol, jitter })
    }

    /// The posterior.
    pub fn posterior(&self) -> &InducingPosterior {
        &self.post
    }

    /// The jitter it was built with.
    pub fn jitter(&self) -> f64 {
        self.jitter
    }

    /// Mean and variance of the reward at the rows of `x`.
    pub fn predict(&self, x: ArrayView2<'_, f64>) -> Result<(Array1<f64>, Array1<f64>)> {
        let post = &self.post;
        if x.ncols() != post.z.ncols() {
            return Err(Error::InvalidInput(format!(
                "states have {} dimensions, the model {}",
                x.ncols(),
                post.z.ncols()
            )));
        }
        let k = Kernel { kind: post.priors.kernel, log_lengthscale: post.log_lengthscale.0, log_variance: 0.0 };
        let (m, n) = (post.z.nrows(), x.nrows());
        let s = Mat::from_fn(m, m, |i, j| post.scale[[i, j]]);
        let (mut mean, mut var) = (Array1::zeros(n), Array1::zeros(n));
        // In blocks of rows, so memory stays O(block · M) however many states are asked for
        // (10⁵ states at M = 256 would otherwise hold three 200 MB matrices).
        for start in (0..n).step_by(PREDICT_BLOCK) {
            let rows = PREDICT_BLOCK.min(n - start);
            let kzx = Mat::from_fn(m, rows, |r, c| k.eval(sq_dist(post.z.row(r), x.row(start + c)).sqrt()));
            let a = self.chol.solve_lower(&kzx);
            let b = s.transpose() * &a;
            for c in 0..rows {
                let (mut mu, mut a2, mut b2) = (0.0, 0.0, 0.0);
                for r in 0..m {
                    mu += a[(r, c)] * post.mean[r];
                    a2 += a[(r, c)] * a[(r, c)];
                    b2 += b[(r, c)] * b[(r, c)];
                }
                mean[start + c] = mu;
                var[start + c] = (1.0 - a2).max(0.0) + b2;
            }
        }
        Ok((mean, var))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ptrank_core::{Silent, metrics::spearman_rho, rng_from_seed};

    fn problem(n: usize, d: usize, seed: u64) -> PtrProblem {
        let mut rng = rng_from_seed(seed);
        let x = Array2::from_shape_fn((n, d), |_| rng.random_range(-1.5..1.5));
        let pairs: Vec<(usize, usize, bool)> = (0..4 * n)
            .map(|_| {
                let (a, b) = (rng.random_range(0..n), rng.random_range(0..n));
                (a, b, x[[b, 0]] > x[[a, 0]])
            })
            .collect();
        PtrProblem::without_distances(x.view(), &pairs).unwrap()
    }

    #[test]
    fn analytic_gradients_match_finite_differences() {
        let prob = problem(12, 2, 1);
        let mut rng = rng_from_seed(2);
        let z = kmeans_inducing(prob.x.view(), 5, 3, &mut rng);
        let elbo = InducingElbo::new(&prob, PtrPriors::default(), z, 20, 1e-6);
        let p: Vec<f64> = (0..elbo.len()).map(|i| ((i as f64) * 0.61).sin() * 0.4).collect();
        let d = elbo.draw(7, &mut rng);
        let (_, g) = elbo.eval(&p, &d).unwrap();
        let h = 1e-5;
        for i in 0..elbo.len() {
            let (mut up, mut dn) = (p.clone(), p.clone());
            up[i] += h;
            dn[i] -= h;
            let fd = (elbo.eval(&up, &d).unwrap().0 - elbo.eval(&dn, &d).unwrap().0) / (2.0 * h);
            assert!((fd - g[i]).abs() < 1e-4 * fd.abs().max(1.0), "param {i}: fd {fd} vs analytic {}", g[i]);
        }
    }

    #[test]
    fn minibatch_elbo_is_unbiased() {
        let prob = problem(30, 2, 3);
        let mut rng = rng_from_seed(4);
        let z = kmeans_inducing(prob.x.view(), 8, 5, &mut rng);
        let elbo = InducingElbo::new(&prob, PtrPriors::default(), z, 20, 1e-6);
        let p: Vec<f64> = (0..elbo.len()).map(|i| ((i as f64) * 0.37).cos() * 0.3).collect();
        let full_draw = elbo.draw_full(&mut rng);
        let full = elbo.eval(&p, &full_draw).unwrap().0;
        let draws = 3000;
        let mut total = 0.0;
        for _ in 0..draws {
            let mut d = elbo.draw(10, &mut rng);
            // Same hyperparameter draws, only the batch varies.
            d.eps_l = full_draw.eps_l;
            d.eps_s.clone_from(&full_draw.eps_s);
            total += elbo.eval(&p, &d).unwrap().0;
        }
        let mean = total / draws as f64;
        assert!((mean - full).abs() < 0.01 * full.abs(), "minibatch mean {mean} vs full {full}");
    }

    #[test]
    fn full_value_is_the_elbo_on_every_comparison_across_chunks() {
        let prob = problem(600, 2, 3);
        assert!(prob.pairs.len() > FULL_VALUE_CHUNK, "the comparisons must span more than one chunk");
        let mut rng = rng_from_seed(4);
        let z = kmeans_inducing(prob.x.view(), 8, 3, &mut rng);
        let elbo = InducingElbo::new(&prob, PtrPriors::default(), z, 20, 1e-6);
        let p: Vec<f64> = (0..elbo.len()).map(|i| ((i as f64) * 0.37).cos() * 0.3).collect();
        let d = elbo.draw_full(&mut rng);
        let (whole, _) = elbo.eval(&p, &d).unwrap();
        let chunked = elbo.full_value(&p, &d).unwrap();
        assert!((whole - chunked).abs() < 1e-9 * whole.abs(), "one batch {whole} vs chunks {chunked}");
    }

    #[test]
    fn the_convergence_check_waits_for_the_full_data_elbo() {
        // 12 000 comparisons, 32 per step: a state's parameters see a comparison only every
        // ~60 steps, and the minibatch ELBO is scaled by P / B = 375.
        let prob = problem(3000, 2, 4);
        let priors = PtrPriors::default();
        let cfg = InducingConfig { points: 16, batch: 32, max_iterations: 50_000, ..InducingConfig::default() };
        let stop = fit_inducing(&prob, &priors, &cfg, &mut rng_from_seed(5), &mut Silent).unwrap();
        assert!(stop.converged, "no stop in {} steps", stop.elbo_trace.len());
        let steps: Vec<usize> = stop.full_elbo_trace.iter().map(|c| c.0).collect();
        assert!(steps.windows(2).all(|w| w[1] - w[0] == prob.pairs.len().div_ceil(32)), "{steps:?}");
        // The same fit (same seed, so the same path) run three times as long.
        let longer = InducingConfig { tolerance: 0.0, max_iterations: 3 * stop.elbo_trace.len(), ..cfg };
        let long = fit_inducing(&prob, &priors, &longer, &mut rng_from_seed(5), &mut Silent).unwrap();
        assert_eq!(long.full_elbo_trace[..steps.len()], stop.full_elbo_trace[..]);
        // After the stop the full-data ELBO rises by less than the tolerance per window, on
        // average over twice as many windows as the fit ran.
        let (at_stop, after) = (stop.full_elbo_trace.last().unwrap().1, long.full_elbo_trace.last().unwrap().1);
        let per_window = (after - at_stop) / (long.full_elbo_trace.len() - steps.len()) as f64;
        assert!(
            per_window < cfg.tolerance * at_stop.abs(),
            "stopped at {} steps with full-data ELBO {at_stop:.2}; {} steps reach {after:.2} ({per_window:.3} per window)",
            stop.elbo_trace.len(),
            long.elbo_trace.len()
        );
    }

    #[test]
    fn prediction_in_blocks_is_prediction_row_by_row() {
        let prob = problem(60, 2, 6);
        let cfg = InducingConfig { points: 8, batch: 32, max_iterations: 300, ..InducingConfig::default() };
        let post = fit_inducing(&prob, &PtrPriors::default(), &cfg, &mut rng_from_seed(7), &mut Silent).unwrap();
        let pred = InducingPredictor::new(post, cfg.jitter).unwrap();
        let mut rng = rng_from_seed(8);
        let x = Array2::from_shape_fn((PREDICT_BLOCK + 37, 2), |_| rng.random_range(-1.5..1.5));
        let (mean, var) = pred.predict(x.view()).unwrap();
        for i in [0, 1, PREDICT_BLOCK - 1, PREDICT_BLOCK, PREDICT_BLOCK + 36] {
            let (m1, v1) = pred.predict(x.slice(ndarray::s![i..i + 1, ..])).unwrap();
            assert!((m1[0] - mean[i]).abs() < 1e-12 && (v1[0] - var[i]).abs() < 1e-12, "row {i}");
        }
    }

    #[test]
    fn kmeans_places_centres_in_each_cluster() {
        let x = Array2::from_shape_fn((40, 1), |(i, _)| if i < 20 { i as f64 * 0.01 } else { 10.0 + i as f64 * 0.01 });
        let z = kmeans_inducing(x.view(), 2, 5, &mut rng_from_seed(1));
        let mut c: Vec<f64> = z.column(0).to_vec();
        c.sort_by(f64::total_cmp);
        assert!(c[0] < 1.0 && c[1] > 9.0, "{c:?}");
    }

    #[test]
    fn with_every_state_inducing_it_agrees_with_dense_gp_ptr() {
        let mut rng = rng_from_seed(8);
        let n = 40;
        let x: Array2<f64> = Array2::from_shape_fn((n, 2), |_| rng.random_range(-1.5..1.5));
        let truth = |i: usize| (x[[i, 0]] - 0.3f64).powi(2) + x[[i, 1]] * 0.5;
        let pairs: Vec<(usize, usize, bool)> = (0..8 * n)
            .map(|_| {
                let (a, b) = (rng.random_range(0..n), rng.random_range(0..n));
                (a, b, truth(b) > truth(a))
            })
            .collect();
        let dense_problem = PtrProblem::new(x.view(), &pairs).unwrap();
        let inducing_problem = PtrProblem::without_distances(x.view(), &pairs).unwrap();
        let priors = PtrPriors::default();
        let dense = super::super::fit_ptr(
            &dense_problem,
            &priors,
            &super::super::AdviConfig { tolerance: 0.0, max_iterations: 4000, ..Default::default() },
            &mut rng_from_seed(1),
            &mut Silent,
        )
        .unwrap();
        let (dense_mu, dense_log_noise) = (dense.reward_mean.clone(), dense.log_noise_mean.clone());
        let (dm, _) = super::super::PtrPredictor::new(dense).unwrap().predict(x.view()).unwrap();
        let cfg = InducingConfig {
            points: n,
            batch: 4 * n,
            tolerance: 0.0,
            max_iterations: 4000,
            ..InducingConfig::default()
        };
        let post = fit_inducing(&inducing_problem, &priors, &cfg, &mut rng_from_seed(1), &mut Silent).unwrap();
        assert_eq!(post.z, x, "M = N puts the inducing inputs at the states");
        let offsets = post.offsets.clone();
        let log_noise = post.log_noise_mean.clone();
        let (sm, _) = InducingPredictor::new(post, cfg.jitter).unwrap().predict(x.view()).unwrap();
        let rho =
            |a: &Array1<f64>, b: &Array1<f64>| spearman_rho(a.as_slice().unwrap(), b.as_slice().unwrap()).unwrap();
        // The smooth rewards agree, and f + e at the training states is the dense q(r) mean.
        assert!(rho(&dm, &sm) >= 0.99, "inducing vs dense predictions: Spearman {}", rho(&dm, &sm));
        let with_offsets = &sm + &offsets.mean;
        let r = rho(&dense_mu, &with_offsets);
        assert!(r >= 0.99, "f + e vs the dense q(r) mean: Spearman {r}");
        // Each state's noise is inferred like the dense fit's: with the offsets the data inform it.
        let r = rho(&dense_log_noise, &log_noise);
        assert!(r >= 0.8, "log σ² vs dense: Spearman {r}");
    }

    #[test]
    fn at_m_equal_n_with_inducing_inputs_at_the_states_the_elbo_is_the_dense_one() {
        // With the noise and the spread of the hyperparameters taken to zero, both families hold
        // one Gaussian over r = f(X): the dense mean-field q(r) = N(μ, diag s²) and, with Z = X,
        // the whitened q(v) = N(L⁻¹μ, S Sᵀ) for S = L⁻¹ diag(s), L Lᵀ = K_zz. Their ELBOs must
        // agree in value, not only in the rank order of their posteriors.
        use super::super::model::{Family, MeanFieldLayout, PtrElbo};
        let xs = [-1.2, -0.4, 0.1, 0.9, 1.6];
        let n = xs.len();
        let x = Array2::from_shape_vec((n, 1), xs.to_vec()).unwrap();
        let pairs = [(0, 1, true), (1, 2, true), (0, 3, true), (2, 4, true), (3, 1, true), (4, 0, false), (1, 4, true)];
        let priors = PtrPriors::default();
        let (ul, mu, s2) = (0.8f64.ln(), [-0.7, -0.2, 0.3, 0.2, 0.9], [0.3, 0.1, 0.5, 0.2, 0.4]);
        let (tiny_log_sd, no_noise) = (-30.0, -40.0);

        let dense_problem = PtrProblem::new(x.view(), &pairs).unwrap();
        let dense = PtrElbo::new(&dense_problem, priors, 20);
        let lay = MeanFieldLayout { n };
        let mut p = vec![0.0; lay.len()];
        p[MeanFieldLayout::M_L] = ul;
        p[MeanFieldLayout::W_L] = tiny_log_sd;
        for i in 0..n {
            p[lay.m_s().start + i] = no_noise;
            p[lay.w_s().start + i] = tiny_log_sd;
            p[lay.mu().start + i] = mu[i];
            p[lay.w_r().start + i] = 0.5 * f64::ln(s2[i]);
        }
        let mut rng = rng_from_seed(3);
        let eps = dense.draw_eps(Family::MeanField, 1, 0, &mut rng);
        let dense_value = dense.mean_field(&p, &eps).unwrap().0;

        let problem = PtrProblem::without_distances(x.view(), &pairs).unwrap();
        let elbo = InducingElbo::new(&problem, priors, x.clone(), 20, 1e-12);
        let chol = kzz_cholesky(&x, elbo.kernel(ul), 1e-12).unwrap();
        let m = chol.solve_lower(&Mat::from_fn(n, 1, |i, _| mu[i]));
        let s = chol.solve_lower(&Mat::from_fn(n, n, |i, j| if i == j { s2[i].sqrt() } else { 0.0 }));
        let lay = elbo.lay;
        let mut q = vec![0.0; lay.len()];
        q[Layout::M_L] = ul;
        q[Layout::W_L] = tiny_log_sd;
        for k in 0..n {
            q[lay.mean().start + k] = m[(k, 0)];
            for l in 0..k {
                q[lay.s(k, l)] = s[(k, l)];
            }
            assert!(s[(k, k)] > 0.0);
            q[lay.s(k, k)] = s[(k, k)].ln();
            q[lay.m_s().start + k] = no_noise;
            q[lay.w_s().start + k] = tiny_log_sd;
            // Offsets at their prior N(0, σ²): their term of the ELBO is zero.
            q[lay.e().start + k] = 0.0;
            q[lay.w_e().start + k] = 0.5 * no_noise;
        }
        let inducing_value = elbo.eval(&q, &elbo.draw_full(&mut rng)).unwrap().0;
        // The inducing objective leaves out the constant ½(1 + ln 2π) of each of the N + 1
        // hyperparameter Gaussians' entropies (it does not move the optimum).
        let constant = 0.5 * (n + 1) as f64 * (1.0 + (2.0 * std::f64::consts::PI).ln());
        let gap = dense_value - (inducing_value + constant);
        assert!(gap.abs() < 1e-6 * dense_value.abs(), "dense {dense_value} vs inducing {inducing_value} + {constant}");
    }

    #[test]
    fn recovers_a_monotone_reward() {
        let prob = problem(200, 2, 5);
        let cfg = InducingConfig { points: 30, batch: 64, max_iterations: 3000, ..InducingConfig::default() };
        let post = fit_inducing(&prob, &PtrPriors::default(), &cfg, &mut rng_from_seed(6), &mut Silent).unwrap();
        let pred = InducingPredictor::new(post, cfg.jitter).unwrap();
        let (mean, var) = pred.predict(prob.x.view()).unwrap();
        assert!(var.iter().all(|v| *v >= 0.0 && v.is_finite()));
        let truth: Vec<f64> = prob.x.column(0).to_vec();
        let rho = spearman_rho(mean.as_slice().unwrap(), &truth).unwrap();
        assert!(rho > 0.9, "Spearman {rho}");
    }

    /// Inducing-point GP-PTR on 40 evenly spaced 1-D states with 400 comparisons by `truth`
    /// (M = 8: a smooth f cannot follow a single state), seeded.
    fn line_fit(truth: impl Fn(f64, usize) -> f64) -> InducingPosterior {
        let n = 40;
        let xs: Vec<f64> = (0..n).map(|i| i as f64 / (n - 1) as f64 * 3.0 - 1.5).collect();
        let x = Array2::from_shape_vec((n, 1), xs.clone()).unwrap();
        let mut rng = rng_from_seed(3);
        let pairs: Vec<(usize, usize, bool)> = (0..10 * n)
            .map(|_| {
                let (a, b) = (rng.random_range(0..n), rng.random_range(0..n));
                (a, b, truth(xs[b], b) > truth(xs[a], a))
            })
            .collect();
        let problem = PtrProblem::without_distances(x.view(), &pairs).unwrap();
        let cfg = InducingConfig { points: 8, batch: 128, max_iterations: 4000, ..InducingConfig::default() };
        fit_inducing(&problem, &PtrPriors::default(), &cfg, &mut rng_from_seed(1), &mut Silent).unwrap()
    }

    /// The largest value and the next one below it.
    fn top_two(v: &Array1<f64>) -> (usize, f64, f64) {
        let (best, &top) = v.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).unwrap();
        let next = v.iter().enumerate().filter(|(i, _)| *i != best).map(|(_, v)| *v).fold(f64::NEG_INFINITY, f64::max);
        (best, top, next)
    }

    #[test]
    fn an_inconsistent_state_takes_the_slack_of_its_own_offset_and_noise() {
        // State 12 is compared as if it were the best of all, against the smooth order.
        let post = line_fit(|x, i| if i == 12 { 5.0 } else { x });
        let (best, top, next) = top_two(&post.offsets.mean);
        assert_eq!(best, 12, "largest offset at state {best}: {:.2}", post.offsets.mean);
        assert!(top > 2.0 * next.max(0.0), "offset {top:.2} vs the next {next:.2}");
        let (best, top, next) = top_two(&post.log_noise_mean);
        assert_eq!(best, 12, "largest noise at state {best}: {:.2}", post.log_noise_mean);
        assert!(top > next + 1.0, "log σ² {top:.2} vs the next {next:.2}");
    }

    #[test]
    fn with_no_inconsistent_state_the_noise_falls_back_to_its_prior() {
        // Away from the two ends (whose comparisons all go one way, so their rewards have no
        // finite optimum), every state's q(log σ²) mean stays near the prior's median (0 for
        // HalfCauchy(1)) and its offset near 0.
        let post = line_fit(|x, _| x);
        let interior = 3..37;
        for i in interior.clone() {
            let (u, e) = (post.log_noise_mean[i], post.offsets.mean[i]);
            assert!(u.abs() < 1.0, "state {i}: log σ² mean {u:.2}");
            assert!(e.abs() < 1.0, "state {i}: offset {e:.2}");
        }
        let mut abs: Vec<f64> = interior.map(|i| post.offsets.mean[i].abs()).collect();
        abs.sort_by(f64::total_cmp);
        assert!(abs[abs.len() / 2] < 0.3, "median |offset| {:.2}", abs[abs.len() / 2]);
    }
}
