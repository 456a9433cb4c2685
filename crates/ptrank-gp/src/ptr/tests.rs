//! Tests of the PTR ELBO and its ADVI fit.

use ndarray::Array2;
use ptrank_core::{Silent, metrics::spearman_rho, rng_from_seed};
use rand::RngExt;

use super::model::{FullRankLayout, MeanFieldLayout};
use super::*;

fn small_problem(n: usize, seed: u64) -> PtrProblem {
    let mut rng = rng_from_seed(seed);
    let x = Array2::from_shape_fn((n, 2), |_| rng.random_range(-1.5..1.5));
    let mut pairs = Vec::new();
    for k in 0..3 * n {
        let a = k % n;
        let b = (k * 7 + 3) % n;
        pairs.push((a, b, x[[b, 0]] > x[[a, 0]]));
    }
    PtrProblem::new(x.view(), &pairs).unwrap()
}

/// An objective returning its value and gradient.
type Objective<'a> = dyn Fn(&[f64]) -> (f64, Vec<f64>) + 'a;

fn check_blocks(f: &Objective<'_>, params: &[f64], blocks: &[(&str, Vec<usize>)]) {
    let (_, grad) = f(params);
    let h = 1e-5;
    for (name, idx) in blocks {
        for &i in idx {
            let mut up = params.to_vec();
            up[i] += h;
            let mut down = params.to_vec();
            down[i] -= h;
            let fd = (f(&up).0 - f(&down).0) / (2.0 * h);
            let tol = 1e-5 * (1.0 + fd.abs());
            assert!(
                (grad[i] - fd).abs() < tol,
                "block {name}, index {i}: analytic {} vs finite difference {fd}",
                grad[i]
            );
        }
    }
}

#[test]
fn mean_field_gradient_matches_finite_differences_in_every_block() {
    let problem = small_problem(6, 1);
    let n = problem.n();
    let elbo = PtrElbo::new(&problem, PtrPriors::default(), 20);
    let lay = MeanFieldLayout { n };
    let mut rng = rng_from_seed(2);
    let params: Vec<f64> = (0..lay.len()).map(|_| rng.random_range(-0.6..0.6)).collect();
    let eps = elbo.draw_eps(Family::MeanField, 2, 0, &mut rng);
    let f = |p: &[f64]| elbo.mean_field(p, &eps).unwrap();
    let blocks = vec![
        ("m_l", vec![MeanFieldLayout::M_L]),
        ("log sd l", vec![MeanFieldLayout::W_L]),
        ("m_s", lay.m_s().collect()),
        ("log sd s", lay.w_s().collect()),
        ("mu", lay.mu().collect()),
        ("log sd r", lay.w_r().collect()),
    ];
    check_blocks(&f, &params, &blocks);
}

#[test]
fn full_rank_gradient_matches_finite_differences_in_every_block() {
    let problem = small_problem(4, 3);
    let n = problem.n();
    let elbo = PtrElbo::new(&problem, PtrPriors::default(), 20);
    let lay = FullRankLayout { n };
    let mut rng = rng_from_seed(4);
    let params: Vec<f64> = (0..lay.len()).map(|_| rng.random_range(-0.4..0.4)).collect();
    let eps = elbo.draw_eps(Family::FullRank, 2, 0, &mut rng);
    let f = |p: &[f64]| elbo.full_rank(p, &eps).unwrap();
    let d = lay.dim();
    let blocks = vec![
        ("mean", (0..d).collect()),
        ("log diag L", (0..d).map(|i| lay.l(i, i)).collect()),
        ("off-diagonal L", (1..d).flat_map(|i| (0..i).map(move |j| (i, j))).map(|(i, j)| lay.l(i, j)).collect()),
    ];
    check_blocks(&f, &params, &blocks);
}

