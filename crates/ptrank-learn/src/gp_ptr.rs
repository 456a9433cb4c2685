//! GP-PTR: probabilistic temporal ranking with a Gaussian-process reward (paper, "Fully
//! probabilistic model" and "Reward inference using temporal observation ranking").

use std::path::Path;
use std::time::Instant;

use ndarray::{Array1, ArrayView2};
use ptrank_core::{
    Comparisons, Demonstrations, Error, Observer, PairSampler, Result, RewardLearner, RewardModel, Silent,
    UncertainReward, rng_from_seed,
};
use ptrank_gp::ptr::{
    AdviConfig, AtTrainingStates, Family, InducingConfig, InducingMethod, InducingPosterior, InducingPredictor,
    PtrPosterior, PtrPredictor, PtrPriors, PtrProblem, RewardCov, StateOffsets, fit_collapsed, fit_inducing, fit_ptr,
};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::catalogue::{
    FitData, Fitted, LearnedModel, LearnerEntry, Overrides, Resolve, Run, SavedModel, Setting,
    refuse_pairs_with_comparisons, refuse_unused, resolve, resolve_toml, to_toml,
};
use crate::encoder::{Encoder, IdentityEncoder};
use crate::model_file::{ArrayStore, Manifest, manifest};

/// Learner name in model files and on the command line.
pub const LEARNER: &str = "gp-ptr";

/// GP-PTR's row of the catalogue.
pub const ENTRY: LearnerEntry = LearnerEntry {
    name: LEARNER,
    aliases: &[],
    about: "Probabilistic temporal ranking with a Gaussian-process reward, fitted by ADVI",
    settings: &[
        Setting::Pairs,
        Setting::Comparisons,
        Setting::MaxIterations,
        Setting::Inducing,
        Setting::Batch,
        Setting::Color,
    ],
    resolve: resolve_toml::<GpPtrConfig>,
    fit: fit_entry,
    load: load_entry,
};

/// Bytes a dense fit keeps live per unique state squared: about 7 `N × N` matrices of f64
/// (215 MiB measured at N = 2000, `docs/PERFORMANCE.md`).
pub const DENSE_BYTES_PER_STATE2: f64 = 7.0 * 8.0;

/// Seconds per dense ADVI iteration per unique state cubed, measured on the 2-core reference
/// machine of `docs/PERFORMANCE.md` (0.29 s per iteration at N = 2000; ≈ 1 s at 3000).
pub const DENSE_SECONDS_PER_STATE3: f64 = 3.6e-11;

/// Iterations a dense fit typically needs to converge (500–1000 measured from N = 100 to 2000);
/// the projection uses the smaller of this and `[advi] max_iterations`.
pub const DENSE_TYPICAL_ITERATIONS: usize = 1000;

/// How `inference = "auto"` picks (`[auto]`): the dense model while both its memory and its
/// projected time stay within these bounds, inducing points beyond. The projection is a cost
/// model of the reference machine, not a measurement on this one, so the choice is the same on
/// every machine for the same data and settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AutoRule {
    /// Most memory, in GiB, for the dense fit's `N × N` matrices (≈ 56·N² bytes).
    pub max_gib: f64,
    /// Most projected minutes for the dense fit (min(1000, `[advi] max_iterations`) iterations
    /// of 3.6e-11·N³ s each, the reference machine's rate).
    pub max_minutes: f64,
}

impl Default for AutoRule {
    fn default() -> Self {
        Self { max_gib: 1.0, max_minutes: 20.0 }
    }
}

