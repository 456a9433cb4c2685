//! ADVI for the PTR model: the loop, its configuration, and the fitted posterior.

use ndarray::{Array1, Array2};
use ptrank_core::{Control, Observer, Progress};
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::model::{Family, FullRankLayout, MeanFieldLayout, PtrElbo, PtrPriors, PtrProblem, arr};
use crate::optim::{Optimizer, OptimizerKind};
use crate::{Error, Result};

/// ADVI settings.
///
/// PyMC's `pm.fit(method="advi")` is the reference: `adagrad-window` at learning rate 1e-3 for
/// 10 000 iterations with one Monte Carlo draw (set `optimizer = "adagrad-window"`,
/// `learning_rate = 1e-3`, `tolerance = 0` to reproduce it). Our default keeps the same
/// variational family and objective but uses Adam at 0.05 on the lower-variance estimator of
/// [`PtrElbo`] with the convergence check on, which reaches a higher ELBO in a few hundred
/// iterations (measured in `docs/PERFORMANCE.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdviConfig {
    /// Variational family.
    pub family: Family,
    /// Optimiser.
    pub optimizer: OptimizerKind,
    /// Learning rate.
    pub learning_rate: f64,
    /// Most iterations to run.
    pub max_iterations: usize,
    /// Monte Carlo draws of the hyperparameters per iteration.
    pub mc_samples: usize,
    /// Gauss–Hermite nodes for the likelihood expectation (mean-field).
    pub quadrature_nodes: usize,
    /// With the default `quadrature_nodes`, give each comparison the fewest nodes that meet that
    /// rule's accuracy (1e-4) at its variance ([`crate::quadrature::ADAPTIVE_CLASSES`]); with
    /// another `quadrature_nodes` (a rule chosen for another accuracy) or `false`, that rule for
    /// every comparison.
    pub adaptive_quadrature: bool,
    /// Hutchinson probes for the one `N³` trace in the mean-field length-scale gradient
    /// (see [`super::model`]); the trace is computed exactly when that is cheaper (`N ≤ 2P`) or
    /// when this is 0.
    pub trace_probes: usize,
    /// Iterations per convergence window.
    pub window: usize,
    /// Stop after two windows in a row whose mean ELBO rose over the previous window's by less
    /// than `tolerance × (|ELBO| + 1)` or than two standard errors of that rise (the ELBO is a
    /// Monte Carlo estimate); 0 disables early stopping.
    pub tolerance: f64,
    /// Start the mean-field `q(r)` at the Laplace approximation under the starting
    /// hyperparameters (Newton's method on the MAP) instead of at `μ = 0` with sd 0.5 (`false`,
    /// PyMC's kind of start). The full-rank family starts at the same Laplace fit with its whole
    /// covariance `(C₀⁻¹ + W)⁻¹` in the reward block of its Cholesky factor.
    pub warm_start: bool,
}

impl Default for AdviConfig {
    fn default() -> Self {
        Self {
            family: Family::MeanField,
            optimizer: OptimizerKind::Adam,
            learning_rate: 0.05,
            max_iterations: 10_000,
            mc_samples: 1,
            quadrature_nodes: crate::quadrature::DEFAULT_QUADRATURE_NODES,
            adaptive_quadrature: true,
            trace_probes: 8,
            window: 100,
            tolerance: 1e-4,
            warm_start: true,
        }
    }
}

/// Most Monte Carlo draws per ADVI step (each costs a pass over every comparison; 1 is the
/// default, more only lowers the gradient noise).
pub const MAX_MC_SAMPLES: usize = 1000;

/// Most Gauss–Hermite nodes (20 already reach 1e-12 on the expected log-sigmoid; the rule's
/// Newton iterations lose accuracy far beyond this).
pub const MAX_QUADRATURE_NODES: usize = 200;

impl AdviConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: &str| Err(Error::InvalidConfig(m.into()));
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return bad("learning_rate must be positive");
        }
        if self.max_iterations == 0 {
            return bad("max_iterations must be at least 1");
        }
        if self.mc_samples == 0 || self.mc_samples > MAX_MC_SAMPLES {
            return Err(Error::InvalidConfig(format!(
                "mc_samples = {} must be between 1 and {MAX_MC_SAMPLES}",
                self.mc_samples
            )));
        }
        if !(2..=MAX_QUADRATURE_NODES).contains(&self.quadrature_nodes) {
            return Err(Error::InvalidConfig(format!(
                "quadrature_nodes = {} must be between 2 and {MAX_QUADRATURE_NODES}",
                self.quadrature_nodes
            )));
        }
        if self.window == 0 {
            return bad("window must be at least 1");
        }
        if self.tolerance.is_nan() || self.tolerance < 0.0 {
            return bad("tolerance must be non-negative");
        }
        Ok(())
    }
}