#[test]
fn duplicates_share_one_reward() {
    let x = ndarray::array![[0.0], [1.0], [0.0], [2.0], [-0.0]];
    let p = PtrProblem::new(x.view(), &[(0, 1, true), (2, 3, true), (4, 1, true)]).unwrap();
    assert_eq!(p.n(), 3);
    assert_eq!(p.pairs[1].first, 0);
    assert_eq!(p.pairs[2].first, 0);
}

fn monotone_fit(family: Family, iters: usize) -> f64 {
    // 30 states on a line, comparisons by time order along it.
    let n = 30;
    let x = Array2::from_shape_fn((n, 1), |(i, _)| i as f64 * 0.2);
    let mut rng = rng_from_seed(7);
    let pairs: Vec<_> = (0..300)
        .map(|_| {
            let a = rng.random_range(0..n);
            let b = rng.random_range(0..n);
            (a.min(b), a.max(b), true)
        })
        .filter(|(a, b, _)| a != b)
        .collect();
    let problem = PtrProblem::new(x.view(), &pairs).unwrap();
    let cfg = AdviConfig { family, max_iterations: iters, ..Default::default() };
    let post = fit_ptr(&problem, &PtrPriors::default(), &cfg, &mut rng_from_seed(8), &mut Silent).unwrap();
    let truth: Vec<f64> = (0..n).map(|i| i as f64).collect();
    let (mean, var) = PtrPredictor::new(post).unwrap().predict(x.view()).unwrap();
    assert!(var.iter().all(|v| *v > 0.0 && v.is_finite()));
    spearman_rho(mean.as_slice().unwrap(), &truth).unwrap()
}

#[test]
fn mean_field_recovers_a_monotone_reward() {
    assert!(monotone_fit(Family::MeanField, 3000) > 0.95);
}

#[test]
fn full_rank_recovers_a_monotone_reward() {
    assert!(monotone_fit(Family::FullRank, 3000) > 0.9);
}

#[test]
fn same_seed_same_posterior() {
    let problem = small_problem(10, 5);
    let cfg = AdviConfig { max_iterations: 250, ..Default::default() };
    let fit = |s| fit_ptr(&problem, &PtrPriors::default(), &cfg, &mut rng_from_seed(s), &mut Silent).unwrap();
    let (a, b, c) = (fit(1), fit(1), fit(2));
    assert_eq!(a, b);
    assert_ne!(a.reward_mean, c.reward_mean);
}

#[test]
fn hutchinson_trace_is_unbiased_for_the_exact_trace() {
    use super::model::trace_cinv_s_cinv_dk;
    use crate::kernel::{Kernel, KernelKind};
    use crate::linalg::Cholesky;
    let problem = small_problem(12, 5);
    let n = problem.n();
    let kernel = Kernel { kind: KernelKind::Matern32, log_lengthscale: 0.3, log_variance: 0.0 };
    let mut c = faer::Mat::<f64>::zeros(n, n);
    let mut dk = faer::Mat::<f64>::zeros(n, n);
    for i in 0..n {
        for j in 0..n {
            let (k, g) = kernel.eval_with_grad(problem.dist[(i, j)]);
            c[(i, j)] = k + if i == j { 0.2 } else { 0.0 };
            dk[(i, j)] = g;
        }
    }
    let cinv = Cholesky::new(&c, "test").unwrap().inverse();
    let mut rng = rng_from_seed(9);
    let s2: Vec<f64> = (0..n).map(|_| rng.random_range(0.05..1.0)).collect();
    let exact = trace_cinv_s_cinv_dk(&cinv, &dk, &s2, &[]);
    // The exact trace against a plain triple loop.
    let mut direct = 0.0;
    for i in 0..n {
        for j in 0..n {
            let m: f64 = (0..n).map(|k| cinv[(i, k)] * s2[k] * cinv[(k, j)]).sum();
            direct += m * dk[(j, i)];
        }
    }
    assert!((exact - direct).abs() < 1e-9 * direct.abs().max(1.0), "{exact} vs {direct}");
    // Many probes average to the exact value; a single draw differs from it.
    let draws = 4000;
    let mut total = 0.0;
    for _ in 0..draws {
        let z: Vec<f64> = (0..4 * n).map(|_| if rng.random_bool(0.5) { 1.0 } else { -1.0 }).collect();
        total += trace_cinv_s_cinv_dk(&cinv, &dk, &s2, &z);
    }
    let mean = total / draws as f64;
    assert!((mean - exact).abs() < 0.02 * exact.abs(), "Hutchinson mean {mean} vs exact {exact}");
}

