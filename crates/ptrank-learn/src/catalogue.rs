//! The learner catalogue: one table ([`LEARNERS`]) from which the CLI's `--learner` values, model
//! loading ([`SavedModel::load`]) and the Python package's `fit(learner=…)` all come.
//!
//! Each learner is one module that owns its configuration, its fit, its model and its
//! persistence ([`LearnedModel`]), and contributes one [`LearnerEntry`] to the table. An entry
//! declares which [`Setting`]s (the CLI's flags beside `--config`) it uses; any other setting is
//! refused with an error naming the flag and the learner, never silently ignored.
//!
//! Adding a learner:
//! 1. write its module (config with `Default` = the paper's settings, the fit, a model that
//!    implements [`LearnedModel`] and loads from its files);
//! 2. give the module a `pub const ENTRY: LearnerEntry` (name, settings, resolve, fit, load);
//! 3. add that entry to [`LEARNERS`].
//!
//! Nothing else names learners.
//!
//! ```
//! use ndarray::Array2;
//! use ptrank_core::{Demonstrations, RewardModel, Trajectory};
//! use ptrank_learn::catalogue::{self, FitData, Overrides, Run};
//!
//! let demo = Trajectory::from_states(Array2::from_shape_fn((8, 1), |(t, _)| t as f32)).unwrap();
//! let demos = Demonstrations::new(vec![demo]).unwrap();
//! let entry = catalogue::learner("gp-ptr").unwrap();
//! let overrides = Overrides { max_iterations: Some(300), ..Overrides::default() };
//! let data = FitData::new(&demos);
//! let fitted = entry.fit(None, &overrides, &data, 0, &mut Run::silent()).unwrap();
//! let r = fitted.model.reward_batch(demos.stacked_obs().view()).unwrap();
//! assert!(r[7] > r[0]);
//! ```

use std::any::Any;
use std::fmt;
use std::path::Path;
use std::time::Instant;

use ndarray::{Array1, ArrayView2};
use ptrank_core::{
    Comparisons, Demonstrations, Error, Observer, PairSampler, Result, RewardLearner, RewardModel, Silent,
    UncertainReward, rng_from_seed,
};
use ptrank_nn::Compute;
use ptrank_nn::train::Checkpointing;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::model_file::{ArrayStore, MANIFEST, Manifest, read_model, write_model};
use crate::neural::VaeEncoder;

/// Every learner of this build, in the order `--help` lists them.
pub static LEARNERS: &[LearnerEntry] = &[
    crate::gp_ptr::ENTRY,
    crate::ltr::ENTRY,
    crate::maxent::ENTRY,
    crate::trex::ENTRY,
    crate::drex::ENTRY,
    crate::neural::ML_PTR_ENTRY,
    crate::neural::ML_PTR_VAE_ENTRY,
    crate::neural::VAE_ENTRY,
    crate::latent::GP_PTR_VAE_ENTRY,
    crate::latent::GP_LTR_VAE_ENTRY,
    crate::latent::T_REX_VAE_ENTRY,
    crate::latent::SERVO_VAE_ENTRY,
    crate::latent::GP_ME_VAE_ENTRY,
    crate::latent::DEEP_ME_VAE_ENTRY,
];

/// The entry named `name` (or one of its older names).
pub fn learner(name: &str) -> Result<&'static LearnerEntry> {
    LEARNERS.iter().find(|e| e.name == name || e.aliases.contains(&name)).ok_or_else(|| {
        Error::InvalidConfig(format!("unknown learner `{name}` (this build knows: {})", names().join(", ")))
    })
}

/// The learners' names, in table order.
pub fn names() -> Vec<&'static str> {
    LEARNERS.iter().map(|e| e.name).collect()
}