/// The covariance of `q(r)`.
#[derive(Debug, Clone, PartialEq)]
pub enum RewardCov {
    /// Mean-field: independent variances.
    Diagonal(Array1<f64>),
    /// Full-rank: the dense marginal covariance of `r`.
    Dense(Array2<f64>),
}

impl RewardCov {
    /// Marginal variances.
    pub fn variances(&self) -> Array1<f64> {
        match self {
            RewardCov::Diagonal(v) => v.clone(),
            RewardCov::Dense(s) => s.diag().to_owned(),
        }
    }
}

/// A fitted PTR posterior over the unique training states.
#[derive(Debug, Clone, PartialEq)]
pub struct PtrPosterior {
    /// The model's kernel and priors.
    pub priors: PtrPriors,
    /// Unique training states, `N × d`.
    pub x: Array2<f64>,
    /// Variational mean of `log l` and its standard deviation.
    pub log_lengthscale: (f64, f64),
    /// Variational means of `log σ²ᵢ`.
    pub log_noise_mean: Array1<f64>,
    /// Variational standard deviations of `log σ²ᵢ`.
    pub log_noise_sd: Array1<f64>,
    /// Posterior mean rewards `μ` at the training states.
    pub reward_mean: Array1<f64>,
    /// Posterior covariance of the training rewards.
    pub reward_cov: RewardCov,
    /// ELBO estimate at every iteration.
    pub elbo_trace: Vec<f64>,
    /// Whether the convergence check stopped the fit before `max_iterations`.
    pub converged: bool,
}

/// Fits the PTR model by ADVI.
///
/// The returned parameters are the average over the last convergence window (Polyak averaging),
/// which removes most of the step-to-step jitter of a stochastic optimiser.
pub fn fit_ptr(
    problem: &PtrProblem,
    priors: &PtrPriors,
    config: &AdviConfig,
    rng: &mut dyn Rng,
    observer: &mut dyn Observer,
) -> Result<PtrPosterior> {
    config.validate()?;
    for p in [priors.lengthscale, priors.noise] {
        p.validate().map_err(Error::InvalidConfig)?;
    }
    if !problem.has_distances() {
        return Err(Error::InvalidInput(
            "this problem was built without distances (for the inducing-point fit); use PtrProblem::new".into(),
        ));
    }
    let elbo = PtrElbo::new(problem, *priors, config.quadrature_nodes).with_adaptive_quadrature(
        config.adaptive_quadrature && config.quadrature_nodes == crate::quadrature::DEFAULT_QUADRATURE_NODES,
    );
    let n = problem.n();
    let mut params = initial_params(config.family, n, priors);
    if config.warm_start {
        warm_start(problem, priors, config.family, &mut params)?;
    }
    let probes = if n <= 2 * config.trace_probes { 0 } else { config.trace_probes };
    let schedule = Schedule {
        optimizer: config.optimizer,
        learning_rate: config.learning_rate,
        max_iterations: config.max_iterations,
        window: config.window,
        tolerance: config.tolerance,
        label: "ADVI",
    };
    let run = stochastic_ascent(params, &schedule, observer, None, |params| {
        let eps = elbo.draw_eps(config.family, config.mc_samples, probes, rng);
        match config.family {
            Family::MeanField => elbo.mean_field(params, &eps),
            Family::FullRank => elbo.full_rank(params, &eps),
        }
    })?;
    Ok(posterior_from(problem, priors, config.family, &run.params, run.trace, run.converged))
}

/// How [`stochastic_ascent`] steps and when it stops.
pub(crate) struct Schedule {
    pub(crate) optimizer: OptimizerKind,
    pub(crate) learning_rate: f64,
    pub(crate) max_iterations: usize,
    pub(crate) window: usize,
    pub(crate) tolerance: f64,
    /// Name of the fit in the final report line.
    pub(crate) label: &'static str,
}