#[test]
fn convergence_check_stops_early_at_the_long_run_posterior() {
    // 60 noisy 2-D states: the ELBO estimate jitters, so only a noise-aware check can fire.
    let problem = small_problem(60, 11);
    let fit = |tolerance: f64, max_iterations: usize| {
        let cfg = AdviConfig { tolerance, max_iterations, ..Default::default() };
        fit_ptr(&problem, &PtrPriors::default(), &cfg, &mut rng_from_seed(3), &mut Silent).unwrap()
    };
    let early = fit(1e-4, 10_000);
    let long = fit(0.0, 5_000);
    assert!(early.converged && !long.converged);
    assert!(early.elbo_trace.len() < 2_000, "stopped after {} iterations", early.elbo_trace.len());
    let rho = spearman_rho(early.reward_mean.as_slice().unwrap(), long.reward_mean.as_slice().unwrap()).unwrap();
    assert!(rho > 0.98, "early vs long Spearman {rho}");
    let tail = |p: &PtrPosterior| p.elbo_trace[p.elbo_trace.len() - 100..].iter().sum::<f64>() / 100.0;
    assert!(tail(&early) > tail(&long) - 3.0, "early ELBO {} vs long {}", tail(&early), tail(&long));
}

#[test]
fn dense_elbo_equals_a_brute_force_monte_carlo_estimate() {
    use crate::kernel::Kernel;
    use crate::linalg::Cholesky;
    use crate::quadrature::log_sigmoid;
    use faer::Mat;
    use rand_distr::{Distribution, StandardNormal};

    let xs = [-1.1, -0.3, 0.4, 1.2];
    let n = xs.len();
    let x = Array2::from_shape_vec((n, 1), xs.to_vec()).unwrap();
    let pairs = [(0, 1, true), (1, 2, true), (0, 3, true), (3, 2, false), (2, 1, true), (0, 2, true)];
    let problem = PtrProblem::new(x.view(), &pairs).unwrap();
    let priors = PtrPriors::default();
    let elbo = PtrElbo::new(&problem, priors, 20);
    let lay = MeanFieldLayout { n };
    let mut params = vec![0.0; lay.len()];
    params[MeanFieldLayout::M_L] = 1.2f64.ln();
    params[MeanFieldLayout::W_L] = 0.3f64.ln();
    let (m_s, mu) = ([-1.0, -0.5, -1.5, -0.8], [-0.5, 0.1, 0.4, 0.9]);
    for i in 0..n {
        params[lay.m_s().start + i] = m_s[i];
        params[lay.w_s().start + i] = 0.4f64.ln();
        params[lay.mu().start + i] = mu[i];
        params[lay.w_r().start + i] = 0.5f64.ln();
    }
    let mean_se = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
        (m, (var / v.len() as f64).sqrt())
    };
    // Our estimator: r integrated in closed form and by quadrature, hyperparameters sampled.
    let mut rng = rng_from_seed(11);
    let ours: Vec<f64> = (0..20_000)
        .map(|_| elbo.mean_field(&params, &elbo.draw_eps(Family::MeanField, 1, 0, &mut rng)).unwrap().0)
        .collect();
    // Brute force: every coordinate z = (log l, log σ², r) drawn from q, and
    // log p(g | r) + log N(r; 0, K_l + Σ) + log p(log l) + Σ log p(log σ²ᵢ) − log q(z).
    let log_normal =
        |v: f64, m: f64, s: f64| -0.5 * ((v - m) / s).powi(2) - s.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln();
    let draw = |rng: &mut dyn rand::Rng| -> f64 { StandardNormal.sample(rng) };
    let brute: Vec<f64> = (0..200_000)
        .map(|_| {
            let ul = 1.2f64.ln() + 0.3 * draw(&mut rng);
            let us: Vec<f64> = (0..n).map(|i| m_s[i] + 0.4 * draw(&mut rng)).collect();
            let r: Vec<f64> = (0..n).map(|i| mu[i] + 0.5 * draw(&mut rng)).collect();
            let mut log_q = log_normal(ul, 1.2f64.ln(), 0.3);
            log_q += (0..n).map(|i| log_normal(us[i], m_s[i], 0.4) + log_normal(r[i], mu[i], 0.5)).sum::<f64>();
            let lik: f64 = pairs.iter().map(|&(a, b, g)| log_sigmoid(if g { 1.0 } else { -1.0 } * (r[b] - r[a]))).sum();
            let k = Kernel { kind: priors.kernel, log_lengthscale: ul, log_variance: 0.0 };
            let c = Mat::from_fn(n, n, |i, j| k.eval((xs[i] - xs[j]).abs()) + if i == j { us[i].exp() } else { 0.0 });
            let chol = Cholesky::new(&c, "test").unwrap();
            let a = chol.solve_vec(&r);
            let quad: f64 = r.iter().zip(&a).map(|(r, a)| r * a).sum();
            let log_prior_r = -0.5 * quad - 0.5 * chol.log_det() - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
            let hyper = priors.lengthscale.log_density_of_log(ul).0
                + us.iter().map(|&u| priors.noise.log_density_of_log(u).0).sum::<f64>();
            lik + log_prior_r + hyper - log_q
        })
        .collect();
    let ((a, sa), (b, sb)) = (mean_se(&ours), mean_se(&brute));
    let tol = 4.0 * (sa * sa + sb * sb).sqrt();
    assert!((a - b).abs() < tol, "ELBO estimator {a} ± {sa} vs brute-force Monte Carlo {b} ± {sb}");
    assert!(tol < 0.01 * b.abs(), "the check is too loose to mean anything: ± {tol} on {b}");
}

