//! The PTR generative model and its ELBO with gradients (paper, "Fully probabilistic model").
//!
//! ```text
//! l ~ Gamma(2, 0.5)            σ²ᵢ ~ HalfCauchy(1), i = 1..N
//! r ~ N(0, K_l(X', X') + diag(σ²))
//! g ~ Bernoulli(sigmoid(r_t2 − r_t1))
//! ```
//!
//! # Parameterisation (and why)
//! Unconstrained variables are `u_l = log l`, `u_s = log σ²` and `r` itself — the *centred*,
//! non-whitened form PyMC builds for this model, so our mean-field family is exactly PyMC's
//! (`pm.fit(method="advi")`) and posteriors can be compared one to one. Whitening (`r = L v`)
//! would give a different, correlated family in `r` and tie every likelihood term to a Cholesky
//! backward pass.
//!
//! # The ELBO estimator
//! For the mean-field family the `r`-block is integrated in closed form for each draw of the
//! hyperparameters (Rao–Blackwellisation; `shared/notes/gp-ptr-inference.md`):
//! `E_q[log N(r; 0, C)] = −½(μᵀC⁻¹μ + tr(C⁻¹S)) − ½ log|C| − (N/2) log 2π`, and each likelihood
//! term depends on the Gaussian scalar `r_t2 − r_t1`, integrated by Gauss–Hermite quadrature. Only
//! `(u_l, u_s)` are sampled, with the reparameterisation trick. The estimator is unbiased for the
//! same ELBO PyMC maximises, with far less variance, so larger steps converge in fewer
//! iterations. The full-rank family uses the plain reparameterised estimator over all `2N + 1`
//! variables.
//!
//! # Cost per iteration
//! One Cholesky of `C` (`N³/3`) and its inverse (`2N³/3`); everything else is `O(N²)`. The one
//! term that would need a dense product, `tr(C⁻¹SC⁻¹K')` in the gradient of `log l`, is
//! estimated with Hutchinson probes above `N = 2P` ([`AdviConfig::trace_probes`](super::AdviConfig)).

use std::cell::RefCell;

use faer::Mat;
use ndarray::{Array1, Array2, ArrayView2};
use ptrank_core::RowComparison;
use rand::{Rng, RngExt};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::kernel::{Kernel, KernelKind};
use crate::linalg::{CholeskyWork, distances};
use crate::prior::Prior;
use crate::quadrature::{GaussHermite, log_sigmoid};
use crate::{Error, Result};

const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// The model's fixed choices: kernel and priors. `Default` is the paper's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PtrPriors {
    /// Kernel family (unit amplitude).
    pub kernel: KernelKind,
    /// Prior of the length scale `l`.
    pub lengthscale: Prior,
    /// Prior of each noise variance `σ²ᵢ`.
    pub noise: Prior,
}

impl Default for PtrPriors {
    fn default() -> Self {
        Self {
            kernel: KernelKind::Matern32,
            lengthscale: Prior::Gamma { shape: 2.0, rate: 0.5 },
            noise: Prior::HalfCauchy { scale: 1.0 },
        }
    }
}

/// Unique latent states and the comparisons between them.
#[derive(Debug, Clone)]
pub struct PtrProblem {
    /// Unique states, `N × d`.
    pub x: Array2<f64>,
    /// Comparisons between rows of `x`.
    pub pairs: Vec<RowComparison>,
    /// Pairwise Euclidean distances between rows of `x`.
    pub(crate) dist: Mat<f64>,
}

impl PtrProblem {
    /// Builds a problem from states (rows, not necessarily unique) and comparisons
    /// `(a, b, g)` between rows (`g` true when row `b` is preferred). Identical rows are merged
    /// into one latent reward.
    pub fn new(states: ArrayView2<'_, f64>, comparisons: &[(usize, usize, bool)]) -> Result<Self> {
        let mut p = Self::build(states, comparisons)?;
        p.dist = distances(p.x.view(), p.x.view());
        Ok(p)
    }

