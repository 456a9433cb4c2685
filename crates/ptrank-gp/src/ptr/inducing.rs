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
//! - **Per-state noise at large N**: `q(log σ²ᵢ) = N(mᵢ, sᵢ²)` for every state. With the
//!   offsets that is `4N` parameters.
//! - `q(log l) = N(m_l, s_l²)`, one reparameterised draw per step. Its gradient goes through the
//!   Cholesky of `K_zz` and every `a_i`; we take it by a central difference of the minibatch
//!   likelihood at the same draws (two more evaluations per step, `h = 1e-4`), which is exact
//!   to `O(h²)` and far simpler than differentiating a Cholesky. Every other block has analytic
//!   gradients (checked against finite differences in the tests).
//!
//! # The local step
//! The `4N` per-state parameters are *local* in the sense of stochastic variational inference
//! (Hoffman et al. 2013): each enters only its own state's terms and its ~10 comparisons. Adam
//! on minibatches moves them badly — a state's parameters see a likelihood gradient only when
//! one of its comparisons is drawn, scaled by `P / B`, and the prior's pull every step — so by
//! default ([`InducingConfig::local_step`]) Adam fits only the global parameters (`q(log l)`,
//! `q(v)`), with the per-state ones held fixed, and at the end of every window the per-state
//! ones are fitted on every comparison with the global ones fixed at the window's average: the
//! moments of `f_j − f_i` for all `P` comparisons once (`O(P·M²)`, as one full-data ELBO), then
//! L-BFGS on the per-state terms, each iteration one vectorised Gauss–Hermite pass over the
//! comparisons (`O(P)`). There the offsets' prior term is in closed form
//! (`E[1/σ²ᵢ] = e^{−mᵢ + sᵢ²/2}`) and the noise's hyperprior by quadrature, so the local
//! objective is deterministic. A minibatch step then costs `O(B·M² + M³)`, independent of `N`.
//! With `local_step = false` every parameter is stepped by Adam on minibatches, the per-state
//! terms at one reparameterised draw of each `log σ²ᵢ` per step (`O(N)` per step).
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
use super::predict::{AtTrainingStates, override_training_states};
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
    /// Optimise the `4N` per-state parameters (offsets and noise) exactly at the end of every
    /// window — L-BFGS on every comparison with the global `q(v)` and `q(l)` fixed, SVI's local
    /// step — and Adam only the global ones on minibatches; `false`: Adam all of them on
    /// minibatches (each state's parameters then see a likelihood gradient only when one of
    /// its comparisons is drawn).
    pub local_step: bool,
    /// Couple each state's offset to its own smooth reward: `q(εᵢ | fᵢ) = N(eᵢ + cᵢ (fᵢ − E fᵢ),
    /// tᵢ²)`, one more parameter `cᵢ` per state, instead of `q(εᵢ)` independent of `f`. The
    /// posterior of `(fᵢ, εᵢ)` given a state's data is anti-correlated (the data fix their sum
    /// `rᵢ`); with `cᵢ` the family holds that. Needs `local_step` (the `cᵢ` are fitted
    /// there). Measured (docs/PERFORMANCE.md): at N = 2000 a fifth of the ELBO gap to the dense
    /// fit closed, at N = 10⁴ 115 nats higher, for 1.2–1.4× the time per step.
    pub offset_coupling: bool,
    /// How the inducing-point posterior is fitted ([`InducingMethod`]).
    pub method: InducingMethod,
    /// Start the collapsed fit's `q(r̃)` at the Laplace approximation under the starting
    /// hyperparameters, as the dense fit's `[advi] warm_start` (read by `method = "collapsed"`
    /// only; the stochastic fit starts at the prior, and `false` with it is an error). Measured
    /// (docs/PERFORMANCE.md): N = 2000, M = 256, 2.6× fewer steps to a higher ELBO.
    pub warm_start: bool,
}

/// How an inducing-point fit runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InducingMethod {
    /// Minibatches of comparisons, `q(v)` full rank over the inducing values and per-state
    /// offsets (this module): a step costs `O(B·M² + M³)`, independent of `N`.
    #[default]
    Stochastic,
    /// The dense fit's mean-field `q(r)` with the prior's covariance through the inducing
    /// points ([`super::collapsed`]): every comparison each step, `O(N·M²)` a step, the bound
    /// equal to the dense fit's at `M = N`. Uses neither `batch`, `local_step` nor
    /// `offset_coupling`.
    Collapsed,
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
            local_step: true,
            offset_coupling: true,
            method: InducingMethod::Stochastic,
            warm_start: true,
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
        if self.method == InducingMethod::Collapsed {
            let d = Self::default();
            let unused: Vec<&str> = [
                ("batch", self.batch != d.batch),
                ("local_step", self.local_step != d.local_step),
                ("offset_coupling", self.offset_coupling != d.offset_coupling),
            ]
            .into_iter()
            .filter_map(|(k, set)| set.then_some(k))
            .collect();
            if !unused.is_empty() {
                return Err(Error::InvalidConfig(format!(
                    "inducing-point GP-PTR: method = \"collapsed\" uses every comparison each step and no offsets of its own: remove {} (only method = \"stochastic\" reads them)",
                    unused.join(", ")
                )));
            }
        }
        if self.method == InducingMethod::Stochastic && !self.warm_start {
            return bad(
                "warm_start = false: the stochastic fit has no warm start (only method = \"collapsed\" reads it): remove it",
            );
        }
        if self.offset_coupling && !self.local_step {
            return bad(
                "offset_coupling = true needs local_step = true (the local step fits the couplings): with local_step = false set offset_coupling = false",
            );
        }
        Ok(())
    }
}

/// Parameter layout: `[m_l, w_l, m (M), S packed lower by rows (diagonal as log), m_s (N), w_s (N),
/// e (N), w_e (N), c (N, with offset coupling only)]` — `e, w_e` the per-state offsets
/// `q(εᵢ) = N(eᵢ, e^{2 w_eᵢ})`, `c` their couplings to `fᵢ`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Layout {
    m: usize,
    n: usize,
    coupled: bool,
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
    /// The couplings `cᵢ` (empty without offset coupling).
    fn c(&self) -> std::ops::Range<usize> {
        let a = self.w_e().end;
        a..a + if self.coupled { self.n } else { 0 }
    }
    fn len(&self) -> usize {
        self.c().end
    }
    /// Number of global parameters (`m_l, w_l, m, S`): the per-state ones follow them.
    fn globals(&self) -> usize {
        self.m_s().start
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
    /// Each state's number of comparisons (ties not counted): the weights of the minibatch
    /// estimate of the couplings' prior term.
    degree: Vec<u32>,
}

/// Gradients of the minibatch likelihood: in `m`, in `S` (dense lower), and per state
/// `(state, ∂/∂eᵢ, ∂/∂tᵢ²)` for the offsets' means and variances.
type LikGrad = (Vec<f64>, Mat<f64>, Vec<OffsetGrad>);

/// `(state, ∂/∂eᵢ, ∂/∂tᵢ²)` of one comparison's likelihood term.
type OffsetGrad = (usize, f64, f64);

/// The couplings of the offsets to `f` as the global step reads them: `cᵢ` and
/// `κᵢ = ½ cᵢ² E[1/σ²ᵢ]` (the weight of `Vᵢ` in the couplings' prior term), per state.
#[derive(Clone, Copy)]
struct Coupled<'b> {
    c: &'b [f64],
    kappa: &'b [f64],
}

/// A comparison's moments under `q(v)`: the mean of `f_j − f_i`, its variance `d` and the
/// endpoints' variances `vi`, `vj`.
struct EndpointMoments {
    mu: f64,
    d: f64,
    vi: f64,
    vj: f64,
}

/// Mean and variance of `f_j − f_i` from column `c` of `Δa` and `Δb = SᵀΔa`, with the prior
/// variance `prior_var` of `f_j − f_i`.
fn column_moments(da: &Mat<f64>, db: &Mat<f64>, mean: &[f64], prior_var: f64, c: usize) -> (f64, f64) {
    let (mut a2, mut b2, mut mu) = (0.0, 0.0, 0.0);
    for r in 0..da.nrows() {
        a2 += da[(r, c)] * da[(r, c)];
        b2 += db[(r, c)] * db[(r, c)];
        mu += da[(r, c)] * mean[r];
    }
    (mu, (prior_var - a2).max(0.0) + b2)
}