impl AutoRule {
    /// Checks the bounds.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [("max_gib", self.max_gib), ("max_minutes", self.max_minutes)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::InvalidConfig(format!("[auto] {name} = {v} must be positive and finite")));
            }
        }
        Ok(())
    }

    /// Memory (GiB) and projected minutes of a dense fit on `n` unique states.
    pub fn dense_cost(n: usize, advi: &AdviConfig) -> (f64, f64) {
        let n = n as f64;
        let gib = DENSE_BYTES_PER_STATE2 * n * n / f64::from(1u32 << 30);
        let iterations = advi.max_iterations.min(DENSE_TYPICAL_ITERATIONS) as f64;
        (gib, iterations * DENSE_SECONDS_PER_STATE3 * n.powi(3) / 60.0)
    }

    /// Whether the dense fit on `n` unique states is within both bounds (and within
    /// `PTRANK_MAX_ARRAY_BYTES`).
    pub fn dense_fits(&self, n: usize, advi: &AdviConfig) -> bool {
        let (gib, minutes) = Self::dense_cost(n, advi);
        let cap = ptrank_core::io::npz::max_array_bytes() as f64 / f64::from(1u32 << 30);
        gib <= self.max_gib.min(cap) && minutes <= self.max_minutes
    }

    /// Why `auto` chose the dense model for `n` unique states.
    fn why_dense(&self, n: usize, advi: &AdviConfig) -> String {
        let (gib, minutes) = Self::dense_cost(n, advi);
        format!(
            "{n} unique states need ≈ {gib:.2} GiB and ≈ {minutes:.1} min (reference machine), within [auto] max_gib = {} and max_minutes = {}",
            self.max_gib, self.max_minutes
        )
    }

    /// Why `auto` chose inducing points for `n` unique states.
    fn why_inducing(&self, n: usize, advi: &AdviConfig) -> String {
        let (gib, minutes) = Self::dense_cost(n, advi);
        format!(
            "dense on {n} unique states would need ≈ {gib:.2} GiB and ≈ {minutes:.0} min (reference machine), over [auto] max_gib = {} or max_minutes = {}",
            self.max_gib, self.max_minutes
        )
    }
}

/// Dense or inducing-point inference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Inference {
    /// Dense while its memory and projected time stay within [`GpPtrConfig::auto`], inducing
    /// points beyond.
    #[default]
    Auto,
    /// The dense model (ADVI over every state's reward), at any size.
    Dense,
    /// Inducing points ([`GpPtrConfig::inducing`]) at any size.
    Inducing,
}

impl Inference {
    /// The name in config files.
    pub fn name(self) -> &'static str {
        match self {
            Inference::Auto => "auto",
            Inference::Dense => "dense",
            Inference::Inducing => "inducing",
        }
    }
}

/// Configuration of GP-PTR; `Default` is the paper's model with our ADVI defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct GpPtrConfig {
    /// How comparisons are drawn from the demonstrations.
    pub pairs: PairSampler,
    /// Kernel and priors.
    pub priors: PtrPriors,
    /// Variational inference settings (dense).
    pub advi: AdviConfig,
    /// Dense or inducing points.
    pub inference: Inference,
    /// How `inference = "auto"` chooses.
    pub auto: AutoRule,
    /// Inducing-point settings (used when [`GpPtrConfig::inference`] picks them); `[sparse]` in
    /// model folders written before the rename.
    #[serde(alias = "sparse")]
    pub inducing: InducingConfig,
    /// What predictions give at the states the model was fitted on: `"smooth"` (the paper's
    /// predictor) or `"posterior"` (each training state's own posterior reward, its per-state
    /// slack kept). Model folders written before this key predict `"smooth"`.
    pub at_training_states: AtTrainingStates,
}

/// What a fit did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// Frames in the demonstrations.
    pub frames: usize,
    /// Unique latent states after merging duplicates.
    pub unique_states: usize,
    /// Comparisons fitted.
    pub comparisons: usize,
    /// ADVI iterations run.
    pub iterations: usize,
    /// Whether the convergence check stopped the fit.
    pub converged: bool,
    /// Mean ELBO estimate over the last 100 iterations.
    pub final_elbo: f64,
    /// The full-data ELBO at the returned parameters (inducing-point fits: its convergence
    /// check's last value, same constants left out as `final_elbo`).
    #[serde(default)]
    pub full_elbo: Option<f64>,
    /// Posterior median of the length scale.
    pub lengthscale: f64,
    /// Inducing points, when the inducing-point variant was fitted.
    #[serde(default)]
    pub inducing_points: Option<usize>,
}