    fn build(states: ArrayView2<'_, f64>, comparisons: &[(usize, usize, bool)]) -> Result<Self> {
        let n = states.nrows();
        if n == 0 || states.ncols() == 0 {
            return Err(Error::InvalidInput("no states to fit".into()));
        }
        if states.iter().any(|v| !v.is_finite()) {
            return Err(Error::InvalidInput("a state value is not finite".into()));
        }
        let (unique_rows, map) = merge_duplicates(states);
        let x = Array2::from_shape_fn((unique_rows.len(), states.ncols()), |(i, k)| states[[unique_rows[i], k]]);
        let mut pairs = Vec::with_capacity(comparisons.len());
        for (idx, &(a, b, g)) in comparisons.iter().enumerate() {
            if a >= n || b >= n {
                return Err(Error::InvalidInput(format!("comparison {idx} names state {} of {n}", a.max(b))));
            }
            pairs.push(RowComparison { first: map[a], second: map[b], g });
        }
        if pairs.is_empty() {
            return Err(Error::InvalidInput("no comparisons to fit".into()));
        }
        Ok(Self { x, pairs, dist: Mat::zeros(0, 0) })
    }

    /// As [`PtrProblem::new`], without the `N × N` distance matrix the dense ELBO needs (for
    /// the inducing-point fit, whose memory must stay linear in `N`).
    pub fn without_distances(states: ArrayView2<'_, f64>, comparisons: &[(usize, usize, bool)]) -> Result<Self> {
        Self::build(states, comparisons)
    }

    /// Whether the distance matrix of the dense ELBO is present.
    pub fn has_distances(&self) -> bool {
        self.dist.nrows() == self.x.nrows()
    }

    /// Number of unique states `N`.
    pub fn n(&self) -> usize {
        self.x.nrows()
    }
}

/// The identity of a state row: its bits, with +0.0 and −0.0 one state.
pub(crate) fn state_key(row: ndarray::ArrayView1<'_, f64>) -> Vec<u64> {
    row.iter().map(|v| (v + 0.0).to_bits()).collect()
}

/// Indices of the first occurrence of each distinct row, and each row's unique index.
pub fn merge_duplicates(states: ArrayView2<'_, f64>) -> (Vec<usize>, Vec<usize>) {
    use std::collections::HashMap;
    let mut seen: HashMap<Vec<u64>, usize> = HashMap::new();
    let mut unique = Vec::new();
    let mut map = Vec::with_capacity(states.nrows());
    for (r, row) in states.rows().into_iter().enumerate() {
        let id = *seen.entry(state_key(row)).or_insert_with(|| {
            unique.push(r);
            unique.len() - 1
        });
        map.push(id);
    }
    (unique, map)
}

/// The variational family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Family {
    /// Independent Gaussians over every unconstrained variable (PyMC's `advi`).
    MeanField,
    /// One Gaussian with a dense Cholesky factor over all variables (PyMC's `fullrank_advi`).
    FullRank,
}

/// Layout of the mean-field parameter vector.
#[derive(Debug, Clone, Copy)]
pub(crate) struct MeanFieldLayout {
    pub n: usize,
}

impl MeanFieldLayout {
    pub const M_L: usize = 0;
    pub const W_L: usize = 1;
    pub fn m_s(&self) -> std::ops::Range<usize> {
        2..2 + self.n
    }
    pub fn w_s(&self) -> std::ops::Range<usize> {
        2 + self.n..2 + 2 * self.n
    }
    pub fn mu(&self) -> std::ops::Range<usize> {
        2 + 2 * self.n..2 + 3 * self.n
    }
    pub fn w_r(&self) -> std::ops::Range<usize> {
        2 + 3 * self.n..2 + 4 * self.n
    }
    pub fn len(&self) -> usize {
        2 + 4 * self.n
    }
}

/// Layout of the full-rank parameter vector: mean of `z = (u_l, u_s, r)` (`D = 2N + 1`), then the
/// lower triangle of the Cholesky factor row by row, its diagonal stored as logs.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FullRankLayout {
    pub n: usize,
}

impl FullRankLayout {
    pub fn dim(&self) -> usize {
        2 * self.n + 1
    }
    pub fn len(&self) -> usize {
        let d = self.dim();
        d + d * (d + 1) / 2
    }
    /// Index of `L[i][j]`, `j ≤ i`.
    pub fn l(&self, i: usize, j: usize) -> usize {
        self.dim() + i * (i + 1) / 2 + j
    }
}

