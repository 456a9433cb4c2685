//! GP-ME-IRL: maximum-entropy IRL with a Gaussian-process reward (Levine, Popović & Koltun
//! 2011, "Nonlinear inverse reinforcement learning with Gaussian processes").
//!
//! The reward of every MDP state is the GP posterior mean given rewards `u` at inducing points
//! `X_u` — here, as in the paper, the distinct states the demonstrations visit:
//! `r = K_{r,u} K_{u,u}⁻¹ u`. The objective is the max-ent likelihood of the demonstrations plus
//! the GP prior of `u` and hyperpriors,
//! `log P(D | r) + log N(u; 0, K_{u,u}) + log p(l) + log p(β)`,
//! maximised jointly over `u`, the length scale `l` and the amplitude `β` of an RBF kernel.
//! `K_{u,u}` carries a small fixed noise on its diagonal (Levine's regulariser; `noise`).
//!
//! The likelihood is Ziebart's finite-horizon maximum entropy: each demonstration `s_0 … s_T`
//! is a path of `T` moves from its own start, `log P(τ) = Σ_{t=1..T} r(s_t) − log Z_T(s_0)`,
//! whose gradient in `r` is the demonstration's state counts minus the expected visitation
//! frequencies of the soft-optimal policy ([`ptrank_plan::soft_value_iteration`]). One soft
//! backward pass at the longest horizon serves every demonstration: a demonstration of `T` moves
//! uses its last `T` steps.
//!
//! Optimisation: Adam on `(u, log l, log β)` (Levine uses L-BFGS; the objective is the same).

use std::path::Path;

use ndarray::{Array1, Array2, ArrayView2};
use ptrank_core::{Demonstrations, Error, Result, RewardLearner, RewardModel, UncertainReward};
use ptrank_envs::GridWorld;
use ptrank_gp::linalg::Cholesky;
use ptrank_gp::optim::Optimizer;
use ptrank_gp::{OptimizerKind, Prior};
use ptrank_plan::{Horizon, TabularMdp, soft_value_iteration, visitation_frequencies};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::catalogue::{
    FitData, Fitted, LearnedModel, LearnerEntry, Overrides, Resolve, Run, SavedModel, Setting, fit_plain, resolve_toml,
    zero_variance,
};
use crate::model_file::{ArrayStore, Manifest, WEIGHTS, config_of, manifest, mat, to_json, vec1};

/// Learner name of GP-ME-IRL model folders.
pub const LEARNER: &str = "gp-me-irl";

/// GP-ME-IRL's row of the catalogue.
pub const ENTRY: LearnerEntry = LearnerEntry {
    name: LEARNER,
    aliases: &[],
    about: "Baseline: maximum-entropy IRL with a GP reward (grid-world states; the grid's side: --grid-size, config key grid_size)",
    settings: &[Setting::GridSize],
    resolve: resolve_toml::<GpMeIrlConfig>,
    fit: fit_entry,
    load: load_entry,
};

impl Resolve for GpMeIrlConfig {
    fn apply(&mut self, o: &Overrides, _: &FitData<'_>) -> Result<()> {
        if let Some(g) = o.grid_size {
            self.grid_size = g;
        }
        self.validate()
    }
}

fn fit_entry(text: Option<&str>, o: &Overrides, data: &FitData<'_>, seed: u64, _: &mut Run<'_>) -> Result<Fitted> {
    fit_plain::<GpMeIrlConfig, _>(LEARNER, text, o, data, seed, |model, config, demos| {
        Ok(SavedGpMeIrl { model, config: config.clone(), obs_shape: demos.obs_shape().to_vec() })
    })
}

fn load_entry(m: &Manifest, mut store: ArrayStore, dir: &Path) -> Result<SavedModel> {
    let w = dir.join(WEIGHTS);
    let config: GpMeIrlConfig = config_of(m, dir)?;
    let dim = m.obs_shape.iter().product();
    let inducing = mat(store.take("inducing", &[None, Some(dim)], &w)?, &w)?;
    let weights = vec1(store.take("weights", &[Some(inducing.nrows())], &w)?, &w)?;
    let h = vec1(store.take("hyperparameters", &[Some(2)], &w)?, &w)?;
    if !(h[0] > 0.0 && h[1] > 0.0) {
        return Err(Error::format(&w, "hyperparameters must be positive"));
    }
    let model = GpMeIrl { inducing, weights, lengthscale: h[0], amplitude: h[1], trace: Vec::new() };
    Ok(SavedGpMeIrl { model, config, obs_shape: m.obs_shape.clone() }.into())
}

