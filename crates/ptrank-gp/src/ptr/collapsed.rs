//! Collapsed inducing-point GP-PTR: the dense fit's mean-field family over the rewards, with
//! the prior's `N × N` covariance replaced by inducing points — memory `O(N·M)`, a step
//! `O(N·M² + P·M)`.
//!
//! # Why
//! The stochastic inducing fit ([`super::inducing`]) splits each reward `rᵢ = fᵢ + εᵢ` into a
//! GP part and an offset with a factorised `q(v) q(ε)`. The data pin the sum, so the exact
//! posterior of the two parts is anti-correlated, and that family pays for it in every state:
//! at N = 2000 its ELBO stays 4.5–5.6 % below the dense fit's whatever M (docs/PERFORMANCE.md).
//! This family keeps the dense fit's `q(r)` and gives the parts the prior's own conditional
//! instead, which costs nothing in the bound.
//!
//! # The bound
//! Write `f = A v + g` with whitened inducing values `v ~ N(0, I)`, `A = K_nz L_z⁻ᵀ`
//! (`L_z L_zᵀ = K_zz`) and the Nyström residual `g ~ N(0, K − Q)`, `Q = A Aᵀ`, independent of
//! `v`. Let `r̃ = A v + ε`, so `r = r̃ + g` and `r̃ ~ N(0, Q + Σ)`. The family is
//!
//! ```text
//! q(v, ε, g | l) = q(r̃ | l) · p(v, ε | r̃) · p(g),     q(r̃ | l) = N(μ, S + A Ψ Aᵀ)
//! ```
//!
//! with `S = diag(s²)`, `Ψ = L_Ψ L_Ψᵀ` (`M × M`, `L_Ψ` lower triangular) and the dense fit's
//! mean-field `q(log l) q(log σ²)`. Both conditionals are the prior's, so the KL to the prior
//! is exactly `KL(q(r̃) ‖ N(0, Q + Σ))` — no price for splitting `r̃` into `A v` and `ε` — and
//! each comparison sees `r_j − r_i ~ N(μ_j − μ_i, s²_i + s²_j + ‖L_Ψᵀ(aⱼ − aᵢ)‖² + ρᵢⱼ)` with
//! the residual's `ρᵢⱼ = (K − Q)ᵢᵢ + (K − Q)ⱼⱼ − 2(K − Q)ᵢⱼ = 2 − 2kᵢⱼ − ‖aᵢ − aⱼ‖²` (unit
//! amplitude, `aᵢ` the rows of `A`). A valid ELBO of the paper's model for any inducing inputs.
//! The `A Ψ Aᵀ` part holds the correlations along the inducing directions, where the prior
//! `Q + Σ` has them and a diagonal `S` cannot (it is the stochastic fit's `q(v)` covariance
//! `S_v S_vᵀ` seen through `A`); it depends on `l` through `A`, so its entropy is taken per draw.
//! At `M = N` with the inducing inputs at the states, `Q = K`, `ρ = 0`, and with `Ψ = 0` it
//! **is** the dense mean-field ELBO (tested to 1e-7): what is left at `M < N` is the residual
//! held at its prior.
//!
//! # Computing it
//! With `D = Σ⁻¹`, `B = I + Aᵀ D A` (`M × M`, `L_B L_Bᵀ = B`) and `V = L_B⁻¹ Aᵀ D` (`M × N`),
//! Woodbury gives `C⁻¹ = D − Vᵀ V` and `log |C| = log |B| + Σ log σ²ᵢ`, so every term of the
//! dense prior term — `μᵀ C⁻¹ μ`, `tr(C⁻¹ S)`, `diag C⁻¹`, `diag(C⁻¹ S C⁻¹)` — is a handful of
//! `M × N` products; `tr(Ψ Aᵀ C⁻¹ A) = tr Ψ − tr(Ψ B⁻¹)`, and the entropy's
//! `log |S + A Ψ Aᵀ| = Σ log s²ᵢ + log |I + L_Ψᵀ Aᵀ S⁻¹ A L_Ψ|`. The length-scale gradient goes
//! through `A`: `dAᵀ = L_z⁻¹ dK_zn − Φ(P) Aᵀ` with `P = L_z⁻¹ dK_zz L_z⁻ᵀ` and `Φ` its lower
//! triangle with half the diagonal (the Cholesky factor's derivative). Everything is analytic
//! (checked against finite differences in the tests). The estimator is the dense one: one
//! reparameterised draw of the hyperparameters per step, the rewards integrated in closed form
//! and by Gauss–Hermite quadrature, Adam on every parameter with every comparison, and the
//! dense fit's convergence rule on the ELBO estimates. A step costs about twenty `M × N × M`
//! products, `O(N·M² + P·M)`; memory about twenty `M × N` matrices (N = 2000, M = 256: 85 MiB).

use faer::Mat;
use ndarray::{Array1, Array2};
use ptrank_core::Observer;
use rand::Rng;

use super::fit::{Schedule, damped_newton_step, initial_params, stochastic_ascent};
use super::inducing::{InducingConfig, InducingPosterior, StateOffsets, kmeans_inducing};
use super::model::{Family, MeanFieldLayout, PriorTerm, PtrElbo, PtrPriors, PtrProblem};
use crate::kernel::Kernel;
use crate::linalg::Cholesky;
use crate::optim::OptimizerKind;
use crate::quadrature::{GaussHermite, log_sigmoid};
use crate::{Error, Result};

const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// About this many `M × N` matrices are live in one step (85 MiB measured at N = 2000,
/// M = 256: 20 × 4 MB and the rest).
const LIVE_MATRICES: usize = 20;

/// Fixed hyperparameter draws of the convergence check (each one more evaluation per window).
const CHECK_DRAWS: usize = 8;

/// The collapsed ELBO of a [`PtrProblem`] with inducing inputs `z`, in the dense mean-field
/// layout (`[m_l, w_l, m_s (N), w_s (N), μ (N), w_r (N)]`) and with the dense fit's draws
/// ([`PtrElbo::draw_eps`] without probes).
pub struct CollapsedElbo<'a> {
    problem: &'a PtrProblem,
    priors: PtrPriors,
    /// Inducing inputs, `M × d`.
    z: Array2<f64>,
    jitter: f64,
    quadrature: GaussHermite,
    /// Distances from every inducing input to every state, `M × N` column-major (state `j`'s
    /// `M` distances contiguous at `j·M`).
    dist_zn: Vec<f64>,
    /// Distances between the inducing inputs, `M × M` column-major.
    dist_zz: Vec<f64>,
    /// Comparisons between different states: `(first, second, sign)`, and their distances.
    pairs: Vec<(usize, usize, f64)>,
    pair_dist: Vec<f64>,
    /// Comparisons of a state with itself (each adds `log σ(0)`).
    self_pairs: usize,
    /// The hyperprior terms, shared with the dense fit.
    dense: PtrElbo<'a>,
}