/// Expected Gaussian prior term and its gradients for one draw of the hyperparameters.
pub(crate) struct PriorTerm {
    pub value: f64,
    /// ∂/∂μ (or ∂/∂r for a point value of r).
    pub d_mu: Vec<f64>,
    /// ∂/∂s²ᵢ (mean-field only; zeros otherwise).
    pub d_s2: Vec<f64>,
    pub d_ul: f64,
    pub d_us: Vec<f64>,
}

/// The ELBO of a [`PtrProblem`] under given priors, with its gradient.
pub struct PtrElbo<'a> {
    pub(crate) problem: &'a PtrProblem,
    pub(crate) priors: PtrPriors,
    pub(crate) quadrature: GaussHermite,
    /// The comparisons with identical outcomes merged, for the likelihood terms.
    pub(crate) merged: MergedComparisons,
    /// Smaller rules for comparisons of small variance (`(largest variance, rule)`, ascending);
    /// empty: `quadrature` for all ([`PtrElbo::with_adaptive_quadrature`]).
    classes: Vec<(f64, GaussHermite)>,
    /// The `N × N` buffers of [`PtrElbo::prior_term`], allocated on first use and kept.
    work: RefCell<Option<PriorWork>>,
}

/// A problem's comparisons with repeats merged: every distinct (loser, winner) pair of states
/// once, with the number of comparisons that had that outcome. Two comparisons with the same
/// winner and loser have the same likelihood term, so the sum over the distinct ones, each
/// weighted by its count, is the same likelihood; a few demonstrations give many repeats (10
/// comparisons per frame from a 20-frame demonstration are 200 draws of its 190 pairs).
#[derive(Debug, Clone, Default)]
pub(crate) struct MergedComparisons {
    /// The less preferred state of each distinct outcome.
    pub(crate) loser: Vec<usize>,
    /// The preferred state.
    winner: Vec<usize>,
    /// How many comparisons had this outcome.
    count: Vec<f64>,
    /// Comparisons of a state with itself (each contributes `log σ(0)`).
    pub(crate) ties: usize,
}

impl MergedComparisons {
    /// Merges in order of first occurrence (so the sums run in a fixed order).
    fn of(pairs: &[RowComparison]) -> Self {
        use std::collections::HashMap;
        let mut m = Self::default();
        let mut index: HashMap<(usize, usize), usize> = HashMap::with_capacity(pairs.len());
        for p in pairs {
            if p.first == p.second {
                m.ties += 1;
                continue;
            }
            let key = if p.g { (p.first, p.second) } else { (p.second, p.first) };
            let next = m.loser.len();
            let c = *index.entry(key).or_insert(next);
            if c == next {
                m.loser.push(key.0);
                m.winner.push(key.1);
                m.count.push(0.0);
            }
            m.count[c] += 1.0;
        }
        m
    }
}

/// Buffers reused by every [`PtrElbo::prior_term`] call: the covariance, its length-scale
/// derivative, and the factorisation and inverse.
#[derive(Debug)]
struct PriorWork {
    c: Mat<f64>,
    dk: Mat<f64>,
    chol: CholeskyWork,
}

impl<'a> PtrElbo<'a> {
    /// An ELBO with `nodes`-point Gauss–Hermite quadrature for the likelihood.
    pub fn new(problem: &'a PtrProblem, priors: PtrPriors, nodes: usize) -> Self {
        let merged = MergedComparisons::of(&problem.pairs);
        Self {
            problem,
            priors,
            quadrature: GaussHermite::new(nodes),
            merged,
            classes: Vec::new(),
            work: RefCell::new(None),
        }
    }

    /// With `adaptive`, each comparison's expectation takes the smallest rule of
    /// [`crate::quadrature::ADAPTIVE_CLASSES`] its variance allows (never more nodes than this
    /// ELBO's rule); comparisons of larger variance keep this ELBO's rule.
    pub fn with_adaptive_quadrature(mut self, adaptive: bool) -> Self {
        let nodes = self.quadrature.nodes.len();
        self.classes = if adaptive {
            crate::quadrature::ADAPTIVE_CLASSES
                .iter()
                .filter(|(_, n)| *n < nodes)
                .map(|&(v, n)| (v, GaussHermite::new(n)))
                .collect()
        } else {
            Vec::new()
        };
        self
    }