/// A GP-ME-IRL model with its configuration and observation shape.
#[derive(Debug, Clone)]
pub struct SavedGpMeIrl {
    /// The model.
    pub model: GpMeIrl,
    /// The configuration it was fitted with.
    pub config: GpMeIrlConfig,
    /// Shape of one observation.
    pub obs_shape: Vec<usize>,
}

impl LearnedModel for SavedGpMeIrl {
    fn learner(&self) -> &'static str {
        LEARNER
    }

    fn obs_shape(&self) -> &[usize] {
        &self.obs_shape
    }

    /// Inducing states, mean weights and hyperparameters.
    fn to_files(&self, seed: Option<u64>) -> Result<(Manifest, ArrayStore)> {
        let model = &self.model;
        let mut store = ArrayStore::default();
        store.insert("inducing", model.inducing.clone().into_dyn());
        store.insert("weights", model.weights.clone().into_dyn());
        store.insert("hyperparameters", Array1::from(vec![model.lengthscale, model.amplitude]).into_dyn());
        let fit = serde_json::json!({
            "inducing_points": model.inducing.nrows(),
            "lengthscale": model.lengthscale,
            "amplitude": model.amplitude,
            "final_objective": model.trace.last(),
        });
        Ok((manifest(LEARNER, seed, &self.obs_shape, to_json(&self.config)?, fit), store))
    }
}

impl RewardModel for SavedGpMeIrl {
    fn reward_batch(&self, x: ArrayView2<'_, f32>) -> Result<Array1<f64>> {
        self.model.reward_batch(x)
    }
}

impl UncertainReward for SavedGpMeIrl {
    /// The posterior-mean reward: variance 0.
    fn reward_moments(&self, x: ArrayView2<'_, f32>) -> Result<(Array1<f64>, Array1<f64>)> {
        zero_variance(&self.model, x)
    }
}

/// GP-ME-IRL settings. Defaults: RBF kernel starting at `l = 1`, `β = 1`, with the PTR model's
/// Gamma(2, 0.5) length-scale prior and a Gamma(2, 0.5) amplitude prior (both weak), noise
/// 1e-2 on the inducing covariance, 500 Adam steps at 0.05.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GpMeIrlConfig {
    /// Side of the grid world the demonstrations were made in (the MDP max-ent IRL needs).
    pub grid_size: usize,
    /// Prior of the length scale.
    pub lengthscale_prior: Prior,
    /// Prior of the kernel amplitude β.
    pub amplitude_prior: Prior,
    /// Fixed noise variance on the diagonal of `K_{u,u}`.
    pub noise: f64,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Optimisation steps.
    pub iterations: usize,
    /// Give the MDP a *stay* action (Levine et al.'s grid worlds have one).
    pub stay_action: bool,
}

impl Default for GpMeIrlConfig {
    fn default() -> Self {
        Self {
            grid_size: 10,
            lengthscale_prior: Prior::Gamma { shape: 2.0, rate: 0.5 },
            amplitude_prior: Prior::Gamma { shape: 2.0, rate: 0.5 },
            noise: 1e-2,
            learning_rate: 0.05,
            iterations: 500,
            stay_action: true,
        }
    }
}

/// A fitted GP-ME-IRL reward.
#[derive(Debug, Clone, PartialEq)]
pub struct GpMeIrl {
    /// Inducing states.
    pub inducing: Array2<f64>,
    /// `K_{u,u}⁻¹ u`, the weights of the posterior mean.
    pub weights: Array1<f64>,
    /// Length scale.
    pub lengthscale: f64,
    /// Amplitude β.
    pub amplitude: f64,
    /// Objective (log posterior, up to a constant) at every step.
    pub trace: Vec<f64>,
}