/// A setting a fit can be given beside its configuration: a flag of `ptrank fit`, a keyword of
/// the Python `fit`. Each learner declares the ones it uses ([`LearnerEntry::settings`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Setting {
    /// Number of comparisons to sample.
    Pairs,
    /// Given comparisons instead of sampled ones.
    Comparisons,
    /// Most optimiser iterations.
    MaxIterations,
    /// Inducing points.
    Inducing,
    /// Items per optimiser step.
    Batch,
    /// Passes over the training items.
    Epochs,
    /// Optimiser step size.
    LearningRate,
    /// Side of the conv nets' square input.
    ImageSize,
    /// Side of the grid-world MDP.
    GridSize,
    /// Checkpoint folder (and interval).
    Checkpoint,
    /// Continue from a checkpoint.
    Resume,
    /// Training device.
    Device,
    /// A pretrained VAE's encoder.
    Encoder,
    /// RGB frames kept as three channels.
    Color,
}

impl Setting {
    /// Every setting.
    pub const ALL: [Setting; 14] = [
        Setting::Pairs,
        Setting::Comparisons,
        Setting::MaxIterations,
        Setting::Inducing,
        Setting::Batch,
        Setting::Epochs,
        Setting::LearningRate,
        Setting::ImageSize,
        Setting::GridSize,
        Setting::Checkpoint,
        Setting::Resume,
        Setting::Device,
        Setting::Encoder,
        Setting::Color,
    ];

    /// The CLI flag.
    pub fn flag(self) -> &'static str {
        match self {
            Setting::Pairs => "--pairs",
            Setting::Comparisons => "--comparisons",
            Setting::MaxIterations => "--max-iterations",
            Setting::Inducing => "--inducing",
            Setting::Batch => "--batch",
            Setting::Epochs => "--epochs",
            Setting::LearningRate => "--learning-rate",
            Setting::ImageSize => "--image-size",
            Setting::GridSize => "--grid-size",
            Setting::Checkpoint => "--checkpoint",
            Setting::Resume => "--resume",
            Setting::Device => "--device",
            Setting::Encoder => "--encoder",
            Setting::Color => "--color",
        }
    }
}

impl fmt::Display for Setting {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.flag())
    }
}

/// The settings that change a learner's configuration (`None`: as the configuration says).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Overrides {
    /// Comparisons to sample.
    pub pairs: Option<usize>,
    /// Most optimiser iterations (ADVI, dense and inducing).
    pub max_iterations: Option<usize>,
    /// Inducing points (switches GP-PTR to them).
    pub inducing: Option<usize>,
    /// Items per step.
    pub batch: Option<usize>,
    /// Passes over the training items.
    pub epochs: Option<usize>,
    /// Learning rate.
    pub learning_rate: Option<f64>,
    /// Side of the conv nets' square input.
    pub image_size: Option<usize>,
    /// Side of the grid world.
    pub grid_size: Option<usize>,
}

impl Overrides {
    /// The settings given.
    pub fn given(&self) -> Vec<Setting> {
        let mut out = Vec::new();
        let mut add = |on: bool, s: Setting| {
            if on {
                out.push(s);
            }
        };
        add(self.pairs.is_some(), Setting::Pairs);
        add(self.max_iterations.is_some(), Setting::MaxIterations);
        add(self.inducing.is_some(), Setting::Inducing);
        add(self.batch.is_some(), Setting::Batch);
        add(self.epochs.is_some(), Setting::Epochs);
        add(self.learning_rate.is_some(), Setting::LearningRate);
        add(self.image_size.is_some(), Setting::ImageSize);
        add(self.grid_size.is_some(), Setting::GridSize);
        out
    }
}

/// What a fit learns from.
#[derive(Debug, Clone, Copy)]
pub struct FitData<'a> {
    /// The demonstrations.
    pub demos: &'a Demonstrations,
    /// Given comparisons (otherwise the learner samples its own).
    pub comparisons: Option<&'a Comparisons>,
    /// A pretrained encoder for the VAE* learners (otherwise they train a VAE first).
    pub encoder: Option<&'a VaeEncoder>,
    /// The frames were read with their colour kept (`[H, W, 3]`).
    pub color: bool,
}

impl<'a> FitData<'a> {
    /// Demonstrations alone.
    pub fn new(demos: &'a Demonstrations) -> Self {
        Self { demos, comparisons: None, encoder: None, color: false }
    }
}