/// ELBO values and gradients of the dense families on fixed inputs, concatenated: mean-field
/// (with trace probes), then full-rank.
fn elbo_fingerprint() -> Vec<f64> {
    let problem = small_problem(80, 11);
    let n = problem.n();
    let elbo = PtrElbo::new(&problem, PtrPriors::default(), 20);
    let mut rng = rng_from_seed(12);
    let mut out = Vec::new();
    // Mean field: rewards spread over ±3 so that comparisons reach the sigmoid's tails.
    let lay = MeanFieldLayout { n };
    let mut p: Vec<f64> = (0..lay.len()).map(|_| rng.random_range(-0.6..0.6)).collect();
    for i in lay.mu() {
        p[i] *= 5.0;
    }
    let eps = elbo.draw_eps(Family::MeanField, 2, 8, &mut rng);
    let (v, g) = elbo.mean_field(&p, &eps).unwrap();
    out.push(v);
    out.extend(g);
    // Full rank on a smaller problem (its parameters grow as N²).
    let small = small_problem(20, 13);
    let small_elbo = PtrElbo::new(&small, PtrPriors::default(), 20);
    let lay = FullRankLayout { n: small.n() };
    let p: Vec<f64> = (0..lay.len()).map(|i| ((i as f64) * 0.37).sin() * 0.3).collect();
    let eps = small_elbo.draw_eps(Family::FullRank, 2, 0, &mut rng);
    let (v, g) = small_elbo.full_rank(&p, &eps).unwrap();
    out.push(v);
    out.extend(g);
    out
}