impl RewardModel for GpMeIrl {
    fn reward_batch(&self, x: ArrayView2<'_, f32>) -> Result<Array1<f64>> {
        if x.ncols() != self.inducing.ncols() {
            return Err(Error::InvalidData(format!(
                "observations have {} values, the model expects {}",
                x.ncols(),
                self.inducing.ncols()
            )));
        }
        let x = x.mapv(f64::from);
        let k = rbf_cross(x.view(), self.inducing.view(), self.lengthscale, self.amplitude);
        Ok(k.dot(&self.weights))
    }
}

/// The problem in MDP form: state features, inducing points and demonstrations as state paths.
struct Problem {
    mdp: TabularMdp,
    features: Array2<f64>,
    inducing: Array2<f64>,
    paths: Vec<Vec<usize>>,
    /// Empirical visit counts of the steps after the start, summed over demonstrations.
    counts: Vec<f64>,
    horizon: usize,
}

impl GpMeIrlConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: &str| Err(Error::InvalidConfig(format!("gp-me-irl: {m}")));
        if !(2..=ptrank_envs::grid::MAX_GRID_SIZE).contains(&self.grid_size) {
            return Err(Error::InvalidConfig(format!(
                "gp-me-irl: grid_size = {} must be between 2 and {}",
                self.grid_size,
                ptrank_envs::grid::MAX_GRID_SIZE
            )));
        }
        if !(self.noise > 0.0 && self.noise.is_finite()) {
            return bad("noise must be positive");
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) || self.iterations == 0 {
            return bad("learning_rate must be positive and iterations at least 1");
        }
        for p in [self.lengthscale_prior, self.amplitude_prior] {
            p.validate().map_err(Error::InvalidConfig)?;
        }
        Ok(())
    }

    fn problem(&self, demos: &Demonstrations) -> Result<Problem> {
        let world = GridWorld { size: self.grid_size, goal: (0, 0), peak: 1.0, width: 1.0 };
        let mdp = if self.stay_action { TabularMdp::grid_with_stay(&world) } else { TabularMdp::grid(&world) };
        let features = GridWorld::observe_all(&world.cells()).mapv(f64::from);
        let paths: Vec<Vec<usize>> = crate::grid::grid_walks(demos, self.grid_size)?
            .iter()
            .map(|p| p.iter().map(|&c| ptrank_plan::grid_index(&world, c)).collect())
            .collect();
        let mut counts = vec![0.0; mdp.n_states];
        let mut seen = vec![false; mdp.n_states];
        let mut inducing_states = Vec::new();
        for path in &paths {
            for (t, &s) in path.iter().enumerate() {
                if t > 0 {
                    counts[s] += 1.0;
                }
                if !seen[s] {
                    seen[s] = true;
                    inducing_states.push(s);
                }
            }
        }
        let inducing = Array2::from_shape_fn((inducing_states.len(), 2), |(i, k)| features[[inducing_states[i], k]]);
        let horizon = paths.iter().map(|p| p.len() - 1).max().unwrap_or(1);
        Ok(Problem { mdp, features, inducing, paths, counts, horizon })
    }

    /// The Cholesky factor of `K_uu` plus the fixed noise on its diagonal.
    fn kuu_cholesky(&self, kuu: &Array2<f64>) -> Result<Cholesky> {
        let mut k = ptrank_gp::linalg::to_faer(kuu.view());
        for i in 0..kuu.nrows() {
            k[(i, i)] += self.noise;
        }
        Cholesky::new(&k, "the GP-ME-IRL inducing covariance").map_err(Error::from)
    }

    /// The log posterior and its gradient in `[u…, log l, log β]`.
    fn objective(&self, p: &Problem, params: &[f64]) -> Result<(f64, Vec<f64>)> {
        let m = p.inducing.nrows();
        let u = &params[..m];
        let (ll, lb) = (params[m], params[m + 1]);
        let (l, beta) = (ll.exp(), lb.exp());
        // Kernels and their log-l derivatives (the log-β derivative of a kernel is itself).
        let kuu_f = rbf_cross(p.inducing.view(), p.inducing.view(), l, beta);
        let dkuu = rbf_dlog_l(p.inducing.view(), p.inducing.view(), l, &kuu_f);
        let kru = rbf_cross(p.features.view(), p.inducing.view(), l, beta);
        let dkru = rbf_dlog_l(p.features.view(), p.inducing.view(), l, &kru);
        let chol = self.kuu_cholesky(&kuu_f)?;
        let a = Array1::from(chol.solve_vec(u));
        let r = kru.dot(&a);
        // Max-ent likelihood and its gradient in r.
        let plan = soft_value_iteration(&p.mdp, r.as_slice().unwrap_or(&[]), Horizon::Finite { steps: p.horizon })?;
        let mut value = p.counts.iter().zip(&r).map(|(c, r)| c * r).sum::<f64>();
        let mut g_r = Array1::from(p.counts.clone());
        for path in &p.paths {
            let moves = path.len() - 1;
            let first = p.horizon - moves;
            value -= plan.values[first][path[0]];
            let tail = ptrank_plan::SoftPlan {
                values: Vec::new(),
                policy: plan.policy[first..].to_vec(),
                horizon: Horizon::Finite { steps: moves },
            };
            let mut start = vec![0.0; p.mdp.n_states];
            start[path[0]] = 1.0;
            let d = visitation_frequencies(&p.mdp, &tail, &start, 0)?;
            for (g, d) in g_r.iter_mut().zip(&d) {
                *g -= d;
            }
        }
        // Chain rule through r = K_ru a, a = K_uu⁻¹ u: w = K_uu⁻¹ K_ruᵀ g.
        let w = Array1::from(chol.solve_vec(kru.t().dot(&g_r).as_slice().unwrap_or(&[])));
        let mut grad = vec![0.0; m + 2];
        for i in 0..m {
            grad[i] = w[i] - a[i]; // likelihood + prior −½ uᵀK⁻¹u
        }
        // ∂/∂θ of the likelihood: gᵀ(∂K_ru)a − wᵀ(∂K_uu)a.
        let lik_dl = g_r.dot(&dkru.dot(&a)) - w.dot(&dkuu.dot(&a));
        let lik_db = g_r.dot(&kru.dot(&a)) - w.dot(&kuu_f.dot(&a));
        // GP prior log N(u; 0, K): value and ½ tr((aaᵀ − K⁻¹) ∂K).
        let kinv = ptrank_gp::linalg::to_ndarray(chol.inverse().as_ref());
        let quad: f64 = u.iter().zip(&a).map(|(u, a)| u * a).sum();
        value += -0.5 * quad - 0.5 * chol.log_det();
        let half_tr = |dk: &Array2<f64>| {
            let mut t = 0.0;
            for i in 0..m {
                for j in 0..m {
                    t += (a[i] * a[j] - kinv[(i, j)]) * dk[(i, j)];
                }
            }
            0.5 * t
        };
        let (pl, gl) = self.lengthscale_prior.log_density_of_log(ll);
        let (pb, gb) = self.amplitude_prior.log_density_of_log(lb);
        value += pl + pb;
        grad[m] = lik_dl + half_tr(&dkuu) + gl;
        grad[m + 1] = lik_db + half_tr(&kuu_f) + gb;
        Ok((value, grad))
    }
}