/// How a fit runs: checkpoints, device, progress (the neural learners use the first two).
pub struct Run<'a> {
    /// Checkpoint folder, interval and resume.
    pub checkpoints: Checkpointing,
    /// Where nets train; `None` is the CPU, not asked for.
    pub device: Option<Compute>,
    /// Progress and stopping (a progress bar and Ctrl-C in the CLI); `None` is silent.
    pub observer: Option<&'a mut dyn Observer>,
}

impl<'a> Run<'a> {
    /// CPU, no checkpoints, no progress.
    pub fn silent() -> Self {
        Self { checkpoints: Checkpointing::default(), device: None, observer: None }
    }

    /// The observer, or silence.
    pub fn observer<'s>(&'s mut self, silent: &'s mut Silent) -> &'s mut dyn Observer {
        match self.observer.as_deref_mut() {
            Some(o) => o,
            None => silent,
        }
    }

    /// The run settings given.
    pub fn given(&self) -> Vec<Setting> {
        let mut out = Vec::new();
        if self.checkpoints.dir.is_some() || self.checkpoints.every > 0 {
            out.push(Setting::Checkpoint);
        }
        if self.checkpoints.resume {
            out.push(Setting::Resume);
        }
        if self.device.is_some() {
            out.push(Setting::Device);
        }
        out
    }
}

/// A fitted model and what to say about it.
#[derive(Debug)]
pub struct Fitted {
    /// The model.
    pub model: SavedModel,
    /// The fully resolved configuration as TOML (written beside the model as `config.toml`).
    pub config_toml: String,
    /// Lines describing the fit (the CLI prints them).
    pub summary: Vec<String>,
    /// Remarks about choices the fit made (the CLI prints them to stderr).
    pub notes: Vec<String>,
    /// The fit stopped before its planned end (Ctrl-C); the model is what was reached.
    pub stopped_early: bool,
}

/// One row of the catalogue.
#[derive(Clone, Copy)]
pub struct LearnerEntry {
    /// The name (`--learner`, model files, Python).
    pub name: &'static str,
    /// Older names, accepted by `--learner` and in model files.
    pub aliases: &'static [&'static str],
    /// One line for `--help`.
    pub about: &'static str,
    /// The settings this learner uses; every other one is refused.
    pub settings: &'static [Setting],
    /// Resolves a configuration (TOML text, or the defaults) and the overrides into the fully
    /// resolved configuration as TOML, refusing what the learner would not use on `data`.
    pub resolve: fn(Option<&str>, &Overrides, &FitData<'_>) -> Result<String>,
    /// Resolves as [`LearnerEntry::resolve`] does, then fits; every random draw comes from `seed`.
    pub fit: fn(Option<&str>, &Overrides, &FitData<'_>, u64, &mut Run<'_>) -> Result<Fitted>,
    /// Loads a checked model folder of this learner.
    pub load: fn(&Manifest, ArrayStore, &Path) -> Result<SavedModel>,
}

impl fmt::Debug for LearnerEntry {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("LearnerEntry").field("name", &self.name).field("settings", &self.settings).finish()
    }
}

impl LearnerEntry {
    /// Refuses every setting in `given` that this learner does not use.
    pub fn check(&self, given: &[Setting]) -> Result<()> {
        match given.iter().find(|s| !self.settings.contains(s)) {
            // Both used by this learner, but not together.
            None if given.contains(&Setting::Comparisons) && given.contains(&Setting::Pairs) => {
                Err(Error::InvalidConfig(
                    "--pairs does not apply with --comparisons: the given comparisons are used as they are, none are sampled"
                        .into(),
                ))
            }
            None => Ok(()),
            Some(s) => {
                let takes = if self.settings.is_empty() {
                    "it takes only --config".to_string()
                } else {
                    let flags: Vec<&str> = self.settings.iter().map(|s| s.flag()).collect();
                    format!("it takes {} and --config", flags.join(", "))
                };
                Err(Error::InvalidConfig(format!("{s} does not apply to {} ({takes})", self.name)))
            }
        }
    }

