//! `ptrank simulate demos`, `ptrank scan` and `ptrank reproduce ultrasound`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use ndarray::Array2;
use ptrank_core::RewardModel;
use ptrank_core::io::write_dir_atomically;
use ptrank_envs::ultrasound::UltrasoundPhantom;
use ptrank_experiments::control::ControlTask;
use ptrank_experiments::ultrasound::study::{UltrasoundStudy, run_study, scan_trial};
use ptrank_experiments::ultrasound::{SimulateConfig, report, simulate, write_demo_folder, write_png};
use ptrank_learn::SavedModel;
use ptrank_policy::bayes_opt::BayesOptConfig;

use crate::config_file::read_toml;

/// Simulators.
#[derive(Debug, Subcommand)]
pub enum SimulateCommand {
    /// Demonstrations: on the ultrasound phantom, exploratory scans (PNG frame folders, poses,
    /// ground truth and a ptrank `.npz`); on a control task, a PPO expert's episodes (one `.npz`).
    Demos(SimulateDemosArgs),
}

/// Which simulated environment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SimEnv {
    /// The ultrasound phantom scanned by the exploratory demonstrator.
    Ultrasound,
    /// Pendulum-v1, demonstrated by a PPO expert.
    Pendulum,
    /// Acrobot-v1, demonstrated by a PPO expert.
    Acrobot,
    /// Hopper (MuJoCo; needs `--features mujoco`), demonstrated by a PPO expert.
    Hopper,
    /// HalfCheetah (MuJoCo; needs `--features mujoco`), demonstrated by a PPO expert.
    Halfcheetah,
    /// Ant (MuJoCo; needs `--features mujoco`), demonstrated by a PPO expert.
    Ant,
}

/// Arguments of `simulate demos`.
#[derive(Debug, Args)]
pub struct SimulateDemosArgs {
    /// The environment.
    #[arg(long, value_enum, default_value = "ultrasound")]
    pub env: SimEnv,
    /// Demonstrations (the paper: 10 ultrasound scans; 100 episodes of a control task).
    #[arg(long)]
    pub count: Option<usize>,
    /// Frames per demonstration (ultrasound; the paper: ≈ 500).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Seed of the phantoms and the demonstrator, or of the expert and its episodes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A TOML file with `count`, `[phantom]` and `[demonstrator]` settings (ultrasound).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Control tasks: the `.npz` layout, ptrank's or imitation's legacy one.
    #[arg(long, value_enum, default_value = "ptrank")]
    pub format: crate::control::DemoFormat,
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
    /// Output: a folder for ultrasound, a `.npz` file for a control task (written atomically).
    #[arg(long)]
    pub out: PathBuf,
}

/// Arguments of `scan`.
#[derive(Debug, Args)]
pub struct ScanArgs {
    /// A reward model folder (any image reward, e.g. gp-ptr-vae).
    #[arg(long)]
    pub model: PathBuf,
    /// Seed of the phantom scanned.
    #[arg(long, default_value_t = 0)]
    pub phantom_seed: u64,
    /// Seed of the BO policy's random draws.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Most frames (the paper: 350).
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// A TOML file with `[phantom]` and `[scan]` (BO) settings.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder: `trace.csv` (step, pose, reward), `final.png`, `summary.txt`.
    #[arg(long)]
    pub out: PathBuf,
}