impl RewardLearner for GpMeIrlConfig {
    type Model = GpMeIrl;

    /// Deterministic: `rng` is unused (the objective has no randomness).
    fn fit(&self, demos: &Demonstrations, _rng: &mut dyn Rng) -> Result<GpMeIrl> {
        self.validate()?;
        let p = self.problem(demos)?;
        let m = p.inducing.nrows();
        let mut params = vec![0.0; m + 2];
        let mut opt = Optimizer::new(OptimizerKind::Adam, self.learning_rate, params.len());
        let mut trace = Vec::with_capacity(self.iterations);
        for _ in 0..self.iterations {
            let (value, grad) = self.objective(&p, &params)?;
            if !value.is_finite() || grad.iter().any(|g| !g.is_finite()) {
                return Err(Error::Numerical("gp-me-irl: the objective became non-finite".into()));
            }
            trace.push(value);
            // The optimiser ascends (it maximises the ELBO elsewhere).
            opt.step(&mut params, &grad);
        }
        let (l, beta) = (params[m].exp(), params[m + 1].exp());
        let chol = self.kuu_cholesky(&rbf_cross(p.inducing.view(), p.inducing.view(), l, beta))?;
        let weights = Array1::from(chol.solve_vec(&params[..m]));
        Ok(GpMeIrl { inducing: p.inducing, weights, lengthscale: l, amplitude: beta, trace })
    }
}

