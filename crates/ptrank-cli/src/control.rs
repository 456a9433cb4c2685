//! `ptrank simulate demos --env pendulum|acrobot|…` (a PPO expert's demonstrations) and
//! `ptrank reproduce control` (Table 3).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use ptrank_core::io::npz::{write_imitation_npz, write_npz};
use ptrank_experiments::control::report;
use ptrank_experiments::control::{
    ControlStudy, ControlTask, record_demos, run_control, to_demonstrations, train_expert,
};
use ptrank_policy::control_env::ActionSpace;
use ptrank_policy::ppo::Ppo;

use crate::config_file::read_toml;

/// The control tasks on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TaskArg {
    /// Pendulum-v1 (swing up and balance).
    Pendulum,
    /// Acrobot-v1 (swing the tip above the bar).
    Acrobot,
    /// Hopper (MuJoCo; needs `--features mujoco`).
    Hopper,
    /// HalfCheetah (MuJoCo; needs `--features mujoco`).
    Halfcheetah,
    /// Ant (MuJoCo; needs `--features mujoco`).
    Ant,
}

impl From<TaskArg> for ControlTask {
    fn from(t: TaskArg) -> Self {
        match t {
            TaskArg::Pendulum => ControlTask::Pendulum,
            TaskArg::Acrobot => ControlTask::Acrobot,
            TaskArg::Hopper => ControlTask::Hopper,
            TaskArg::Halfcheetah => ControlTask::HalfCheetah,
            TaskArg::Ant => ControlTask::Ant,
        }
    }
}

/// The `.npz` layouts demonstrations are written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DemoFormat {
    /// ptrank's (`obs`, `lengths`, per-transition `actions` and `rewards`).
    Ptrank,
    /// imitation's legacy layout (`obs`, `acts`, `rews`, `indices`, `terminal`, `infos`), which
    /// `imitation.data.serialize.load` reads.
    Imitation,
}

/// What `simulate demos` needs for a control task.
pub struct ControlDemos<'a> {
    /// The task.
    pub task: ControlTask,
    /// Demonstrations.
    pub count: usize,
    /// Seed of the expert's training and of the recorded episodes.
    pub seed: u64,
    /// Env steps to train the expert (default per task).
    pub expert_steps: Option<u64>,
    /// A saved expert to use instead of training one.
    pub expert: Option<&'a Path>,
    /// Where to save the trained expert.
    pub save_expert: Option<&'a Path>,
    /// Record the deterministic policy instead of sampled actions.
    pub deterministic: bool,
    /// Layout.
    pub format: DemoFormat,
    /// Output file.
    pub out: &'a Path,
}

/// Trains (or loads) a PPO expert and writes its demonstrations.
pub fn simulate_control_demos(a: &ControlDemos<'_>) -> Result<()> {
    if a.count == 0 {
        bail!("--count must be at least 1");
    }
    let mut study = ControlStudy::new(a.task);
    if let Some(s) = a.expert_steps {
        study.expert.total_timesteps = s;
    }
    study.sample_demos = !a.deterministic;
    let start = Instant::now();
    let env = a.task.make_env()?;
    let expert = match a.expert {
        Some(dir) => {
            let p = Ppo::load(dir).with_context(|| format!("{}: cannot load the expert", dir.display()))?;
            if p.action_space() != &env.action_space() {
                bail!("{}: the saved agent was trained on another task", dir.display());
            }
            p
        }
        None => {
            eprintln!(
                "training a PPO expert on {} for {} env steps (seed {})",
                a.task.gym_id(),
                study.expert.total_timesteps,
                a.seed
            );
            let (p, log) = train_expert(&study, a.seed)?;
            let last: Vec<f64> = log.episodes.iter().rev().take(10).map(|e| e.true_return).collect();
            eprintln!(
                "expert trained in {:.1}s; mean return of its last {} training episodes {:.1}",
                start.elapsed().as_secs_f64(),
                last.len(),
                last.iter().sum::<f64>() / last.len().max(1) as f64
            );
            p
        }
    };
    if let Some(dir) = a.save_expert {
        expert.save(dir)?;
        eprintln!("expert saved to {}", dir.display());
    }
    let episodes = record_demos(&study, &expert, a.count, a.seed ^ 0x5eed_de30)?;
    let demos = to_demonstrations(&episodes)?;
    match a.format {
        DemoFormat::Ptrank => write_npz(a.out, &demos)?,
        DemoFormat::Imitation => {
            // imitation's rollouts mark every finished episode terminal, time limits included.
            let terminal = vec![true; episodes.len()];
            let discrete = matches!(env.action_space(), ActionSpace::Discrete(_));
            write_imitation_npz(a.out, &demos, &terminal, discrete)?;
        }
    }
    let returns: Vec<f64> = episodes.iter().map(|e| e.total_reward()).collect();
    let mean = returns.iter().sum::<f64>() / returns.len() as f64;
    println!(
        "recorded {} demonstrations of {} ({} frames, mean return {mean:.1}) in {:.1}s",
        episodes.len(),
        a.task.gym_id(),
        demos.total_frames(),
        start.elapsed().as_secs_f64()
    );
    println!("written to {}", a.out.display());
    Ok(())
}