/// The vectorised likelihood and kernel must not move the ELBO or its gradient by more than
/// 1e-8 relative from the scalar libm implementation of commit 33e98a8, whose numbers are in the
/// fixture (`PTRANK_WRITE_ELBO_FINGERPRINT=FILE` writes this build's instead). The fixture held
/// the inducing-point ELBO too, until that model gained per-state offsets (issue 17) and with
/// them a different value; its gradients are checked against finite differences instead.
#[test]
fn elbo_and_gradient_match_the_scalar_implementation() {
    let got = elbo_fingerprint();
    if let Ok(path) = std::env::var("PTRANK_WRITE_ELBO_FINGERPRINT") {
        let text: Vec<String> = got.iter().map(|v| format!("{v:e}")).collect();
        std::fs::write(path, text.join("\n") + "\n").unwrap();
        return;
    }
    let want: Vec<f64> =
        include_str!("../../tests/fixtures/elbo-fingerprint-33e98a8.txt").lines().map(|l| l.parse().unwrap()).collect();
    assert_eq!(got.len(), want.len());
    // Relative to the size of each block's gradient, so that components near zero are judged
    // against the gradient's scale rather than against themselves.
    let scale = want.iter().fold(0.0f64, |a, b| a.max(b.abs()));
    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
        assert!((g - w).abs() <= 1e-8 * w.abs().max(1e-3 * scale), "entry {i}: {g:e} vs {w:e}");
    }
}

/// The warm start is the Laplace fit: the log joint's gradient in `r` vanishes at its mean, and
/// each variance is the inverse of the log joint's curvature (finite differences), under the
/// starting hyperparameters, which it leaves where the cold start puts them.
#[test]
fn warm_start_is_the_laplace_fit_under_the_starting_hyperparameters() {
    let problem = small_problem(30, 4);
    let n = problem.n();
    let priors = PtrPriors::default();
    let lay = MeanFieldLayout { n };
    let mut params = super::fit::initial_params(Family::MeanField, n, &priors);
    let cold = params.clone();
    super::fit::warm_start(&problem, &priors, Family::MeanField, &mut params).unwrap();
    let elbo = PtrElbo::new(&problem, priors, 20);
    let (ul, us) = (params[MeanFieldLayout::M_L], params[lay.m_s()].to_vec());
    assert_eq!((ul, &us[..]), (cold[MeanFieldLayout::M_L], &cold[lay.m_s()]), "hyperparameter means stay");
    let grad = |r: &[f64]| -> Vec<f64> {
        let prior = elbo.prior_term(ul, &us, r, None).unwrap();
        let (_, lik) = elbo.likelihood_at(r);
        prior.d_mu.iter().zip(&lik).map(|(a, b)| a + b).collect()
    };
    let mu = params[lay.mu()].to_vec();
    assert!(mu.iter().any(|m| m.abs() > 0.1), "the start moved off 0");
    let g = grad(&mu);
    assert!(g.iter().all(|v| v.abs() < 1e-6), "gradient at the warm start: {g:?}");
    let h = 1e-5;
    for i in 0..n {
        let (mut up, mut down) = (mu.clone(), mu.clone());
        up[i] += h;
        down[i] -= h;
        let curvature = -(grad(&up)[i] - grad(&down)[i]) / (2.0 * h);
        let s2 = (2.0 * params[lay.w_r().start + i]).exp();
        assert!((s2 * curvature - 1.0).abs() < 1e-6, "state {i}: s² {s2} vs 1/curvature {}", 1.0 / curvature);
    }
    for block in [lay.m_s(), lay.w_s()] {
        assert_eq!(params[block.clone()], cold[block]);
    }
}