fn rbf_cross(a: ArrayView2<'_, f64>, b: ArrayView2<'_, f64>, l: f64, beta: f64) -> Array2<f64> {
    Array2::from_shape_fn((a.nrows(), b.nrows()), |(i, j)| {
        let d2: f64 = a.row(i).iter().zip(b.row(j)).map(|(x, y)| (x - y).powi(2)).sum();
        beta * (-0.5 * d2 / (l * l)).exp()
    })
}

fn rbf_dlog_l(a: ArrayView2<'_, f64>, b: ArrayView2<'_, f64>, l: f64, k: &Array2<f64>) -> Array2<f64> {
    Array2::from_shape_fn((a.nrows(), b.nrows()), |(i, j)| {
        let d2: f64 = a.row(i).iter().zip(b.row(j)).map(|(x, y)| (x - y).powi(2)).sum();
        k[(i, j)] * d2 / (l * l)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ptrank_core::{Trajectory, rng_from_seed};
    use ptrank_envs::Cell;

    fn demos_of(paths: &[Vec<Cell>]) -> Demonstrations {
        let trajs = paths.iter().map(|p| Trajectory::from_states(GridWorld::observe_all(p)).unwrap()).collect();
        Demonstrations::new(trajs).unwrap()
    }

    #[test]
    fn objective_gradient_matches_finite_differences() {
        let cfg = GpMeIrlConfig { grid_size: 4, ..GpMeIrlConfig::default() };
        let demos = demos_of(&[vec![(0, 0), (1, 0), (1, 1), (2, 1)], vec![(3, 3), (2, 3), (2, 2)]]);
        let p = cfg.problem(&demos).unwrap();
        let m = p.inducing.nrows();
        let params: Vec<f64> = (0..m + 2).map(|i| ((i as f64) * 0.77).sin() * 0.5).collect();
        let (_, grad) = cfg.objective(&p, &params).unwrap();
        let h = 1e-6;
        for i in 0..m + 2 {
            let (mut up, mut dn) = (params.clone(), params.clone());
            up[i] += h;
            dn[i] -= h;
            let fd = (cfg.objective(&p, &up).unwrap().0 - cfg.objective(&p, &dn).unwrap().0) / (2.0 * h);
            assert!((fd - grad[i]).abs() < 1e-5 * fd.abs().max(1.0), "param {i}: fd {fd} vs {}", grad[i]);
        }
    }

    #[test]
    fn recovers_the_goal_from_optimal_demonstrations() {
        let world = GridWorld { size: 8, goal: (5, 2), peak: 1.0, width: 1.5 };
        let mut rng = rng_from_seed(3);
        let paths: Vec<Vec<Cell>> = [(0, 0), (7, 7), (0, 7), (7, 0), (3, 5)]
            .iter()
            .map(|&s| ptrank_plan::optimal_demonstration(&world, s, &mut rng))
            .collect();
        let model =
            GpMeIrlConfig { grid_size: 8, ..GpMeIrlConfig::default() }.fit(&demos_of(&paths), &mut rng).unwrap();
        let cells = world.cells();
        let r = model.reward_batch(GridWorld::observe_all(&cells).view()).unwrap();
        let best = cells[r.iter().enumerate().fold(0, |b, (i, v)| if *v > r[b] { i } else { b })];
        assert!(best.0.abs_diff(5) + best.1.abs_diff(2) <= 1, "argmax reward at {best:?}");
        assert!(model.trace.last().unwrap() > &model.trace[0]);
    }

    #[test]
    fn off_grid_states_are_refused() {
        let t = Trajectory::from_states(ndarray::array![[0.5f32, 0.0], [1.0, 0.0]]).unwrap();
        let err = GpMeIrlConfig::default()
            .fit(&Demonstrations::new(vec![t]).unwrap(), &mut rng_from_seed(0))
            .unwrap_err()
            .to_string();
        assert!(err.contains("not a cell"), "{err}");
    }
}
