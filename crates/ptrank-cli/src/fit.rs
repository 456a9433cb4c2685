//! `ptrank fit`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use ptrank_core::io::{ReadOptions, read_demonstrations};
use ptrank_core::{Comparisons, rng_from_seed};
use ptrank_learn::gp_ptr::DENSE_STATE_LIMIT;
use ptrank_learn::{GpPtrConfig, SavedModel};

use crate::progress::BarObserver;

/// Which learner to fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Learner {
    /// Probabilistic temporal ranking with a Gaussian-process reward, fitted by ADVI.
    GpPtr,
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
    /// A TOML file with any learner settings (`[pairs]`, `[priors]`, `[advi]`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Most ADVI iterations (overrides the config).
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Keep RGB frames as three channels instead of converting them to gray.
    #[arg(long)]
    pub color: bool,
    /// Output model folder (written atomically).
    #[arg(long)]
    pub out: PathBuf,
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
    if let Some(it) = args.iterations {
        config.advi.max_iterations = it;
    }
    config.validate()?;
    let demos = read_demonstrations(&args.demos, &ReadOptions { keep_color: args.color })?;
    let mut rng = rng_from_seed(args.seed);
    let mut bar = BarObserver::new("ADVI", config.advi.max_iterations);
    let start = Instant::now();
    let model = match args.learner {
        Learner::GpPtr => {
            let comparisons = match &args.comparisons {
                Some(path) => Comparisons::read_csv(path, &demos)?,
                None => config.pairs.sample(&demos, &mut rng)?,
            };
            let frames = demos.total_frames();
            if frames > DENSE_STATE_LIMIT {
                eprintln!(
                    "note: {frames} frames; dense GP-PTR costs O(N³) per step above ~{DENSE_STATE_LIMIT} unique states (an inducing-point variant is planned)"
                );
            }
            config.fit_comparisons(&demos, &comparisons, &mut rng, &mut bar)?
        }
    };
    let r = model.report();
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
    println!("model written to {}", args.out.display());
    Ok(())
}
