//! Bayesian optimisation with an upper confidence bound: the active viewpoint selection policy
//! of the paper's "Autonomous ultrasound scanning — Active viewpoint selection".
//!
//! The policy keeps a buffer of visited end-effector positions `s` (3-D, metres) and the rewards
//! a reward model gave the images seen there, refits a zero-mean GP with an RBF kernel to them
//! after every observation (eq. BO: length scale by bounded maximum likelihood in
//! `[1e-5, 0.01]` m, fixed noise `α = 0.5`), and moves next to
//! `argmax_s μ(s) + β σ(s)` (eq. aq, `β = 1`) inside a box of acceptable positions. With no
//! prior information the GP's σ dominates at first, so the policy explores, then exploits as the
//! buffer fills. A trial stops once the pose has converged to a stable point, or after 350 frames
//! (the paper's "Policy evaluation").
//!
//! The interface is ask/tell, so the loop can run outside — a robot moves to the asked pose,
//! images, scores the image with a reward model, and tells the pose it actually reached:
//!
//! ```
//! use ptrank_plan::{BayesOptConfig, BayesOptUcb};
//!
//! let cfg = BayesOptConfig { max_steps: 20, ..BayesOptConfig::default() };
//! let mut bo = BayesOptUcb::new(cfg, 7).unwrap();
//! while !bo.converged() && bo.steps() < 20 {
//!     let pose = bo.ask().unwrap();
//!     let reward = -((pose[0] - 0.02).powi(2) + (pose[1] - 0.03).powi(2)) * 1e3;
//!     bo.tell(pose, reward).unwrap();
//! }
//! let (best_pose, _mean) = bo.best().unwrap();
//! assert!(best_pose.iter().all(|v| (0.0..=0.05).contains(v)));
//! ```
//!
//! The acquisition is maximised over a fixed candidate set (a lattice over the box plus seeded
//! uniform points, drawn once), then refined by a compass search around the best candidate, so
//! the asked pose is not tied to the lattice and repeated asks on the same data agree (which is
//! what lets the convergence test fire).

use ndarray::{Array1, Array2};
use ptrank_core::{Error, Result, SeededRng, rng_from_seed};
use ptrank_gp::{ExactGp, ExactGpConfig, KernelKind};
use rand::RngExt;
use serde::{Deserialize, Serialize};

/// A pose (end-effector position, metres).
pub type Pose = [f64; 3];

/// Settings of [`BayesOptUcb`]; `Default` is the paper's, apart from the search box, which
/// callers must set to their volume of acceptable positions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BayesOptConfig {
    /// Lower corner of the search box (metres).
    pub lower: Pose,
    /// Upper corner of the search box (metres). The default box is the paper's 50 × 50 × 30 mm.
    pub upper: Pose,
    /// UCB exploration weight β (paper: 1).
    pub beta: f64,
    /// The surrogate GP: RBF, length scale by bounded maximum likelihood in `(1e-5, 0.01)` m,
    /// amplitude fixed at 1, fixed noise variance 0.5 (scikit-learn's `alpha`), zero prior mean.
    pub gp: ExactGpConfig,
    /// Most observations in a trial (paper: 350 frames).
    pub max_steps: usize,
    /// Lattice of acquisition candidates over the box, points per axis.
    pub grid: [usize; 3],
    /// Extra uniform candidates in the box, drawn once (seeded).
    pub random_candidates: usize,
    /// Poses drawn uniformly in the box before the GP chooses.
    pub initial_random: usize,
    /// Compass-search refinement of the best candidate stops below this step (metres); 0 turns
    /// refinement off.
    pub refine_tolerance: f64,
    /// Refit in `O(n²)` by extending the previous fit with the new observation whenever the
    /// previous length scale still satisfies the bounded maximum-likelihood conditions on the
    /// extended data (it sits on a bound, the gradient pointing outwards: a local maximum, as one
    /// L-BFGS-B start finds), and update the acquisition over the candidates by one row in
    /// `O(n·candidates)`; otherwise, and always when false, the multi-start fit of `gp` runs on
    /// every observation and the acquisition is recomputed in `O(n²·candidates)`.
    pub incremental: bool,
    /// Convergence: the last `converge_window` asked poses ...
    pub converge_window: usize,
    /// ... all lie within this distance (metres) of their mean.
    pub converge_radius: f64,
}