/// Arguments of `reproduce ultrasound`.
#[derive(Debug, Args)]
pub struct UltrasoundArgs {
    /// A CI-sized run (a minute, not an hour).
    #[arg(long)]
    pub quick: bool,
    /// Seed of everything.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A TOML file with the study's settings (see `config.toml` in an output folder).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder (written atomically).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `simulate …`.
pub fn run_simulate(cmd: &SimulateCommand) -> Result<()> {
    let SimulateCommand::Demos(a) = cmd;
    let task = match a.env {
        SimEnv::Ultrasound => None,
        SimEnv::Pendulum => Some(ControlTask::Pendulum),
        SimEnv::Acrobot => Some(ControlTask::Acrobot),
        SimEnv::Hopper => Some(ControlTask::Hopper),
        SimEnv::Halfcheetah => Some(ControlTask::HalfCheetah),
        SimEnv::Ant => Some(ControlTask::Ant),
    };
    if let Some(task) = task {
        if a.frames.is_some() || a.config.is_some() {
            bail!("--frames and --config are for --env ultrasound; a control task's episodes end with the task");
        }
        return crate::control::simulate_control_demos(&crate::control::ControlDemos {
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
    if a.format != crate::control::DemoFormat::Ptrank {
        bail!(
            "--format is for control tasks; ultrasound demonstrations are written as frame folders and a ptrank .npz"
        );
    }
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

#[derive(serde::Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
struct ScanFile {
    phantom: ptrank_envs::ultrasound::PhantomConfig,
    scan: BayesOptConfig,
}

/// Runs `scan`.
pub fn run_scan(a: &ScanArgs) -> Result<()> {
    let file: ScanFile = match &a.config {
        Some(p) => read_toml(p)?,
        None => ScanFile::default(),
    };
    let mut bo = file.scan;
    if let Some(m) = a.max_steps {
        bo.max_steps = m;
    }
    let model = SavedModel::load(&a.model)?;
    let phantom = UltrasoundPhantom::new(&file.phantom, a.phantom_seed)?;
    let side = phantom.config().image_size;
    if model.obs_shape() != [side, side] {
        bail!(
            "{}: the model expects observations of shape {:?}; the phantom renders {side}×{side} frames",
            a.model.display(),
            model.obs_shape()
        );
    }
    let start = Instant::now();
    let outcome = scan_trial(&model, &phantom, &bo, a.seed)?;
    let (visits, converged, final_pose) = (outcome.visits, outcome.converged, outcome.final_pose);
    let frame = phantom.render(final_pose);
    let check = Array2::from_shape_vec((1, side * side), frame.pixels.clone())?;
    let final_reward = model.reward_batch(check.view())?[0];
    write_dir_atomically(&a.out, |tmp| {
        let mut csv = String::from("step,x,y,z,reward\n");
        for (i, (p, r)) in visits.iter().enumerate() {
            csv.push_str(&format!("{i},{},{},{},{r}\n", p[0], p[1], p[2]));
        }
        std::fs::write(tmp.join("trace.csv"), csv).map_err(|e| ptrank_core::Error::io(&tmp.join("trace.csv"), e))?;
        write_png(&tmp.join("final.png"), &frame.pixels, side)?;
        let text = format!(
            "steps {}\nconverged {converged}\nfinal pose {:?}\nfinal reward {final_reward}\nground-truth quality {}\n",
            visits.len(),
            final_pose,
            frame.quality
        );
        std::fs::write(tmp.join("summary.txt"), text).map_err(|e| ptrank_core::Error::io(&tmp.join("summary.txt"), e))
    })?;
    println!(
        "scanned phantom {} in {} frames ({}, {:.1}s): final pose ({:.1}, {:.1}, {:.1}) mm, reward {final_reward:.3}, ground-truth quality {:.3}",
        a.phantom_seed,
        visits.len(),
        if converged { "converged" } else { "step cap" },
        start.elapsed().as_secs_f64(),
        final_pose[0] * 1e3,
        final_pose[1] * 1e3,
        final_pose[2] * 1e3,
        frame.quality
    );
    println!("written to {}", a.out.display());
    Ok(())
}

/// Runs `reproduce ultrasound`.
pub fn run_reproduce(a: &UltrasoundArgs) -> Result<()> {
    let study = match (&a.config, a.quick) {
        (Some(p), _) => read_toml(p)?,
        (None, true) => UltrasoundStudy::quick(),
        (None, false) => UltrasoundStudy::default(),
    };
    let start = Instant::now();
    let say = |line: &str| eprintln!("[{:>6.1}s] {line}", start.elapsed().as_secs_f64());
    let results = run_study(&study, a.seed, &say).context("ultrasound study")?;
    report::write(&a.out, &study, a.seed, &results)?;
    print!("{}", report::summary(&study, a.seed, &results));
    println!("\nwritten to {} in {:.1}s", a.out.display(), start.elapsed().as_secs_f64());
    Ok(())
}