    /// [`GaussHermite::expected_log_sigmoid_batch`] over every comparison, each with the rule
    /// its variance class allows: the comparisons grouped by class (in their order within each
    /// class), integrated class by class, the results written back in place.
    fn expected_log_sigmoid_all(&self, mean: &[f64], var: &[f64], v: &mut [f64], gm: &mut [f64], gv: &mut [f64]) {
        if self.classes.is_empty() {
            self.quadrature.expected_log_sigmoid_batch(mean, var, v, gm, gv);
            return;
        }
        let k = mean.len();
        let class_of = |x: f64| self.classes.iter().position(|(bound, _)| x <= *bound).unwrap_or(self.classes.len());
        let mut order: Vec<Vec<usize>> = vec![Vec::new(); self.classes.len() + 1];
        for c in 0..k {
            order[class_of(var[c])].push(c);
        }
        let (mut m, mut s) = (Vec::with_capacity(k), Vec::with_capacity(k));
        let (mut a, mut b, mut d) = (vec![0.0; k], vec![0.0; k], vec![0.0; k]);
        for (class, members) in order.iter().enumerate() {
            if members.is_empty() {
                continue;
            }
            m.clear();
            s.clear();
            m.extend(members.iter().map(|&c| mean[c]));
            s.extend(members.iter().map(|&c| var[c]));
            let rule = self.classes.get(class).map_or(&self.quadrature, |(_, r)| r);
            let j = members.len();
            rule.expected_log_sigmoid_batch(&m, &s, &mut a[..j], &mut b[..j], &mut d[..j]);
            for (t, &c) in members.iter().enumerate() {
                v[c] = a[t];
                gm[c] = b[t];
                gv[c] = d[t];
            }
        }
    }

    /// `E_{q(r)}[log N(r; 0, K_l + diag(e^{u_s}))]` with `q(r) = N(μ, diag(s2))` (`s2 = None`
    /// gives `log N(μ; 0, C)`), and gradients. `s2` comes with the trace probes of
    /// [`trace_cinv_s_cinv_dk`] (empty: exact).
    pub(crate) fn prior_term(
        &self,
        ul: f64,
        us: &[f64],
        mu: &[f64],
        s2: Option<(&[f64], &[f64])>,
    ) -> Result<PriorTerm> {
        let n = self.problem.n();
        let kernel = Kernel { kind: self.priors.kernel, log_lengthscale: ul, log_variance: 0.0 };
        let dist = &self.problem.dist;
        let mut work = self.work.borrow_mut();
        let PriorWork { c, dk, chol } = work.get_or_insert_with(|| PriorWork {
            c: Mat::zeros(n, n),
            dk: Mat::zeros(n, n),
            chol: CholeskyWork::new(n),
        });
        // Only the lower triangle of C: the factorisation reads nothing else.
        kernel.fill_lower_with_symmetric_grad(dist, c, dk);
        let noise: Vec<f64> = us.iter().map(|u| crate::fastmath::exp(*u)).collect();
        for i in 0..n {
            c[(i, i)] += noise[i];
        }
        if !noise.iter().all(|v| v.is_finite()) || !ul.is_finite() {
            return Err(Error::Diverged("a hyperparameter draw is not finite".into()));
        }
        chol.factor(c, "the PTR prior covariance K + Σ")?;
        let a = chol.solve_vec(mu);
        let quad: f64 = mu.iter().zip(&a).map(|(m, a)| m * a).sum();
        let mut value = -0.5 * quad - 0.5 * chol.log_det() - 0.5 * n as f64 * LN_2PI;
        let cinv = chol.inverse();
        let dk = &*dk;
        let d_mu: Vec<f64> = a.iter().map(|v| -v).collect();
        let mut d_s2 = vec![0.0; n];
        // G = ∂value/∂C = ½(a aᵀ + C⁻¹ S C⁻¹ − C⁻¹); d_ul = Σ G ∘ K', and diag(C⁻¹ S C⁻¹).
        let mut p_diag = vec![0.0; n];
        let s2_only = s2.map(|(s2, _)| s2);
        let mut d_ul = prior_reductions(cinv, dk, &a, s2_only, &mut p_diag);
        if let Some((s2, probes)) = s2 {
            value -= 0.5 * (0..n).map(|i| s2[i] * cinv[(i, i)]).sum::<f64>();
            for i in 0..n {
                d_s2[i] = -0.5 * cinv[(i, i)];
            }
            d_ul += 0.5 * trace_cinv_s_cinv_dk(cinv, dk, s2, probes);
        }
        let d_us: Vec<f64> = (0..n).map(|i| 0.5 * (a[i] * a[i] + p_diag[i] - cinv[(i, i)]) * noise[i]).collect();
        Ok(PriorTerm { value, d_mu, d_s2, d_ul, d_us })
    }