/// A fitted GP-PTR reward model.
#[derive(Debug, Clone)]
pub struct GpPtr {
    config: GpPtrConfig,
    obs_shape: Vec<usize>,
    predictor: Predictor,
    report: FitReport,
}

/// The fitted posterior, dense or inducing-point.
#[derive(Debug, Clone)]
enum Predictor {
    Dense(PtrPredictor),
    Inducing(InducingPredictor),
}

impl GpPtrConfig {
    /// Checks every part of the configuration.
    pub fn validate(&self) -> Result<()> {
        if self.pairs.count == Some(0) {
            return Err(Error::InvalidConfig("the number of pairs must be at least 1".into()));
        }
        self.advi.validate()?;
        self.inducing.validate()?;
        self.auto.validate()?;
        for p in [self.priors.lengthscale, self.priors.noise] {
            p.validate().map_err(Error::InvalidConfig)?;
        }
        Ok(())
    }

    /// Fits on comparisons sampled by [`GpPtrConfig::pairs`], reporting progress.
    pub fn fit_observed(
        &self,
        demos: &Demonstrations,
        rng: &mut dyn Rng,
        observer: &mut dyn Observer,
    ) -> Result<GpPtr> {
        self.validate()?;
        let comparisons = self.pairs.sample(demos, rng)?;
        self.fit_comparisons(demos, &comparisons, rng, observer)
    }

    /// Fits on given comparisons (human labels, or identical inputs for comparisons with other
    /// tools).
    pub fn fit_comparisons(
        &self,
        demos: &Demonstrations,
        comparisons: &Comparisons,
        rng: &mut dyn Rng,
        observer: &mut dyn Observer,
    ) -> Result<GpPtr> {
        self.validate()?;
        let states = IdentityEncoder.encode(demos.stacked_obs().view())?;
        let offsets: Vec<usize> = demos
            .trajectories()
            .iter()
            .scan(0, |acc, t| {
                let start = *acc;
                *acc += t.len();
                Some(start)
            })
            .collect();
        let rows: Vec<(usize, usize, bool)> =
            comparisons.iter().map(|c| (offsets[c.demo] + c.t1, offsets[c.demo] + c.t2, c.g)).collect();
        let inducing = self.inducing_for(|| ptrank_gp::ptr::merge_duplicates(states.view()).0.len());
        let report = |n: usize,
                      trace: &[f64],
                      converged: bool,
                      log_l: f64,
                      inducing_points: Option<usize>,
                      full_elbo: Option<f64>| {
            let tail = &trace[trace.len().saturating_sub(100)..];
            FitReport {
                frames: demos.total_frames(),
                unique_states: n,
                comparisons: comparisons.len(),
                iterations: trace.len(),
                converged,
                final_elbo: tail.iter().sum::<f64>() / tail.len().max(1) as f64,
                full_elbo,
                lengthscale: log_l.exp(),
                inducing_points,
            }
        };
        let (predictor, report) = if inducing {
            let problem = PtrProblem::without_distances(states.view(), &rows)?;
            let q = match self.inducing.method {
                InducingMethod::Stochastic => fit_inducing(&problem, &self.priors, &self.inducing, rng, observer)?,
                InducingMethod::Collapsed => fit_collapsed(&problem, &self.priors, &self.inducing, rng, observer)?,
            };
            let full = q.full_elbo_trace.last().map(|c| c.1);
            let r = report(problem.n(), &q.elbo_trace, q.converged, q.log_lengthscale.0, Some(q.z.nrows()), full);
            (Predictor::Inducing(InducingPredictor::new(q, self.inducing.jitter)?), r)
        } else {
            let problem = PtrProblem::new(states.view(), &rows)?;
            let q = fit_ptr(&problem, &self.priors, &self.advi, rng, observer)?;
            let r = report(problem.n(), &q.elbo_trace, q.converged, q.log_lengthscale.0, None, None);
            (Predictor::Dense(PtrPredictor::new(q)?), r)
        };
        Ok(GpPtr { config: self.clone(), obs_shape: demos.obs_shape().to_vec(), predictor, report })
    }
}

