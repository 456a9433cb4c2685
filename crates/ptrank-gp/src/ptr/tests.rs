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
    let eps = elbo.draw_eps(Family::MeanField, 2, &mut rng);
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
    let eps = elbo.draw_eps(Family::FullRank, 2, &mut rng);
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
    assert_eq!(p.pairs[1].i, 0);
    assert_eq!(p.pairs[2].i, 0);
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