/// [`EndpointMoments`] of comparison `c` from the endpoints' columns `aᵢ` (column `c` of `a`)
/// and `a_j` (column `b + c`) and `bm = Sᵀa`; the prior variance at a state is `k(0) = 1`.
fn endpoint_moments(a: &Mat<f64>, bm: &Mat<f64>, mean: &[f64], prior_var: f64, c: usize, b: usize) -> EndpointMoments {
    let (mut ai2, mut aj2, mut da2, mut bi2, mut bj2, mut db2, mut mu) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for r in 0..a.nrows() {
        let (ai, aj, bi, bj) = (a[(r, c)], a[(r, b + c)], bm[(r, c)], bm[(r, b + c)]);
        ai2 += ai * ai;
        aj2 += aj * aj;
        da2 += (aj - ai) * (aj - ai);
        bi2 += bi * bi;
        bj2 += bj * bj;
        db2 += (bj - bi) * (bj - bi);
        mu += (aj - ai) * mean[r];
    }
    EndpointMoments {
        mu,
        d: (prior_var - da2).max(0.0) + db2,
        vi: (1.0 - ai2).max(0.0) + bi2,
        vj: (1.0 - aj2).max(0.0) + bj2,
    }
}

/// See [`InducingElbo::distances`].
struct BatchDistances {
    to_second: Vec<f64>,
    to_first: Vec<f64>,
    between: Vec<f64>,
}

/// The random draws of one step: the length-scale and noise normals, and the comparison batch.
pub struct Draws {
    eps_l: f64,
    eps_s: Vec<f64>,
    batch: Vec<usize>,
}

/// Squared Euclidean distance; contiguous rows (every row of a standard-layout array) in four
/// independent partial sums, which the compiler vectorises.
fn sq_dist(a: ndarray::ArrayView1<'_, f64>, b: ndarray::ArrayView1<'_, f64>) -> f64 {
    let (Some(a), Some(b)) = (a.as_slice(), b.as_slice()) else {
        return a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
    };
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| (x - y) * (x - y)).sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            let d = x[l] - y[l];
            acc[l] += d * d;
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

impl<'a> InducingElbo<'a> {
    /// An ELBO with inducing inputs `z` (`M × d`).
    pub fn new(problem: &'a PtrProblem, priors: PtrPriors, z: Array2<f64>, nodes: usize, jitter: f64) -> Self {
        let lay = Layout { m: z.nrows(), n: problem.n(), coupled: false };
        let mut degree = vec![0u32; problem.n()];
        for pr in problem.pairs.iter().filter(|pr| pr.first != pr.second) {
            degree[pr.first] += 1;
            degree[pr.second] += 1;
        }
        Self { problem, priors, z, quadrature: GaussHermite::new(nodes), jitter, lay, degree }
    }