/// `A = K_nz L_z⁻ᵀ` as `Aᵀ` (`M × N`) and its length-scale derivative.
struct Projection {
    at: Mat<f64>,
    d_at: Mat<f64>,
}

/// The parameter layout: the dense mean-field one, then `L_Ψ`'s lower triangle by rows.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CollapsedLayout {
    pub n: usize,
    pub m: usize,
}

impl CollapsedLayout {
    fn dense(&self) -> MeanFieldLayout {
        MeanFieldLayout { n: self.n }
    }
    /// Index of `L_Ψ[i][j]`, `j ≤ i`.
    pub fn psi(&self, i: usize, j: usize) -> usize {
        self.dense().len() + i * (i + 1) / 2 + j
    }
    pub fn len(&self) -> usize {
        self.dense().len() + self.m * (self.m + 1) / 2
    }
}

/// Where `L_Ψ` starts: `0.3·I` (a fifth of the prior's variance along each inducing direction
/// on top of the mean-field part; at exactly 0 its gradient vanishes).
const PSI_START: f64 = 0.3;

fn row_dist(a: ndarray::ArrayView1<'_, f64>, b: ndarray::ArrayView1<'_, f64>) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

/// `Σ_{ij} x_ij y_ij`.
fn frobenius(x: &Mat<f64>, y: &Mat<f64>) -> f64 {
    let mut acc = 0.0;
    for j in 0..x.ncols() {
        let (cx, cy) = (x.col(j), y.col(j));
        for i in 0..x.nrows() {
            acc += cx[i] * cy[i];
        }
    }
    acc
}

/// The squared norm of every column.
fn col_norms2(x: &Mat<f64>) -> Vec<f64> {
    (0..x.ncols()).map(|j| x.col(j).iter().map(|v| v * v).sum()).collect()
}

/// `x · diag(w)`.
fn scale_cols(x: &Mat<f64>, w: impl Fn(usize) -> f64) -> Mat<f64> {
    Mat::from_fn(x.nrows(), x.ncols(), |i, j| x[(i, j)] * w(j))
}

/// `structure` of `dst = l · r` (a lower or rectangular destination, a triangular or full `l`).
fn structured_product(
    dst: faer::linalg::matmul::triangular::BlockStructure,
    l: faer::MatRef<'_, f64>,
    l_structure: faer::linalg::matmul::triangular::BlockStructure,
    r: faer::MatRef<'_, f64>,
) -> Mat<f64> {
    use faer::linalg::matmul::triangular::{BlockStructure, matmul};
    let mut out = Mat::zeros(l.nrows(), r.ncols());
    matmul(
        out.as_mut(),
        dst,
        faer::Accum::Replace,
        l,
        l_structure,
        r,
        BlockStructure::Rectangular,
        1.0,
        faer::Par::Seq,
    );
    out
}

/// The lower triangle of `x yᵀ` (half a product; the upper triangle is zero), for products
/// known to be symmetric.
fn symmetric_lower(x: &Mat<f64>, y: &Mat<f64>) -> Mat<f64> {
    use faer::linalg::matmul::triangular::BlockStructure;
    structured_product(BlockStructure::TriangularLower, x.as_ref(), BlockStructure::Rectangular, y.transpose())
}

/// `x yᵀ` for a product known to be symmetric: its lower triangle computed and mirrored.
fn symmetric(x: &Mat<f64>, y: &Mat<f64>) -> Mat<f64> {
    let mut g = symmetric_lower(x, y);
    for j in 0..g.ncols() {
        for i in 0..j {
            g[(i, j)] = g[(j, i)];
        }
    }
    g
}

/// `L x` for a lower-triangular `L` (half a product).
fn lower_times(l: faer::MatRef<'_, f64>, x: &Mat<f64>) -> Mat<f64> {
    use faer::linalg::matmul::triangular::BlockStructure;
    structured_product(BlockStructure::Rectangular, l, BlockStructure::TriangularLower, x.as_ref())
}

/// `Lᵀ x` for a lower-triangular `L` (half a product).
fn lower_transpose_times(l: &Mat<f64>, x: &Mat<f64>) -> Mat<f64> {
    use faer::linalg::matmul::triangular::BlockStructure;
    structured_product(BlockStructure::Rectangular, l.transpose(), BlockStructure::TriangularUpper, x.as_ref())
}

/// `I + x xᵀ` for the columns of `x`, factorised (the factorisation reads the lower triangle).
fn identity_plus_gram(x: &Mat<f64>, what: &'static str) -> Result<Cholesky> {
    let mut b = symmetric_lower(x, x);
    for i in 0..b.nrows() {
        b[(i, i)] += 1.0;
    }
    Cholesky::new(&b, what)
}

/// For `Aᵀ` and `D = Σ⁻¹`: `L_B` of `B = I + Aᵀ D A`, `V = L_B⁻¹ Aᵀ D` (so `C⁻¹ = D − Vᵀ V`)
/// and `H = L_B⁻ᵀ V = B⁻¹ Aᵀ D`.
fn woodbury(at: &Mat<f64>, d: &[f64]) -> Result<(Cholesky, Mat<f64>, Mat<f64>)> {
    let lb = identity_plus_gram(&scale_cols(at, |j| d[j].sqrt()), "the collapsed inducing matrix I + Aᵀ Σ⁻¹ A")?;
    let v = lb.solve_lower(&scale_cols(at, |j| d[j]));
    let mut h = v.clone();
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(lb.l().transpose(), h.as_mut(), faer::Par::Seq);
    Ok((lb, v, h))
}

impl<'a> CollapsedElbo<'a> {
    /// An ELBO with inducing inputs `z` (`M × d`), `nodes`-point quadrature and `jitter` on
    /// `K_zz`'s diagonal.
    pub fn new(problem: &'a PtrProblem, priors: PtrPriors, z: Array2<f64>, nodes: usize, jitter: f64) -> Self {
        let (m, n) = (z.nrows(), problem.n());
        let x = &problem.x;
        let mut dist_zn = vec![0.0; m * n];
        for j in 0..n {
            for k in 0..m {
                dist_zn[j * m + k] = row_dist(z.row(k), x.row(j));
            }
        }
        let mut dist_zz = vec![0.0; m * m];
        for j in 0..m {
            for k in 0..m {
                dist_zz[j * m + k] = row_dist(z.row(k), z.row(j));
            }
        }
        let mut pairs = Vec::with_capacity(problem.pairs.len());
        let mut pair_dist = Vec::with_capacity(problem.pairs.len());
        let mut self_pairs = 0;
        for p in &problem.pairs {
            if p.first == p.second {
                self_pairs += 1;
            } else {
                pairs.push((p.first, p.second, p.sign()));
                pair_dist.push(row_dist(x.row(p.first), x.row(p.second)));
            }
        }
        Self {
            problem,
            priors,
            z,
            jitter,
            quadrature: GaussHermite::new(nodes),
            dist_zn,
            dist_zz,
            pairs,
            pair_dist,
            self_pairs,
            dense: PtrElbo::new(problem, priors, nodes),
        }
    }

