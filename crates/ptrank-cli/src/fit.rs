//! `ptrank fit`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use ptrank_core::io::{ReadOptions, read_demonstrations};
use ptrank_core::{Comparisons, rng_from_seed};
use ptrank_learn::baseline_files::{D_REX, T_REX};
use ptrank_learn::gp_ptr::{DENSE_STATE_LIMIT, Inference};
use ptrank_learn::{DrexConfig, GpLtrConfig, GpMeIrlConfig, GpPtrConfig, RewardLearner, SavedModel, TrexConfig};

use crate::progress::BarObserver;

/// Which learner to fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Learner {
    /// Probabilistic temporal ranking with a Gaussian-process reward, fitted by ADVI.
    GpPtr,
    /// Baseline: GP regression of the reward to normalised time t/(T−1).
    GpLtr,
    /// Baseline: maximum-entropy IRL with a GP reward (grid-world states; see --grid-size).
    GpMeIrl,
    /// Baseline: T-REX, demonstrations ranked by length (shorter better).
    TRex,
    /// Baseline: D-REX, noise-injected behaviour-cloning rollouts in the grid world (see --grid-size).
    DRex,
    /// Neural PTR: ranking loss on a reward net (RewardNet on states; conv encoder on images).
    MlPtr,
    /// Neural PTR on images, trained jointly with the convolutional VAE (the paper's loss).
    MlPtrVae,
    /// The convolutional VAE alone: an encoder for the VAE* learners (--encoder).
    Vae,
    /// GP-PTR on a pretrained VAE's latent mean (GP-PTR-VAE*).
    GpPtrVae,
    /// Baseline: GP-LTR on a VAE latent.
    LtrVae,
    /// Baseline: T-REX on a VAE latent, demonstrations ranked by length.
    TrexVae,
    /// Baseline: cosine similarity of a frame's latent to the demonstrations' final frames.
    ServoVae,
    /// Baseline: max-ent IRL with a GP reward on a VAE latent (sampled partition function).
    GpMeVae,
    /// Baseline: max-ent IRL with a network reward on a VAE latent (sampled partition function).
    DeepMeVae,
}

/// Fit a reward model to demonstrations.
#[derive(Debug, Args)]
pub struct FitArgs {
    /// Demonstrations: a folder of frame folders or CSV files, or a `.npz`.
    #[arg(long)]
    pub demos: PathBuf,
    /// The learner.
    #[arg(long, value_enum, default_value = "gp-ptr")]
    pub learner: Learner,
    /// Number of comparisons to sample (default: 10 per frame).
    #[arg(long)]
    pub pairs: Option<usize>,
    /// Fit on these comparisons (`demo,t1,t2,g`; g = 1 when frame t2 is preferred) instead of
    /// sampling them.
    #[arg(long)]
    pub comparisons: Option<PathBuf>,
    /// Seed of every random draw.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A TOML file with the learner's settings (gp-ptr: `[pairs]`, `[priors]`, `[advi]`; the
    /// baselines: the fields of their `config.toml`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Side of the grid world the demonstrations were made in (gp-me-irl and d-rex need the MDP).
    #[arg(long)]
    pub grid_size: Option<usize>,
    /// Most ADVI iterations (overrides the config).
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Fit GP-PTR with M inducing points (minibatched comparisons; memory linear in the number
    /// of frames). Without it, inducing points are used above 2000 unique states.
    #[arg(long)]
    pub inducing: Option<usize>,
    /// Comparisons per step (the inducing-point fit and the neural learners; frames for vae).
    #[arg(long)]
    pub batch: Option<usize>,
    /// Keep RGB frames as three channels instead of converting them to gray.
    #[arg(long)]
    pub color: bool,
    /// Output model folder (written atomically).
    #[arg(long)]
    pub out: PathBuf,
    /// Neural learners.
    #[command(flatten)]
    pub neural: crate::neural_fit::NeuralArgs,
}

/// Reads a learner config from TOML.
pub fn read_config(path: &Path) -> Result<GpPtrConfig> {
    read_toml(path)
}

/// Reads any config from TOML, naming the file in errors.
pub fn read_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read config", path.display()))?;
    toml::from_str(&text).map_err(|e| {
        let msg = e.message().replace('\n', " ");
        anyhow::anyhow!("{}: invalid config: {msg}", path.display())
    })
}

