//! `ptrank simulate demos`: exploratory scans of the ultrasound phantom, or a PPO expert's
//! episodes of a control task.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use clap::{Args, Subcommand, ValueEnum};
use ptrank_core::io::imitation_hf::write_imitation_hf;
use ptrank_core::io::npz::{write_imitation_npz, write_npz};
use ptrank_envs::control::ActionSpace;
use ptrank_experiments::control::{ControlStudy, ControlTask, record_demos, to_demonstrations, train_expert};
use ptrank_experiments::ultrasound::{SimulateConfig, simulate, write_demo_folder};
use ptrank_rl::ppo::Ppo;

use crate::config_file::read_toml;

/// Simulators.
#[derive(Debug, Subcommand)]
pub enum SimulateCommand {
    /// Demonstrations: on the ultrasound phantom, exploratory scans (PNG frame folders, poses,
    /// ground truth and a ptrank `.npz`); on a control task, a PPO expert's episodes (one `.npz`).
    Demos(SimulateDemosArgs),
}

/// Which simulated environment: the ultrasound phantom, or a control task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimEnv {
    /// The ultrasound phantom scanned by the exploratory demonstrator.
    Ultrasound,
    /// A control task demonstrated by a PPO expert.
    Control(ControlTask),
}

/// Arguments of `simulate demos`.
#[derive(Debug, Args)]
pub struct SimulateDemosArgs {
    /// The environment.
    #[arg(long, default_value = "ultrasound", value_parser = sim_env_parser())]
    pub env: SimEnv,
    /// Demonstrations (the paper: 10 ultrasound scans; 100 episodes of a control task).
    #[arg(long)]
    pub count: Option<usize>,
    /// Most frames per demonstration (ultrasound): a scan stops once it has settled on a good
    /// view, or at this cap (default 600; the paper: ≈ 500 on average). A small cap gives every
    /// scan the same length, which T-REX cannot rank.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Seed of the phantoms and the demonstrator, or of the expert and its episodes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A TOML file with `count`, `[phantom]` and `[demonstrator]` settings (ultrasound).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Control tasks: ptrank's `.npz`, imitation's legacy `.npz`, or imitation's current
    /// HuggingFace `datasets` folder (`imitation-hf`; `--out` is then a folder).
    #[arg(long, value_enum, default_value = "ptrank")]
    pub format: DemoFormat,
    /// Control tasks: env steps to train the PPO expert (default: 1 000 000 for Pendulum,
    /// 200 000 for Acrobot).
    #[arg(long)]
    pub expert_steps: Option<u64>,
    /// Control tasks: a saved expert (a folder from `--save-expert`) instead of training one.
    #[arg(long)]
    pub expert: Option<PathBuf>,
    /// Control tasks: save the trained expert to this folder.
    #[arg(long)]
    pub save_expert: Option<PathBuf>,
    /// Control tasks: record the expert's deterministic actions (default: sampled, as
    /// imitation's `rollout` does).
    #[arg(long)]
    pub deterministic: bool,
    /// Output: a folder for ultrasound and `--format imitation-hf`, a `.npz` file otherwise
    /// (written atomically).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `simulate …`.
pub fn run(cmd: &SimulateCommand) -> Result<()> {
    let SimulateCommand::Demos(a) = cmd;
    if let SimEnv::Control(task) = a.env {
        if a.format == DemoFormat::ImitationHf {
            crate::output::folder(&a.out, &[a.expert.as_deref(), a.save_expert.as_deref()])?;
        } else {
            crate::output::file(&a.out, &[a.expert.as_deref(), a.save_expert.as_deref()])?;
        }
        if let Some(dir) = &a.save_expert {
            crate::output::folder(dir, &[a.expert.as_deref(), Some(&a.out)])?;
        }
        if a.frames.is_some() || a.config.is_some() {
            bail!("--frames and --config are for --env ultrasound; a control task's episodes end with the task");
        }
        return simulate_control_demos(&ControlDemos {
            task,
            count: a.count.unwrap_or(100),
            seed: a.seed,
            expert_steps: a.expert_steps,
            expert: a.expert.as_deref(),
            save_expert: a.save_expert.as_deref(),
            deterministic: a.deterministic,
            format: a.format,
            out: &a.out,
        });
    }
    if a.expert_steps.is_some() || a.expert.is_some() || a.save_expert.is_some() || a.deterministic {
        bail!(
            "--expert-steps, --expert, --save-expert and --deterministic are for control tasks, not --env ultrasound"
        );
    }
    if a.format != DemoFormat::Ptrank {
        bail!(
            "--format is for control tasks; ultrasound demonstrations are written as frame folders and a ptrank .npz"
        );
    }
    crate::output::folder(&a.out, &[a.config.as_deref()])?;
    let mut config: SimulateConfig = match &a.config {
        Some(p) => read_toml(p)?,
        None => SimulateConfig::default(),
    };
    if let Some(c) = a.count {
        config.count = c;
    }
    if let Some(f) = a.frames {
        config.demonstrator.frames = f;
    }
    let start = Instant::now();
    let demos = simulate(&config, a.seed)?;
    write_demo_folder(&a.out, &demos, &config, a.seed)?;
    let frames: usize = demos.iter().map(|d| d.frames.len()).sum();
    let best: Vec<String> =
        demos.iter().map(|d| format!("{:.2}", d.frames.iter().map(|f| f.quality).fold(0.0, f64::max))).collect();
    println!(
        "simulated {} demonstrations, {frames} frames, in {:.1}s (best ground-truth quality per demonstration: {})",
        demos.len(),
        start.elapsed().as_secs_f64(),
        best.join(", ")
    );
    println!("written to {} (fit with --demos {}/demos.npz; truth.csv for evaluate)", a.out.display(), a.out.display());
    Ok(())
}

/// The layouts control-task demonstrations are written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DemoFormat {
    /// ptrank's (`obs`, `lengths`, per-transition `actions` and `rewards`).
    Ptrank,
    /// imitation's legacy layout (`obs`, `acts`, `rews`, `indices`, `terminal`, `infos`), which
    /// `imitation.data.serialize.load` reads.
    Imitation,
    /// imitation's current layout: the HuggingFace `datasets` folder that
    /// `imitation.data.serialize.save` writes (`state.json`, `dataset_info.json`, an Arrow file).
    ImitationHf,
}