/// Arguments of `reproduce control`.
#[derive(Debug, Args)]
pub struct ControlArgs {
    /// The task.
    #[arg(long, value_enum)]
    pub env: TaskArg,
    /// PPO env steps on each learned reward (the paper: 500 000).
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
    /// Seed of everything.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A CI-sized run (seconds): checks the pipeline, not the numbers.
    #[arg(long)]
    pub quick: bool,
    /// A TOML file with the study's settings (see `config.toml` in an output folder).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder (written atomically).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `reproduce control`.
pub fn run_reproduce_control(a: &ControlArgs) -> Result<()> {
    let task: ControlTask = a.env.into();
    if a.config.is_some() && a.quick {
        bail!(
            "--quick and --config exclude each other (a config holds every setting; see `config.toml` of a --quick run)"
        );
    }
    let mut study: ControlStudy = match (&a.config, a.quick) {
        (Some(p), _) => read_toml(p)?,
        (None, true) => ControlStudy::quick(task),
        (None, false) => ControlStudy::new(task),
    };
    if a.config.is_some() && study.task != task {
        bail!("the config is for {} but --env is {}", study.task.name(), task.name());
    }
    if let Some(s) = a.steps {
        study.agent.total_timesteps = s;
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
    let start = Instant::now();
    let say = |line: &str| eprintln!("[{:>7.1}s] {line}", start.elapsed().as_secs_f64());
    let results = run_control(&study, a.seed, &say).context("control study")?;
    report::write(&a.out, &study, a.seed, &results)?;
    print!("{}", report::summary(&study, a.seed, &results));
    println!("\nwritten to {} in {:.1}s", a.out.display(), start.elapsed().as_secs_f64());
    Ok(())
}

/// Arguments of `bench control`.
#[derive(Debug, Args)]
pub struct ControlBenchArgs {
    /// The task whose PPO training is timed.
    #[arg(long, value_enum, default_value = "pendulum")]
    pub env: TaskArg,
    /// Env steps with random actions, per task, for the raw env speed.
    #[arg(long, default_value_t = 200_000)]
    pub env_steps: u64,
    /// PPO training steps (whole rollouts of 2048; SB3 defaults).
    #[arg(long, default_value_t = 20_480)]
    pub ppo_steps: u64,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Runs `bench control`: env steps/s of every built-in task with random actions, then PPO
/// training steps/s (SB3 defaults, observation normalisation, true reward) on one task. The
/// side-by-side peer is `bench/sb3_ppo.py`.
pub fn run_bench_control(a: &ControlBenchArgs) -> Result<()> {
    use ptrank_policy::control_env::Action;
    use rand::RngExt;
    let mut tasks = vec![ControlTask::Pendulum, ControlTask::Acrobot];
    if !tasks.contains(&a.env.into()) {
        tasks.push(a.env.into());
    }
    for task in tasks {
        let mut env = task.make_env()?;
        let mut rng = ptrank_core::rng_from_seed(a.seed);
        let space = env.action_space();
        env.reset(&mut rng);
        let start = Instant::now();
        let mut episodes = 0u64;
        for _ in 0..a.env_steps {
            let action = match &space {
                ActionSpace::Discrete(n) => Action::Discrete(rng.random_range(0..*n)),
                ActionSpace::Box { low, high } => {
                    Action::Continuous(low.iter().zip(high).map(|(l, h)| rng.random_range(*l..=*h)).collect())
                }
            };
            let step = env.step(&action, &mut rng)?;
            if step.terminated || step.truncated {
                env.reset(&mut rng);
                episodes += 1;
            }
        }
        let s = start.elapsed().as_secs_f64();
        crate::bench_report::print_line(
            "env",
            serde_json::json!({
                "env": task.gym_id(), "steps": a.env_steps, "episodes": episodes, "seconds": s,
                "steps_per_s": a.env_steps as f64 / s,
            }),
        );
    }
    let task: ControlTask = a.env.into();
    let env = task.make_env()?;
    let config = ptrank_policy::PpoConfig { total_timesteps: a.ppo_steps, ..ptrank_policy::PpoConfig::default() };
    let mut ppo = Ppo::new(config, env.obs_dim(), env.action_space(), a.seed)?;
    let start = Instant::now();
    let log = ppo.learn(vec![env], None, &mut ptrank_core::Silent)?;
    let s = start.elapsed().as_secs_f64();
    crate::bench_report::print_line(
        "ppo",
        serde_json::json!({
            "env": task.gym_id(), "steps": log.timesteps, "seconds": s,
            "steps_per_s": log.timesteps as f64 / s,
            "peak_rss_mib": crate::bench_report::peak_rss_mib(),
        }),
    );
    Ok(())
}