    /// The settings a fit of `overrides`, `data` and `run` was given.
    pub fn given(overrides: &Overrides, data: &FitData<'_>, run: &Run<'_>) -> Vec<Setting> {
        let mut g = overrides.given();
        if data.comparisons.is_some() {
            g.push(Setting::Comparisons);
        }
        if data.encoder.is_some() {
            g.push(Setting::Encoder);
        }
        if data.color {
            g.push(Setting::Color);
        }
        g.extend(run.given());
        g
    }

    /// Checks the settings, then fits (the one fit entry point of the CLI and Python).
    pub fn fit(
        &self,
        config: Option<&str>,
        overrides: &Overrides,
        data: &FitData<'_>,
        seed: u64,
        run: &mut Run<'_>,
    ) -> Result<Fitted> {
        self.check(&Self::given(overrides, data, run))?;
        (self.fit)(config, overrides, data, seed, run)
    }
}

/// A configuration the catalogue can resolve: parsed from TOML (missing keys take their
/// defaults), then given the overrides its learner uses.
pub trait Resolve: Sized + Serialize + DeserializeOwned + Default {
    /// Applies the overrides, refusing any that this configuration would not use on `data`.
    fn apply(&mut self, overrides: &Overrides, data: &FitData<'_>) -> Result<()>;
}

/// Parses a configuration from TOML (missing keys take their defaults), or takes the defaults.
pub fn parse<C: DeserializeOwned + Default>(text: Option<&str>) -> Result<C> {
    match text {
        Some(t) => toml::from_str(t).map_err(|e| Error::InvalidConfig(e.message().replace('\n', " "))),
        None => Ok(C::default()),
    }
}

/// Parses `text` (or takes the defaults) and applies `overrides`.
pub fn resolve<C: Resolve>(text: Option<&str>, overrides: &Overrides, data: &FitData<'_>) -> Result<C> {
    let mut config: C = parse(text)?;
    config.apply(overrides, data)?;
    Ok(config)
}

/// [`resolve`] as TOML text (an entry's `resolve`).
pub fn resolve_toml<C: Resolve>(text: Option<&str>, overrides: &Overrides, data: &FitData<'_>) -> Result<String> {
    to_toml(&resolve::<C>(text, overrides, data)?)
}

/// A configuration as TOML.
pub fn to_toml<C: Serialize>(config: &C) -> Result<String> {
    toml::to_string(config).map_err(|e| Error::InvalidConfig(format!("cannot write the configuration as TOML ({e})")))
}

/// Fits a learner that needs only the demonstrations and a seeded stream (the baselines);
/// `wrap` turns the fitted model into one that can be saved.
pub fn fit_plain<C, M>(
    learner: &str,
    text: Option<&str>,
    overrides: &Overrides,
    data: &FitData<'_>,
    seed: u64,
    wrap: impl FnOnce(C::Model, &C, &Demonstrations) -> Result<M>,
) -> Result<Fitted>
where
    C: Resolve + RewardLearner,
    M: LearnedModel,
{
    let config: C = resolve(text, overrides, data)?;
    let mut rng = rng_from_seed(seed);
    let start = Instant::now();
    let model = config.fit(data.demos, &mut rng)?;
    let model = SavedModel::from(wrap(model, &config, data.demos)?);
    let summary = vec![fitted_line(learner, data.demos, start.elapsed().as_secs_f64())];
    Ok(Fitted { model, config_toml: to_toml(&config)?, summary, notes: Vec::new(), stopped_early: false })
}

/// The first line the CLI prints after a fit.
pub fn fitted_line(learner: &str, demos: &Demonstrations, seconds: f64) -> String {
    format!("fitted {learner} on {} demonstrations ({} frames) in {seconds:.2}s", demos.len(), demos.total_frames())
}

/// Refuses a `[pairs]` section other than the defaults when the comparisons are given (none
/// are sampled then).
pub fn refuse_pairs_with_comparisons(pairs: &PairSampler, data: &FitData<'_>) -> Result<()> {
    if data.comparisons.is_some() {
        refuse_unused(pairs, &PairSampler::default(), "pairs", "the comparisons are given, so none are sampled")?;
    }
    Ok(())
}

/// An error when `section` of the configuration differs from its default: keys the chosen mode
/// does not read are refused rather than ignored.
pub fn refuse_unused<T: PartialEq>(value: &T, default: &T, section: &str, why: &str) -> Result<()> {
    if value == default {
        Ok(())
    } else {
        Err(Error::InvalidConfig(format!("the [{section}] settings are not used: {why}")))
    }
}

/// A fitted model that can be saved, loaded and asked for rewards.
pub trait LearnedModel: UncertainReward + fmt::Debug + Send + Sync + Any {
    /// The learner's name, as written in the model folder.
    fn learner(&self) -> &'static str;
    /// Shape of one observation.
    fn obs_shape(&self) -> &[usize];
    /// The manifest and arrays of its model folder.
    fn to_files(&self, seed: Option<u64>) -> Result<(Manifest, ArrayStore)>;
}

/// Rewards with variance 0 (deterministic models).
pub fn zero_variance(model: &dyn RewardModel, x: ArrayView2<'_, f32>) -> Result<(Array1<f64>, Array1<f64>)> {
    let r = model.reward_batch(x)?;
    let n = r.len();
    Ok((r, Array1::zeros(n)))
}

/// A model of any learner, loaded from (or bound for) a model folder.
#[derive(Debug)]
pub struct SavedModel(Box<dyn LearnedModel>);

impl<T: LearnedModel> From<T> for SavedModel {
    fn from(model: T) -> Self {
        SavedModel(Box::new(model))
    }
}

impl SavedModel {
    /// Loads and checks a model folder of any learner in [`LEARNERS`].
    pub fn load(dir: &Path) -> Result<Self> {
        let (manifest, store) = read_model(dir)?;
        let entry = learner(&manifest.learner).map_err(|e| Error::format(&dir.join(MANIFEST), e.to_string()))?;
        (entry.load)(&manifest, store, dir)
    }