impl Default for BayesOptConfig {
    fn default() -> Self {
        Self {
            lower: [0.0; 3],
            upper: [0.05, 0.05, 0.03],
            beta: 1.0,
            gp: ExactGpConfig {
                kernel: KernelKind::Rbf,
                lengthscale_bounds: (1e-5, 0.01),
                variance: 1.0,
                variance_bounds: (1.0, 1.0),
                noise: 0.5,
                normalize_mean: false,
                starts: 3,
            },
            max_steps: 350,
            grid: [21, 21, 13],
            random_candidates: 1000,
            initial_random: 5,
            refine_tolerance: 1e-4,
            incremental: true,
            converge_window: 15,
            converge_radius: 1e-3,
        }
    }
}

/// Most lattice points accepted, so a typo cannot ask for a billion predictions per step.
const MAX_CANDIDATES: usize = 2_000_000;

impl BayesOptConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        for d in 0..3 {
            let (lo, hi) = (self.lower[d], self.upper[d]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(Error::InvalidConfig(format!(
                    "search box axis {d}: lower {lo} must be below upper {hi} (both finite)"
                )));
            }
        }
        if !(self.beta >= 0.0 && self.beta.is_finite()) {
            return Err(Error::InvalidConfig(format!("beta = {} must be finite and non-negative", self.beta)));
        }
        if self.max_steps == 0 {
            return Err(Error::InvalidConfig("max_steps must be at least 1".into()));
        }
        if self.grid.contains(&0) {
            return Err(Error::InvalidConfig(format!("grid {:?} needs at least one point per axis", self.grid)));
        }
        let lattice = self.grid.iter().try_fold(1usize, |acc, &g| acc.checked_mul(g));
        match lattice.and_then(|l| l.checked_add(self.random_candidates)) {
            Some(total) if total <= MAX_CANDIDATES => {}
            _ => {
                return Err(Error::InvalidConfig(format!(
                    "grid {:?} plus {} random candidates exceeds {MAX_CANDIDATES} candidates",
                    self.grid, self.random_candidates
                )));
            }
        }
        if !(self.refine_tolerance >= 0.0 && self.refine_tolerance.is_finite()) {
            return Err(Error::InvalidConfig("refine_tolerance must be finite and non-negative".into()));
        }
        if self.converge_window < 2 {
            return Err(Error::InvalidConfig("converge_window must be at least 2".into()));
        }
        if !(self.converge_radius >= 0.0 && self.converge_radius.is_finite()) {
            return Err(Error::InvalidConfig("converge_radius must be finite and non-negative".into()));
        }
        self.gp.validate()?;
        Ok(())
    }
}

/// What [`BayesOptUcb::run`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    /// Every `(pose, reward)` observed, in order.
    pub observations: Vec<(Pose, f64)>,
    /// Whether the trial stopped on convergence (not on `max_steps`).
    pub converged: bool,
    /// The visited pose with the highest posterior mean, and that mean.
    pub best: Option<(Pose, f64)>,
}

/// The BO-UCB scanning policy (see the module docs).
#[derive(Debug, Clone)]
pub struct BayesOptUcb {
    config: BayesOptConfig,
    rng: SeededRng,
    candidates: Array2<f64>,
    observations: Vec<(Pose, f64)>,
    asked: Vec<Pose>,
    gp: Option<ExactGp>,
    /// Whether `gp` extends the previous fit by one observation (see `incremental`).
    extended: bool,
    /// The acquisition's ingredients over `candidates`, for the current or the previous `gp`.
    cache: Option<CandidateCache>,
}

/// Predictions over the candidate set in whitened form: `V = L⁻¹ K(X, candidates)` row by row,
/// `β = L⁻¹ y`, and the running sums `Σ_i V_i β_i` (the mean) and `Σ_i V_i²` (the explained
/// variance). Extending the GP by one observation adds one row to each.
#[derive(Debug, Clone)]
struct CandidateCache {
    rows: Vec<Vec<f64>>,
    beta: Vec<f64>,
    mean: Vec<f64>,
    explained: Vec<f64>,
    kernel: ptrank_gp::Kernel,
}

impl CandidateCache {
    fn build(gp: &ExactGp, candidates: &Array2<f64>) -> Result<Self> {
        let (v, beta) = gp.whitened(candidates.view())?;
        let (n, m) = (v.nrows(), v.ncols());
        let mut rows = vec![vec![0.0; m]; n];
        let (mut mean, mut explained) = (vec![0.0; m], vec![0.0; m]);
        for j in 0..m {
            for (i, &x) in v.col_as_slice(j).iter().enumerate() {
                rows[i][j] = x;
                mean[j] += x * beta[i];
                explained[j] += x * x;
            }
        }
        Ok(Self { rows, beta, mean, explained, kernel: gp.kernel() })
    }