    /// Hyperprior log densities in log space (with Jacobians) and their gradients.
    pub(crate) fn hyperprior(&self, ul: f64, us: &[f64]) -> (f64, f64, Vec<f64>) {
        let (vl, gl) = self.priors.lengthscale.log_density_of_log(ul);
        let mut value = vl;
        let mut g = Vec::with_capacity(us.len());
        if let Prior::HalfCauchy { .. } = self.priors.noise {
            // The paper's noise prior, for every state at once without libm.
            let mut sum = 0.0;
            let density = self.priors.noise.log_density_of_log_fn();
            for &u in us {
                let (v, d) = density(u);
                sum += v;
                g.push(d);
            }
            return (value + sum, gl, g);
        }
        for &u in us {
            let (v, d) = self.priors.noise.log_density_of_log(u);
            value += v;
            g.push(d);
        }
        (value, gl, g)
    }

    /// Expected log likelihood under `q(r) = N(μ, diag(s2))`, with gradients in μ and s2: the
    /// means and variances of every distinct outcome's `r_winner − r_loser` gathered,
    /// integrated in one vectorised batch ([`GaussHermite::expected_log_sigmoid_batch`]), and
    /// scattered back weighted by how many comparisons had that outcome.
    pub(crate) fn expected_likelihood(&self, mu: &[f64], s2: &[f64]) -> (f64, Vec<f64>, Vec<f64>) {
        let n = mu.len();
        let (mut d_mu, mut d_s2) = (vec![0.0; n], vec![0.0; n]);
        let m = &self.merged;
        let k = m.loser.len();
        let mean: Vec<f64> = (0..k).map(|c| mu[m.winner[c]] - mu[m.loser[c]]).collect();
        let var: Vec<f64> = (0..k).map(|c| s2[m.loser[c]] + s2[m.winner[c]]).collect();
        let (mut v, mut gm, mut gv) = (vec![0.0; k], vec![0.0; k], vec![0.0; k]);
        self.expected_log_sigmoid_all(&mean, &var, &mut v, &mut gm, &mut gv);
        let mut value = m.ties as f64 * log_sigmoid(0.0);
        for c in 0..k {
            let (w, l, count) = (m.winner[c], m.loser[c], m.count[c]);
            value += count * v[c];
            d_mu[w] += count * gm[c];
            d_mu[l] -= count * gm[c];
            d_s2[l] += count * gv[c];
            d_s2[w] += count * gv[c];
        }
        (value, d_mu, d_s2)
    }

    /// Log likelihood at a point `r`, with gradient (the logits of the distinct outcomes
    /// gathered, `log σ` and `σ` evaluated in one vectorisable loop, the gradient scattered back
    /// weighted by the outcomes' counts).
    pub(crate) fn likelihood_at(&self, r: &[f64]) -> (f64, Vec<f64>) {
        let m = &self.merged;
        let mut grad = vec![0.0; r.len()];
        let mut d: Vec<f64> = m.loser.iter().zip(&m.winner).map(|(&l, &w)| r[w] - r[l]).collect();
        let mut logs = vec![0.0; d.len()];
        for (v, l) in d.iter_mut().zip(logs.iter_mut()) {
            // log σ(d) and σ(−d) from one exponential.
            let e = crate::fastmath::exp_nonpositive(-v.abs());
            *l = crate::fastmath::log_sigmoid_from(*v, e);
            *v = if *v >= 0.0 { e } else { 1.0 } / (1.0 + e);
        }
        let mut value = m.ties as f64 * log_sigmoid(0.0);
        for c in 0..d.len() {
            let count = m.count[c];
            value += count * logs[c];
            grad[m.winner[c]] += count * d[c];
            grad[m.loser[c]] -= count * d[c];
        }
        (value, grad)
    }