    /// Writes the model folder atomically.
    pub fn save(&self, dir: &Path, seed: Option<u64>) -> Result<()> {
        self.save_with(dir, seed, &[])
    }

    /// Writes the model folder atomically, with extra text files beside the model.
    pub fn save_with(&self, dir: &Path, seed: Option<u64>, extras: &[(&str, String)]) -> Result<()> {
        let (manifest, store) = self.0.to_files(seed)?;
        write_model(dir, manifest, &store, extras)
    }

    /// An error when a weight of the model is NaN or infinite (a diverged fit): what
    /// [`SavedModel::save`] refuses, checked without writing.
    pub fn check_finite(&self) -> Result<()> {
        let (manifest, store) = self.0.to_files(None)?;
        store.check_finite(&manifest.learner)
    }

    /// Shape of one observation the model expects.
    pub fn obs_shape(&self) -> &[usize] {
        self.0.obs_shape()
    }

    /// Learner name.
    pub fn learner(&self) -> &'static str {
        self.0.learner()
    }

    /// The model as its own type, when it is one.
    pub fn downcast_ref<T: LearnedModel>(&self) -> Option<&T> {
        let any: &dyn Any = self.0.as_ref();
        any.downcast_ref()
    }
}

impl RewardModel for SavedModel {
    fn reward_batch(&self, x: ArrayView2<'_, f32>) -> Result<Array1<f64>> {
        self.0.reward_batch(x)
    }
}

impl UncertainReward for SavedModel {
    /// GP models give their predictive variance; the networks and GP-ME-IRL's posterior-mean
    /// reward are deterministic, with variance 0.
    fn reward_moments(&self, x: ArrayView2<'_, f32>) -> Result<(Array1<f64>, Array1<f64>)> {
        self.0.reward_moments(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_aliases_are_unique() {
        let mut all: Vec<&str> =
            LEARNERS.iter().flat_map(|e| std::iter::once(e.name).chain(e.aliases.iter().copied())).collect();
        let n = all.len();
        all.sort_unstable();
        all.dedup();
        assert_eq!(all.len(), n, "a name or alias is used twice");
        for e in LEARNERS {
            assert_eq!(learner(e.name).map(|f| f.name).ok(), Some(e.name));
            for a in e.aliases {
                assert_eq!(learner(a).map(|f| f.name).ok(), Some(e.name));
            }
        }
        assert!(learner("no-such").is_err());
    }
}
