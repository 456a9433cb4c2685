#![allow(clippy::unwrap_used)]
//! The BO-UCB scanning policy: finds a peak, is reproducible, refuses bad observations, stops on
//! convergence.

use ptrank_core::rng_from_seed;
use ptrank_plan::{BayesOptConfig, BayesOptUcb, Pose};
use rand::RngExt;
use rand_distr::{Distribution, Normal};

/// A Gaussian bump of amplitude `height` and width `width` (metres) at `peak`.
fn bump(peak: Pose, width: f64, height: f64) -> impl Fn(Pose) -> f64 {
    move |p: Pose| {
        let d2: f64 = p.iter().zip(&peak).map(|(a, b)| (a - b).powi(2)).sum();
        height * (-0.5 * d2 / (width * width)).exp()
    }
}

fn dist(a: Pose, b: Pose) -> f64 {
    a.iter().zip(&b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt()
}

#[test]
fn finds_the_peak_of_a_noisy_bump() {
    // An 8 mm bump inside the default 50 × 50 × 30 mm box, on the scale of the GP's length
    // scale bound (10 mm); its height 3 is well above the prior's UCB of 1 far from data.
    let (peak, height) = ([0.031, 0.018, 0.012], 3.0);
    let f = bump(peak, 0.008, height);
    let mut noise_rng = rng_from_seed(11);
    let noise = Normal::new(0.0, 0.05).unwrap();
    let cfg = BayesOptConfig { max_steps: 150, ..BayesOptConfig::default() };
    let mut bo = BayesOptUcb::new(cfg.clone(), 3).unwrap();
    let trace = bo.run(|p| f(p) + noise.sample(&mut noise_rng)).unwrap();
    let (best, _) = trace.best.unwrap();
    assert!(dist(best, peak) < 3e-3, "best pose {best:?} is {:.2} mm from the peak", dist(best, peak) * 1e3);
    // The bump fills a few percent of the box: uniform poses score ≈ 0.1 of its height on
    // average (≈ 0.29 here), the best pose ≥ 0.93 of it.
    let mut rng = rng_from_seed(12);
    let random_mean = (0..2000)
        .map(|_| f(std::array::from_fn(|d| cfg.lower[d] + rng.random::<f64>() * (cfg.upper[d] - cfg.lower[d]))))
        .sum::<f64>()
        / 2000.0;
    assert!(f(best) > 5.0 * random_mean, "best pose scores {:.3}, random poses {random_mean:.3} on average", f(best));
    // Once found, the peak is exploited: the last asks sit on the bump, not spread over the box.
    let tail = &trace.observations[trace.observations.len() - 10..];
    let tail_mean = tail.iter().map(|(p, _)| f(*p)).sum::<f64>() / tail.len() as f64;
    assert!(
        tail_mean > 0.5 * height && tail_mean > 3.0 * random_mean,
        "the last 10 of {} asks score {tail_mean:.3} on average (height {height}, random poses {random_mean:.3}): {:?}",
        trace.observations.len(),
        tail.iter().map(|(p, _)| *p).collect::<Vec<_>>()
    );
}

#[test]
fn same_seed_same_trajectory() {
    let f = bump([0.02, 0.03, 0.01], 0.008, 2.0);
    let trial = |seed: u64| {
        let cfg = BayesOptConfig { max_steps: 25, ..BayesOptConfig::default() };
        let mut bo = BayesOptUcb::new(cfg, seed).unwrap();
        bo.run(&f).unwrap();
        bo.asked().to_vec()
    };
    let a = trial(5);
    assert_eq!(a.len(), 25);
    assert_eq!(a, trial(5));
    assert_ne!(a, trial(6));
}

#[test]
fn bad_tells_are_refused_and_change_nothing() {
    let mut bo = BayesOptUcb::new(BayesOptConfig::default(), 0).unwrap();
    let inside = [0.01, 0.01, 0.01];
    for (pose, reward, says) in [
        (inside, f64::NAN, "not finite"),
        (inside, f64::INFINITY, "not finite"),
        ([f64::NAN, 0.01, 0.01], 1.0, "not finite"),
        ([0.01, 0.06, 0.01], 1.0, "outside the search box"),
        ([0.01, 0.01, -0.001], 1.0, "outside the search box"),
    ] {
        let err = bo.tell(pose, reward).unwrap_err().to_string();
        assert!(err.contains(says), "{err}");
    }
    assert_eq!(bo.steps(), 0);
    assert!(bo.best().is_none());
    bo.tell(inside, 0.5).unwrap();
    assert_eq!(bo.steps(), 1);
    assert_eq!(bo.best().unwrap().0, inside);
}

#[test]
fn converges_before_max_steps_on_an_easy_function() {
    let peak = [0.025, 0.02, 0.015];
    let f = bump(peak, 0.008, 5.0);
    let cfg = BayesOptConfig { max_steps: 200, ..BayesOptConfig::default() };
    let mut bo = BayesOptUcb::new(cfg, 1).unwrap();
    let trace = bo.run(&f).unwrap();
    assert!(trace.converged && trace.observations.len() < 200, "{} steps", trace.observations.len());
    assert!(bo.converged());
    assert!(dist(trace.best.unwrap().0, peak) < 3e-3);
}

#[test]
fn posterior_is_the_prior_before_data_and_tracks_observations_after() {
    let mut bo = BayesOptUcb::new(BayesOptConfig::default(), 2).unwrap();
    let (m, s) = bo.posterior(&[[0.01, 0.01, 0.01], [0.04, 0.04, 0.02]]).unwrap();
    assert_eq!((m, s), (vec![0.0, 0.0], vec![1.0, 1.0]));
    let here = [0.02, 0.02, 0.02];
    for _ in 0..4 {
        bo.tell(here, 2.0).unwrap();
    }
    let far = [0.045, 0.045, 0.0];
    let (m, s) = bo.posterior(&[here, far]).unwrap();
    // Four observations of 2 with noise 0.5: the posterior mean there is 2·4/(4 + 0.5).
    assert!((m[0] - 8.0 / 4.5).abs() < 1e-6, "{m:?}");
    assert!(s[0] < s[1] && (s[1] - 1.0).abs() < 1e-6);
}

#[test]
fn random_start_then_gp_asks_stay_in_the_box() {
    let cfg = BayesOptConfig { lower: [-0.01, 0.1, 0.2], upper: [0.01, 0.15, 0.21], ..BayesOptConfig::default() };
    let mut bo = BayesOptUcb::new(cfg.clone(), 4).unwrap();
    let mut rng = rng_from_seed(4);
    for _ in 0..20 {
        let p = bo.ask().unwrap();
        for d in 0..3 {
            assert!(p[d] >= cfg.lower[d] && p[d] <= cfg.upper[d], "{p:?}");
        }
        let r: f64 = Normal::new(0.0, 1.0).unwrap().sample(&mut rng);
        bo.tell(p, r).unwrap();
    }
}

#[test]
fn invalid_configs_are_refused() {
    let bad = [
        BayesOptConfig { lower: [0.0, 0.0, 0.03], ..BayesOptConfig::default() },
        BayesOptConfig { beta: -1.0, ..BayesOptConfig::default() },
        BayesOptConfig { grid: [0, 3, 3], ..BayesOptConfig::default() },
        BayesOptConfig { converge_window: 1, ..BayesOptConfig::default() },
        BayesOptConfig { max_steps: 0, ..BayesOptConfig::default() },
    ];
    for cfg in bad {
        assert!(BayesOptUcb::new(cfg, 0).is_err());
    }
}

#[test]
fn resume_equals_telling_one_by_one() {
    let f = bump([0.02, 0.03, 0.01], 0.008, 1.0);
    let mut rng = rng_from_seed(5);
    let cfg = BayesOptConfig::default();
    let history: Vec<(Pose, f64)> = (0..30)
        .map(|_| {
            let p: Pose = std::array::from_fn(|d| cfg.lower[d] + rng.random::<f64>() * (cfg.upper[d] - cfg.lower[d]));
            (p, f(p))
        })
        .collect();
    let mut told = BayesOptUcb::new(cfg.clone(), 9).unwrap();
    for &(p, r) in &history {
        told.tell(p, r).unwrap();
    }
    let mut resumed = BayesOptUcb::resume(cfg.clone(), 9, &history).unwrap();
    assert_eq!(resumed.history(), told.history());
    assert_eq!(resumed.gp().unwrap().kernel(), told.gp().unwrap().kernel());
    assert_eq!(resumed.ask().unwrap(), told.ask().unwrap());
    // Bad entries are refused as `tell` refuses them.
    let bad = [([0.02, 0.03, 0.5], 1.0)];
    let err = BayesOptUcb::resume(cfg, 9, &bad).unwrap_err().to_string();
    assert!(err.contains("outside the search box"), "{err}");
}

/// The incremental refit and acquisition make the same decisions as refitting from scratch on
/// every observation (where the length scale sits on its bound, as it does here throughout).
#[test]
fn incremental_steps_match_full_refits() {
    let f = bump([0.031, 0.018, 0.012], 0.008, 3.0);
    let noise = Normal::new(0.0, 0.05).unwrap();
    let run = |incremental: bool| {
        let cfg = BayesOptConfig { max_steps: 80, incremental, ..BayesOptConfig::default() };
        let mut bo = BayesOptUcb::new(cfg, 4).unwrap();
        let mut noise_rng = rng_from_seed(21);
        let trace = bo.run(|p| f(p) + noise.sample(&mut noise_rng)).unwrap();
        // On the upper bound: the case the incremental path serves.
        assert!((bo.gp().unwrap().kernel().lengthscale() - 0.01).abs() < 1e-12);
        trace
    };
    let (fast, full) = (run(true), run(false));
    assert_eq!(fast.observations.len(), full.observations.len());
    for (k, ((a, ra), (b, rb))) in fast.observations.iter().zip(&full.observations).enumerate() {
        assert!(dist(*a, *b) < 1e-9, "step {k}: {a:?} vs {b:?}");
        assert!((ra - rb).abs() < 1e-9);
    }
}