/// Runs `ptrank fit`.
pub fn run(args: &FitArgs) -> Result<()> {
    if args.grid_size.is_some() && !matches!(args.learner, Learner::GpMeIrl | Learner::DRex) {
        bail!("--grid-size applies to gp-me-irl and d-rex only");
    }
    if crate::neural_fit::handles(args.learner) {
        return crate::neural_fit::run(args);
    }
    let n = &args.neural;
    if n.epochs.is_some()
        || n.lr.is_some()
        || n.image_size.is_some()
        || n.checkpoint.is_some()
        || n.resume
        || n.encoder.is_some()
        || n.device != "cpu"
    {
        bail!(
            "--epochs, --lr, --image-size, --checkpoint, --resume, --encoder and --device apply to the neural learners"
        );
    }
    if args.learner != Learner::GpPtr {
        return run_baseline(args);
    }
    let mut config = match &args.config {
        Some(p) => read_config(p)?,
        None => GpPtrConfig::default(),
    };
    if let Some(p) = args.pairs {
        if p == 0 {
            bail!("--pairs must be at least 1");
        }
        config.pairs.pairs = Some(p);
    }
    if let Some(m) = args.inducing {
        config.inference = Inference::Inducing;
        config.sparse.inducing = m;
    }
    if let Some(b) = args.batch {
        config.sparse.batch = b;
    }
    if let Some(it) = args.iterations {
        config.advi.max_iterations = it;
        config.sparse.max_iterations = it;
    }
    match &args.config {
        Some(p) => config.validate().with_context(|| format!("{}: invalid config", p.display()))?,
        None => config.validate()?,
    }
    let demos = read_demonstrations(&args.demos, &ReadOptions { keep_color: args.color })?;
    let mut rng = rng_from_seed(args.seed);
    let mut bar = BarObserver::new("ADVI", config.advi.max_iterations);
    let start = Instant::now();
    let comparisons = match &args.comparisons {
        Some(path) => Comparisons::read_csv(path, &demos)?,
        None => config.pairs.sample(&demos, &mut rng)?,
    };
    let model = config.fit_comparisons(&demos, &comparisons, &mut rng, &mut bar)?;
    let r = model.report();
    match (config.inference, r.inducing_points) {
        (Inference::Auto, Some(m)) => eprintln!(
            "note: {} unique states > {DENSE_STATE_LIMIT}: fitted with {m} inducing points (--inducing M to choose, or inference = \"dense\" in the config)",
            r.unique_states
        ),
        (Inference::Dense, None) if r.unique_states > DENSE_STATE_LIMIT => eprintln!(
            "note: dense GP-PTR on {} unique states costs O(N³) per step and O(N²) memory; --inducing M is linear",
            r.unique_states
        ),
        _ => {}
    }
    let toml_text = toml::to_string(model.config()).context("cannot serialise the resolved config")?;
    SavedModel::GpPtr(model.clone()).save_with(&args.out, Some(args.seed), &[("config.toml", toml_text)])?;
    println!(
        "fitted gp-ptr on {} demonstrations: {} frames, {} unique states, {} comparisons; {} iterations ({}), ELBO {:.3}, length scale {:.3}, {:.2}s",
        demos.len(),
        r.frames,
        r.unique_states,
        r.comparisons,
        r.iterations,
        if r.converged { "converged" } else { "iteration cap" },
        r.final_elbo,
        r.lengthscale,
        start.elapsed().as_secs_f64()
    );
    if let Some(m) = r.inducing_points {
        println!("inducing points: {m}, {} comparisons per step", config.sparse.batch);
    }
    println!("model written to {}", args.out.display());
    Ok(())
}

/// The learner's config: from `--config`, or its defaults.
fn baseline_config<T: serde::de::DeserializeOwned + Default>(args: &FitArgs) -> Result<T> {
    match &args.config {
        Some(p) => read_toml(p),
        None => Ok(T::default()),
    }
}

fn run_baseline(args: &FitArgs) -> Result<()> {
    if args.comparisons.is_some()
        || args.pairs.is_some()
        || args.iterations.is_some()
        || args.inducing.is_some()
        || args.batch.is_some()
    {
        bail!(
            "--comparisons, --pairs, --iterations, --inducing and --batch apply to gp-ptr only; baselines take --config"
        );
    }
    let demos = read_demonstrations(&args.demos, &ReadOptions { keep_color: args.color })?;
    let mut rng = rng_from_seed(args.seed);
    let start = Instant::now();
    let shape = demos.obs_shape().to_vec();
    let fitted = || -> Result<(SavedModel, String)> {
        Ok(match args.learner {
            Learner::GpLtr => {
                let c: GpLtrConfig = baseline_config(args)?;
                (SavedModel::GpLtr(c.fit(&demos, &mut rng)?, shape), toml::to_string(&c)?)
            }
            Learner::GpMeIrl => {
                let mut c: GpMeIrlConfig = baseline_config(args)?;
                if let Some(g) = args.grid_size {
                    c.grid_size = g;
                }
                (SavedModel::GpMeIrl(c.fit(&demos, &mut rng)?, c.clone(), shape), toml::to_string(&c)?)
            }
            Learner::TRex => {
                let c: TrexConfig = baseline_config(args)?;
                let json = serde_json::to_value(&c)?;
                (SavedModel::Trex(c.fit(&demos, &mut rng)?, T_REX, json), toml::to_string(&c)?)
            }
            Learner::DRex => {
                let mut c: DrexConfig = baseline_config(args)?;
                if let Some(g) = args.grid_size {
                    c.grid_size = g;
                }
                let json = serde_json::to_value(&c)?;
                (SavedModel::Trex(c.fit(&demos, &mut rng)?, D_REX, json), toml::to_string(&c)?)
            }
            _ => unreachable!("handled by run"),
        })
    };
    let (model, toml_text) = fitted().with_context(|| {
        let hint = if matches!(args.learner, Learner::GpMeIrl | Learner::DRex) {
            " (grid learners: see --grid-size)"
        } else {
            ""
        };
        format!("{}{hint}", args.demos.display())
    })?;
    model.save_with(&args.out, Some(args.seed), &[("config.toml", toml_text)])?;
    println!(
        "fitted {} on {} demonstrations ({} frames) in {:.2}s",
        model.learner(),
        demos.len(),
        demos.total_frames(),
        start.elapsed().as_secs_f64()
    );
    println!("model written to {}", args.out.display());
    Ok(())
}