    pub(crate) fn layout(&self) -> CollapsedLayout {
        CollapsedLayout { n: self.problem.n(), m: self.z.nrows() }
    }

    /// Number of parameters: the dense mean-field layout's, then `L_Ψ`.
    pub fn len(&self) -> usize {
        self.layout().len()
    }

    /// Whether there are no parameters (never).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The inducing inputs.
    pub fn inducing_inputs(&self) -> &Array2<f64> {
        &self.z
    }

    /// The starting parameters: the dense fit's cold start, `L_Ψ = 0.3·I`.
    pub fn initial(&self, priors: &PtrPriors) -> Vec<f64> {
        let lay = self.layout();
        let mut p = initial_params(Family::MeanField, lay.n, priors);
        p.resize(lay.len(), 0.0);
        for i in 0..lay.m {
            p[lay.psi(i, i)] = PSI_START;
        }
        p
    }

    /// Draws for [`CollapsedElbo::mean_field`]: per sample `[ε_l, ε_s (N)]`.
    pub fn draw_eps(&self, samples: usize, rng: &mut dyn Rng) -> Vec<Vec<f64>> {
        self.dense.draw_eps(Family::MeanField, samples, 0, rng)
    }

    fn kernel(&self, ul: f64) -> Kernel {
        Kernel { kind: self.priors.kernel, log_lengthscale: ul, log_variance: 0.0 }
    }

    /// `L_z` (with jitter) at length scale `e^{ul}`, and `K_zz`'s derivative.
    fn kzz(&self, ul: f64) -> Result<(Cholesky, Mat<f64>)> {
        let m = self.z.nrows();
        let (mut k, mut dk) = (vec![0.0; m * m], vec![0.0; m * m]);
        self.kernel(ul).eval_with_grad_many(&self.dist_zz, &mut k, &mut dk);
        let kzz = Mat::from_fn(m, m, |i, j| k[j * m + i] + if i == j { self.jitter } else { 0.0 });
        let dkzz = Mat::from_fn(m, m, |i, j| dk[j * m + i]);
        Ok((Cholesky::new(&kzz, "the inducing covariance K_zz")?, dkzz))
    }

    /// `Aᵀ = L_z⁻¹ K_zn` and `dAᵀ/d log l = L_z⁻¹ dK_zn − Φ(L_z⁻¹ dK_zz L_z⁻ᵀ) Aᵀ`.
    fn projection(&self, ul: f64) -> Result<Projection> {
        let (m, n) = (self.z.nrows(), self.problem.n());
        let (lz, dkzz) = self.kzz(ul)?;
        let (mut k, mut dk) = (vec![0.0; m * n], vec![0.0; m * n]);
        self.kernel(ul).eval_with_grad_many(&self.dist_zn, &mut k, &mut dk);
        let kzn = Mat::from_fn(m, n, |i, j| k[j * m + i]);
        let dkzn = Mat::from_fn(m, n, |i, j| dk[j * m + i]);
        let at = lz.solve_lower(&kzn);
        // P = L⁻¹ dK L⁻ᵀ = L⁻¹ (L⁻¹ dK)ᵀ (dK symmetric); Φ(P): lower triangle, half diagonal.
        let x1 = lz.solve_lower(&dkzz);
        let p = lz.solve_lower(&x1.transpose().to_owned());
        let phi = Mat::from_fn(m, m, |i, j| match i.cmp(&j) {
            std::cmp::Ordering::Greater => p[(i, j)],
            std::cmp::Ordering::Equal => 0.5 * p[(i, i)],
            std::cmp::Ordering::Less => 0.0,
        });
        let d_at = lz.solve_lower(&dkzn) - lower_times(phi.as_ref(), &at);
        Ok(Projection { at, d_at })
    }

    /// `L_Ψ` as a dense lower-triangular matrix.
    fn lpsi(&self, params: &[f64]) -> Mat<f64> {
        let lay = self.layout();
        Mat::from_fn(lay.m, lay.m, |i, j| if j <= i { params[lay.psi(i, j)] } else { 0.0 })
    }