/// The full-rank warm start is the same Laplace fit with its whole covariance: the reward block
/// of `L Lᵀ` inverts the log joint's Hessian (by finite differences); the hyperparameter rows of
/// `L` stay as they start.
#[test]
fn full_rank_warm_start_carries_the_laplace_covariance() {
    let problem = small_problem(20, 4);
    let n = problem.n();
    let priors = PtrPriors::default();
    let lay = FullRankLayout { n };
    let mut params = super::fit::initial_params(Family::FullRank, n, &priors);
    let cold = params.clone();
    super::fit::warm_start(&problem, &priors, Family::FullRank, &mut params).unwrap();
    let elbo = PtrElbo::new(&problem, priors, 20);
    let (ul, us) = (params[0], params[1..=n].to_vec());
    assert_eq!(params[..=n], cold[..=n], "hyperparameter means stay");
    for i in 0..=n {
        for j in 0..=i {
            assert_eq!(params[lay.l(i, j)], cold[lay.l(i, j)], "L[{i}][{j}] of the hyperparameters stays");
        }
    }
    let grad = |r: &[f64]| -> Vec<f64> {
        let prior = elbo.prior_term(ul, &us, r, None).unwrap();
        let (_, lik) = elbo.likelihood_at(r);
        prior.d_mu.iter().zip(&lik).map(|(a, b)| a + b).collect()
    };
    let mu = params[n + 1..lay.dim()].to_vec();
    assert!(mu.iter().any(|m| m.abs() > 0.1), "the start moved off 0");
    assert!(grad(&mu).iter().all(|v| v.abs() < 1e-6), "gradient at the warm start");
    let l = |i: usize, j: usize| match j.cmp(&i) {
        std::cmp::Ordering::Greater => 0.0,
        std::cmp::Ordering::Equal => params[lay.l(i, i)].exp(),
        std::cmp::Ordering::Less => params[lay.l(i, j)],
    };
    let d = lay.dim();
    let cov = |a: usize, b: usize| (0..d).map(|k| l(n + 1 + a, k) * l(n + 1 + b, k)).sum::<f64>();
    let h = 1e-5;
    // Column k of the negative Hessian, then (cov · H)[i][k] must be the identity.
    for k in 0..n {
        let (mut up, mut down) = (mu.clone(), mu.clone());
        up[k] += h;
        down[k] -= h;
        let (gu, gd) = (grad(&up), grad(&down));
        let column: Vec<f64> = gu.iter().zip(&gd).map(|(u, d)| -(u - d) / (2.0 * h)).collect();
        for i in 0..n {
            let product: f64 = (0..n).map(|j| cov(i, j) * column[j]).sum();
            let want = if i == k { 1.0 } else { 0.0 };
            assert!((product - want).abs() < 1e-5, "(Σ H)[{i}][{k}] = {product}");
        }
    }
}

/// Full-rank warm and cold starts reach the same posterior.
#[test]
fn full_rank_warm_and_cold_starts_agree() {
    let problem = small_problem(25, 5);
    let fit = |warm_start: bool| {
        let cfg = AdviConfig { warm_start, family: Family::FullRank, ..Default::default() };
        fit_ptr(&problem, &PtrPriors::default(), &cfg, &mut rng_from_seed(3), &mut Silent).unwrap()
    };
    let (warm, cold) = (fit(true), fit(false));
    let rho = spearman_rho(warm.reward_mean.as_slice().unwrap(), cold.reward_mean.as_slice().unwrap()).unwrap();
    assert!(rho > 0.99, "warm vs cold: rho {rho}");
    assert!(warm.converged && cold.converged);
}

/// Warm and cold starts reach the same posterior; the warm one sooner.
#[test]
fn warm_and_cold_starts_agree() {
    let problem = small_problem(60, 5);
    let fit = |warm_start: bool| {
        let cfg = AdviConfig { warm_start, ..Default::default() };
        fit_ptr(&problem, &PtrPriors::default(), &cfg, &mut rng_from_seed(3), &mut Silent).unwrap()
    };
    let (warm, cold) = (fit(true), fit(false));
    let rho = spearman_rho(warm.reward_mean.as_slice().unwrap(), cold.reward_mean.as_slice().unwrap()).unwrap();
    assert!(rho > 0.99, "warm vs cold: rho {rho}");
    assert!(warm.converged && cold.converged);
    assert!(warm.elbo_trace.len() <= cold.elbo_trace.len(), "{} vs {}", warm.elbo_trace.len(), cold.elbo_trace.len());
}

