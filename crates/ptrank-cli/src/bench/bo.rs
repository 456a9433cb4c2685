//! `ptrank bench bo`: seconds per step of the BO-UCB scanning policy (refit the 3-D GP with its
//! bounded maximum-likelihood length scale on the n poses observed so far, then maximise
//! `μ + σ` over the candidate lattice), split into fit and predict, at several n and over a whole
//! loop — the side-by-side with scikit-learn's `GaussianProcessRegressor` in
//! `bench/sklearn_bo.py` (same poses, written to `poses.csv`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use ptrank_core::io::write_file_atomically;
use ptrank_core::rng_from_seed;
use ptrank_plan::{BayesOptConfig, BayesOptUcb, Pose};
use rand::RngExt;

/// Arguments of `bench bo`.
#[derive(Debug, Args)]
pub struct BoBenchArgs {
    /// Observation counts to time one step at, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [25usize, 50, 100, 200, 350])]
    pub n: Vec<usize>,
    /// Steps of the whole loop, counting the initial random poses (0: skip the loop).
    #[arg(long, default_value_t = 350)]
    pub steps: usize,
    /// Candidate lattice over the 50 × 50 × 30 mm volume, points per axis.
    #[arg(long, value_delimiter = ',', default_values_t = [21usize, 21, 13])]
    pub grid: Vec<usize>,
    /// Timed steps per n (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Seed of the observed poses.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Folder to write `poses.csv` to (the observations, for `bench/sklearn_bo.py`).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// The synthetic reward of the benchmark: a bump of width 8 mm at (30, 20, 15) mm, the same
/// function as `bench/sklearn_bo.py`'s.
fn reward(p: Pose) -> f64 {
    const TARGET: Pose = [0.03, 0.02, 0.015];
    const WIDTH: f64 = 0.008;
    let d2: f64 = p.iter().zip(&TARGET).map(|(a, b)| (a - b).powi(2)).sum();
    (-d2 / (2.0 * WIDTH * WIDTH)).exp()
}

/// Fit and predict seconds of repeated steps.
#[derive(Default)]
struct Timings {
    fit: Vec<f64>,
    predict: Vec<f64>,
}

impl Timings {
    fn push(&mut self, (fit, predict): (f64, f64)) {
        self.fit.push(fit);
        self.predict.push(predict);
    }

