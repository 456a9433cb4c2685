//! `ptrank predict`: rewards (mean and std) for every frame of some demonstrations.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use clap::Args;
use ptrank_core::io::rewards::write_reward_rows;
use ptrank_core::io::{ReadOptions, RewardRow, read_demonstrations, write_reward_csv};
use ptrank_core::{Demonstrations, UncertainReward};
use ptrank_learn::SavedModel;

/// Predict rewards for every frame of some demonstrations.
#[derive(Debug, Args)]
pub struct PredictArgs {
    /// Model folder written by `ptrank fit`.
    #[arg(long)]
    pub model: PathBuf,
    /// Demonstrations: any path `fit --demos` takes (`--obs` is an older name).
    #[arg(long, alias = "obs")]
    pub demos: PathBuf,
    /// Output CSV (`demo,t,reward_mean,reward_std`); stdout without it.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Keep RGB frames as three channels.
    #[arg(long)]
    pub color: bool,
}

pub fn load(model: &Path, obs: &Path, color: bool) -> Result<(SavedModel, Demonstrations)> {
    let model = SavedModel::load(model)?;
    let demos = read_demonstrations(obs, &ReadOptions { keep_color: color })?;
    if demos.obs_shape() != model.obs_shape() {
        bail!(
            "{}: observations have shape {:?} but the model was fitted on shape {:?}",
            obs.display(),
            demos.obs_shape(),
            model.obs_shape()
        );
    }
    Ok((model, demos))
}

/// Predicted rows for every frame.
pub fn predict_rows(model: &dyn UncertainReward, demos: &Demonstrations) -> Result<Vec<RewardRow>> {
    let mut rows = Vec::with_capacity(demos.total_frames());
    for (d, traj) in demos.trajectories().iter().enumerate() {
        let (mean, var) = model.reward_moments(traj.obs())?;
        for t in 0..traj.len() {
            rows.push(RewardRow { demo: d, t, reward_mean: mean[t], reward_std: var[t].sqrt() });
        }
    }
    Ok(rows)
}

/// Runs `ptrank predict`.
pub fn run(args: &PredictArgs) -> Result<()> {
    if let Some(out) = &args.out {
        crate::output::file(out, &[Some(&args.model), Some(&args.demos)])?;
    }
    let (model, demos) = load(&args.model, &args.demos, args.color)?;
    let rows = predict_rows(&model, &demos)?;
    match &args.out {
        Some(path) => {
            write_reward_csv(path, &rows)?;
            eprintln!("{} rewards written to {}", rows.len(), path.display());
        }
        None => {
            let stdout = std::io::stdout();
            write_reward_rows(&mut stdout.lock(), &rows)?;
        }
    }
    Ok(())
}