/// The vectorised half-Cauchy hyperprior equals the scalar densities (values and gradients).
#[test]
fn batched_noise_hyperprior_is_the_scalar_one() {
    let problem = small_problem(5, 1);
    for scale in [1.0, 0.3, 7.0] {
        let priors = PtrPriors { noise: crate::Prior::HalfCauchy { scale }, ..Default::default() };
        let elbo = PtrElbo::new(&problem, priors, 13);
        let us: Vec<f64> = (-400..=400).map(|i| i as f64 * 0.1).collect();
        let (value, gl, g) = elbo.hyperprior(0.3, &us);
        let (vl, wl) = priors.lengthscale.log_density_of_log(0.3);
        let mut want = vl;
        for (u, got) in us.iter().zip(&g) {
            let (v, d) = priors.noise.log_density_of_log(*u);
            want += v;
            assert!((got - d).abs() < 1e-14, "u = {u}: gradient {got} vs {d}");
        }
        assert_eq!(gl, wl);
        assert!((value - want).abs() < 1e-12 * want.abs(), "{value} vs {want}");
    }
}

#[test]
fn posterior_predictions_at_training_states_are_q_r() {
    // 30 states on a line ranked by position, but state 12 compared as the best of all: its
    // own q(r) carries it (its noise variance lets it sit off the smooth GP), the paper's
    // conditioning k(x)ᵀC⁻¹μ does not.
    let n = 30;
    let x = Array2::from_shape_fn((n, 1), |(i, _)| i as f64 * 0.2);
    let truth = |i: usize| if i == 12 { 100.0 } else { i as f64 };
    let mut rng = rng_from_seed(7);
    let pairs: Vec<_> = (0..20 * n)
        .map(|_| (rng.random_range(0..n), rng.random_range(0..n)))
        .filter(|(a, b)| a != b)
        .map(|(a, b)| (a, b, truth(b) > truth(a)))
        .collect();
    let problem = PtrProblem::new(x.view(), &pairs).unwrap();
    let post =
        fit_ptr(&problem, &PtrPriors::default(), &AdviConfig::default(), &mut rng_from_seed(8), &mut Silent).unwrap();
    let (mu, s2) = match &post.reward_cov {
        RewardCov::Diagonal(s2) => (post.reward_mean.clone(), s2.clone()),
        RewardCov::Dense(_) => unreachable!("mean-field by default"),
    };
    let pred = PtrPredictor::new(post).unwrap();
    let (sm, sv) = pred.predict_with(x.view(), AtTrainingStates::Smooth).unwrap();
    assert_eq!((sm.clone(), sv), pred.predict(x.view()).unwrap());
    let (pm, pv) = pred.predict_with(x.view(), AtTrainingStates::Posterior).unwrap();
    assert_eq!((pm.clone(), pv), (mu, s2));
    let argmax = |v: &ndarray::Array1<f64>| v.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).unwrap().0;
    assert_eq!(argmax(&pm), 12, "q(r) mean {pm:.2}");
    assert_ne!(argmax(&sm), 12, "smooth {sm:.2}");
    // A state between two training states gets the smooth prediction either way.
    let between = Array2::from_shape_vec((1, 1), vec![0.1]).unwrap();
    assert_eq!(
        pred.predict_with(between.view(), AtTrainingStates::Posterior).unwrap(),
        pred.predict(between.view()).unwrap()
    );
}