impl RewardLearner for GpPtrConfig {
    type Model = GpPtr;

    fn fit(&self, demos: &Demonstrations, rng: &mut dyn Rng) -> Result<GpPtr> {
        self.fit_observed(demos, rng, &mut Silent)
    }
}

impl GpPtrConfig {
    /// Whether a fit on `demos` uses inducing points.
    pub fn uses_inducing(&self, demos: &Demonstrations) -> Result<bool> {
        let n = if self.inference == Inference::Auto { unique_states(demos)? } else { 0 };
        Ok(self.inducing_for(|| n))
    }

    /// The mode [`GpPtrConfig::inference`] picks, counting the unique states only for `Auto`.
    fn inducing_for(&self, unique_states: impl FnOnce() -> usize) -> bool {
        match self.inference {
            Inference::Dense => false,
            Inference::Inducing => true,
            Inference::Auto => !self.auto.dense_fits(unique_states(), &self.advi),
        }
    }
}

impl Resolve for GpPtrConfig {
    /// `--inducing` switches to inducing points; `--max-iterations` sets the chosen mode's cap;
    /// `--batch` and `[inducing]` apply to inducing points only, `[advi]` to the dense fit only.
    fn apply(&mut self, o: &Overrides, data: &FitData<'_>) -> Result<()> {
        refuse_pairs_with_comparisons(&self.pairs, data)?;
        if let Some(p) = o.pairs {
            if p == 0 {
                return Err(Error::InvalidConfig("--pairs must be at least 1".into()));
            }
            self.pairs.count = Some(p);
        }
        if let Some(m) = o.inducing {
            self.inference = Inference::Inducing;
            self.inducing.points = m;
        }
        if self.inference != Inference::Auto {
            let why = format!("inference = \"{}\" (the bounds are for \"auto\")", self.inference.name());
            refuse_unused(&self.auto, &AutoRule::default(), "auto", &why)?;
        }
        let n = if self.inference == Inference::Inducing { 0 } else { unique_states(data.demos)? };
        let inducing = self.inducing_for(|| n);
        if inducing {
            let why = match self.inference {
                Inference::Auto => format!(
                    "inference = \"auto\" chose inducing points ({}), which read [inducing]; set inference = \"dense\" to use them",
                    self.auto.why_inducing(n, &self.advi)
                ),
                _ => "inducing points read [inducing]".into(),
            };
            refuse_unused(&self.advi, &AdviConfig::default(), "advi", &why)?;
            if let Some(b) = o.batch {
                self.inducing.batch = b;
            }
            if let Some(it) = o.max_iterations {
                self.inducing.max_iterations = it;
            }
        } else {
            if self.inference == Inference::Dense {
                check_dense_memory(n)?;
            }
            let why = "this fit is dense (set inference = \"inducing\" or --inducing M to use them)";
            refuse_unused(&self.inducing, &InducingConfig::default(), "inducing", why)?;
            if o.batch.is_some() {
                return Err(Error::InvalidConfig(format!(
                    "--batch applies to the inducing-point fit, and this fit is dense ({n} unique states, within [auto]): add --inducing M, or drop --batch"
                )));
            }
            if let Some(it) = o.max_iterations {
                self.advi.max_iterations = it;
            }
        }
        self.validate()
    }
}