    /// For one draw `(ul, us)` of the hyperparameters: the prior term
    /// `E_q[log N(r̃; 0, Q + Σ)]`, the `A Ψ Aᵀ` part of `q(r̃)`'s entropy (`½ log |J|`,
    /// `J = I + L_Ψᵀ Aᵀ S⁻¹ A L_Ψ`; the mean-field part `Σ log sᵢ` does not depend on the draw)
    /// and the likelihood with the residual, with their gradients.
    /// Returns the terms in the dense prior term's shape and `∂/∂L_Ψ` (full `M × M`; only its
    /// lower triangle is a parameter).
    fn draw_terms(
        &self,
        ul: f64,
        us: &[f64],
        mu: &[f64],
        s2: &[f64],
        lpsi: &Mat<f64>,
    ) -> Result<(PriorTerm, Mat<f64>)> {
        let n = self.problem.n();
        let m = self.z.nrows();
        if !ul.is_finite() || !us.iter().all(|u| u.is_finite()) {
            return Err(Error::Diverged("a hyperparameter draw is not finite".into()));
        }
        let Projection { at, d_at } = self.projection(ul)?;
        let sigma2: Vec<f64> = us.iter().map(|u| crate::fastmath::exp(*u)).collect();
        let d: Vec<f64> = us.iter().map(|u| crate::fastmath::exp(-u)).collect();
        if !sigma2.iter().chain(&d).all(|v| v.is_finite() && *v > 0.0) {
            return Err(Error::Diverged("a noise draw is not finite".into()));
        }
        let (lb, v, h) = woodbury(&at, &d)?;

        // The mean-field part, as the dense prior term: a = C⁻¹ μ = D μ − Vᵀ (V μ).
        let mu_col = Mat::from_fn(n, 1, |i, _| mu[i]);
        let vt_vmu = v.transpose() * (&v * &mu_col);
        let a: Vec<f64> = (0..n).map(|i| d[i] * mu[i] - vt_vmu[(i, 0)]).collect();
        let vn = col_norms2(&v);
        let cdiag: Vec<f64> = (0..n).map(|i| d[i] - vn[i]).collect();
        // diag(C⁻¹ S C⁻¹)ᵢ = dᵢ² sᵢ² − 2 dᵢ sᵢ² ‖Vᵢ‖² + Vᵢᵀ (V S Vᵀ) Vᵢ.
        let vs = scale_cols(&v, |j| s2[j].sqrt());
        let rv = symmetric(&vs, &vs) * &v;
        let csc: Vec<f64> = (0..n)
            .map(|i| {
                let quad: f64 = v.col(i).iter().zip(rv.col(i).iter()).map(|(x, y)| x * y).sum();
                d[i] * d[i] * s2[i] - 2.0 * d[i] * s2[i] * vn[i] + quad
            })
            .collect();
        let quad: f64 = mu.iter().zip(&a).map(|(x, y)| x * y).sum();
        let trace: f64 = s2.iter().zip(&cdiag).map(|(x, y)| x * y).sum();
        let log_det = lb.log_det() + us.iter().sum::<f64>();
        let mut value = -0.5 * (quad + trace + log_det + n as f64 * LN_2PI);
        let mut d_mu: Vec<f64> = a.iter().map(|x| -x).collect();
        let mut d_s2: Vec<f64> = cdiag.iter().map(|c| -0.5 * c).collect();
        let mut d_us: Vec<f64> = (0..n).map(|i| 0.5 * (a[i] * a[i] + csc[i] - cdiag[i]) * sigma2[i]).collect();
        // ∂/∂Aᵀ of that part: (Aᵀa) aᵀ + (H S) D − ((H S) Vᵀ) V − H, then ⟨·, dAᵀ⟩.
        let at_a = &at * Mat::from_fn(n, 1, |i, _| a[i]);
        let hs = scale_cols(&h, |j| s2[j]);
        // (H S Vᵀ) V = L_B⁻ᵀ (V S Vᵀ V), H = L_B⁻ᵀ V.
        let mut hsvv = rv.clone();
        faer::linalg::triangular_solve::solve_upper_triangular_in_place(
            lb.l().transpose(),
            hsvv.as_mut(),
            faer::Par::Seq,
        );
        let mut d_ul = 0.0;
        for j in 0..n {
            let (ch, chs, chv, cd) = (h.col(j), hs.col(j), hsvv.col(j), d_at.col(j));
            for k in 0..m {
                d_ul += (at_a[(k, 0)] * a[j] + chs[k] * d[j] - chv[k] - ch[k]) * cd[k];
            }
        }

        // The A Ψ Aᵀ part of the prior term: −½ tr(Ψ Aᵀ C⁻¹ A) = −½ tr Ψ + ½ tr(Ψ B⁻¹).
        let binv = lb.inverse();
        let binv_l = &binv * lpsi;
        let tr_psi = frobenius(lpsi, lpsi);
        let tr_psi_binv = frobenius(lpsi, &binv_l);
        value += -0.5 * (tr_psi - tr_psi_binv);
        let mut d_lpsi = &binv_l - lpsi;
        // d/dusᵢ: ½ dᵢ ‖L_Ψᵀ B⁻¹ Aᵀ eᵢ‖² = ½ σ²ᵢ ‖(L_Ψᵀ H)ᵢ‖²; d/dAᵀ: −B⁻¹ Ψ H.
        let k1 = lower_transpose_times(lpsi, &h);
        for (i, k) in col_norms2(&k1).into_iter().enumerate() {
            d_us[i] += 0.5 * sigma2[i] * k;
        }
        d_ul -= frobenius(&(&binv_l * &k1), &d_at);

        // The entropy's ½ log |J|, J = I + L_Ψᵀ F L_Ψ, F = Aᵀ S⁻¹ A.
        let g = lower_transpose_times(lpsi, &at);
        let lj = identity_plus_gram(
            &scale_cols(&g, |j| 1.0 / s2[j].sqrt()),
            "the collapsed posterior's I + L_Ψᵀ Aᵀ S⁻¹ A L_Ψ",
        )?;
        value += 0.5 * lj.log_det();
        let ts = scale_cols(&at, |j| 1.0 / s2[j].sqrt());
        let f = symmetric(&ts, &ts);
        let jinv = lj.inverse();
        d_lpsi += &f * lpsi * &jinv;
        let ljg = lj.solve_lower(&g);
        for (i, q) in col_norms2(&ljg).into_iter().enumerate() {
            d_s2[i] -= 0.5 * q / (s2[i] * s2[i]);
        }
        let p1 = lpsi * &jinv * lpsi.transpose();
        d_ul += frobenius(&scale_cols(&(&p1 * &at), |j| 1.0 / s2[j]), &d_at);

        // The likelihood: each comparison's variance sᵢ² + sⱼ² + ‖L_Ψᵀ(aⱼ − aᵢ)‖² + ρᵢⱼ.
        let dg = lower_transpose_times(lpsi, &d_at);
        let kernel = self.kernel(ul);
        let np = self.pairs.len();
        let (mut kp, mut dkp) = (vec![0.0; np], vec![0.0; np]);
        kernel.eval_with_grad_many(&self.pair_dist, &mut kp, &mut dkp);
        let (mut mean, mut var, mut d_var) = (Vec::with_capacity(np), Vec::with_capacity(np), Vec::with_capacity(np));
        for (c, &(i, j, sign)) in self.pairs.iter().enumerate() {
            let (mut dd, mut ddl, mut gg, mut ggl) = (0.0, 0.0, 0.0, 0.0);
            let (ti, tj, dti, dtj) = (at.col(i), at.col(j), d_at.col(i), d_at.col(j));
            let (gi, gj, dgi, dgj) = (g.col(i), g.col(j), dg.col(i), dg.col(j));
            for k in 0..m {
                let delta = tj[k] - ti[k];
                dd += delta * delta;
                ddl += delta * (dtj[k] - dti[k]);
                let gamma = gj[k] - gi[k];
                gg += gamma * gamma;
                ggl += gamma * (dgj[k] - dgi[k]);
            }
            let rho = 2.0 - 2.0 * kp[c] - dd;
            mean.push(sign * (mu[j] - mu[i]));
            let (rho, d_rho) = if rho > 0.0 { (rho, -2.0 * dkp[c] - 2.0 * ddl) } else { (0.0, 0.0) };
            var.push(s2[i] + s2[j] + gg + rho);
            d_var.push(d_rho + 2.0 * ggl);
        }
        let (mut lv, mut gm, mut gv) = (vec![0.0; np], vec![0.0; np], vec![0.0; np]);
        self.quadrature.expected_log_sigmoid_batch(&mean, &var, &mut lv, &mut gm, &mut gv);
        value += lv.iter().sum::<f64>() + self.self_pairs as f64 * log_sigmoid(0.0);
        // ∂/∂L_Ψ of Σ_c gv_c ‖L_Ψᵀ δ_c‖² = 2 (Σ_c gv_c δ_c δ_cᵀ) L_Ψ, the sum as (Aᵀ Λ) A with
        // Λ the comparisons' weighted graph Laplacian.
        let mut y = Mat::<f64>::zeros(m, n);
        for (c, &(i, j, sign)) in self.pairs.iter().enumerate() {
            d_mu[j] += sign * gm[c];
            d_mu[i] -= sign * gm[c];
            d_s2[i] += gv[c];
            d_s2[j] += gv[c];
            d_ul += gv[c] * d_var[c];
            for k in 0..m {
                let delta = gv[c] * (at[(k, j)] - at[(k, i)]);
                y[(k, j)] += delta;
                y[(k, i)] -= delta;
            }
        }
        d_lpsi += symmetric(&y, &at) * lpsi * 2.0;
        Ok((PriorTerm { value, d_mu, d_s2, d_ul, d_us }, d_lpsi))
    }