    /// Adds the row of the GP's last observation (the GP extends the one the cache was built
    /// for by exactly that observation).
    fn extend(&mut self, gp: &ExactGp, candidates: &Array2<f64>) {
        let l = gp.lower_factor();
        let n = self.rows.len();
        let m = candidates.nrows();
        let x = gp.inputs().row(n).to_owned();
        let r: Vec<f64> = candidates
            .rows()
            .into_iter()
            .map(|c| c.iter().zip(&x).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt())
            .collect();
        let mut row = vec![0.0; m];
        gp.kernel().eval_many(&r, &mut row);
        // v_new = (k_new − Σ_i l_{n,i} v_i) / l_{n,n}.
        for (i, prev) in self.rows.iter().enumerate() {
            let c = l[(n, i)];
            for (a, b) in row.iter_mut().zip(prev) {
                *a -= c * b;
            }
        }
        let d = l[(n, n)];
        let y = gp.centred_targets()[n];
        let beta = (y - (0..n).map(|i| l[(n, i)] * self.beta[i]).sum::<f64>()) / d;
        for ((v, mean), explained) in row.iter_mut().zip(&mut self.mean).zip(&mut self.explained) {
            *v /= d;
            *mean += *v * beta;
            *explained += *v * *v;
        }
        self.rows.push(row);
        self.beta.push(beta);
    }

    fn ucb(&self, gp: &ExactGp, beta: f64) -> Vec<f64> {
        let prior = gp.kernel().eval(0.0);
        let offset = gp.y_offset();
        self.mean.iter().zip(&self.explained).map(|(m, e)| offset + m + beta * (prior - e).max(0.0).sqrt()).collect()
    }
}

impl BayesOptUcb {
    /// A policy with no observations; all its random draws come from `seed`.
    pub fn new(config: BayesOptConfig, seed: u64) -> Result<Self> {
        config.validate()?;
        let mut rng = rng_from_seed(seed);
        let [gx, gy, gz] = config.grid;
        let lattice = gx * gy * gz;
        let mut candidates = Array2::zeros((lattice + config.random_candidates, 3));
        let axis = |d: usize, i: usize, g: usize| {
            if g == 1 {
                0.5 * (config.lower[d] + config.upper[d])
            } else {
                config.lower[d] + (config.upper[d] - config.lower[d]) * i as f64 / (g - 1) as f64
            }
        };
        let mut row = 0;
        for i in 0..gx {
            for j in 0..gy {
                for k in 0..gz {
                    candidates[[row, 0]] = axis(0, i, gx);
                    candidates[[row, 1]] = axis(1, j, gy);
                    candidates[[row, 2]] = axis(2, k, gz);
                    row += 1;
                }
            }
        }
        for r in lattice..candidates.nrows() {
            let p = uniform_pose(&config, &mut rng);
            for d in 0..3 {
                candidates[[r, d]] = p[d];
            }
        }
        Ok(Self {
            config,
            rng,
            candidates,
            observations: Vec::new(),
            asked: Vec::new(),
            gp: None,
            extended: false,
            cache: None,
        })
    }

    /// The settings.
    pub fn config(&self) -> &BayesOptConfig {
        &self.config
    }

    /// The next pose to visit: uniform in the box for the first `initial_random` observations,
    /// then the maximiser of `μ + β σ` under the GP fitted to everything told so far.
    pub fn ask(&mut self) -> Result<Pose> {
        let pose = match (&self.gp, self.observations.len() >= self.config.initial_random) {
            (Some(gp), true) => {
                let n = gp.inputs().nrows();
                let cache = match self.cache.take() {
                    Some(c) if c.rows.len() == n && c.kernel == gp.kernel() => c,
                    Some(mut c) if self.extended && c.rows.len() + 1 == n && c.kernel == gp.kernel() => {
                        c.extend(gp, &self.candidates);
                        c
                    }
                    _ => CandidateCache::build(gp, &self.candidates)?,
                };
                let ucb = cache.ucb(gp, self.config.beta);
                self.cache = Some(cache);
                maximise_ucb(&self.config, &self.candidates, &ucb, gp, &mut self.rng)?
            }
            // No data and no random start: the prior UCB is flat, so any candidate will do.
            (None, true) => row_pose(&self.candidates, self.rng.random_range(0..self.candidates.nrows())),
            (_, false) => uniform_pose(&self.config, &mut self.rng),
        };
        self.asked.push(pose);
        Ok(pose)
    }