/// The number of distinct states in `demos` (what the GP's matrices are sized by).
fn unique_states(demos: &Demonstrations) -> Result<usize> {
    let states = IdentityEncoder.encode(demos.stacked_obs().view())?;
    Ok(ptrank_gp::ptr::merge_duplicates(states.view()).0.len())
}

/// Refuses a dense fit whose `N × N` matrices cannot fit: about 7 of them are live per step
/// (215 MiB measured at N = 2000, docs/PERFORMANCE.md), bounded by `PTRANK_MAX_ARRAY_BYTES`.
fn check_dense_memory(unique_states: usize) -> Result<()> {
    let need = DENSE_BYTES_PER_STATE2 * (unique_states as f64).powi(2);
    let limit = ptrank_core::io::npz::max_array_bytes() as f64;
    if need > limit {
        let gib = |b: f64| b / f64::from(1u32 << 30);
        return Err(Error::InvalidConfig(format!(
            "inference = \"dense\" on {unique_states} unique states needs about {:.1} GiB (N × N matrices), over the {:.1} GiB bound (PTRANK_MAX_ARRAY_BYTES): use inference = \"inducing\" (memory linear in N)",
            gib(need),
            gib(limit)
        )));
    }
    Ok(())
}

fn fit_entry(text: Option<&str>, o: &Overrides, data: &FitData<'_>, seed: u64, run: &mut Run<'_>) -> Result<Fitted> {
    let config: GpPtrConfig = resolve(text, o, data)?;
    let demos = data.demos;
    let mut rng = rng_from_seed(seed);
    let start = Instant::now();
    let comparisons = match data.comparisons {
        Some(c) => c.clone(),
        None => config.pairs.sample(demos, &mut rng)?,
    };
    let mut silent = Silent;
    let model = config.fit_comparisons(demos, &comparisons, &mut rng, run.observer(&mut silent))?;
    let r = model.report().clone();
    let mut notes = Vec::new();
    match (config.inference, r.inducing_points) {
        (Inference::Auto, Some(m)) => notes.push(format!(
            "note: fitted with {m} inducing points: {} (--inducing M to choose, raise the [auto] bounds, or inference = \"dense\")",
            config.auto.why_inducing(r.unique_states, &config.advi)
        )),
        (Inference::Auto, None) => notes.push(format!(
            "note: fitted the dense model: {} (--inducing M or inference = \"inducing\" to choose inducing points)",
            config.auto.why_dense(r.unique_states, &config.advi)
        )),
        (Inference::Dense, None) if !config.auto.dense_fits(r.unique_states, &config.advi) => notes.push(format!(
            "note: dense GP-PTR on {} unique states costs O(N³) per step and O(N²) memory (beyond what inference = \"auto\" would choose); --inducing M is linear",
            r.unique_states
        )),
        _ => {}
    }
    let mut summary = vec![format!(
        "fitted gp-ptr on {} demonstrations: {} frames, {} unique states, {} comparisons; {} iterations ({}), ELBO {:.3} (mean of the last 100 estimates), length scale {:.3}, {:.2}s",
        demos.len(),
        r.frames,
        r.unique_states,
        r.comparisons,
        r.iterations,
        if r.converged { "converged" } else { "iteration cap" },
        r.final_elbo,
        r.lengthscale,
        start.elapsed().as_secs_f64()
    )];
    if let Some(m) = r.inducing_points {
        let full = r.full_elbo.map(|v| format!("; full-data ELBO {v:.3}")).unwrap_or_default();
        summary.push(match config.inducing.method {
            InducingMethod::Stochastic => {
                format!("inducing points: {m}, {} comparisons per step{full}", config.inducing.batch)
            }
            InducingMethod::Collapsed => format!("inducing points: {m}, collapsed (every comparison each step)"),
        });
    }
    Ok(Fitted { config_toml: to_toml(&config)?, model: model.into(), summary, notes, stopped_early: false })
}