    /// Mean-field ELBO estimate and gradient for the draws `eps` of [`PtrElbo::draw_eps`] (each
    /// `[ε_l, ε_s (N), probes (P·N)]`), averaging over draws. With no probes the gradient is the
    /// exact gradient of the returned value.
    pub fn mean_field(&self, params: &[f64], eps: &[Vec<f64>]) -> Result<(f64, Vec<f64>)> {
        let n = self.problem.n();
        let mu = &params[MeanFieldLayout { n }.mu()];
        let mut grad = vec![0.0; MeanFieldLayout { n }.len()];
        let value = self.mean_field_with(
            params,
            eps,
            &mut grad,
            |s2| self.expected_likelihood(mu, s2),
            |ul, us, s2, e| self.prior_term(ul, us, mu, Some((s2, &e[n + 1..]))),
        )?;
        Ok((value, grad))
    }

    /// The mean-field ELBO around its per-draw terms, shared by the dense and the collapsed
    /// fit: `start(s²)` gives the terms that do not depend on the hyperparameters (value and
    /// gradients in `μ`, `s²`), `draw(ul, us, s², e)` those of one draw `e` of
    /// `(log l, log σ²)`; this adds the hyperprior, chains the hyperparameter gradients to their
    /// variational means and sds, averages over the draws and adds the mean-field entropy.
    /// Writes the dense layout's gradient into `grad[..MeanFieldLayout::len()]` and returns
    /// the value.
    pub(crate) fn mean_field_with(
        &self,
        params: &[f64],
        eps: &[Vec<f64>],
        grad: &mut [f64],
        start: impl FnOnce(&[f64]) -> (f64, Vec<f64>, Vec<f64>),
        mut draw: impl FnMut(f64, &[f64], &[f64], &[f64]) -> Result<PriorTerm>,
    ) -> Result<f64> {
        let n = self.problem.n();
        let lay = MeanFieldLayout { n };
        let w_r = &params[lay.w_r()];
        // The N-length exponentials by the vectorisable `fastmath::exp` (libm's are scalar calls).
        let s2: Vec<f64> = w_r.iter().map(|w| crate::fastmath::exp(2.0 * w)).collect();
        let (mut value, mut d_mu, mut d_s2) = start(&s2);

        let inv = 1.0 / eps.len() as f64;
        let (m_l, w_l) = (params[MeanFieldLayout::M_L], params[MeanFieldLayout::W_L]);
        let m_s = &params[lay.m_s()];
        let sd_s: Vec<f64> = params[lay.w_s()].iter().map(|w| crate::fastmath::exp(*w)).collect();
        for e in eps {
            let ul = m_l + w_l.exp() * e[0];
            let us: Vec<f64> = (0..n).map(|i| m_s[i] + sd_s[i] * e[1 + i]).collect();
            let pt = draw(ul, &us, &s2, e)?;
            let (hv, hl, hs) = self.hyperprior(ul, &us);
            value += inv * (pt.value + hv);
            for i in 0..n {
                d_mu[i] += inv * pt.d_mu[i];
                d_s2[i] += inv * pt.d_s2[i];
            }
            let gul = pt.d_ul + hl;
            grad[MeanFieldLayout::M_L] += inv * gul;
            grad[MeanFieldLayout::W_L] += inv * gul * e[0] * w_l.exp();
            for i in 0..n {
                let gus = pt.d_us[i] + hs[i];
                grad[lay.m_s().start + i] += inv * gus;
                grad[lay.w_s().start + i] += inv * gus * e[1 + i] * sd_s[i];
            }
        }
        // Entropy of the mean-field Gaussian: Σ log s + (D/2)(1 + log 2π).
        let dim = 2 * n + 1;
        value +=
            w_l + params[lay.w_s()].iter().sum::<f64>() + w_r.iter().sum::<f64>() + 0.5 * dim as f64 * (1.0 + LN_2PI);
        grad[MeanFieldLayout::W_L] += 1.0;
        for i in 0..n {
            grad[lay.w_s().start + i] += 1.0;
            grad[lay.mu().start + i] = d_mu[i];
            grad[lay.w_r().start + i] = d_s2[i] * 2.0 * s2[i] + 1.0;
        }
        Ok(value)
    }

