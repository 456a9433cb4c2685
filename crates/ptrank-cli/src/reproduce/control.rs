//! `ptrank reproduce control`: Table 3 (a PPO expert's demonstrations → ML-PTR / GAIL / AIRL →
//! PPO on the learned reward).

use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use ptrank_experiments::control::policy::load_policy;
use ptrank_experiments::control::report;
use ptrank_experiments::control::{ControlStudy, ControlTask, run_control_with};

use super::QuickStudyArgs;

/// Arguments of `reproduce control`.
#[derive(Debug, Args)]
pub struct ControlArgs {
    /// The task.
    #[arg(long, value_parser = crate::args::task_parser())]
    pub env: ControlTask,
    /// PPO env steps on each learned reward, ML-PTR's and GAIL's/AIRL's generator (the paper:
    /// 500 000).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Seeds per method (the paper: 3, best reported).
    #[arg(long)]
    pub seeds: Option<usize>,
    /// Demonstrations from the expert (the paper: 100; `--demos` is an older name).
    #[arg(long, alias = "demos")]
    pub count: Option<usize>,
    /// Env steps to train the expert (default: 1 000 000 for Pendulum, 200 000 for Acrobot).
    #[arg(long)]
    pub expert_steps: Option<u64>,
    /// Use this expert instead of training one: the `expert/` folder of an earlier run (the same
    /// expert and seed give the same demonstrations), a `train-policy` folder or any PPO checkpoint.
    #[arg(long, conflicts_with = "expert_steps")]
    pub expert: Option<std::path::PathBuf>,
    /// Quick run, seed, config and output.
    #[command(flatten)]
    pub run: QuickStudyArgs,
}

/// Runs `reproduce control`.
pub fn run(a: &ControlArgs) -> Result<()> {
    let task = a.env;
    let mut study: ControlStudy = a.run.study(|| ControlStudy::quick(task), || ControlStudy::new(task))?;
    if a.run.config.is_some() && study.task != task {
        bail!("the config is for {} but --env is {}", study.task.name(), task.name());
    }
    if let Some(s) = a.steps {
        study.agent.total_timesteps = s;
        study.ml_ptr_policy.ppo.total_timesteps = s;
    }
    if let Some(s) = a.seeds {
        study.seeds = s;
    }
    if let Some(d) = a.count {
        study.demos = d;
    }
    if let Some(s) = a.expert_steps {
        study.expert.total_timesteps = s;
    }
    // Fail before hours of training if the task cannot be made.
    task.make_env()?;
    let expert = match &a.expert {
        Some(dir) => {
            crate::output::folder(&a.run.out, &[Some(dir)])?;
            Some(load_policy(dir)?.0)
        }
        None => None,
    };
    let start = Instant::now();
    let say = |line: &str| eprintln!("[{:>7.1}s] {line}", start.elapsed().as_secs_f64());
    let results = run_control_with(&study, a.run.seed, expert, &say).with_context(|| {
        a.expert.as_ref().map_or("control study".into(), |d| format!("control study with the expert {}", d.display()))
    })?;
    report::write(&a.run.out, &study, a.run.seed, &results)?;
    print!("{}", report::summary(&study, a.run.seed, &results));
    println!("\nwritten to {} in {:.1}s", a.run.out.display(), start.elapsed().as_secs_f64());
    Ok(())
}