    /// With offset coupling ([`InducingConfig::offset_coupling`]): `N` more parameters, the
    /// couplings `cᵢ`, after the offsets.
    pub fn with_coupling(mut self, coupled: bool) -> Self {
        self.lay.coupled = coupled;
        self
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

    /// Draws for [`InducingElbo::eval_globals`]: the length-scale normal and the batch (no
    /// per-state draws).
    fn draw_globals(&self, batch: usize, rng: &mut dyn Rng) -> Draws {
        let p = self.problem.pairs.len();
        Draws {
            eps_l: StandardNormal.sample(&mut *rng),
            eps_s: Vec::new(),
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

    /// The distances a batch's kernel columns need: `‖z_r − x_j‖` and `‖z_r − x_i‖` for every
    /// inducing input `r` and comparison `(i, j)` (column-major, `M` per comparison), and
    /// `‖x_i − x_j‖`. They do not depend on the length scale, so one step computes them once
    /// for its three likelihood evaluations.
    fn distances(&self, batch: &[usize]) -> BatchDistances {
        let m = self.lay.m;
        let x = &self.problem.x;
        let mut d = BatchDistances {
            to_second: Vec::with_capacity(m * batch.len()),
            to_first: Vec::with_capacity(m * batch.len()),
            between: Vec::with_capacity(batch.len()),
        };
        for &q in batch {
            let pr = &self.problem.pairs[q];
            let (xi, xj) = (x.row(pr.first), x.row(pr.second));
            for zr in self.z.rows() {
                d.to_second.push(sq_dist(zr, xj).sqrt());
                d.to_first.push(sq_dist(zr, xi).sqrt());
            }
            d.between.push(sq_dist(xi, xj).sqrt());
        }
        d
    }

    /// For each comparison of a batch (given by its [`Self::distances`]): the column
    /// `Δa = L_z⁻¹ (k_z(x_j) − k_z(x_i))` (an `M × B` matrix) and the prior variance of
    /// `f_j − f_i`, `2 − 2 k(x_i, x_j)`. The kernel values come from the vectorised
    /// [`Kernel::eval_many`].
    fn differences(&self, ul: f64, chol: &Cholesky, dist: &BatchDistances) -> (Mat<f64>, Vec<f64>) {
        let m = self.lay.m;
        let (ki, kj, prior_var) = self.kernel_columns(ul, dist);
        let da = Mat::<f64>::from_fn(m, prior_var.len(), |r, c| kj[c * m + r] - ki[c * m + r]);
        (chol.solve_lower(&da), prior_var)
    }

    /// The kernel values of a batch's [`BatchDistances`] (vectorised [`Kernel::eval_many`]):
    /// `k_z(x_i)` and `k_z(x_j)` column-major (`M` per comparison) and the prior variance of
    /// `f_j − f_i`, `2 − 2 k(x_i, x_j)`.
    fn kernel_columns(&self, ul: f64, dist: &BatchDistances) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let m = self.lay.m;
        let b = dist.between.len();
        let k = self.kernel(ul);
        let (mut kj, mut ki, mut kij) = (vec![0.0; m * b], vec![0.0; m * b], vec![0.0; b]);
        k.eval_many(&dist.to_second, &mut kj);
        k.eval_many(&dist.to_first, &mut ki);
        k.eval_many(&dist.between, &mut kij);
        (ki, kj, kij.iter().map(|k| 2.0 - 2.0 * k).collect())
    }

    /// [`Self::differences`] for coupled offsets: the endpoints' columns side by side,
    /// `[L_z⁻¹ k_z(x_i) | L_z⁻¹ k_z(x_j)]` (`M × 2B`), and the prior variance of `f_j − f_i`.
    fn endpoint_columns(&self, ul: f64, chol: &Cholesky, dist: &BatchDistances) -> (Mat<f64>, Vec<f64>) {
        let m = self.lay.m;
        let (ki, kj, prior_var) = self.kernel_columns(ul, dist);
        let b = prior_var.len();
        let cols = Mat::<f64>::from_fn(m, 2 * b, |r, c| if c < b { ki[c * m + r] } else { kj[(c - b) * m + r] });
        (chol.solve_lower(&cols), prior_var)
    }

    /// The minibatch likelihood `(P/B) Σ E[log σ(sign·(r_j − r_i))]` at length scale `e^{ul}`,
    /// with `r = f + ε` and the offsets `q(εᵢ) = N(eᵢ, t2ᵢ)`; gradients in `m`, `S` (dense lower)
    /// and the offsets when `grad`. With `coupling` the offsets are coupled to `f`
    /// ([`Coupled`]): the variance of each comparison then needs each state's variance
    /// `Vᵢ = Var_q(fᵢ)` besides that of `f_j − f_i`, and the value also holds the minibatch
    /// estimate of the couplings' prior term (no offset gradients are returned then: the
    /// local step fits the per-state parameters).
    #[allow(clippy::too_many_arguments)]
    fn likelihood(
        &self,
        ul: f64,
        p: &[f64],
        s: &Mat<f64>,
        offset: &[f64],
        t2: &[f64],
        coupling: Option<Coupled<'_>>,
        batch: &[usize],
        dist: &BatchDistances,
        grad: bool,
    ) -> Result<(f64, Option<LikGrad>)> {
        let m = self.lay.m;
        let b = batch.len();
        if b == 0 {
            return Ok((0.0, grad.then(|| (vec![0.0; m], Mat::zeros(m, m), Vec::new()))));
        }
        if let Some(cp) = coupling {
            return self.coupled_likelihood(ul, p, s, offset, t2, cp, batch, dist, grad);
        }
        let chol = self.kzz_chol(ul)?;
        let (da, prior_var) = self.differences(ul, &chol, dist);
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
            let (mu, var) = column_moments(&da, &db, mean, prior_var[c], c);
            q_mean.push(pr.sign() * (mu + offset[pr.second] - offset[pr.first]));
            q_var.push(var + t2[pr.first] + t2[pr.second]);
            cols.push(c);
        }
        let k = q_mean.len();
        let (mut v, mut gm, mut gv) = (vec![0.0; k], vec![0.0; k], vec![0.0; k]);
        self.quadrature.expected_log_sigmoid_batch(&q_mean, &q_var, &mut v, &mut gm, &mut gv);
        value += scale * v.iter().sum::<f64>();
        if !grad {
            return Ok((value, None));
        }
        for (j, &c) in cols.iter().enumerate() {
            let pr = &self.problem.pairs[batch[c]];
            gm_col[c] = scale * gm[j] * pr.sign();
            gv_col[c] = scale * gv[j];
            g_offset.push((pr.first, -gm_col[c], scale * gv[j]));
            g_offset.push((pr.second, gm_col[c], scale * gv[j]));
        }
        let g_mean: Vec<f64> = (0..m).map(|r| (0..b).map(|c| da[(r, c)] * gm_col[c]).sum()).collect();
        // ∂‖SᵀΔa‖²/∂S = 2 Δa Δbᵀ, summed with weights gv.
        let weighted = Mat::from_fn(m, b, |r, c| 2.0 * gv_col[c] * da[(r, c)]);
        let g_s = &weighted * db.transpose();
        Ok((value, Some((g_mean, g_s, g_offset))))
    }

    /// [`Self::likelihood`] with coupled offsets. Per comparison `(i, j)`, with `α = 1 + cᵢ`,
    /// `β = 1 + c_j`, `D = Var(f_j − f_i)`:
    /// `Var(r_j − r_i) = αβ (D − Vᵢ − V_j) + α² Vᵢ + β² V_j + tᵢ² + t_j²`. The couplings' prior
    /// term `−Σᵢ κᵢ Vᵢ` (`κᵢ = ½ cᵢ² E[1/σ²ᵢ]`, the only per-state term that depends on the
    /// global parameters) is estimated from the batch's endpoints, each weighted by
    /// `P / (B · degreeᵢ)`: unbiased, since a comparison drawn uniformly has state `i` as an
    /// endpoint with probability `degreeᵢ / P` (a state with no comparison has `cᵢ = 0`).
    #[allow(clippy::too_many_arguments)]
    fn coupled_likelihood(
        &self,
        ul: f64,
        p: &[f64],
        s: &Mat<f64>,
        offset: &[f64],
        t2: &[f64],
        cp: Coupled<'_>,
        batch: &[usize],
        dist: &BatchDistances,
        grad: bool,
    ) -> Result<(f64, Option<LikGrad>)> {
        let m = self.lay.m;
        let b = batch.len();
        let chol = self.kzz_chol(ul)?;
        let (a, prior_var) = self.endpoint_columns(ul, &chol, dist);
        let bm = s.transpose() * &a;
        let mean = &p[self.lay.mean()];
        let scale = self.problem.pairs.len() as f64 / b as f64;
        let mut value = 0.0;
        // Per comparison: the endpoints' variances and the coefficients of D, Vᵢ and V_j in
        // the comparison's variance.
        let (mut q_mean, mut q_var, mut cols) = (Vec::with_capacity(b), Vec::with_capacity(b), Vec::with_capacity(b));
        let mut coef = Vec::with_capacity(b);
        for (c, &q) in batch.iter().enumerate() {
            let pr = &self.problem.pairs[q];
            if pr.first == pr.second {
                value += scale * crate::quadrature::log_sigmoid(0.0);
                continue;
            }
            let mo = endpoint_moments(&a, &bm, mean, prior_var[c], c, b);
            let (al, be) = (1.0 + cp.c[pr.first], 1.0 + cp.c[pr.second]);
            q_mean.push(pr.sign() * (mo.mu + offset[pr.second] - offset[pr.first]));
            q_var.push(
                al * be * (mo.d - mo.vi - mo.vj) + al * al * mo.vi + be * be * mo.vj + t2[pr.first] + t2[pr.second],
            );
            // The couplings' prior term at the endpoints.
            let (wi, wj) = (scale / f64::from(self.degree[pr.first]), scale / f64::from(self.degree[pr.second]));
            value -= wi * cp.kappa[pr.first] * mo.vi + wj * cp.kappa[pr.second] * mo.vj;
            coef.push((al * be, al * (al - be), be * (be - al), -wi * cp.kappa[pr.first], -wj * cp.kappa[pr.second]));
            cols.push(c);
        }
        let k = q_mean.len();
        let (mut v, mut gm, mut gv) = (vec![0.0; k], vec![0.0; k], vec![0.0; k]);
        self.quadrature.expected_log_sigmoid_batch(&q_mean, &q_var, &mut v, &mut gm, &mut gv);
        value += scale * v.iter().sum::<f64>();
        if !grad {
            return Ok((value, None));
        }
        // Gradients in the comparison's mean and in D, Vᵢ, V_j.
        let (mut g_mu, mut g_d, mut g_vi, mut g_vj) = (vec![0.0; b], vec![0.0; b], vec![0.0; b], vec![0.0; b]);
        for (j, &c) in cols.iter().enumerate() {
            let pr = &self.problem.pairs[batch[c]];
            let (cd, ci, cj, ki, kj) = coef[j];
            let gw = scale * gv[j];
            g_mu[c] = scale * gm[j] * pr.sign();
            g_d[c] = gw * cd;
            g_vi[c] = gw * ci + ki;
            g_vj[c] = gw * cj + kj;
        }
        // μ = (a_j − a_i)ᵀ m; D holds ‖Sᵀ(a_j − a_i)‖², Vᵢ holds ‖Sᵀaᵢ‖²: their gradients in S
        // are 2 Δa Δbᵀ and 2 aᵢ bᵢᵀ. With the endpoints side by side (columns c and B + c):
        // 2 [aᵢ (g_D + g_Vᵢ) − a_j g_D | a_j (g_D + g_Vj) − aᵢ g_D] [bᵢ | b_j]ᵀ.
        let g_mean: Vec<f64> = (0..m).map(|r| (0..b).map(|c| (a[(r, b + c)] - a[(r, c)]) * g_mu[c]).sum()).collect();
        let weighted = Mat::from_fn(m, 2 * b, |r, col| {
            let (c, first) = if col < b { (col, true) } else { (col - b, false) };
            let (ai, aj) = (a[(r, c)], a[(r, b + c)]);
            if first {
                2.0 * (ai * (g_d[c] + g_vi[c]) - aj * g_d[c])
            } else {
                2.0 * (aj * (g_d[c] + g_vj[c]) - ai * g_d[c])
            }
        });
        let g_s = &weighted * bm.transpose();
        Ok((value, Some((g_mean, g_s, Vec::new()))))
    }

    /// ELBO estimate and gradient at `p` for the draws `d`.
    /// Not for a coupled layout (its per-state terms need every state's variance: the coupled
    /// fit uses the local step and [`Self::expected_value`]).
    pub fn eval(&self, p: &[f64], d: &Draws) -> Result<(f64, Vec<f64>)> {
        let lay = self.lay;
        if lay.coupled {
            return Err(Error::InvalidConfig(
                "the minibatch ELBO of every parameter does not take coupled offsets (use the local step)".into(),
            ));
        }
        let mut grad = vec![0.0; lay.len()];
        let m_s = &p[lay.m_s()];
        let w_s = &p[lay.w_s()];
        let us: Vec<f64> = (0..lay.n).map(|i| m_s[i] + w_s[i].exp() * d.eps_s[i]).collect();
        let sigma2: Vec<f64> = us.iter().map(|u| u.exp()).collect();
        let offset = &p[lay.e()];
        let w_e = &p[lay.w_e()];
        let t2: Vec<f64> = w_e.iter().map(|w| (2.0 * w).exp()).collect();
        let (mut value, g_offset) = self.eval_globals(p, offset, &t2, None, d, &mut grad)?;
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

    /// [`InducingElbo::eval`] without the per-state terms: the value and gradient in the global
    /// parameters (the first [`Layout::globals`] entries of `p` and `grad`; the rest are not
    /// read or written) with the offsets `q(εᵢ) = N(offsetᵢ, t2ᵢ)` held fixed — the minibatch
    /// likelihood, the length scale's prior and entropy, minus the KL of `q(v)`. Also returns
    /// the likelihood's gradients in the offsets, two entries per comparison.
    fn eval_globals(
        &self,
        p: &[f64],
        offset: &[f64],
        t2: &[f64],
        coupling: Option<Coupled<'_>>,
        d: &Draws,
        grad: &mut [f64],
    ) -> Result<(f64, Vec<OffsetGrad>)> {
        let lay = self.lay;
        let (m_l, w_l) = (p[Layout::M_L], p[Layout::W_L]);
        let ul = m_l + w_l.exp() * d.eps_l;
        if !ul.is_finite() {
            return Err(Error::Diverged("the length-scale draw is not finite".into()));
        }
        let s = self.s_matrix(p);
        let dist = self.distances(&d.batch);
        let (lik, g) = self.likelihood(ul, p, &s, offset, t2, coupling, &d.batch, &dist, true)?;
        let mut value = lik;
        let Some((g_mean, g_s, g_offset)) = g else { unreachable!("gradients were requested") };
        // Length scale: central difference of the likelihood at the same draws.
        let h = 1e-4;
        let up = self.likelihood(ul + h, p, &s, offset, t2, coupling, &d.batch, &dist, false)?.0;
        let dn = self.likelihood(ul - h, p, &s, offset, t2, coupling, &d.batch, &dist, false)?.0;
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
        Ok((value, g_offset))
    }

    /// Mean and variance of `f_j − f_i` under `q` for every comparison (in the problem's
    /// order; ties get zeros), at length scale `e^{ul}` and the global parameters `g` — what
    /// the likelihood needs besides the offsets. Computed in chunks of [`FULL_VALUE_CHUNK`]
    /// comparisons (memory `O(chunk · M)` besides the `2P` results).
    fn comparison_moments(&self, ul: f64, g: &[f64]) -> Result<(Vec<f64>, Vec<f64>)> {
        let chol = self.kzz_chol(ul)?;
        let s = self.s_matrix(g);
        let mean = &g[self.lay.mean()];
        let pairs = self.problem.pairs.len();
        let (mut mu, mut var) = (vec![0.0; pairs], vec![0.0; pairs]);
        let all: Vec<usize> = (0..pairs).collect();
        for chunk in all.chunks(FULL_VALUE_CHUNK) {
            let (da, prior_var) = self.differences(ul, &chol, &self.distances(chunk));
            let db = s.transpose() * &da;
            for (c, &q) in chunk.iter().enumerate() {
                if self.problem.pairs[q].first == self.problem.pairs[q].second {
                    continue;
                }
                (mu[q], var[q]) = column_moments(&da, &db, mean, prior_var[c], c);
            }
        }
        Ok((mu, var))
    }

    /// Each state's variance `Vᵢ = Var_q(f(xᵢ)) = 1 − ‖aᵢ‖² + ‖Sᵀaᵢ‖²`, `aᵢ = L_z⁻¹ k_z(xᵢ)`,
    /// at length scale `e^{ul}` and the global parameters `g`, in chunks of
    /// [`FULL_VALUE_CHUNK`] states.
    fn state_variances(&self, ul: f64, g: &[f64]) -> Result<Vec<f64>> {
        let m = self.lay.m;
        let chol = self.kzz_chol(ul)?;
        let s = self.s_matrix(g);
        let k = self.kernel(ul);
        let x = &self.problem.x;
        let mut out = Vec::with_capacity(self.lay.n);
        for start in (0..self.lay.n).step_by(FULL_VALUE_CHUNK) {
            let rows = FULL_VALUE_CHUNK.min(self.lay.n - start);
            let mut d = Vec::with_capacity(m * rows);
            for i in start..start + rows {
                d.extend(self.z.rows().into_iter().map(|zr| sq_dist(zr, x.row(i)).sqrt()));
            }
            let mut kv = vec![0.0; d.len()];
            k.eval_many(&d, &mut kv);
            let a = chol.solve_lower(&Mat::<f64>::from_fn(m, rows, |r, c| kv[c * m + r]));
            let bm = s.transpose() * &a;
            for c in 0..rows {
                let (mut a2, mut b2) = (0.0, 0.0);
                for r in 0..m {
                    a2 += a[(r, c)] * a[(r, c)];
                    b2 += bm[(r, c)] * bm[(r, c)];
                }
                out.push((1.0 - a2).max(0.0) + b2);
            }
        }
        Ok(out)
    }

    /// The terms of the ELBO that hold the per-state parameters `x` (`4N` entries laid out as
    /// `[m_s, w_s, e, w_e]`, and the couplings `c` as a fifth block of `N` when the layout
    /// is coupled) given the comparisons' moments of `f` ([`Self::comparison_moments`]) and,
    /// when coupled, the states' variances `v` ([`Self::state_variances`]):
    /// `(likelihood over every comparison, per-state terms)`, with the gradient of their sum in
    /// `x` written to `grad` when given. The per-state terms are expectations under
    /// `q(log σ²ᵢ) = N(m_sᵢ, e^{2 w_sᵢ})` — in closed form for the offsets' prior
    /// (`E[1/σ²ᵢ] = e^{−m_sᵢ + s²ᵢ/2}`), by Gauss–Hermite quadrature for the noise's hyperprior —
    /// where [`Self::eval`] takes one draw of each `log σ²ᵢ`. With coupling, the offset's prior
    /// term holds `E[εᵢ²] = eᵢ² + tᵢ² + cᵢ² Vᵢ`.
    fn local_terms(&self, mu: &[f64], var: &[f64], v: &[f64], x: &[f64], grad: Option<&mut [f64]>) -> (f64, f64) {
        let n = self.lay.n;
        let (m_s, rest) = x.split_at(n);
        let (w_s, rest) = rest.split_at(n);
        let (e, rest) = rest.split_at(n);
        let (w_e, c) = rest.split_at(n);
        let coupled = !c.is_empty();
        let t2: Vec<f64> = w_e.iter().map(|w| (2.0 * w).exp()).collect();
        let pairs = &self.problem.pairs;
        let mut lik = 0.0;
        let (mut q_mean, mut q_var, mut idx) =
            (Vec::with_capacity(pairs.len()), Vec::with_capacity(pairs.len()), Vec::new());
        for (q, pr) in pairs.iter().enumerate() {
            if pr.first == pr.second {
                lik += crate::quadrature::log_sigmoid(0.0);
                continue;
            }
            q_mean.push(pr.sign() * (mu[q] + e[pr.second] - e[pr.first]));
            let f_var = if coupled {
                let (al, be) = (1.0 + c[pr.first], 1.0 + c[pr.second]);
                let (vi, vj) = (v[pr.first], v[pr.second]);
                al * be * (var[q] - vi - vj) + al * al * vi + be * be * vj
            } else {
                var[q]
            };
            q_var.push(f_var + t2[pr.first] + t2[pr.second]);
            idx.push(q);
        }
        let k = q_mean.len();
        let (mut lv, mut gm, mut gv) = (vec![0.0; k], vec![0.0; k], vec![0.0; k]);
        self.quadrature.expected_log_sigmoid_batch(&q_mean, &q_var, &mut lv, &mut gm, &mut gv);
        lik += lv.iter().sum::<f64>();
        let (mut g_e, mut g_t2, mut g_c) = (vec![0.0; n], vec![0.0; n], vec![0.0; if coupled { n } else { 0 }]);
        for (j, &q) in idx.iter().enumerate() {
            let pr = &pairs[q];
            let gmean = pr.sign() * gm[j];
            g_e[pr.second] += gmean;
            g_e[pr.first] -= gmean;
            g_t2[pr.first] += gv[j];
            g_t2[pr.second] += gv[j];
            if coupled {
                let (al, be) = (1.0 + c[pr.first], 1.0 + c[pr.second]);
                let (vi, vj) = (v[pr.first], v[pr.second]);
                let cross = var[q] - vi - vj;
                g_c[pr.first] += gv[j] * (be * cross + 2.0 * al * vi);
                g_c[pr.second] += gv[j] * (al * cross + 2.0 * be * vj);
            }
        }
        // Gauss–Hermite in probabilists' form: E[h(u)] ≈ Σ ω_k h(m + √2 s x_k) / √π.
        let (nodes, weights) = (&self.quadrature.nodes, &self.quadrature.weights);
        let norm = std::f64::consts::PI.sqrt().recip();
        let mut states = 0.0;
        let mut grad = grad;
        let density = self.priors.noise.log_density_of_log_fn();
        for i in 0..n {
            let s = w_s[i].exp();
            let inv_sigma2 = (-m_s[i] + 0.5 * s * s).exp();
            let coupled_var = if coupled { c[i] * c[i] * v[i] } else { 0.0 };
            let second_moment = e[i] * e[i] + t2[i] + coupled_var;
            let (mut hp, mut hp_m, mut hp_s) = (0.0, 0.0, 0.0);
            for (x, w) in nodes.iter().zip(weights) {
                let z = std::f64::consts::SQRT_2 * x;
                let (pv, pg) = density(m_s[i] + s * z);
                hp += w * pv;
                hp_m += w * pg;
                hp_s += w * pg * z;
            }
            let (hp, hp_m, hp_s) = (hp * norm, hp_m * norm, hp_s * norm);
            states += -0.5 * m_s[i] - 0.5 * second_moment * inv_sigma2 + w_e[i] + 0.5 + hp + w_s[i];
            if let Some(g) = grad.as_deref_mut() {
                g[i] = -0.5 + 0.5 * second_moment * inv_sigma2 + hp_m;
                g[n + i] = -0.5 * second_moment * inv_sigma2 * s * s + hp_s * s + 1.0;
                g[2 * n + i] = g_e[i] - e[i] * inv_sigma2;
                g[3 * n + i] = (g_t2[i] - 0.5 * inv_sigma2) * 2.0 * t2[i] + 1.0;
                if coupled {
                    g[4 * n + i] = g_c[i] - c[i] * v[i] * inv_sigma2;
                }
            }
        }
        (lik, states)
    }

    /// The states' variances when the layout is coupled (empty otherwise).
    fn variances_if_coupled(&self, ul: f64, g: &[f64]) -> Result<Vec<f64>> {
        if self.lay.coupled { self.state_variances(ul, g) } else { Ok(Vec::new()) }
    }

    /// SVI's local step: maximises the ELBO over the per-state parameters `x` (updated in
    /// place; see [`Self::local_terms`]) with the global parameters `g` and the length-scale
    /// draw `eps_l` fixed, by L-BFGS on every comparison. Returns `(likelihood, per-state
    /// terms)` at the optimum. Each iteration is one Gauss–Hermite pass over the comparisons,
    /// `O(P)`; the moments of `f` are computed once, `O(P·M²)`.
    /// Also returns the states' variances `Vᵢ` it used (empty when not coupled).
    fn local_step(&self, g: &[f64], eps_l: f64, x: &mut [f64]) -> Result<(f64, f64, Vec<f64>)> {
        let ul = g[Layout::M_L] + g[Layout::W_L].exp() * eps_l;
        let (mu, var) = self.comparison_moments(ul, g)?;
        let v = self.variances_if_coupled(ul, g)?;
        crate::optim::lbfgs_maximise(x, LOCAL_STEP_ITERATIONS, LOCAL_STEP_HISTORY, LOCAL_STEP_TOLERANCE, |x, grad| {
            let (lik, states) = self.local_terms(&mu, &var, &v, x, Some(grad));
            Ok(lik + states)
        })?;
        let (lik, states) = self.local_terms(&mu, &var, &v, x, None);
        Ok((lik, states, v))
    }

    /// The global parameters' own terms of the ELBO at length-scale draw `eps_l`: the length
    /// scale's prior and entropy minus the KL of `q(v)` (no likelihood).
    fn global_terms(&self, g: &[f64], eps_l: f64) -> Result<f64> {
        let none = Draws { eps_l, eps_s: Vec::new(), batch: Vec::new() };
        let mut grad = vec![0.0; self.lay.globals()];
        Ok(self.eval_globals(g, &[], &[], None, &none, &mut grad)?.0)
    }

    /// The ELBO on every comparison at `p`, without gradients, at the length-scale draw
    /// `eps_l` and with the per-state terms in expectation (see [`Self::local_terms`]; one
    /// draw of each `log σ²ᵢ` would add noise of order √N nats). Memory `O(chunk · M + P)`.
    pub fn expected_value(&self, p: &[f64], eps_l: f64) -> Result<f64> {
        let g = &p[..self.lay.globals()];
        let ul = g[Layout::M_L] + g[Layout::W_L].exp() * eps_l;
        let (mu, var) = self.comparison_moments(ul, g)?;
        let v = self.variances_if_coupled(ul, g)?;
        let (lik, states) = self.local_terms(&mu, &var, &v, &p[self.lay.globals()..], None);
        Ok(lik + states + self.global_terms(g, eps_l)?)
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

/// Comparisons per chunk of [`InducingElbo::comparison_moments`].
const FULL_VALUE_CHUNK: usize = 2048;

/// Most L-BFGS iterations of one local step, its memory and its relative tolerance (at N = 10⁴:
/// 15–30 iterations a window; 1e-10 took 50–60 for a local optimum 0.2 nats higher and the
/// same stop, 0.04 nats higher, in 23 % more time).
const LOCAL_STEP_ITERATIONS: usize = 200;
const LOCAL_STEP_HISTORY: usize = 6;
const LOCAL_STEP_TOLERANCE: f64 = 1e-7;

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
    /// The offsets' couplings `cᵢ` to `fᵢ`, `q(εᵢ | fᵢ) = N(meanᵢ + cᵢ (fᵢ − E fᵢ), sdᵢ²)`
    /// ([`InducingConfig::offset_coupling`]; empty without).
    pub coupling: Array1<f64>,
}

impl StateOffsets {
    /// No offsets (states of dimension `d`).
    pub fn none(d: usize) -> Self {
        Self { states: Array2::zeros((0, d)), mean: Array1::zeros(0), sd: Array1::zeros(0), coupling: Array1::zeros(0) }
    }
}

/// The per-state parameters `[m_s, w_s, e, w_e]` (and `c` when coupled) between two local
/// steps, with what every minibatch step reads of them.
struct LocalState {
    x: Vec<f64>,
    n: usize,
    /// Offset variances `tᵢ² = e^{2 w_eᵢ}`.
    t2: Vec<f64>,
    /// `κᵢ = ½ cᵢ² E[1/σ²ᵢ]` (empty when not coupled).
    kappa: Vec<f64>,
    /// The per-state terms of the ELBO but the couplings' prior term `−Σ κᵢ Vᵢ` (constant
    /// between local steps; the global step estimates that one, it depends on `q(v)`).
    states: f64,
}

impl LocalState {
    fn new(x: Vec<f64>, n: usize) -> Self {
        let mut st = Self { x, n, t2: Vec::new(), kappa: Vec::new(), states: 0.0 };
        st.refresh(0.0, &[]);
        st
    }

    /// After a local step: `states` are its per-state terms, `v` the states' variances it used.
    fn refresh(&mut self, states: f64, v: &[f64]) {
        let n = self.n;
        self.t2 = self.x[3 * n..4 * n].iter().map(|w| (2.0 * w).exp()).collect();
        self.states = states;
        if self.x.len() > 4 * n {
            self.kappa = (0..n)
                .map(|i| {
                    let s = self.x[n + i].exp();
                    let c = self.x[4 * n + i];
                    0.5 * c * c * (-self.x[i] + 0.5 * s * s).exp()
                })
                .collect();
            self.states += self.kappa.iter().zip(v).map(|(k, v)| k * v).sum::<f64>();
        }
    }

    fn offset(&self) -> &[f64] {
        &self.x[2 * self.n..3 * self.n]
    }

    fn coupling(&self) -> Option<Coupled<'_>> {
        (self.x.len() > 4 * self.n).then(|| Coupled { c: &self.x[4 * self.n..], kappa: &self.kappa })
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
    let (z, p, run) = fit_parameters(problem, priors, config, rng, observer)?;
    let lay = Layout { m: z.nrows(), n: problem.n(), coupled: config.offset_coupling };
    let scale = Array2::from_shape_fn((lay.m, lay.m), |(k, l)| match l.cmp(&k) {
        std::cmp::Ordering::Greater => 0.0,
        std::cmp::Ordering::Equal => p[lay.s(k, k)].exp(),
        std::cmp::Ordering::Less => p[lay.s(k, l)],
    });
    Ok(InducingPosterior {
        priors: *priors,
        z,
        log_lengthscale: (p[Layout::M_L], p[Layout::W_L].exp()),
        mean: p[lay.mean()].iter().copied().collect(),
        scale,
        log_noise_mean: p[lay.m_s()].iter().copied().collect(),
        offsets: StateOffsets {
            states: problem.x.clone(),
            mean: p[lay.e()].iter().copied().collect(),
            sd: p[lay.w_e()].iter().map(|w| w.exp()).collect(),
            coupling: p[lay.c()].iter().copied().collect(),
        },
        elbo_trace: run.trace,
        full_elbo_trace: run.checks,
        converged: run.converged,
    })
}

/// [`fit_inducing`]'s optimisation: the inducing inputs, every variational parameter (in
/// [`Layout`] order) and the ascent's record.
fn fit_parameters(
    problem: &PtrProblem,
    priors: &PtrPriors,
    config: &InducingConfig,
    rng: &mut dyn Rng,
    observer: &mut dyn Observer,
) -> Result<(Array2<f64>, Vec<f64>, super::fit::Ascent)> {
    config.validate()?;
    for p in [priors.lengthscale, priors.noise] {
        p.validate().map_err(Error::InvalidConfig)?;
    }
    let z = kmeans_inducing(problem.x.view(), config.points, config.kmeans_iterations, rng);
    let elbo = InducingElbo::new(problem, *priors, z, config.quadrature_nodes, config.jitter)
        .with_coupling(config.offset_coupling);
    let batch = config.batch.min(problem.pairs.len().max(1));
    let schedule = Schedule {
        optimizer: OptimizerKind::Adam,
        learning_rate: config.learning_rate,
        max_iterations: config.max_iterations,
        window: config.window.max(problem.pairs.len().div_ceil(batch)),
        tolerance: config.tolerance,
        label: "inducing-point ADVI",
    };
    let lay = elbo.lay;
    let (p, run) = if config.local_step {
        // Adam on the global parameters only; the per-state ones are set by the local step at
        // the end of every window (at the window's averaged globals), and the check is the
        // full-data ELBO there, with the per-state terms in expectation.
        let init = elbo.initial();
        let (globals, locals) = init.split_at(lay.globals());
        let mut start = LocalState::new(locals.to_vec(), lay.n);
        // The per-state terms at the start (they do not depend on f's moments).
        let zeros = vec![0.0; problem.pairs.len()];
        let no_var = vec![0.0; lay.n];
        start.refresh(elbo.local_terms(&zeros, &zeros, &no_var, &start.x, None).1, &no_var);
        let locals = std::cell::RefCell::new(start);
        let eps_l: f64 = StandardNormal.sample(&mut *rng);
        let mut check = |g: &[f64]| -> Result<f64> {
            let mut st = locals.borrow_mut();
            let (lik, states, v) = elbo.local_step(g, eps_l, &mut st.x)?;
            st.refresh(states, &v);
            Ok(lik + states + elbo.global_terms(g, eps_l)?)
        };
        let run = stochastic_ascent(globals.to_vec(), &schedule, observer, Some(&mut check), |g| {
            let st = locals.borrow();
            let d = elbo.draw_globals(batch, rng);
            let mut grad = vec![0.0; g.len()];
            let (value, _) = elbo.eval_globals(g, st.offset(), &st.t2, st.coupling(), &d, &mut grad)?;
            Ok((value + st.states, grad))
        })?;
        if run.checks.is_empty() {
            // Shorter than one window: the per-state parameters have not been fitted yet.
            check(&run.params)?;
        }
        let mut p = run.params.clone();
        p.extend_from_slice(&locals.borrow().x);
        (p, run)
    } else {
        // The convergence check's length-scale draw, fixed for the whole fit: between two
        // checks only the parameters change, so a rise is the ELBO's, not the draw's noise.
        let eps_l: f64 = StandardNormal.sample(&mut *rng);
        let mut check = |params: &[f64]| elbo.expected_value(params, eps_l);
        let run = stochastic_ascent(elbo.initial(), &schedule, observer, Some(&mut check), |params| {
            let d = elbo.draw(batch, rng);
            elbo.eval(params, &d)
        })?;
        (run.params.clone(), run)
    };
    Ok((elbo.z, p, run))
}

/// Predictions of an inducing-point posterior: [`InducingPredictor::predict`] gives the
/// noise-free reward `f(x)` given `q(v)`, hyperparameters at their variational medians — what
/// the dense predictor gives, at training states too (there `k(x)ᵀ C⁻¹ μ`, not the state's own
/// `μᵢ`); [`InducingPredictor::predict_with`] and [`AtTrainingStates::Posterior`] give a
/// training state `f(xᵢ) + εᵢ` with the per-state offsets ([`InducingPosterior::offsets`]),
/// the counterpart of the dense fit's `q(rᵢ)`.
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
        if off.mean.len() != n
            || off.sd.len() != n
            || !(off.coupling.is_empty() || off.coupling.len() == n)
            || (n > 0 && off.states.ncols() != post.z.ncols())
        {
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

    /// Mean and variance of the reward at the rows of `x`, with `at` deciding what a training
    /// state gets: with [`AtTrainingStates::Posterior`], `rᵢ = fᵢ + εᵢ` — mean `E fᵢ + eᵢ`,
    /// variance `(1 + cᵢ)² Var fᵢ + tᵢ²` (`cᵢ = 0` without offset coupling; the collapsed fit's
    /// offsets are taken as independent of `f`, so its variance there is approximate). A model
    /// folder written before the offsets existed has none: there both readings agree.
    pub fn predict_with(&self, x: ArrayView2<'_, f64>, at: AtTrainingStates) -> Result<(Array1<f64>, Array1<f64>)> {
        let mut moments = self.predict(x)?;
        if at == AtTrainingStates::Posterior {
            let off = &self.post.offsets;
            override_training_states(x, off.states.view(), &mut moments, |i, mean, var| {
                let c = off.coupling.get(i).copied().unwrap_or(0.0);
                (mean + off.mean[i], (1.0 + c) * (1.0 + c) * var + off.sd[i] * off.sd[i])
            });
        }
        Ok(moments)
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

    /// The per-state parameters of a random point, in the local step's layout.
    /// Mean of Monte Carlo `values` and its standard error.
    fn mean_and_se(values: &[f64]) -> (f64, f64) {
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        (mean, (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt())
    }

    fn local_block(elbo: &InducingElbo<'_>, p: &[f64]) -> Vec<f64> {
        p[elbo.lay.globals()..].to_vec()
    }

    #[test]
    fn local_terms_gradient_matches_finite_differences() {
        for coupled in [false, true] {
            local_terms_gradient_check(coupled);
        }
    }

    fn local_terms_gradient_check(coupled: bool) {
        let prob = problem(15, 2, 1);
        let mut rng = rng_from_seed(2);
        let z = kmeans_inducing(prob.x.view(), 5, 3, &mut rng);
        let elbo = InducingElbo::new(&prob, PtrPriors::default(), z, 13, 1e-6).with_coupling(coupled);
        let p: Vec<f64> = (0..elbo.len()).map(|i| ((i as f64) * 0.61).sin() * 0.4).collect();
        let (mu, var) = elbo.comparison_moments(0.2, &p[..elbo.lay.globals()]).unwrap();
        let v = elbo.variances_if_coupled(0.2, &p[..elbo.lay.globals()]).unwrap();
        assert_eq!(v.len(), if coupled { prob.n() } else { 0 });
        let x = local_block(&elbo, &p);
        let f = |x: &[f64]| {
            let (a, b) = elbo.local_terms(&mu, &var, &v, x, None);
            a + b
        };
        let mut g = vec![0.0; x.len()];
        elbo.local_terms(&mu, &var, &v, &x, Some(&mut g));
        let h = 1e-6;
        for i in 0..x.len() {
            let (mut up, mut dn) = (x.clone(), x.clone());
            up[i] += h;
            dn[i] -= h;
            let fd = (f(&up) - f(&dn)) / (2.0 * h);
            assert!((fd - g[i]).abs() < 1e-6 * fd.abs().max(1.0), "param {i}: fd {fd} vs analytic {}", g[i]);
        }
    }

    /// The local step's objective is the ELBO: the full-data likelihood of [`InducingElbo::eval`]
    /// at every comparison, and its per-state terms averaged over the draws of `log σ²ᵢ`.
    #[test]
    fn local_terms_are_the_expectation_of_the_per_state_draws() {
        let prob = problem(20, 2, 3);
        let mut rng = rng_from_seed(4);
        let z = kmeans_inducing(prob.x.view(), 6, 3, &mut rng);
        let elbo = InducingElbo::new(&prob, PtrPriors::default(), z, 20, 1e-6);
        let p: Vec<f64> = (0..elbo.len()).map(|i| ((i as f64) * 0.37).cos() * 0.5).collect();
        let full = elbo.draw_full(&mut rng);
        let ul = p[Layout::M_L] + p[Layout::W_L].exp() * full.eps_l;
        let g = &p[..elbo.lay.globals()];
        let (mu, var) = elbo.comparison_moments(ul, g).unwrap();
        let (lik, states) = elbo.local_terms(&mu, &var, &[], &local_block(&elbo, &p), None);
        let want = lik + states + elbo.global_terms(g, full.eps_l).unwrap();
        let draws = 20_000;
        let values: Vec<f64> = (0..draws)
            .map(|_| {
                let mut d = elbo.draw_full(&mut rng);
                d.eps_l = full.eps_l;
                elbo.eval(&p, &d).unwrap().0
            })
            .collect();
        let (mean, se) = mean_and_se(&values);
        assert!((mean - want).abs() < 4.0 * se, "Monte Carlo {mean} ± {se} vs {want}");
    }

    #[test]
    fn the_local_step_is_a_stationary_point_of_the_per_state_terms() {
        let prob = problem(40, 2, 5);
        let mut rng = rng_from_seed(6);
        let z = kmeans_inducing(prob.x.view(), 6, 3, &mut rng);
        let elbo = InducingElbo::new(&prob, PtrPriors::default(), z, 13, 1e-6);
        let p: Vec<f64> = (0..elbo.len()).map(|i| ((i as f64) * 0.37).cos() * 0.5).collect();
        let g = &p[..elbo.lay.globals()];
        let mut x = elbo.initial()[elbo.lay.globals()..].to_vec();
        let ul = g[Layout::M_L] + g[Layout::W_L].exp() * 0.3;
        let (mu, var) = elbo.comparison_moments(ul, g).unwrap();
        let largest = |x: &[f64]| {
            let mut grad = vec![0.0; x.len()];
            elbo.local_terms(&mu, &var, &[], x, Some(&mut grad));
            grad.iter().fold(0.0f64, |m, v| m.max(v.abs()))
        };
        let (before, at_start) = (elbo.local_terms(&mu, &var, &[], &x, None), largest(&x));
        let (lik, states, _) = elbo.local_step(g, 0.3, &mut x).unwrap();
        assert!(lik + states > before.0 + before.1 + 1.0, "{before:?} -> {:?}", (lik, states));
        // Stopped by the relative tolerance (1e-7 of the ELBO per iteration), not at 0 exactly.
        let worst = largest(&x);
        assert!(worst < 1e-3 * at_start && worst < 2e-3, "largest gradient entry {at_start} -> {worst}");
    }

    /// With few comparisons per step, Adam moves each state's parameters only when one of its
    /// comparisons is drawn; the local step fits them on all of them, and after the same
    /// number of steps the ELBO is higher.
    #[test]
    fn the_local_step_reaches_a_higher_elbo_than_minibatch_updates_of_the_per_state_terms() {
        let prob = problem(800, 2, 8);
        let values: Vec<f64> = [(true, false), (false, false)]
            .into_iter()
            .map(|(local_step, offset_coupling)| {
                let cfg = InducingConfig {
                    points: 12,
                    batch: 32,
                    max_iterations: 2000,
                    tolerance: 0.0,
                    local_step,
                    offset_coupling,
                    ..InducingConfig::default()
                };
                let (z, p, _) =
                    fit_parameters(&prob, &PtrPriors::default(), &cfg, &mut rng_from_seed(9), &mut Silent).unwrap();
                InducingElbo::new(&prob, PtrPriors::default(), z, cfg.quadrature_nodes, cfg.jitter)
                    .with_coupling(offset_coupling)
                    .expected_value(&p, 0.0)
                    .unwrap()
            })
            .collect();
        // Measured: −1925.8 against −1945.0.
        assert!(values[0] > values[1] + 10.0, "ELBO with the local step {:.2}, without {:.2}", values[0], values[1]);
    }

    /// With inconsistent labels on states far apart for the kernel (12-d), each `fᵢ` is
    /// nearly as free as `εᵢ` and the data pin their sum `rᵢ` more than either part; coupling
    /// `εᵢ` to `fᵢ` lets the family hold that: at M = N the fit reaches a higher ELBO than with
    /// independent offsets, same steps and seed. (In 2-d the neighbours pin `fᵢ` and the two
    /// agree to 0.1 nats.)
    #[test]
    fn coupled_offsets_reach_a_higher_elbo_on_inconsistent_data() {
        let mut rng = rng_from_seed(12);
        let n = 80;
        let x: Array2<f64> = Array2::from_shape_fn((n, 12), |_| rng.random_range(-1.5..1.5));
        let pairs: Vec<(usize, usize, bool)> = (0..8 * n)
            .map(|_| {
                let (a, b) = (rng.random_range(0..n), rng.random_range(0..n));
                let flip = rng.random::<f64>() < 0.25;
                (a, b, (x[[b, 0]] > x[[a, 0]]) != flip)
            })
            .collect();
        let prob = PtrProblem::without_distances(x.view(), &pairs).unwrap();
        let values: Vec<f64> = [false, true]
            .into_iter()
            .map(|offset_coupling| {
                let cfg = InducingConfig {
                    points: n,
                    batch: 128,
                    max_iterations: 1500,
                    tolerance: 0.0,
                    offset_coupling,
                    ..InducingConfig::default()
                };
                let (z, p, _) =
                    fit_parameters(&prob, &PtrPriors::default(), &cfg, &mut rng_from_seed(3), &mut Silent).unwrap();
                InducingElbo::new(&prob, PtrPriors::default(), z, cfg.quadrature_nodes, cfg.jitter)
                    .with_coupling(offset_coupling)
                    .expected_value(&p, 0.0)
                    .unwrap()
            })
            .collect();
        // Measured: −552.5 against −556.2.
        assert!(
            values[1] > values[0] + 1.0,
            "ELBO with coupled offsets {:.3}, independent {:.3}",
            values[1],
            values[0]
        );
    }

    /// A coupled problem: its ELBO, parameters `p` with non-zero couplings, and the per-state
    /// block's `κᵢ` as the fit's [`LocalState`] computes them.
    fn coupled_setup(prob: &PtrProblem, m: usize) -> (InducingElbo<'_>, Vec<f64>, Vec<f64>) {
        let mut rng = rng_from_seed(4);
        let z = kmeans_inducing(prob.x.view(), m, 3, &mut rng);
        let elbo = InducingElbo::new(prob, PtrPriors::default(), z, 20, 1e-6).with_coupling(true);
        let mut p: Vec<f64> = (0..elbo.len()).map(|i| ((i as f64) * 0.37).cos() * 0.5).collect();
        for (k, i) in elbo.lay.c().enumerate() {
            p[i] = -0.9 * ((k as f64) * 0.71).sin().abs();
        }
        let st = LocalState::new(p[elbo.lay.globals()..].to_vec(), prob.n());
        (elbo, p, st.kappa)
    }

    /// The global step's coupled likelihood on every comparison at once is the local step's
    /// likelihood (two codings of the same variances) minus the couplings' prior term
    /// `Σ κᵢ Vᵢ`, exactly; on random minibatches it is that on average.
    #[test]
    fn coupled_minibatch_terms_are_unbiased_for_the_local_terms() {
        let prob = problem(30, 2, 3);
        let (elbo, p, kappa) = coupled_setup(&prob, 6);
        let lay = elbo.lay;
        let ul = 0.15;
        let g = &p[..lay.globals()];
        let (mu, var) = elbo.comparison_moments(ul, g).unwrap();
        let v = elbo.state_variances(ul, g).unwrap();
        let x = &p[lay.globals()..];
        let (lik, _) = elbo.local_terms(&mu, &var, &v, x, None);
        let want = lik - kappa.iter().zip(&v).map(|(k, v)| k * v).sum::<f64>();
        let t2: Vec<f64> = p[lay.w_e()].iter().map(|w| (2.0 * w).exp()).collect();
        let cp = Some(Coupled { c: &p[lay.c()], kappa: &kappa });
        let s = elbo.s_matrix(&p);
        let value = |batch: &[usize]| {
            let dist = elbo.distances(batch);
            elbo.likelihood(ul, &p, &s, &p[lay.e()], &t2, cp, batch, &dist, false).unwrap().0
        };
        let all: Vec<usize> = (0..prob.pairs.len()).collect();
        let full = value(&all);
        assert!((full - want).abs() < 1e-9 * want.abs(), "every comparison {full} vs local terms {want}");
        let mut rng = rng_from_seed(5);
        let draws = 4000;
        let values: Vec<f64> =
            (0..draws).map(|_| value(&(0..10).map(|_| rng.random_range(0..all.len())).collect::<Vec<_>>())).collect();
        let (mean, se) = mean_and_se(&values);
        assert!((mean - want).abs() < 4.0 * se, "minibatch mean {mean} ± {se} vs {want}");
    }

    /// The coupled likelihood is `E log σ(±(r_j − r_i))` for `v ~ q(v)`, `f | v` from the GP's
    /// conditional (jointly over the states) and `εᵢ = eᵢ + cᵢ (fᵢ − E fᵢ) + tᵢ ξᵢ`: Monte Carlo.
    #[test]
    fn coupled_likelihood_is_the_expectation_over_f_and_the_coupled_offsets() {
        let prob = problem(20, 2, 3);
        let (elbo, p, _) = coupled_setup(&prob, 5);
        let lay = elbo.lay;
        let (n, m, ul) = (prob.n(), lay.m, 0.1);
        let g = &p[..lay.globals()];
        let (mu, var) = elbo.comparison_moments(ul, g).unwrap();
        let v = elbo.state_variances(ul, g).unwrap();
        let (want, _) = elbo.local_terms(&mu, &var, &v, &p[lay.globals()..], None);
        let k = elbo.kernel(ul);
        let chol = kzz_cholesky(&elbo.z, k, 1e-6).unwrap();
        let kx = |a: usize, b: usize| k.eval(sq_dist(prob.x.row(a), prob.x.row(b)).sqrt());
        let a = chol.solve_lower(&Mat::from_fn(m, n, |r, i| k.eval(sq_dist(elbo.z.row(r), prob.x.row(i)).sqrt())));
        let resid = Mat::from_fn(n, n, |i, j| {
            kx(i, j) - (0..m).map(|r| a[(r, i)] * a[(r, j)]).sum::<f64>() + if i == j { 1e-9 } else { 0.0 }
        });
        let rl = Cholesky::new(&resid, "residual").unwrap();
        let s = elbo.s_matrix(&p);
        let mean = &p[lay.mean()];
        let (e, c) = (&p[lay.e()], &p[lay.c()]);
        let t: Vec<f64> = p[lay.w_e()].iter().map(|w| w.exp()).collect();
        let ef: Vec<f64> = (0..n).map(|i| (0..m).map(|r| a[(r, i)] * mean[r]).sum()).collect();
        let mut rng = rng_from_seed(6);
        let draws = 20_000;
        let values: Vec<f64> = (0..draws)
            .map(|_| {
                let xi: Vec<f64> = (0..m).map(|_| StandardNormal.sample(&mut rng)).collect();
                let u: Vec<f64> = (0..m).map(|r| mean[r] + (0..=r).map(|l| s[(r, l)] * xi[l]).sum::<f64>()).collect();
                let eta: Vec<f64> = (0..n).map(|_| StandardNormal.sample(&mut rng)).collect();
                let r: Vec<f64> = (0..n)
                    .map(|i| {
                        let f = (0..m).map(|q| a[(q, i)] * u[q]).sum::<f64>()
                            + (0..=i).map(|j| rl.l()[(i, j)] * eta[j]).sum::<f64>();
                        let zeta: f64 = StandardNormal.sample(&mut rng);
                        f + e[i] + c[i] * (f - ef[i]) + t[i] * zeta
                    })
                    .collect();
                prob.pairs
                    .iter()
                    .map(|pr| crate::quadrature::log_sigmoid(pr.sign() * (r[pr.second] - r[pr.first])))
                    .sum::<f64>()
            })
            .collect();
        let (avg, se) = mean_and_se(&values);
        assert!((avg - want).abs() < 4.0 * se, "Monte Carlo {avg} ± {se} vs {want}");
    }

    /// The global step's gradient with coupled offsets, against finite differences of its
    /// value at the same draws.
    #[test]
    fn coupled_global_gradients_match_finite_differences() {
        let prob = problem(12, 2, 1);
        let (elbo, p, kappa) = coupled_setup(&prob, 5);
        let lay = elbo.lay;
        let t2: Vec<f64> = p[lay.w_e()].iter().map(|w| (2.0 * w).exp()).collect();
        let cp = Some(Coupled { c: &p[lay.c()], kappa: &kappa });
        let d = elbo.draw_globals(9, &mut rng_from_seed(3));
        let value = |q: &[f64]| {
            let mut g = vec![0.0; lay.globals()];
            elbo.eval_globals(q, &p[lay.e()], &t2, cp, &d, &mut g).unwrap()
        };
        let mut g = vec![0.0; lay.globals()];
        elbo.eval_globals(&p, &p[lay.e()], &t2, cp, &d, &mut g).unwrap();
        let h = 1e-5;
        for i in 0..lay.globals() {
            let (mut up, mut dn) = (p.clone(), p.clone());
            up[i] += h;
            dn[i] -= h;
            let fd = (value(&up).0 - value(&dn).0) / (2.0 * h);
            assert!((fd - g[i]).abs() < 1e-4 * fd.abs().max(1.0), "param {i}: fd {fd} vs analytic {}", g[i]);
        }
    }

    #[test]
    fn offset_coupling_without_the_local_step_is_refused() {
        let cfg = InducingConfig { local_step: false, ..InducingConfig::default() };
        let err = cfg.validate().unwrap_err().to_string();
        assert!(err.contains("offset_coupling = true needs local_step = true"), "{err}");
        InducingConfig { offset_coupling: false, ..cfg }.validate().unwrap();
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

    /// Without per-state randomness (every `q(log σ²ᵢ)` sd tiny), the full-data value in chunks
    /// is [`InducingElbo::eval`] with every comparison as one batch.
    #[test]
    fn expected_value_is_the_elbo_on_every_comparison_across_chunks() {
        let prob = problem(600, 2, 3);
        assert!(prob.pairs.len() > FULL_VALUE_CHUNK, "the comparisons must span more than one chunk");
        let mut rng = rng_from_seed(4);
        let z = kmeans_inducing(prob.x.view(), 8, 3, &mut rng);
        let elbo = InducingElbo::new(&prob, PtrPriors::default(), z, 20, 1e-6);
        let mut p: Vec<f64> = (0..elbo.len()).map(|i| ((i as f64) * 0.37).cos() * 0.3).collect();
        p[elbo.lay.w_s()].iter_mut().for_each(|w| *w = -30.0);
        let d = elbo.draw_full(&mut rng);
        let (whole, _) = elbo.eval(&p, &d).unwrap();
        let chunked = elbo.expected_value(&p, d.eps_l).unwrap();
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
    fn posterior_predictions_at_training_states_keep_the_offset() {
        let post = line_fit(|x, i| if i == 12 { 5.0 } else { x });
        let pred = InducingPredictor::new(post.clone(), 1e-6).unwrap();
        let x = post.offsets.states.clone();
        let (sm, sv) = pred.predict_with(x.view(), AtTrainingStates::Smooth).unwrap();
        assert_eq!((sm.clone(), sv.clone()), pred.predict(x.view()).unwrap());
        let (pm, pv) = pred.predict_with(x.view(), AtTrainingStates::Posterior).unwrap();
        for i in 0..x.nrows() {
            let c = post.offsets.coupling.get(i).copied().unwrap_or(0.0);
            assert_eq!(pm[i], sm[i] + post.offsets.mean[i]);
            assert_eq!(pv[i], (1.0 + c) * (1.0 + c) * sv[i] + post.offsets.sd[i].powi(2));
        }
        // The inconsistent state is the best under its own posterior, not under the smooth part.
        assert_eq!(top_two(&pm).0, 12, "posterior {pm:.2}");
        assert_ne!(top_two(&sm).0, 12, "smooth {sm:.2}");
        // Off the training states (and with rows in another order) both readings agree.
        let off = Array2::from_shape_vec((3, 1), vec![0.01, x[[12, 0]], 2.0]).unwrap();
        let (om, ov) = pred.predict_with(off.view(), AtTrainingStates::Posterior).unwrap();
        let (qm, qv) = pred.predict(off.view()).unwrap();
        assert_eq!((om[0], ov[0], om[2], ov[2]), (qm[0], qv[0], qm[2], qv[2]));
        assert_eq!(om[1], pm[12]);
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