    /// ELBO estimate and gradient at `params` ([`CollapsedElbo::len`] of them: the dense
    /// mean-field layout, then `L_Ψ`) for the draws `eps` ([`CollapsedElbo::draw_eps`]),
    /// averaged over draws. The gradient is the exact gradient of the returned value.
    pub fn mean_field(&self, params: &[f64], eps: &[Vec<f64>]) -> Result<(f64, Vec<f64>)> {
        let cl = self.layout();
        let n = cl.n;
        let lay = cl.dense();
        if params.len() != cl.len() || eps.iter().any(|e| e.len() < n + 1) {
            return Err(Error::InvalidInput(format!(
                "collapsed ELBO: {} parameters and draws of length {:?} for {n} states and {} inducing points",
                params.len(),
                eps.first().map(Vec::len),
                cl.m
            )));
        }
        let mut grad = vec![0.0; cl.len()];
        let mu = &params[lay.mu()];
        let lpsi = self.lpsi(params);
        let mut d_lpsi = Mat::<f64>::zeros(cl.m, cl.m);
        let inv = 1.0 / eps.len() as f64;
        // The mean-field part of q(r̃)'s entropy and the hyperparameters' are the dense fit's;
        // the A Ψ Aᵀ part is in each draw's terms (it depends on l).
        let value = self.dense.mean_field_with(
            params,
            eps,
            &mut grad,
            |_| (0.0, vec![0.0; n], vec![0.0; n]),
            |ul, us, s2, _| {
                let (t, d) = self.draw_terms(ul, us, mu, s2, &lpsi)?;
                d_lpsi += &d * inv;
                Ok(t)
            },
        )?;
        for i in 0..cl.m {
            for j in 0..=i {
                grad[cl.psi(i, j)] = d_lpsi[(i, j)];
            }
        }
        Ok((value, grad))
    }

    /// The inducing-point posterior this fit implies at the variational medians of the
    /// hyperparameters (`l = e^{m_l}`, `σ²ᵢ = e^{m_sᵢ}`): `q(v) = ∫ p(v | r̃) q(r̃) dr̃ =
    /// N(H μ, B⁻¹ + H S_q Hᵀ)` with `H = B⁻¹ Aᵀ Σ⁻¹` and `S_q = S + A Ψ Aᵀ` (`H A = I − B⁻¹`),
    /// and the offsets' moments under `q(ε) = ∫ p(ε | r̃) q(r̃) dr̃`: mean `μ − A H μ`, variance
    /// `(A B⁻¹ Aᵀ)ᵢᵢ + σ⁴ᵢ (C⁻¹ S_q C⁻¹)ᵢᵢ`.
    fn posterior(&self, params: &[f64], elbo_trace: Vec<f64>, converged: bool) -> Result<InducingPosterior> {
        let cl = self.layout();
        let (n, m) = (cl.n, cl.m);
        let lay = cl.dense();
        let ul = params[MeanFieldLayout::M_L];
        let us = &params[lay.m_s()];
        let mu = &params[lay.mu()];
        let s2: Vec<f64> = params[lay.w_r()].iter().map(|w| (2.0 * w).exp()).collect();
        let lpsi = self.lpsi(params);
        let at = self.projection(ul)?.at;
        let d: Vec<f64> = us.iter().map(|u| (-u).exp()).collect();
        let (lb, v, h) = woodbury(&at, &d)?;
        let mean_v = &h * Mat::from_fn(n, 1, |i, _| mu[i]);
        let binv = lb.inverse();
        let hs = scale_cols(&h, |j| s2[j].sqrt());
        let ha_l = (Mat::<f64>::identity(m, m) - &binv) * &lpsi;
        let mut cov = &binv + &hs * hs.transpose() + &ha_l * ha_l.transpose();
        for i in 0..m {
            for j in 0..i {
                let s = 0.5 * (cov[(i, j)] + cov[(j, i)]);
                cov[(i, j)] = s;
                cov[(j, i)] = s;
            }
        }
        let chol = Cholesky::new(&cov, "the implied covariance of the whitened inducing values")?;
        let l = chol.l();
        let scale = Array2::from_shape_fn((m, m), |(i, j)| if j <= i { l[(i, j)] } else { 0.0 });
        // Offsets: E[ε | r̃] = Σ C⁻¹ r̃, Var(ε | r̃) = diag(A B⁻¹ Aᵀ); C⁻¹ A = D A B⁻¹.
        let a_mean = at.transpose() * &mean_v;
        let cond = col_norms2(&lb.solve_lower(&at));
        let vn = col_norms2(&v);
        let vs = scale_cols(&v, |j| s2[j].sqrt());
        let rv = (&vs * vs.transpose()) * &v;
        let k1 = col_norms2(&(lpsi.transpose() * &h));
        let sd: Array1<f64> = (0..n)
            .map(|i| {
                let quad: f64 = v.col(i).iter().zip(rv.col(i).iter()).map(|(x, y)| x * y).sum();
                let csc = d[i] * d[i] * s2[i] - 2.0 * d[i] * s2[i] * vn[i] + quad + k1[i];
                let sigma2 = us[i].exp();
                (cond[i] + sigma2 * sigma2 * csc).max(0.0).sqrt()
            })
            .collect();
        Ok(InducingPosterior {
            priors: self.priors,
            z: self.z.clone(),
            log_lengthscale: (ul, params[MeanFieldLayout::W_L].exp()),
            mean: (0..m).map(|k| mean_v[(k, 0)]).collect(),
            scale,
            log_noise_mean: us.iter().copied().collect(),
            offsets: StateOffsets {
                states: self.problem.x.clone(),
                mean: (0..n).map(|i| mu[i] - a_mean[(i, 0)]).collect(),
                sd,
                coupling: Array1::zeros(0),
            },
            elbo_trace,
            full_elbo_trace: Vec::new(),
            converged,
        })
    }
}

/// Most Newton steps of the warm start (the dense fit's bound; 6–9 are taken here).
const MAX_NEWTON_STEPS: usize = 30;

/// Most conjugate-gradient iterations per solve with `E = Σ⁻¹ + W`, and the relative residual
/// they stop at (`E` is well conditioned: `Σ⁻¹` plus a graph Laplacian of weights ≤ ¼).
const CG_MAX_ITERATIONS: usize = 1000;
const CG_TOLERANCE: f64 = 1e-11;

