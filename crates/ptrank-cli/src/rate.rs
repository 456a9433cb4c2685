//! `ptrank rate`: pairwise image comparisons (human annotations) → image ratings, the human
//! reference against which reward models are scored (paper, "Reward inference evaluation").

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use ptrank_core::rng_from_seed;
use ptrank_learn::rating::{RatingConfig, read_preferences_csv, write_ratings_csv};

/// Turn pairwise image comparisons into ratings.
#[derive(Debug, Args)]
pub struct RateArgs {
    /// Comparisons: a CSV with columns `image_a,image_b,winner` (winner `a`, `b` or an image name).
    #[arg(long)]
    pub comparisons: PathBuf,
    /// Output CSV: `image,rating_mean,rating_sd,rating,rank` (rating min–max scaled to [0, 1],
    /// rank 1 the best), best first.
    #[arg(long)]
    pub out: PathBuf,
    /// Sweeps over the comparisons: 1 is assumed-density filtering, more refine it by
    /// expectation propagation.
    #[arg(long, default_value_t = 3)]
    pub passes: usize,
    /// Seed of the order in which each sweep visits the comparisons.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Runs `ptrank rate`.
pub fn run(args: &RateArgs) -> Result<()> {
    crate::output::file(&args.out, &[Some(&args.comparisons)])?;
    let comparisons = read_preferences_csv(&args.comparisons)?;
    let config = RatingConfig { passes: args.passes, ..RatingConfig::default() };
    let model = config.fit(&comparisons, &mut rng_from_seed(args.seed)).context("rating the images")?;
    write_ratings_csv(&args.out, &model.ratings())?;
    println!(
        "rated {} images from {} comparisons ({} passes) → {}",
        model.len(),
        comparisons.len(),
        args.passes,
        args.out.display()
    );
    Ok(())
}