fn load_entry(m: &Manifest, store: ArrayStore, dir: &Path) -> Result<SavedModel> {
    GpPtr::from_files(m, store, dir).map(SavedModel::from)
}

impl GpPtr {
    /// The configuration it was fitted with.
    pub fn config(&self) -> &GpPtrConfig {
        &self.config
    }

    /// Shape of one observation.
    pub fn obs_shape(&self) -> &[usize] {
        &self.obs_shape
    }

    /// What the fit did.
    pub fn report(&self) -> &FitReport {
        &self.report
    }

    /// The dense variational posterior at the training states (`None` for inducing points).
    pub fn posterior(&self) -> Option<&PtrPosterior> {
        match &self.predictor {
            Predictor::Dense(p) => Some(p.posterior()),
            Predictor::Inducing(_) => None,
        }
    }

    /// The inducing-point posterior (`None` for the dense model).
    pub fn inducing_posterior(&self) -> Option<&InducingPosterior> {
        match &self.predictor {
            Predictor::Inducing(p) => Some(p.posterior()),
            Predictor::Dense(_) => None,
        }
    }

    /// The ELBO estimate at every iteration.
    pub fn elbo_trace(&self) -> &[f64] {
        match &self.predictor {
            Predictor::Dense(p) => &p.posterior().elbo_trace,
            Predictor::Inducing(p) => &p.posterior().elbo_trace,
        }
    }

    fn check_width(&self, x: ArrayView2<'_, f32>) -> Result<()> {
        let dim: usize = self.obs_shape.iter().product();
        if x.ncols() != dim {
            return Err(Error::InvalidData(format!(
                "observations have {} values but the model was fitted on observations of shape {:?} ({dim} values)",
                x.ncols(),
                self.obs_shape
            )));
        }
        Ok(())
    }

    /// The manifest and arrays of a model folder.
    pub fn to_files(&self, seed: Option<u64>) -> Result<(Manifest, ArrayStore)> {
        let mut store = ArrayStore::default();
        let dyn1 = |a: &Array1<f64>| a.clone().into_dyn();
        let p = match &self.predictor {
            Predictor::Dense(p) => p.posterior(),
            Predictor::Inducing(p) => {
                let q = p.posterior();
                store.insert("inducing", q.z.clone().into_dyn());
                store.insert("inducing_mean", dyn1(&q.mean));
                store.insert("inducing_scale", q.scale.clone().into_dyn());
                store.insert("log_noise_mean", dyn1(&q.log_noise_mean));
                if q.offsets.states.nrows() > 0 {
                    store.insert("states", q.offsets.states.clone().into_dyn());
                    store.insert("offset_mean", dyn1(&q.offsets.mean));
                    store.insert("offset_sd", dyn1(&q.offsets.sd));
                    if !q.offsets.coupling.is_empty() {
                        store.insert("offset_coupling", dyn1(&q.offsets.coupling));
                    }
                }
                store
                    .insert("log_lengthscale", Array1::from(vec![q.log_lengthscale.0, q.log_lengthscale.1]).into_dyn());
                store.insert("elbo_trace", Array1::from(q.elbo_trace.clone()).into_dyn());
                return self.manifest_with(seed, store);
            }
        };
        store.insert("states", p.x.clone().into_dyn());
        store.insert("reward_mean", dyn1(&p.reward_mean));
        match &p.reward_cov {
            RewardCov::Diagonal(v) => store.insert("reward_var", dyn1(v)),
            RewardCov::Dense(s) => store.insert("reward_cov", s.clone().into_dyn()),
        }
        store.insert("log_noise_mean", dyn1(&p.log_noise_mean));
        store.insert("log_noise_sd", dyn1(&p.log_noise_sd));
        store.insert("log_lengthscale", Array1::from(vec![p.log_lengthscale.0, p.log_lengthscale.1]).into_dyn());
        store.insert("elbo_trace", Array1::from(p.elbo_trace.clone()).into_dyn());
        self.manifest_with(seed, store)
    }