impl CollapsedElbo<'_> {
    /// `X E = B` for each of the `k` rows of `B` (`k × N`, state `i`'s `k` entries contiguous at
    /// `i·k`), `E = diag(d) + W` with `W` the comparisons' graph Laplacian of weights `w`, by
    /// Jacobi-preconditioned conjugate gradients, one system per row.
    fn solve_e(&self, d: &[f64], w: &[f64], b: &[f64], k: usize) -> Vec<f64> {
        let n = d.len();
        let mut diag = d.to_vec();
        for (&(i, j, _), &wc) in self.pairs.iter().zip(w) {
            diag[i] += wc;
            diag[j] += wc;
        }
        let apply = |p: &[f64], out: &mut [f64]| {
            for i in 0..n {
                for r in 0..k {
                    out[i * k + r] = d[i] * p[i * k + r];
                }
            }
            for (&(i, j, _), &wc) in self.pairs.iter().zip(w) {
                for r in 0..k {
                    let delta = wc * (p[j * k + r] - p[i * k + r]);
                    out[j * k + r] += delta;
                    out[i * k + r] -= delta;
                }
            }
        };
        let dots = |a: &[f64], b: &[f64]| {
            let mut s = vec![0.0; k];
            for (ca, cb) in a.chunks_exact(k).zip(b.chunks_exact(k)) {
                for r in 0..k {
                    s[r] += ca[r] * cb[r];
                }
            }
            s
        };
        let precondition = |r: &[f64], z: &mut [f64]| {
            for i in 0..n {
                for c in 0..k {
                    z[i * k + c] = r[i * k + c] / diag[i];
                }
            }
        };
        let stop: Vec<f64> = dots(b, b).into_iter().map(|s| s * CG_TOLERANCE * CG_TOLERANCE).collect();
        let mut x = vec![0.0; n * k];
        let mut r = b.to_vec();
        let mut z = vec![0.0; n * k];
        precondition(&r, &mut z);
        let mut p = z.clone();
        let mut q = vec![0.0; n * k];
        let mut rz = dots(&r, &z);
        for _ in 0..CG_MAX_ITERATIONS {
            apply(&p, &mut q);
            let pq = dots(&p, &q);
            let alpha: Vec<f64> = (0..k).map(|c| if pq[c] > 0.0 { rz[c] / pq[c] } else { 0.0 }).collect();
            for i in 0..n {
                for c in 0..k {
                    x[i * k + c] += alpha[c] * p[i * k + c];
                    r[i * k + c] -= alpha[c] * q[i * k + c];
                }
            }
            if dots(&r, &r).iter().zip(&stop).all(|(rr, s)| rr <= s) {
                break;
            }
            precondition(&r, &mut z);
            let next = dots(&r, &z);
            for i in 0..n {
                for c in 0..k {
                    let beta = if rz[c] > 0.0 { next[c] / rz[c] } else { 0.0 };
                    p[i * k + c] = z[i * k + c] + beta * p[i * k + c];
                }
            }
            rz = next;
        }
        x
    }

    /// The Laplace approximation of `q(r̃)` under the prior `N(0, Q + Σ)` at log length scale
    /// `ul` and log noise variances `us`, as the dense fit's warm start: the MAP of
    /// `log N(r̃; 0, C) + Σ log σ(±(r̃_j − r̃_i))` by Newton's method and the diagonal of the
    /// precision `Λ = C⁻¹ + W` there, or `None` when Newton's method does not end finite.
    /// Nothing `N × N`: with `C⁻¹ = D − Vᵀ V` (Woodbury, as in the ELBO) and `E = D + W`
    /// (sparse), `Λ⁻¹ = E⁻¹ + E⁻¹ Vᵀ (I − V E⁻¹ Vᵀ)⁻¹ V E⁻¹`, the `E`-solves by conjugate
    /// gradients: a Newton step costs `O(N·M² + iterations · P·M)`.
    fn laplace(&self, ul: f64, us: &[f64]) -> Result<Option<(Vec<f64>, Vec<f64>)>> {
        use crate::quadrature::sigmoid;
        let n = self.problem.n();
        let m = self.z.nrows();
        let at = self.projection(ul)?.at;
        let d: Vec<f64> = us.iter().map(|u| (-u).exp()).collect();
        let (_, v, _) = woodbury(&at, &d)?;
        let vn = col_norms2(&v);
        // V as M × N with state i's column contiguous (the layout of `solve_e`).
        let mut v_rows = vec![0.0; m * n];
        for i in 0..n {
            v_rows[i * m..(i + 1) * m].copy_from_slice(&v.col_as_slice(i)[..m]);
        }
        let cinv = |r: &[f64]| -> Vec<f64> {
            let vr = &v * Mat::from_fn(n, 1, |i, _| r[i]);
            let back = v.transpose() * vr;
            (0..n).map(|i| d[i] * r[i] - back[(i, 0)]).collect()
        };
        let objective = |r: &[f64]| -> f64 {
            let quad: f64 = r.iter().zip(cinv(r)).map(|(a, b)| a * b).sum();
            let lik: f64 = self.pairs.iter().map(|&(i, j, s)| crate::quadrature::log_sigmoid(s * (r[j] - r[i]))).sum();
            lik - 0.5 * quad
        };
        let weights = |r: &[f64]| -> Vec<f64> {
            self.pairs
                .iter()
                .map(|&(i, j, s)| {
                    let x = s * (r[j] - r[i]);
                    sigmoid(x) * sigmoid(-x)
                })
                .collect()
        };
        let mut r = vec![0.0; n];
        let mut value = objective(&r);
        for _ in 0..MAX_NEWTON_STEPS {
            // The Newton point solves Λ r' = W r + ∇ log-likelihood.
            let w = weights(&r);
            let mut b = vec![0.0; n];
            for (&(i, j, s), &wc) in self.pairs.iter().zip(&w) {
                let g = s * sigmoid(-s * (r[j] - r[i])) + wc * (r[j] - r[i]);
                b[j] += g;
                b[i] -= g;
            }
            let x = self.solve_e(&d, &w, &v_rows, m);
            let y = self.solve_e(&d, &w, &b, 1);
            // K = I − V E⁻¹ Vᵀ (M × M), r' = y + X K⁻¹ V y with X = E⁻¹ Vᵀ.
            let xm = Mat::from_fn(m, n, |k, i| x[i * m + k]);
            let kmat = Mat::<f64>::identity(m, m) - &v * xm.transpose();
            let kmat = Mat::from_fn(m, m, |a, c| 0.5 * (kmat[(a, c)] + kmat[(c, a)]));
            let vy = &v * Mat::from_fn(n, 1, |i, _| y[i]);
            let t = Cholesky::new(&kmat, "the warm start's I − V E⁻¹ Vᵀ")?.solve_mat(&vy);
            let corr = xm.transpose() * t;
            let newton: Vec<f64> = (0..n).map(|i| y[i] + corr[(i, 0)]).collect();
            let (next, next_value, moved) = damped_newton_step(&r, &newton, value, objective);
            r = next;
            value = next_value;
            if moved < 1e-6 {
                break;
            }
        }
        if !r.iter().all(|x| x.is_finite()) {
            return Ok(None);
        }
        let w = weights(&r);
        let mut precision: Vec<f64> = (0..n).map(|i| d[i] - vn[i]).collect();
        for (&(i, j, _), &wc) in self.pairs.iter().zip(&w) {
            precision[i] += wc;
            precision[j] += wc;
        }
        Ok(Some((r, precision)))
    }

    /// Starts `q(r̃)` at the Laplace approximation under the starting hyperparameters
    /// ([`CollapsedElbo::laplace`]): `μ` at the MAP, `s²ᵢ = 1/Λᵢᵢ` (the best diagonal fit, as
    /// the dense fit's start). `L_Ψ` stays as it starts. Leaves `params` as they are if Newton's
    /// method does not end finite.
    pub fn warm_start(&self, params: &mut [f64]) -> Result<()> {
        let lay = self.layout().dense();
        let us = params[lay.m_s()].to_vec();
        let Some((r, precision)) = self.laplace(params[MeanFieldLayout::M_L], &us)? else {
            return Ok(());
        };
        params[lay.mu()].copy_from_slice(&r);
        for (w, p) in params[lay.w_r()].iter_mut().zip(&precision) {
            *w = -0.5 * p.max(f64::MIN_POSITIVE).ln();
        }
        Ok(())
    }
}