    /// A policy that has already observed `history` (in order), with the GP fitted once to all
    /// of it — a scan resumed from its log, without refitting after every entry. Asks continue
    /// from `seed`'s stream as if the policy were new.
    pub fn resume(config: BayesOptConfig, seed: u64, history: &[(Pose, f64)]) -> Result<Self> {
        let mut bo = Self::new(config, seed)?;
        for &(pose, reward) in history {
            bo.check_observation(pose, reward)?;
            bo.observations.push((pose, reward));
        }
        if !bo.observations.is_empty() {
            let (x, y) = bo.training_data();
            bo.gp = Some(bo.fit(x.view(), y.view())?);
        }
        Ok(bo)
    }

    /// Records that `pose` (need not be the asked one — e.g. where the robot actually got to)
    /// gave `reward`, and refits the GP on every observation.
    pub fn tell(&mut self, pose: Pose, reward: f64) -> Result<()> {
        self.check_observation(pose, reward)?;
        let extended = match (&self.gp, self.config.incremental) {
            (Some(gp), true) => gp.append(&self.config.gp, &pose, reward)?,
            _ => None,
        };
        self.observations.push((pose, reward));
        self.extended = extended.is_some();
        self.gp = Some(match extended {
            Some(gp) => gp,
            None => {
                let (x, y) = self.training_data();
                self.fit(x.view(), y.view())?
            }
        });
        Ok(())
    }

    fn fit(&self, x: ndarray::ArrayView2<'_, f64>, y: ndarray::ArrayView1<'_, f64>) -> Result<ExactGp> {
        Ok(if self.config.incremental { self.config.gp.fit_extendable(x, y)? } else { self.config.gp.fit(x, y)? })
    }

    fn check_observation(&self, pose: Pose, reward: f64) -> Result<()> {
        if pose.iter().any(|v| !v.is_finite()) {
            return Err(Error::InvalidData(format!("told pose {pose:?} is not finite")));
        }
        if !reward.is_finite() {
            return Err(Error::InvalidData(format!("told reward {reward} at pose {pose:?} is not finite")));
        }
        for d in 0..3 {
            // A tolerance of a nanometre-scale rounding error, not of a robot's overshoot:
            // callers clamp measured poses into the box themselves.
            let tol = 1e-9 * (self.config.upper[d] - self.config.lower[d]);
            if pose[d] < self.config.lower[d] - tol || pose[d] > self.config.upper[d] + tol {
                return Err(Error::InvalidData(format!(
                    "told pose {pose:?} lies outside the search box {:?}..{:?} (axis {d})",
                    self.config.lower, self.config.upper
                )));
            }
        }
        Ok(())
    }

    /// Whether the last `converge_window` asked poses all lie within `converge_radius` of their
    /// mean.
    pub fn converged(&self) -> bool {
        let w = self.config.converge_window;
        if self.asked.len() < w {
            return false;
        }
        let recent = &self.asked[self.asked.len() - w..];
        let mut mean = [0.0; 3];
        for p in recent {
            for d in 0..3 {
                mean[d] += p[d] / w as f64;
            }
        }
        recent.iter().all(|p| distance(p, &mean) <= self.config.converge_radius)
    }

    /// Observations told so far.
    pub fn steps(&self) -> usize {
        self.observations.len()
    }

    /// The visited pose with the highest posterior mean, and that mean; `None` before any
    /// observation.
    pub fn best(&self) -> Option<(Pose, f64)> {
        let gp = self.gp.as_ref()?;
        let (x, _) = self.training_data();
        let (mean, _) = gp.predict(x.view()).ok()?;
        self.observations.iter().zip(mean.iter()).max_by(|a, b| a.1.total_cmp(b.1)).map(|((pose, _), m)| (*pose, *m))
    }

    /// Every `(pose, reward)` told, in order.
    pub fn history(&self) -> &[(Pose, f64)] {
        &self.observations
    }

    /// Every pose asked, in order.
    pub fn asked(&self) -> &[Pose] {
        &self.asked
    }

    /// The fitted GP, once something has been told.
    pub fn gp(&self) -> Option<&ExactGp> {
        self.gp.as_ref()
    }