    /// Full-rank ELBO estimate and gradient for standard-normal draws `eps` (each of length
    /// `2N + 1`), averaging over draws.
    pub fn full_rank(&self, params: &[f64], eps: &[Vec<f64>]) -> Result<(f64, Vec<f64>)> {
        let n = self.problem.n();
        let lay = FullRankLayout { n };
        let d = lay.dim();
        let mut grad = vec![0.0; lay.len()];
        let lij = |i: usize, j: usize| {
            let v = params[lay.l(i, j)];
            if i == j { v.exp() } else { v }
        };
        let inv = 1.0 / eps.len() as f64;
        let mut value = 0.0;
        for e in eps {
            let z: Vec<f64> = (0..d).map(|i| params[i] + (0..=i).map(|j| lij(i, j) * e[j]).sum::<f64>()).collect();
            let (ul, us, r) = (z[0], &z[1..=n], &z[n + 1..]);
            let pt = self.prior_term(ul, us, r, None)?;
            let (hv, hl, hs) = self.hyperprior(ul, us);
            let (lv, lg) = self.likelihood_at(r);
            value += inv * (pt.value + hv + lv);
            let mut gz = vec![0.0; d];
            gz[0] = pt.d_ul + hl;
            for i in 0..n {
                gz[1 + i] = pt.d_us[i] + hs[i];
                gz[n + 1 + i] = pt.d_mu[i] + lg[i];
            }
            for i in 0..d {
                grad[i] += inv * gz[i];
                for j in 0..i {
                    grad[lay.l(i, j)] += inv * gz[i] * e[j];
                }
                grad[lay.l(i, i)] += inv * gz[i] * e[i] * lij(i, i);
            }
        }
        for i in 0..d {
            value += params[lay.l(i, i)];
            grad[lay.l(i, i)] += 1.0;
        }
        value += 0.5 * d as f64 * (1.0 + LN_2PI);
        Ok((value, grad))
    }

    /// Draws the noise one step needs: per sample, standard normals for the sampled block
    /// (mean-field: `N + 1` hyperparameters; full-rank: all `2N + 1` coordinates) and, for the
    /// mean-field family, `probes × N` Rademacher signs for [`trace_cinv_s_cinv_dk`].
    pub fn draw_eps(&self, family: Family, samples: usize, probes: usize, rng: &mut dyn Rng) -> Vec<Vec<f64>> {
        let n = self.problem.n();
        let (normals, signs) = match family {
            Family::MeanField => (n + 1, probes * n),
            Family::FullRank => (2 * n + 1, 0),
        };
        (0..samples)
            .map(|_| {
                let mut e: Vec<f64> = (0..normals).map(|_| StandardNormal.sample(&mut *rng)).collect();
                e.extend((0..signs).map(|_| if rng.random_bool(0.5) { 1.0 } else { -1.0 }));
                e
            })
            .collect()
    }
}

/// The `N²` reductions of [`PtrElbo::prior_term`]: returns `½ Σᵢⱼ (aᵢaⱼ − C⁻¹ᵢⱼ) K'ᵢⱼ` and, with
/// `s2`, writes `diag(C⁻¹ S C⁻¹)` into `p_diag`. Each sum runs in four interleaved partial sums
/// (fixed in the code, so every machine adds in the same order), which lets the compiler use
/// vector registers — a single running sum is a chain of dependent scalar additions — and the
/// loops are compiled for AVX2 where the CPU has it (no fused multiply-adds: the same bits).
fn prior_reductions(cinv: &Mat<f64>, dk: &Mat<f64>, a: &[f64], s2: Option<&[f64]>, p_diag: &mut [f64]) -> f64 {
    #[inline(always)]
    fn body(cinv: &Mat<f64>, dk: &Mat<f64>, a: &[f64], s2: Option<&[f64]>, p_diag: &mut [f64]) -> f64 {
        let n = a.len();
        let mut d_ul = 0.0;
        for j in 0..n {
            let (cinv_j, dk_j) = (&cinv.col_as_slice(j)[..n], &dk.col_as_slice(j)[..n]);
            d_ul += 0.5 * (a[j] * dot4(a, dk_j) - dot4(cinv_j, dk_j));
            if let Some(s2) = s2 {
                // diag(C⁻¹ S C⁻¹), down column j (C⁻¹ is symmetric; columns are contiguous).
                p_diag[j] = dot4_sq(cinv_j, &s2[..n]);
            }
        }
        d_ul
    }
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        #[target_feature(enable = "avx2")]
        fn with_avx2(cinv: &Mat<f64>, dk: &Mat<f64>, a: &[f64], s2: Option<&[f64]>, p_diag: &mut [f64]) -> f64 {
            body(cinv, dk, a, s2, p_diag)
        }
        // SAFETY: AVX2 was detected just above; the body is safe code.
        #[allow(unsafe_code)]
        return unsafe { with_avx2(cinv, dk, a, s2, p_diag) };
    }
    body(cinv, dk, a, s2, p_diag)
}