#[test]
fn repeated_comparisons_are_merged_without_changing_the_likelihood() {
    // Every outcome three times, once written the other way round (b, a, !g), and a tie.
    let mut rng = rng_from_seed(4);
    let n = 12;
    let x = Array2::from_shape_fn((n, 1), |(i, _)| i as f64 * 0.3);
    let mut pairs = Vec::new();
    for _ in 0..40 {
        let (a, b) = (rng.random_range(0..n), rng.random_range(0..n));
        let g = rng.random_range(0.0..1.0) < 0.7;
        pairs.extend([(a, b, g), (a, b, g), (b, a, !g)]);
    }
    pairs.push((3, 3, true));
    let problem = PtrProblem::new(x.view(), &pairs).unwrap();
    let elbo = PtrElbo::new(&problem, PtrPriors::default(), 13);
    let mu: Vec<f64> = (0..n).map(|_| rng.random_range(-2.0..2.0)).collect();
    let s2: Vec<f64> = (0..n).map(|_| rng.random_range(0.01..2.0)).collect();
    // The sums one comparison at a time, with the scalar rule and libm.
    let (mut value, mut d_mu, mut d_s2, mut at, mut grad) = (0.0, vec![0.0; n], vec![0.0; n], 0.0, vec![0.0; n]);
    for p in &problem.pairs {
        if p.first == p.second {
            // r − r = 0 whatever q(r) is.
            value += crate::quadrature::log_sigmoid(0.0);
            at += crate::quadrature::log_sigmoid(0.0);
            continue;
        }
        let s = p.sign();
        let (v, gm, gv) =
            elbo.quadrature.expected_log_sigmoid(s * (mu[p.second] - mu[p.first]), s2[p.first] + s2[p.second]);
        value += v;
        d_mu[p.second] += s * gm;
        d_mu[p.first] -= s * gm;
        d_s2[p.first] += gv;
        d_s2[p.second] += gv;
        let d = s * (mu[p.second] - mu[p.first]);
        at += crate::quadrature::log_sigmoid(d);
        grad[p.second] += s * crate::quadrature::sigmoid(-d);
        grad[p.first] -= s * crate::quadrature::sigmoid(-d);
    }
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1.0);
    let (v, gm, gv) = elbo.expected_likelihood(&mu, &s2);
    assert!(close(v, value), "{v} vs {value}");
    assert!(gm.iter().zip(&d_mu).chain(gv.iter().zip(&d_s2)).all(|(a, b)| close(*a, *b)));
    let (v, g) = elbo.likelihood_at(&mu);
    assert!(close(v, at), "{v} vs {at}");
    assert!(g.iter().zip(&grad).all(|(a, b)| close(*a, *b)));
    // At most one distinct outcome per draw, and every tie counted.
    let ties = problem.pairs.iter().filter(|p| p.first == p.second).count();
    assert!(ties >= 1 && elbo.merged.ties == ties);
    assert!(elbo.merged.loser.len() <= 40 - (ties - 1) / 3, "{} outcomes", elbo.merged.loser.len());
}

#[test]
fn adaptive_quadrature_is_within_the_rules_tolerance_of_the_fixed_one() {
    // Comparison variances from ≈ 0.02 to ≈ 4.4: every class, and the configured rule beyond the last.
    let problem = small_problem(40, 9);
    let fixed = PtrElbo::new(&problem, PtrPriors::default(), 13);
    let adaptive = PtrElbo::new(&problem, PtrPriors::default(), 13).with_adaptive_quadrature(true);
    let mut rng = rng_from_seed(10);
    let mu: Vec<f64> = (0..40).map(|_| rng.random_range(-3.0..3.0)).collect();
    let s2: Vec<f64> = (0..40).map(|i| 0.01 * (1.15f64).powi(i)).collect();
    let (fv, fm, fs) = fixed.expected_likelihood(&mu, &s2);
    let (av, am, as_) = adaptive.expected_likelihood(&mu, &s2);
    // Each term within the tolerance, so each sum within it times the terms it sums.
    let terms = problem.pairs.len() as f64;
    let tol = crate::quadrature::QUADRATURE_TOLERANCE;
    assert!((fv - av).abs() <= tol * terms, "{fv} vs {av}");
    assert!(fv != av, "the classes were used");
    for (a, b) in fm.iter().zip(&am).chain(fs.iter().zip(&as_)) {
        assert!((a - b).abs() <= tol * terms, "{a} vs {b}");
    }
    // Off, it is the fixed rule bit for bit.
    let off = PtrElbo::new(&problem, PtrPriors::default(), 13).with_adaptive_quadrature(false);
    assert_eq!(off.expected_likelihood(&mu, &s2), (fv, fm, fs));
}
