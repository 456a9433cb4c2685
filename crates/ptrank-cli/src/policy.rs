//! `ptrank train-policy` (PPO on a saved reward model of a control task, or on its true reward)
//! and `ptrank evaluate-policy` (the deterministic test episodes of a trained policy again).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Result, bail};
use clap::Args;
use ptrank_experiments::control::policy::{
    PolicyFile, PolicyRunInfo, check_fits, load_policy, mean_std, test_policy, write_policy_dir,
};
use ptrank_experiments::control::{ControlTask, PolicyConfig, PolicyReward, train_policy};
use ptrank_learn::SavedModel;

use crate::progress::BarObserver;

/// Arguments of `train-policy`.
#[derive(Debug, Args)]
pub struct TrainPolicyArgs {
    /// The control task.
    #[arg(long, value_parser = crate::args::task_parser())]
    pub env: ControlTask,
    /// `true` (the env's own reward) or a model folder written by `ptrank fit` on the task's
    /// observations (write `./true` for a folder named `true`).
    #[arg(long)]
    pub reward: String,
    /// PPO env steps (default: the config's `[ppo] total_timesteps`, 500 000).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Seed of the policy's weights, its training draws and its test episodes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A TOML file with `[ppo]`, `reward_timing` and `reward_output` (as in `[ml_ptr_policy]` of
    /// a `reproduce control` config), or a train-policy folder's `config.toml`; keys left out
    /// take the task's defaults (the authors' recipe).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Deterministic test episodes on the true reward after training.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Output folder (written atomically).
    #[arg(long)]
    pub out: PathBuf,
}

/// Arguments of `evaluate-policy`.
#[derive(Debug, Args)]
pub struct EvaluatePolicyArgs {
    /// A folder written by `train-policy` (or a PPO checkpoint, e.g. `simulate demos --save-expert`).
    #[arg(long)]
    pub policy: PathBuf,
    /// The control task.
    #[arg(long, value_parser = crate::args::task_parser())]
    pub env: ControlTask,
    /// Deterministic test episodes on the true reward.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Seed of the test episodes (default: the seed the policy was trained with, else 0).
    #[arg(long)]
    pub seed: Option<u64>,
}

/// `--config`'s settings over the task's defaults; with `--reward true` the reward keys do not
/// apply and are refused.
fn policy_config(path: Option<&Path>, task: ControlTask, true_reward: bool) -> Result<PolicyConfig> {
    let base = PolicyConfig::for_task(task);
    let Some(path) = path else { return Ok(base) };
    let mut table: toml::Table = crate::config_file::read_toml(path)?;
    // A train-policy folder's config.toml: its `[policy]` settings (`[run]` is the record of
    // what was run, replaced by this run's flags).
    if let Some(toml::Value::Table(policy)) = table.get("policy").cloned()
        && table.keys().all(|k| k == "policy" || k == "run")
    {
        table = policy;
    }
    if true_reward && let Some(key) = ["reward_timing", "reward_output"].into_iter().find(|k| table.contains_key(*k)) {
        bail!("{}: {key} applies to a learned reward; --reward true trains on the env's own reward", path.display());
    }
    PolicyConfig::over(&base, table).map_err(|e| anyhow::anyhow!("{}: invalid config: {e:#}", path.display()))
}

/// Runs `train-policy`.
pub fn train(a: &TrainPolicyArgs) -> Result<()> {
    let true_reward = a.reward == "true";
    let reward_path = (!true_reward).then(|| PathBuf::from(&a.reward));
    crate::output::folder(&a.out, &[a.config.as_deref(), reward_path.as_deref()])?;
    let mut config = policy_config(a.config.as_deref(), a.env, true_reward)?;
    if let Some(s) = a.steps {
        config.ppo.total_timesteps = s;
    }
    if a.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let model = match &reward_path {
        Some(p) => {
            let m = SavedModel::load(p)?;
            check_fits(a.env, m.obs_shape(), &format!("{}: the model ({})", p.display(), m.learner()))?;
            Some(m)
        }
        None => None,
    };
    let reward = match &model {
        Some(m) => PolicyReward::Learned { model: m, obs_shape: m.obs_shape() },
        None => PolicyReward::True,
    };
    let start = Instant::now();
    eprintln!(
        "PPO on {} ({} reward) for {} env steps, seed {}",
        a.env.gym_id(),
        if true_reward { "the true" } else { "a learned" },
        config.ppo.total_timesteps,
        a.seed
    );
    let mut bar = BarObserver::new("PPO", config.ppo.total_timesteps as usize);
    let trained = train_policy(a.env, reward, &config, a.seed, a.episodes, &mut bar)?;
    let file = PolicyFile {
        run: PolicyRunInfo { env: a.env.name().into(), reward: a.reward.clone(), seed: a.seed, episodes: a.episodes },
        policy: config,
    };
    write_policy_dir(&a.out, a.env, &file, &trained)?;
    let (mean, std) = trained.test_mean_std();
    println!("true return: {mean:.1} ± {std:.1} over {} test episodes", a.episodes);
    println!("written to {} in {:.1}s", a.out.display(), start.elapsed().as_secs_f64());
    Ok(())
}

/// Runs `evaluate-policy`.
pub fn evaluate(a: &EvaluatePolicyArgs) -> Result<()> {
    if a.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let (ppo, file) = load_policy(&a.policy)?;
    if let Some(f) = &file
        && f.run.env != a.env.name()
    {
        bail!("{}: the policy was trained on {}, not {}", a.policy.display(), f.run.env, a.env.name());
    }
    let seed = a.seed.or(file.as_ref().map(|f| f.run.seed)).unwrap_or(0);
    let returns =
        test_policy(&ppo, a.env, a.episodes, seed).map_err(|e| anyhow::anyhow!("{}: {e:#}", a.policy.display()))?;
    let (mean, std) = mean_std(&returns);
    println!("true return: {mean:.1} ± {std:.1} over {} test episodes (seed {seed})", a.episodes);
    Ok(())
}