/// `Σ xᵢ yᵢ` in four partial sums (lanes `i mod 4`), added pairwise at the end.
#[inline(always)]
fn dot4(x: &[f64], y: &[f64]) -> f64 {
    sum4(x, y, |a, b| a * b)
}

/// `Σ xᵢ² yᵢ`, as [`dot4`].
#[inline(always)]
fn dot4_sq(x: &[f64], y: &[f64]) -> f64 {
    sum4(x, y, |a, b| a * a * b)
}

/// `Σ term(xᵢ, yᵢ)` in four partial sums (lanes `i mod 4`), added pairwise at the end.
#[inline(always)]
fn sum4(x: &[f64], y: &[f64], term: impl Fn(f64, f64) -> f64) -> f64 {
    let n = x.len().min(y.len());
    let (x, y) = (&x[..n], &y[..n]);
    let mut acc = [0.0; 4];
    let mut xc = x.chunks_exact(4);
    let mut yc = y.chunks_exact(4);
    for (xs, ys) in (&mut xc).zip(&mut yc) {
        for l in 0..4 {
            acc[l] += term(xs[l], ys[l]);
        }
    }
    for (l, (xv, yv)) in xc.remainder().iter().zip(yc.remainder()).enumerate() {
        acc[l] += term(*xv, *yv);
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

/// `tr(C⁻¹ S C⁻¹ K')`, the length-scale derivative of the mean-field term `tr(C⁻¹S)`.
///
/// Exactly it costs a dense `N × N × N` product, twice the Cholesky and the inverse together, so
/// with `probes` (Rademacher sign vectors `z`, `P × N` of them, concatenated) it is estimated by
/// Hutchinson's trace estimator `(1/P) Σ yᵀ K' y` with `y = C⁻¹ S^{1/2} z`, at `4 N² P` flops. The
/// estimate is unbiased, and it only enters the gradient of `log l`, which the hyperparameter draws
/// already make stochastic. With no probes the trace is exact.
pub(crate) fn trace_cinv_s_cinv_dk(cinv: &Mat<f64>, dk: &Mat<f64>, s2: &[f64], probes: &[f64]) -> f64 {
    let n = s2.len();
    let sd: Vec<f64> = s2.iter().map(|v| v.sqrt()).collect();
    if probes.is_empty() {
        // Σ_ij (W Wᵀ)_ij K'_ij with W = C⁻¹ S^{1/2}.
        let w = Mat::from_fn(n, n, |i, k| cinv[(i, k)] * sd[k]);
        let kw = dk * &w;
        return (0..n).flat_map(|k| (0..n).map(move |i| (i, k))).map(|(i, k)| w[(i, k)] * kw[(i, k)]).sum();
    }
    let p = probes.len() / n;
    let z = Mat::from_fn(n, p, |i, k| probes[k * n + i] * sd[i]);
    let y = cinv * &z;
    let ky = dk * &y;
    let mut tr = 0.0;
    for k in 0..p {
        for i in 0..n {
            tr += y[(i, k)] * ky[(i, k)];
        }
    }
    tr / p as f64
}

/// Convenience: the vector `x` as an ndarray.
pub(crate) fn arr(x: &[f64]) -> Array1<f64> {
    Array1::from(x.to_vec())
}