    fn step(&self) -> f64 {
        median(self.fit.iter().zip(&self.predict).map(|(f, p)| f + p).collect())
    }
}

/// Seconds of `tell(last of poses)` and the `ask` after it, on a policy that has seen the
/// others (and, with `asked`, asked once after them).
fn step(cfg: &BayesOptConfig, seed: u64, poses: &[(Pose, f64)], asked: bool) -> Result<(f64, f64)> {
    let (last, before) = poses.split_last().context("a step needs at least one pose")?;
    let mut bo = BayesOptUcb::resume(cfg.clone(), seed, before)?;
    if asked && !before.is_empty() {
        bo.ask()?;
    }
    let t0 = Instant::now();
    bo.tell(last.0, last.1)?;
    let t1 = Instant::now();
    bo.ask()?;
    Ok(((t1 - t0).as_secs_f64(), t1.elapsed().as_secs_f64()))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 { v[m] } else { 0.5 * (v[m - 1] + v[m]) }
}

/// The policy of the benchmark: the paper's GP and β, the lattice only (no extra random
/// candidates, no compass refinement), so that both sides do the same work per step.
fn peer_config(grid: [usize; 3], steps: usize) -> BayesOptConfig {
    BayesOptConfig {
        grid,
        random_candidates: 0,
        refine_tolerance: 0.0,
        max_steps: steps.max(1),
        ..BayesOptConfig::default()
    }
}

/// Runs `bench bo`.
pub fn run(a: &BoBenchArgs) -> Result<()> {
    if let Some(dir) = &a.out {
        ptrank_core::io::check_output_dir(dir)?;
    }
    let grid: [usize; 3] = match a.grid.as_slice() {
        &[x, y, z] if x > 0 && y > 0 && z > 0 => [x, y, z],
        _ => bail!("--grid {:?}: need three positive point counts, e.g. 21,21,13", a.grid),
    };
    if a.n.is_empty() || a.n.contains(&0) {
        bail!("--n {:?}: need observation counts of at least 1", a.n);
    }
    if a.repeats == 0 {
        bail!("--repeats must be at least 1");
    }
    let defaults = BayesOptConfig::default();
    let cfg = peer_config(grid, a.steps);
    cfg.validate().context("bench bo settings")?;
    let initial = defaults.initial_random;
    if a.steps > 0 && a.steps <= initial {
        bail!("--steps {}: must exceed the {initial} initial random poses", a.steps);
    }
    // Poses uniform in the box, rewarded by the bump (noise-free: both sides see the same data).
    let count = a.n.iter().copied().max().unwrap_or(0).max(initial);
    let mut rng = rng_from_seed(a.seed);
    let poses: Vec<(Pose, f64)> = (0..count)
        .map(|_| {
            let p: Pose = std::array::from_fn(|d| {
                defaults.lower[d] + rng.random::<f64>() * (defaults.upper[d] - defaults.lower[d])
            });
            (p, reward(p))
        })
        .collect();
    if let Some(dir) = &a.out {
        ptrank_core::io::claim_output_dir(dir)?;
        let mut text = String::from("x,y,z,reward\n");
        for (p, r) in &poses {
            text.push_str(&format!("{},{},{},{}\n", p[0], p[1], p[2], r));
        }
        let path = dir.join("poses.csv");
        write_file_atomically(&path, |w| w.write_all(text.as_bytes()).map_err(|e| ptrank_core::Error::io(&path, e)))?;
    }
    let candidates = grid.iter().product::<usize>();
    for &n in &a.n {
        let mut warm = Timings::default();
        let mut cold = Timings::default();
        let mut policy = Vec::new();
        for _ in 0..a.repeats {
            // A loop step: the refit after the n-th observation (`tell`) and the next `ask`, the
            // policy having asked after the (n−1)-th as it does in a scan (so the incremental
            // refit and acquisition apply where the length scale stays on its bound).
            warm.push(step(&cfg, a.seed, &poses[..n], true)?);
            // The same step from scratch: the multi-start fit and the whole acquisition.
            cold.push(step(&BayesOptConfig { incremental: false, ..cfg.clone() }, a.seed, &poses[..n], false)?);
            // The policy's defaults: 1000 more random candidates and compass refinement.
            let (f, p) = step(&BayesOptConfig { grid, ..defaults.clone() }, a.seed, &poses[..n], true)?;
            policy.push(f + p);
        }
        super::report::print_line(
            "bo",
            serde_json::json!({
                "n": n, "candidates": candidates,
                "step_s_median": warm.step(), "fit_s_median": median(warm.fit.clone()),
                "predict_s_median": median(warm.predict.clone()),
                "cold_step_s_median": cold.step(), "cold_fit_s_median": median(cold.fit.clone()),
                "cold_predict_s_median": median(cold.predict.clone()),
                "policy_step_s_median": median(policy),
            }),
        );
    }
    if a.steps > 0 {
        let mut bo = BayesOptUcb::resume(cfg, a.seed, &poses[..initial])?;
        // The loop re-scores the initial poses by the bump, as the peer does.
        let (mut fit_s, mut predict_s) = (0.0, 0.0);
        let start = Instant::now();
        while bo.steps() < a.steps {
            let t0 = Instant::now();
            let pose = bo.ask()?;
            let t1 = Instant::now();
            bo.tell(pose, reward(pose))?;
            predict_s += (t1 - t0).as_secs_f64();
            fit_s += t1.elapsed().as_secs_f64();
        }
        let best = bo.history().iter().map(|(_, r)| *r).fold(f64::NEG_INFINITY, f64::max);
        super::report::print_line(
            "bo",
            serde_json::json!({
                "loop_steps": a.steps, "candidates": candidates,
                "loop_s": start.elapsed().as_secs_f64(), "fit_s": fit_s, "predict_s": predict_s,
                "best_reward": best,
            }),
        );
    }
    Ok(())
}