/// Fits collapsed inducing-point GP-PTR ([`super::inducing::InducingMethod::Collapsed`]):
/// inducing inputs by k-means as the stochastic fit's, the dense fit's start, estimator,
/// optimiser and stopping rule on every comparison. Returns the inducing-point posterior the
/// fit implies (see [`CollapsedElbo`]), so prediction and model folders are the stochastic
/// fit's.
pub fn fit_collapsed(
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
    let (n, m) = (problem.n(), config.points.min(problem.n()));
    let need = (LIVE_MATRICES * 8 * n * m) as f64;
    let limit = ptrank_core::io::npz::max_array_bytes() as f64;
    if need > limit {
        return Err(Error::InvalidInput(format!(
            "collapsed inducing-point GP-PTR on {n} states with {m} inducing points needs about {:.1} GiB (over the {:.1} GiB of PTRANK_MAX_ARRAY_BYTES): use method = \"stochastic\", fewer points, or raise the limit",
            need / f64::from(1u32 << 30),
            limit / f64::from(1u32 << 30)
        )));
    }
    let z = kmeans_inducing(problem.x.view(), config.points, config.kmeans_iterations, rng);
    let elbo = CollapsedElbo::new(problem, *priors, z, config.quadrature_nodes, config.jitter);
    let schedule = Schedule {
        optimizer: OptimizerKind::Adam,
        learning_rate: config.learning_rate,
        max_iterations: config.max_iterations,
        window: config.window,
        tolerance: config.tolerance,
        label: "collapsed inducing-point ADVI",
    };
    // The convergence check: the ELBO averaged over draws of the hyperparameters fixed for the
    // whole fit, at each window's averaged parameters, so that a rise is the parameters' and
    // not the draws'. The dense fit's test on the window means of the estimates fired at 1400
    // steps here while the ELBO still rose by 1.5 nats a window, and one fixed draw at 2600
    // (N = 2000, M = 256: docs/PERFORMANCE.md).
    let fixed = elbo.draw_eps(CHECK_DRAWS, rng);
    let mut check = |p: &[f64]| elbo.mean_field(p, &fixed).map(|(v, _)| v);
    let mut start = elbo.initial(priors);
    if config.warm_start {
        elbo.warm_start(&mut start)?;
    }
    let run = stochastic_ascent(start, &schedule, observer, Some(&mut check), |params| {
        let eps = elbo.draw_eps(1, rng);
        elbo.mean_field(params, &eps)
    })?;
    let mut q = elbo.posterior(&run.params, run.trace, run.converged)?;
    q.full_elbo_trace = run.checks;
    Ok(q)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ptrank_core::{Silent, metrics::spearman_rho, rng_from_seed};
    use rand::RngExt;

    fn states(n: usize, d: usize, seed: u64) -> (Array2<f64>, Vec<(usize, usize, bool)>) {
        let mut rng = rng_from_seed(seed);
        let x = Array2::from_shape_fn((n, d), |_| rng.random_range(-1.5..1.5));
        let pairs = (0..4 * n)
            .map(|k| {
                let (a, b) = (rng.random_range(0..n), if k == 0 { 0 } else { rng.random_range(0..n) });
                let a = if k == 0 { 0 } else { a };
                (a, b, x[[b, 0]] > x[[a, 0]])
            })
            .collect();
        (x, pairs)
    }

    /// Random parameters in the collapsed layout; `L_Ψ` random too, or 0 (the mean-field
    /// family).
    fn random_params(n: usize, m: usize, seed: u64, psi: bool) -> Vec<f64> {
        let lay = CollapsedLayout { n, m };
        let mut rng = rng_from_seed(seed);
        let mut p: Vec<f64> = (0..lay.len()).map(|_| rng.random_range(-0.6..0.6)).collect();
        p[MeanFieldLayout::M_L] = 0.3;
        for i in 0..m {
            for j in 0..=i {
                p[lay.psi(i, j)] = if psi { rng.random_range(-0.4..0.4) } else { 0.0 };
            }
        }
        p
    }

    #[test]
    fn gradients_match_finite_differences_in_every_block() {
        // M < N: the residual's ρ and the length scale's path through A and L_z are all live;
        // the first comparison is of a state with itself.
        let (x, pairs) = states(14, 2, 1);
        let problem = PtrProblem::without_distances(x.view(), &pairs).unwrap();
        let mut rng = rng_from_seed(2);
        let z = kmeans_inducing(problem.x.view(), 5, 3, &mut rng);
        let elbo = CollapsedElbo::new(&problem, PtrPriors::default(), z, 20, 1e-6);
        let n = problem.n();
        let cl = elbo.layout();
        let lay = cl.dense();
        let params = random_params(n, cl.m, 3, true);
        let eps = elbo.draw_eps(2, &mut rng);
        let (_, grad) = elbo.mean_field(&params, &eps).unwrap();
        let h = 1e-5;
        let blocks: Vec<(&str, Vec<usize>)> = vec![
            ("m_l", vec![MeanFieldLayout::M_L]),
            ("log sd l", vec![MeanFieldLayout::W_L]),
            ("m_s", lay.m_s().collect()),
            ("log sd s", lay.w_s().collect()),
            ("mu", lay.mu().collect()),
            ("log sd r", lay.w_r().collect()),
            ("L_psi", (0..cl.m).flat_map(|i| (0..=i).map(move |j| cl.psi(i, j))).collect()),
        ];
        for (name, idx) in blocks {
            for i in idx {
                let (mut up, mut down) = (params.clone(), params.clone());
                up[i] += h;
                down[i] -= h;
                let fd = (elbo.mean_field(&up, &eps).unwrap().0 - elbo.mean_field(&down, &eps).unwrap().0) / (2.0 * h);
                assert!(
                    (grad[i] - fd).abs() < 1e-5 * (1.0 + fd.abs()),
                    "block {name}, index {i}: analytic {} vs finite difference {fd}",
                    grad[i]
                );
            }
        }
    }

    /// The same states and comparisons as a dense problem (with its distances) and as the
    /// collapsed fit's (without).
    fn dense_and_collapsed_problems(n: usize, d: usize, seed: u64) -> (PtrProblem, PtrProblem) {
        let (x, pairs) = states(n, d, seed);
        (PtrProblem::new(x.view(), &pairs).unwrap(), PtrProblem::without_distances(x.view(), &pairs).unwrap())
    }

    #[test]
    fn at_m_equal_n_with_inducing_inputs_at_the_states_it_is_the_dense_elbo() {
        // Q = K and ρ = 0: the same family, the same draws, the same value and gradient as the
        // dense mean-field ELBO (its trace computed exactly), up to the jitter on K_zz.
        let (dense_problem, problem) = dense_and_collapsed_problems(9, 2, 4);
        let priors = PtrPriors::default();
        let dense = PtrElbo::new(&dense_problem, priors, 20);
        let elbo = CollapsedElbo::new(&problem, priors, problem.x.clone(), 20, 1e-11);
        // L_Ψ = 0: the mean-field family, the dense one's.
        let params = random_params(problem.n(), problem.n(), 5, false);
        let eps = dense.draw_eps(Family::MeanField, 3, 0, &mut rng_from_seed(6));
        let dense_len = MeanFieldLayout { n: problem.n() }.len();
        let (dv, dg) = dense.mean_field(&params[..dense_len], &eps).unwrap();
        let (cv, cg) = elbo.mean_field(&params, &eps).unwrap();
        assert!((dv - cv).abs() < 1e-7 * dv.abs(), "dense {dv} vs collapsed {cv}");
        for (i, (a, b)) in dg.iter().zip(&cg).enumerate() {
            assert!((a - b).abs() < 1e-6 * (1.0 + a.abs()), "gradient {i}: dense {a} vs collapsed {b}");
        }
    }

    #[test]
    fn warm_start_is_the_dense_laplace_start_at_m_equal_n_and_raises_the_starting_bound() {
        // At M = N with the inducing inputs at the states Q = K: the MAP and the precision's
        // diagonal are the dense warm start's (its N × N Newton steps), up to the jitter.
        let (dense_problem, problem) = dense_and_collapsed_problems(12, 2, 21);
        let priors = PtrPriors::default();
        let elbo = CollapsedElbo::new(&problem, priors, problem.x.clone(), 20, 1e-11);
        let mut dense = initial_params(Family::MeanField, problem.n(), &priors);
        super::super::fit::warm_start(&dense_problem, &priors, Family::MeanField, &mut dense).unwrap();
        let mut warm = elbo.initial(&priors);
        elbo.warm_start(&mut warm).unwrap();
        let lay = MeanFieldLayout { n: problem.n() };
        assert!(dense[lay.mu()].iter().any(|m| m.abs() > 0.1), "the dense start moved the means");
        for (i, (a, b)) in dense.iter().zip(&warm[..lay.len()]).enumerate() {
            assert!((a - b).abs() < 1e-6 * (1.0 + a.abs()), "parameter {i}: dense {a} vs collapsed {b}");
        }
        // M < N: the start's bound, at fixed draws of the hyperparameters, is well above the
        // cold start's.
        let (x, pairs) = states(80, 3, 22);
        let problem = PtrProblem::without_distances(x.view(), &pairs).unwrap();
        let z = kmeans_inducing(problem.x.view(), 16, 5, &mut rng_from_seed(23));
        let elbo = CollapsedElbo::new(&problem, priors, z, 20, 1e-6);
        let eps = elbo.draw_eps(4, &mut rng_from_seed(24));
        let cold = elbo.initial(&priors);
        let mut warm = cold.clone();
        elbo.warm_start(&mut warm).unwrap();
        let (vc, vw) = (elbo.mean_field(&cold, &eps).unwrap().0, elbo.mean_field(&warm, &eps).unwrap().0);
        assert!(vw > vc + 10.0, "warm start {vw} vs cold {vc}");
    }

    #[test]
    fn fewer_inducing_points_lower_the_bound_and_the_residual_is_what_they_cost() {
        // At fixed parameters the bound can only fall as M drops (the residual held at its
        // prior), and it is the dense one at M = N.
        let (x, pairs) = states(30, 2, 7);
        let problem = PtrProblem::without_distances(x.view(), &pairs).unwrap();
        let priors = PtrPriors::default();
        let eps = PtrElbo::new(&problem, priors, 20).draw_eps(Family::MeanField, 4, 0, &mut rng_from_seed(9));
        let value = |m: usize| {
            let z = kmeans_inducing(problem.x.view(), m, 5, &mut rng_from_seed(10));
            let params = random_params(problem.n(), m, 8, false);
            CollapsedElbo::new(&problem, priors, z, 20, 1e-9).mean_field(&params, &eps).unwrap().0
        };
        let (v4, v30) = (value(4), value(30));
        assert!(v4 < v30 - 0.1, "M = 4: {v4}, M = N: {v30}");
    }

    #[test]
    fn fit_recovers_the_rank_order_and_same_seed_gives_the_same_posterior() {
        let n = 60;
        let mut rng = rng_from_seed(11);
        let x = Array2::from_shape_fn((n, 2), |_| rng.random_range(-1.5..1.5));
        let truth: Vec<f64> = (0..n).map(|i| x[[i, 0]] + 0.5 * x[[i, 1]]).collect();
        let pairs: Vec<(usize, usize, bool)> = (0..6 * n)
            .map(|_| {
                let (a, b) = (rng.random_range(0..n), rng.random_range(0..n));
                (a, b, truth[b] > truth[a])
            })
            .collect();
        let problem = PtrProblem::without_distances(x.view(), &pairs).unwrap();
        let config = InducingConfig {
            points: 20,
            method: super::super::inducing::InducingMethod::Collapsed,
            learning_rate: 0.05,
            ..InducingConfig::default()
        };
        let fit = |seed| fit_collapsed(&problem, &PtrPriors::default(), &config, &mut rng_from_seed(seed), &mut Silent);
        let q = fit(12).unwrap();
        let pred = super::super::inducing::InducingPredictor::new(q.clone(), config.jitter).unwrap();
        let (mean, _) = pred.predict(problem.x.view()).unwrap();
        let rho = spearman_rho(mean.as_slice().unwrap(), &truth).unwrap();
        assert!(rho > 0.9, "rank agreement with the truth {rho}");
        let with_offsets: Vec<f64> = (0..problem.n()).map(|i| mean[i] + q.offsets.mean[i]).collect();
        assert!(spearman_rho(&with_offsets, &truth).unwrap() > 0.9);
        assert_eq!(q, fit(12).unwrap());
        let bad = InducingConfig { batch: 64, ..config.clone() };
        let err = fit_collapsed(&problem, &PtrPriors::default(), &bad, &mut rng_from_seed(1), &mut Silent).unwrap_err();
        assert!(err.to_string().contains("remove batch"), "{err}");
        let cold =
            InducingConfig { method: super::super::inducing::InducingMethod::Stochastic, warm_start: false, ..config };
        let err = cold.validate().unwrap_err();
        assert!(err.to_string().contains("warm_start = false"), "{err}");
    }
}