    /// Posterior mean and standard deviation of the reward at `poses` (the prior before any
    /// observation) — the reward map over the volume.
    pub fn posterior(&self, poses: &[Pose]) -> Result<(Vec<f64>, Vec<f64>)> {
        if poses.iter().flatten().any(|v| !v.is_finite()) {
            return Err(Error::InvalidData("posterior asked at a non-finite pose".into()));
        }
        match &self.gp {
            None => Ok((vec![0.0; poses.len()], vec![self.config.gp.variance.sqrt(); poses.len()])),
            Some(gp) => {
                let xs = Array2::from_shape_fn((poses.len(), 3), |(i, d)| poses[i][d]);
                let (mean, var) = gp.predict(xs.view())?;
                Ok((mean.to_vec(), var.iter().map(|v| v.sqrt()).collect()))
            }
        }
    }

    /// Runs a whole trial against `reward`: ask → reward → tell, until converged or
    /// `max_steps` observations.
    pub fn run(&mut self, mut reward: impl FnMut(Pose) -> f64) -> Result<Trace> {
        while !self.converged() && self.steps() < self.config.max_steps {
            let pose = self.ask()?;
            let r = reward(pose);
            self.tell(pose, r)?;
        }
        Ok(Trace { observations: self.observations.clone(), converged: self.converged(), best: self.best() })
    }

    fn training_data(&self) -> (Array2<f64>, Array1<f64>) {
        let n = self.observations.len();
        let x = Array2::from_shape_fn((n, 3), |(i, d)| self.observations[i].0[d]);
        let y = self.observations.iter().map(|(_, r)| *r).collect();
        (x, y)
    }
}

/// The argmax of the acquisition `ucb` over the candidates (ties at random), refined.
fn maximise_ucb(
    config: &BayesOptConfig,
    candidates: &Array2<f64>,
    ucb: &[f64],
    gp: &ExactGp,
    rng: &mut SeededRng,
) -> Result<Pose> {
    let ucb_of = |xs: &Array2<f64>| -> Result<Vec<f64>> {
        let (mean, var) = gp.predict(xs.view())?;
        Ok(mean.iter().zip(var.iter()).map(|(m, v)| m + config.beta * v.sqrt()).collect())
    };
    let top = ucb.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !top.is_finite() {
        return Err(Error::Numerical("the UCB acquisition is not finite".into()));
    }
    // Flat stretches (far from all data every candidate has μ = 0, σ = 1) tie exactly; break
    // ties at random rather than always sweeping from the lattice's first corner.
    let ties: Vec<usize> = (0..ucb.len()).filter(|&i| ucb[i] >= top - 1e-12 * top.abs().max(1.0)).collect();
    let pick = ties[rng.random_range(0..ties.len())];
    refine(config, row_pose(candidates, pick), top, &ucb_of)
}

/// Compass search from `start`: try ± `h` along each axis (clamped into the box), move to the
/// best improvement, else halve `h`; stops once `h` is below `refine_tolerance` on every axis.
/// Deterministic, so asks on the same data agree.
fn refine(
    cfg: &BayesOptConfig,
    start: Pose,
    value: f64,
    ucb_of: &dyn Fn(&Array2<f64>) -> Result<Vec<f64>>,
) -> Result<Pose> {
    let spacing = |d: usize| (cfg.upper[d] - cfg.lower[d]) / (cfg.grid[d].max(2) - 1) as f64;
    let mut scale = 0.5;
    let (mut here, mut best) = (start, value);
    while cfg.refine_tolerance > 0.0 && (0..3).any(|d| scale * spacing(d) >= cfg.refine_tolerance) {
        let mut trial = Array2::zeros((6, 3));
        for (t, mut row) in trial.rows_mut().into_iter().enumerate() {
            let (d, sign) = (t / 2, if t % 2 == 0 { 1.0 } else { -1.0 });
            for k in 0..3 {
                row[k] = here[k];
            }
            row[d] = (here[d] + sign * scale * spacing(d)).clamp(cfg.lower[d], cfg.upper[d]);
        }
        let values = ucb_of(&trial)?;
        let (i, v) =
            values.iter().enumerate().fold((0, f64::NEG_INFINITY), |acc, (i, &v)| if v > acc.1 { (i, v) } else { acc });
        if v > best {
            best = v;
            here = row_pose(&trial, i);
        } else {
            scale *= 0.5;
        }
    }
    Ok(here)
}

fn uniform_pose(config: &BayesOptConfig, rng: &mut SeededRng) -> Pose {
    std::array::from_fn(|d| {
        let u: f64 = rng.random();
        config.lower[d] + u * (config.upper[d] - config.lower[d])
    })
}

fn row_pose(x: &Array2<f64>, i: usize) -> Pose {
    [x[[i, 0]], x[[i, 1]], x[[i, 2]]]
}

fn distance(a: &Pose, b: &Pose) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt()
}