/// A deterministic objective that [`stochastic_ascent`] checks convergence on.
pub(crate) type Check<'a> = dyn FnMut(&[f64]) -> Result<f64> + 'a;

/// What [`stochastic_ascent`] returns.
pub(crate) struct Ascent {
    /// The Polyak average of the last complete window (the last iterate for fits shorter than
    /// one window).
    pub(crate) params: Vec<f64>,
    /// The estimate at every step.
    pub(crate) trace: Vec<f64>,
    /// Whether the convergence check stopped the ascent.
    pub(crate) converged: bool,
    /// `(steps, value)` of the deterministic check at the end of every window, when one was
    /// given.
    pub(crate) checks: Vec<(usize, f64)>,
}

/// Maximises a stochastic objective from `params`: `step` returns an estimate and its gradient
/// at the current parameters. Reports progress and stops on a convergence check at the end of
/// every window:
/// - without `check`, the noise-aware test of the window means of the estimates
///   ([`WindowStats::flat_after`]);
/// - with `check` (a deterministic objective, e.g. the full-data ELBO at fixed draws), its value
///   at the window's averaged parameters: two windows in a row that raise it by less than
///   `tolerance × (|value| + 1)` stop the ascent. Minibatch estimates are too noisy for the
///   first test at scale: it fires while the full-data ELBO still rises (docs/PERFORMANCE.md).
pub(crate) fn stochastic_ascent(
    mut params: Vec<f64>,
    schedule: &Schedule,
    observer: &mut dyn Observer,
    mut check: Option<&mut Check<'_>>,
    mut step: impl FnMut(&[f64]) -> Result<(f64, Vec<f64>)>,
) -> Result<Ascent> {
    let mut opt = Optimizer::new(schedule.optimizer, schedule.learning_rate, params.len());
    let mut trace = Vec::with_capacity(schedule.max_iterations.min(100_000));
    let mut window_sum = vec![0.0; params.len()];
    let mut window_count = 0usize;
    let mut last_avg = params.clone();
    let mut prev_window: Option<WindowStats> = None;
    let mut flat_windows = 0usize;
    let mut converged = false;
    let mut checks = Vec::new();
    let report_every = (schedule.max_iterations / 200).max(1);
    for it in 0..schedule.max_iterations {
        let (value, grad) = step(&params)?;
        if !value.is_finite() || grad.iter().any(|g| !g.is_finite()) {
            return Err(Error::Diverged(format!(
                "the ELBO became non-finite at iteration {it}; try a smaller learning_rate"
            )));
        }
        trace.push(value);
        opt.step(&mut params, &grad);
        for (s, p) in window_sum.iter_mut().zip(&params) {
            *s += p;
        }
        window_count += 1;
        if window_count == schedule.window {
            last_avg = window_sum.iter().map(|s| s / window_count as f64).collect();
            window_sum.iter_mut().for_each(|s| *s = 0.0);
            window_count = 0;
            let flat = if let Some(f) = check.as_mut() {
                let v = f(&last_avg)?;
                if !v.is_finite() {
                    return Err(Error::Diverged(format!(
                        "the convergence check's objective became non-finite at iteration {it}; try a smaller learning_rate"
                    )));
                }
                let flat = checks.last().is_some_and(|&(_, prev)| v - prev < schedule.tolerance * (v.abs() + 1.0));
                checks.push((it + 1, v));
                flat
            } else {
                let stats = WindowStats::of(&trace[trace.len() - schedule.window..]);
                let flat = prev_window.as_ref().is_some_and(|prev| stats.flat_after(prev, schedule.tolerance));
                prev_window = Some(stats);
                flat
            };
            flat_windows = if flat && schedule.tolerance > 0.0 { flat_windows + 1 } else { 0 };
            converged = flat_windows >= 2;
        }
        let stop = if it % report_every == 0 || converged {
            let full = checks.last().map(|c| ("full_elbo", c.1));
            let values: Vec<(&'static str, f64)> = std::iter::once(("elbo", value)).chain(full).collect();
            observer.observe(&Progress { iteration: it + 1, total: schedule.max_iterations, values: &values })
        } else {
            Control::Continue
        };
        if converged || stop == Control::Stop {
            break;
        }
    }
    let final_params = if trace.len() >= schedule.window { last_avg } else { params };
    let full = checks.last().map(|c| format!(", full-data ELBO {:.3}", c.1)).unwrap_or_default();
    observer.finish(&format!(
        "{} {} after {} iterations, last ELBO estimate {:.3}{full}",
        schedule.label,
        if converged { "converged" } else { "stopped" },
        trace.len(),
        trace.last().copied().unwrap_or(f64::NAN)
    ));
    Ok(Ascent { params: final_params, trace, converged, checks })
}

/// Mean and variance of the ELBO estimates of one convergence window.
pub(crate) struct WindowStats {
    mean: f64,
    var: f64,
    len: usize,
}

impl WindowStats {
    pub(crate) fn of(values: &[f64]) -> Self {
        let len = values.len();
        let mean = values.iter().sum::<f64>() / len as f64;
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (len.max(2) - 1) as f64;
        Self { mean, var, len }
    }

    /// Whether this window's mean ELBO rose over `prev`'s by less than the larger of
    /// `tolerance × (|ELBO| + 1)` and two standard errors of the difference.
    ///
    /// A purely relative test never fires on a stochastic ELBO: with one draw per iteration
    /// the window means jitter by more than 1e-4 of the ELBO long after the optimum is reached
    /// (measured in `docs/PERFORMANCE.md`). Comparing the rise with its own noise stops once
    /// further progress is no longer measurable at this window length.
    pub(crate) fn flat_after(&self, prev: &Self, tolerance: f64) -> bool {
        let se = (self.var / self.len as f64 + prev.var / prev.len as f64).sqrt();
        self.mean - prev.mean < (tolerance * (self.mean.abs() + 1.0)).max(2.0 * se)
    }
}

/// Where the length scale starts: the prior's mode (Gamma(α, β): (α − 1)/β, or its mean when
/// α ≤ 1).
pub(crate) fn lengthscale_start(prior: crate::Prior) -> f64 {
    match prior {
        crate::Prior::Gamma { shape, rate } if shape > 1.0 => (shape - 1.0) / rate,
        crate::Prior::Gamma { shape, rate } => shape / rate,
        crate::Prior::HalfCauchy { scale } => scale,
        crate::Prior::Normal { mean, .. } => mean.abs().max(1e-3),
    }
}

/// Starts `q(r)` at the Laplace approximation of `p(r | g)` under the starting hyperparameters
/// (length scale at its prior mode, every noise variance at its starting value): the mean at the
/// MAP of `log N(r; 0, C₀) + Σ log σ(±(r_j − r_i))`, found by Newton's method (the objective is
/// strictly concave), and the covariance `(C₀⁻¹ + W)⁻¹` at that point — in the mean-field family
/// its best diagonal fit, variances `1 / (C₀⁻¹ + W)ᵢᵢ`; in the full-rank family the whole matrix,
/// as the reward block of the Cholesky factor (the hyperparameter rows stay as they start, with
/// no correlation to `r`). Adam then starts near the ELBO's plateau instead of climbing to it
/// from `μ = 0`: at N = 100–200 that saves one to four windows of iterations with posterior
/// means as close to a long run's (docs/PERFORMANCE.md). (Starting the noise's `q` at the
/// prior's log-space spread, π/2, instead of 0.1 as well was measured and is worse: ρ to a long
/// run fell to 0.981 on one of four data sets.) Costs a few `N × N` factorisations, a few
/// iterations' worth. Leaves `params` as they are if Newton's method does not end finite.
pub(crate) fn warm_start(problem: &PtrProblem, priors: &PtrPriors, family: Family, params: &mut [f64]) -> Result<()> {
    let n = problem.n();
    match family {
        Family::MeanField => {
            let lay = MeanFieldLayout { n };
            let log_noise = params[lay.m_s()].to_vec();
            let Some((r, precision)) = laplace_fit(problem, priors, params[MeanFieldLayout::M_L], &log_noise)? else {
                return Ok(());
            };
            params[lay.mu()].copy_from_slice(&r);
            for (i, w) in params[lay.w_r()].iter_mut().enumerate() {
                *w = -0.5 * precision[(i, i)].ln();
            }
        }
        Family::FullRank => {
            let lay = FullRankLayout { n };
            let log_noise = params[1..=n].to_vec();
            let Some((r, precision)) = laplace_fit(problem, priors, params[0], &log_noise)? else {
                return Ok(());
            };
            let cov = crate::linalg::Cholesky::new(&precision, "the warm start's precision C⁻¹ + W")?.inverse();
            let chol = crate::linalg::Cholesky::new(&cov, "the warm start's covariance (C⁻¹ + W)⁻¹")?;
            let l = chol.l();
            params[n + 1..lay.dim()].copy_from_slice(&r);
            for i in 0..n {
                for j in 0..i {
                    params[lay.l(n + 1 + i, n + 1 + j)] = l[(i, j)];
                }
                params[lay.l(n + 1 + i, n + 1 + i)] = l[(i, i)].ln();
            }
        }
    }
    Ok(())
}

/// One damped Newton step of a warm start from `r` toward the Newton point `newton`: the full
/// step, halved until the objective does not fall (rarely needed: the objective is concave; near
/// the optimum a full step may "lose" by rounding, hence the tolerance). Returns the new point,
/// its objective and the largest coordinate move.
pub(crate) fn damped_newton_step(
    r: &[f64],
    newton: &[f64],
    value: f64,
    objective: impl Fn(&[f64]) -> f64,
) -> (Vec<f64>, f64, f64) {
    let mut step = 1.0;
    loop {
        let next: Vec<f64> = r.iter().zip(newton).map(|(r, t)| r + step * (t - r)).collect();
        let next_value = objective(&next);
        if next_value >= value - 1e-12 * value.abs() || step < 1e-3 {
            let moved = r.iter().zip(&next).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            return (next, next_value, moved);
        }
        step *= 0.5;
    }
}

/// The Laplace approximation of `p(r | g)` at log length scale `log_l` and log noise variances
/// `log_noise`: the MAP `r` and the precision `C⁻¹ + W` there, or `None` when Newton's method
/// does not end finite.
fn laplace_fit(
    problem: &PtrProblem,
    priors: &PtrPriors,
    log_l: f64,
    log_noise: &[f64],
) -> Result<Option<(Vec<f64>, faer::Mat<f64>)>> {
    use crate::linalg::Cholesky;
    use crate::quadrature::sigmoid;
    let n = problem.n();
    let kernel = crate::kernel::Kernel { kind: priors.kernel, log_lengthscale: log_l, log_variance: 0.0 };
    let mut c = faer::Mat::zeros(n, n);
    let mut dk = faer::Mat::zeros(n, n);
    kernel.fill_symmetric_with_grad(&problem.dist, &mut c, &mut dk);
    drop(dk);
    for (i, u) in log_noise.iter().enumerate() {
        c[(i, i)] += u.exp();
    }
    let cinv = Cholesky::new(&c, "the PTR prior covariance K + Σ at the warm start")?.inverse();
    // Objective, and the precision C⁻¹ + W (W: the likelihood's curvature, a weighted graph
    // Laplacian) with the Newton right-hand side W r + ∇ log-likelihood.
    let objective = |r: &[f64]| -> f64 {
        let quad: f64 = (0..n).map(|j| r[j] * (0..n).map(|i| cinv[(i, j)] * r[i]).sum::<f64>()).sum();
        let lik: f64 =
            problem.pairs.iter().map(|p| crate::quadrature::log_sigmoid(p.sign() * (r[p.second] - r[p.first]))).sum();
        lik - 0.5 * quad
    };
    let mut a = faer::Mat::zeros(n, n);
    let system = |r: &[f64], a: &mut faer::Mat<f64>| -> Vec<f64> {
        let mut b = vec![0.0; n];
        for j in 0..n {
            for i in 0..n {
                a[(i, j)] = cinv[(i, j)];
            }
        }
        for p in &problem.pairs {
            if p.first == p.second {
                continue;
            }
            let (i, j, s) = (p.first, p.second, p.sign());
            let d = s * (r[j] - r[i]);
            let w = sigmoid(d) * sigmoid(-d);
            let g = s * sigmoid(-d);
            a[(i, i)] += w;
            a[(j, j)] += w;
            a[(i, j)] -= w;
            a[(j, i)] -= w;
            b[j] += g + w * (r[j] - r[i]);
            b[i] -= g + w * (r[j] - r[i]);
        }
        b
    };
    let mut r = vec![0.0; n];
    let mut value = objective(&r);
    for _ in 0..MAX_NEWTON_STEPS {
        // The Newton point solves (C⁻¹ + W) r' = W r + ∇ log-likelihood.
        let b = system(&r, &mut a);
        let newton = Cholesky::new(&a, "the warm start's Newton system C⁻¹ + W")?.solve_vec(&b);
        let (next, next_value, moved) = damped_newton_step(&r, &newton, value, objective);
        r = next;
        value = next_value;
        if moved < 1e-6 {
            break;
        }
    }
    if !r.iter().all(|v| v.is_finite()) {
        return Ok(None);
    }
    system(&r, &mut a);
    Ok(Some((r, a)))
}

/// Most Newton steps of the warm start (7–8 on the benchmark's data sets, N = 100–1000).
const MAX_NEWTON_STEPS: usize = 30;

pub(crate) fn initial_params(family: Family, n: usize, priors: &PtrPriors) -> Vec<f64> {
    // Start at the prior mode of l (Gamma(α, β): (α − 1)/β, or the mean when α ≤ 1), noise 1
    // (the HalfCauchy(1) median), rewards 0 with sd 0.5, hyperparameter sds 0.1.
    let l0 = lengthscale_start(priors.lengthscale);
    let s0 = match priors.noise {
        crate::Prior::HalfCauchy { scale } => scale,
        crate::Prior::Gamma { shape, rate } => shape / rate,
        crate::Prior::Normal { mean, .. } => mean.abs().max(1e-3),
    };
    let (sd_hyper, sd_r) = (0.1f64, 0.5f64);
    match family {
        Family::MeanField => {
            let lay = MeanFieldLayout { n };
            let mut p = vec![0.0; lay.len()];
            p[MeanFieldLayout::M_L] = l0.ln();
            p[MeanFieldLayout::W_L] = sd_hyper.ln();
            p[lay.m_s()].iter_mut().for_each(|v| *v = s0.ln());
            p[lay.w_s()].iter_mut().for_each(|v| *v = sd_hyper.ln());
            p[lay.w_r()].iter_mut().for_each(|v| *v = sd_r.ln());
            p
        }
        Family::FullRank => {
            let lay = FullRankLayout { n };
            let mut p = vec![0.0; lay.len()];
            p[0] = l0.ln();
            for i in 0..n {
                p[1 + i] = s0.ln();
            }
            for i in 0..lay.dim() {
                p[lay.l(i, i)] = if i <= n { sd_hyper.ln() } else { sd_r.ln() };
            }
            p
        }
    }
}

fn posterior_from(
    problem: &PtrProblem,
    priors: &PtrPriors,
    family: Family,
    p: &[f64],
    elbo_trace: Vec<f64>,
    converged: bool,
) -> PtrPosterior {
    let n = problem.n();
    match family {
        Family::MeanField => {
            let lay = MeanFieldLayout { n };
            PtrPosterior {
                priors: *priors,
                x: problem.x.clone(),
                log_lengthscale: (p[MeanFieldLayout::M_L], p[MeanFieldLayout::W_L].exp()),
                log_noise_mean: arr(&p[lay.m_s()]),
                log_noise_sd: p[lay.w_s()].iter().map(|w| w.exp()).collect(),
                reward_mean: arr(&p[lay.mu()]),
                reward_cov: RewardCov::Diagonal(p[lay.w_r()].iter().map(|w| (2.0 * w).exp()).collect()),
                elbo_trace,
                converged,
            }
        }
        Family::FullRank => {
            let lay = FullRankLayout { n };
            let d = lay.dim();
            let l = |i: usize, j: usize| {
                if j > i {
                    0.0
                } else if i == j {
                    p[lay.l(i, i)].exp()
                } else {
                    p[lay.l(i, j)]
                }
            };
            // Marginal covariance of z: L Lᵀ.
            let cov = |a: usize, b: usize| (0..d).map(|k| l(a, k) * l(b, k)).sum::<f64>();
            let r_cov = Array2::from_shape_fn((n, n), |(i, j)| cov(n + 1 + i, n + 1 + j));
            PtrPosterior {
                priors: *priors,
                x: problem.x.clone(),
                log_lengthscale: (p[0], cov(0, 0).sqrt()),
                log_noise_mean: arr(&p[1..=n]),
                log_noise_sd: (0..n).map(|i| cov(1 + i, 1 + i).sqrt()).collect(),
                reward_mean: arr(&p[n + 1..d]),
                reward_cov: RewardCov::Dense(r_cov),
                elbo_trace,
                converged,
            }
        }
    }
}