    fn manifest_with(&self, seed: Option<u64>, store: ArrayStore) -> Result<(Manifest, ArrayStore)> {
        let config = serde_json::to_value(&self.config).map_err(|e| Error::InvalidData(e.to_string()))?;
        let mut fit = serde_json::to_value(&self.report).map_err(|e| Error::InvalidData(e.to_string()))?;
        if let Some(obj) = fit.as_object_mut() {
            obj.insert("encoder".into(), IdentityEncoder.name().into());
        }
        Ok((manifest(LEARNER, seed, &self.obs_shape, config, fit), store))
    }

    /// Rebuilds a model from a checked manifest and its arrays.
    pub fn from_files(manifest: &Manifest, mut store: ArrayStore, dir: &Path) -> Result<Self> {
        let mpath = dir.join(crate::model_file::MANIFEST);
        let wpath = dir.join(crate::model_file::WEIGHTS);
        let mut config: GpPtrConfig = serde_json::from_value(manifest.config.clone())
            .map_err(|e| Error::format(&mpath, format!("invalid gp-ptr configuration ({e})")))?;
        let report: FitReport = serde_json::from_value(strip_encoder(&manifest.fit))
            .map_err(|e| Error::format(&mpath, format!("invalid fit summary ({e})")))?;
        let dim: usize = manifest.obs_shape.iter().product();
        let vec_of = |a: ndarray::ArrayD<f64>| -> Result<Array1<f64>> {
            a.into_dimensionality::<ndarray::Ix1>().map_err(|e| Error::format(&wpath, e.to_string()))
        };
        let mat_of = |a: ndarray::ArrayD<f64>| -> Result<ndarray::Array2<f64>> {
            a.into_dimensionality::<ndarray::Ix2>().map_err(|e| Error::format(&wpath, e.to_string()))
        };
        if let Some(m) = report.inducing_points {
            let z = mat_of(store.take("inducing", &[Some(m), Some(dim)], &wpath)?)?;
            let mean = vec_of(store.take("inducing_mean", &[Some(m)], &wpath)?)?;
            let scale = mat_of(store.take("inducing_scale", &[Some(m), Some(m)], &wpath)?)?;
            let n = report.unique_states;
            let log_noise_mean = vec_of(store.take("log_noise_mean", &[Some(n)], &wpath)?)?;
            let ll = vec_of(store.take("log_lengthscale", &[Some(2)], &wpath)?)?;
            let elbo_trace = vec_of(store.take("elbo_trace", &[None], &wpath)?)?.to_vec();
            // Per-state offsets: absent in folders written before they existed.
            let offsets = if store.contains("offset_mean") {
                let states = mat_of(store.take("states", &[Some(n), Some(dim)], &wpath)?)?;
                let mean = vec_of(store.take("offset_mean", &[Some(n)], &wpath)?)?;
                let sd = vec_of(store.take("offset_sd", &[Some(n)], &wpath)?)?;
                if sd.iter().any(|v| *v <= 0.0) {
                    return Err(Error::format(
                        &wpath,
                        "array `offset_sd` holds a standard deviation that is not positive",
                    ));
                }
                // Couplings: absent without offset coupling and in older folders.
                let coupling = if store.contains("offset_coupling") {
                    vec_of(store.take("offset_coupling", &[Some(n)], &wpath)?)?
                } else {
                    Array1::zeros(0)
                };
                StateOffsets { states, mean, sd, coupling }
            } else {
                StateOffsets::none(dim)
            };
            // A folder written before offset coupling existed has no couplings and no
            // `offset_coupling` key (which reads as the default, true): record what it was fitted
            // with.
            if offsets.coupling.is_empty() && config.inducing.method == InducingMethod::Stochastic {
                config.inducing.offset_coupling = false;
            }
            // A collapsed fit written before its warm start existed started cold.
            let warm_key = manifest.config.get("inducing").and_then(|i| i.get("warm_start"));
            if warm_key.is_none() && config.inducing.method == InducingMethod::Collapsed {
                config.inducing.warm_start = false;
            }
            let posterior = InducingPosterior {
                priors: config.priors,
                z,
                log_lengthscale: (ll[0], ll[1]),
                mean,
                scale,
                log_noise_mean,
                offsets,
                elbo_trace,
                full_elbo_trace: Vec::new(),
                converged: report.converged,
            };
            let predictor = InducingPredictor::new(posterior, config.inducing.jitter)
                .map_err(|e| Error::format(&wpath, e.to_string()))?;
            return Ok(Self {
                config,
                obs_shape: manifest.obs_shape.clone(),
                predictor: Predictor::Inducing(predictor),
                report,
            });
        }
        let states = store.take("states", &[None, Some(dim)], &wpath)?;
        let n = states.shape()[0];
        let reward_mean = vec_of(store.take("reward_mean", &[Some(n)], &wpath)?)?;
        let reward_cov = match config.advi.family {
            Family::MeanField => RewardCov::Diagonal(vec_of(store.take("reward_var", &[Some(n)], &wpath)?)?),
            Family::FullRank => RewardCov::Dense(
                store
                    .take("reward_cov", &[Some(n), Some(n)], &wpath)?
                    .into_dimensionality()
                    .map_err(|e| Error::format(&wpath, e.to_string()))?,
            ),
        };
        let log_noise_mean = vec_of(store.take("log_noise_mean", &[Some(n)], &wpath)?)?;
        let log_noise_sd = vec_of(store.take("log_noise_sd", &[Some(n)], &wpath)?)?;
        let ll = vec_of(store.take("log_lengthscale", &[Some(2)], &wpath)?)?;
        let elbo_trace = vec_of(store.take("elbo_trace", &[None], &wpath)?)?.to_vec();
        let posterior = PtrPosterior {
            priors: config.priors,
            x: states.into_dimensionality().map_err(|e| Error::format(&wpath, e.to_string()))?,
            log_lengthscale: (ll[0], ll[1]),
            log_noise_mean,
            log_noise_sd,
            reward_mean,
            reward_cov,
            elbo_trace,
            converged: report.converged,
        };
        let predictor = PtrPredictor::new(posterior).map_err(|e| Error::format(&wpath, e.to_string()))?;
        Ok(Self { config, obs_shape: manifest.obs_shape.clone(), predictor: Predictor::Dense(predictor), report })
    }
}

fn strip_encoder(fit: &serde_json::Value) -> serde_json::Value {
    let mut v = fit.clone();
    if let Some(o) = v.as_object_mut() {
        o.remove("encoder");
    }
    v
}

impl RewardModel for GpPtr {
    fn reward_batch(&self, x: ArrayView2<'_, f32>) -> Result<Array1<f64>> {
        Ok(self.reward_moments(x)?.0)
    }
}

impl LearnedModel for GpPtr {
    fn learner(&self) -> &'static str {
        LEARNER
    }

    fn obs_shape(&self) -> &[usize] {
        &self.obs_shape
    }

    fn to_files(&self, seed: Option<u64>) -> Result<(Manifest, ArrayStore)> {
        GpPtr::to_files(self, seed)
    }
}

impl UncertainReward for GpPtr {
    fn reward_moments(&self, x: ArrayView2<'_, f32>) -> Result<(Array1<f64>, Array1<f64>)> {
        self.check_width(x)?;
        let z = IdentityEncoder.encode(x)?;
        let at = self.config.at_training_states;
        Ok(match &self.predictor {
            Predictor::Dense(p) => p.predict_with(z.view(), at)?,
            Predictor::Inducing(p) => p.predict_with(z.view(), at)?,
        })
    }
}