/// What `simulate demos` needs for a control task.
struct ControlDemos<'a> {
    /// The task.
    task: ControlTask,
    /// Demonstrations.
    count: usize,
    /// Seed of the expert's training and of the recorded episodes.
    seed: u64,
    /// Env steps to train the expert (default per task).
    expert_steps: Option<u64>,
    /// A saved expert to use instead of training one.
    expert: Option<&'a Path>,
    /// Where to save the trained expert.
    save_expert: Option<&'a Path>,
    /// Record the deterministic policy instead of sampled actions.
    deterministic: bool,
    /// Layout.
    format: DemoFormat,
    /// Output file.
    out: &'a Path,
}

/// Trains (or loads) a PPO expert and writes its demonstrations.
fn simulate_control_demos(a: &ControlDemos<'_>) -> Result<()> {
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
        DemoFormat::ImitationHf => {
            let terminal = vec![true; episodes.len()];
            let discrete = matches!(env.action_space(), ActionSpace::Discrete(_));
            write_imitation_hf(a.out, &demos, &terminal, discrete)?;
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

/// `simulate demos --env`: `ultrasound` or a control task.
fn sim_env_parser() -> impl TypedValueParser<Value = SimEnv> {
    let ultrasound =
        PossibleValue::new("ultrasound").help("The ultrasound phantom scanned by the exploratory demonstrator");
    PossibleValuesParser::new(std::iter::once(ultrasound).chain(ControlTask::ALL.map(crate::args::task_value))).map(
        |s| match ControlTask::from_name(&s) {
            Some(t) => SimEnv::Control(t),
            None => SimEnv::Ultrasound,
        },
    )
}
