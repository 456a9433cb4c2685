//! `ptrank reproduce`: the paper's studies from the command line; the grid-world commands here,
//! the others in [`ultrasound`] and [`control`].

pub mod control;
pub mod ultrasound;

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use ptrank_experiments::gridworld::report::{read_shards, write_merged, write_study, write_sweep};
use ptrank_experiments::gridworld::{Demonstrator, GridStudy, SweepBy};

/// The studies.
#[derive(Debug, Subcommand)]
pub enum ReproduceCommand {
    /// Tables 1–2: every method on random grid worlds, returns of value iteration on the inferred reward.
    Gridworld(GridworldArgs),
    /// Figs. 7–8: returns against demonstration length or number of demonstrations.
    GridworldSweep(SweepArgs),
    /// Combine the `results.csv` of shards (same study, disjoint environments) into one summary.
    Merge(MergeArgs),
    /// Figs. 10–13: reward agreement with ratings and BO scanning trials on the simulated phantom.
    Ultrasound(ultrasound::UltrasoundArgs),
    /// Table 3: a PPO expert's demonstrations → ML-PTR / GAIL / AIRL → PPO on the learned reward.
    Control(control::ControlArgs),
}

/// Demonstrators on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum DemosArg {
    /// Shortest paths to the goal (Table 1).
    Optimal,
    /// The GP-MPC explorer, sensing every reward however small (Table 2).
    Exploratory,
    /// The GP-MPC explorer blind to rewards below `[searcher] see_threshold` (0.75): it covers
    /// much of the grid before it finds the goal (Table 2 in the paper's regime).
    Searching,
}

impl From<DemosArg> for Demonstrator {
    fn from(d: DemosArg) -> Self {
        match d {
            DemosArg::Optimal => Demonstrator::Optimal,
            DemosArg::Exploratory => Demonstrator::Exploratory,
            DemosArg::Searching => Demonstrator::Searching,
        }
    }
}

/// Settings shared by `reproduce ultrasound` and `reproduce control`.
#[derive(Debug, Args)]
pub struct QuickStudyArgs {
    /// A CI-sized run (a minute or less): checks the pipeline, not the numbers.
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

impl QuickStudyArgs {
    /// The study: read from `--config`, or `quick()` with `--quick`, or `full()`. `--quick` and
    /// `--config` exclude each other (a config holds every setting).
    pub fn study<T: serde::de::DeserializeOwned>(
        &self,
        quick: impl FnOnce() -> T,
        full: impl FnOnce() -> T,
    ) -> Result<T> {
        crate::output::folder(&self.out, &[self.config.as_deref()])?;
        match (&self.config, self.quick) {
            (Some(_), true) => bail!(
                "--quick and --config exclude each other (a config holds every setting; see `config.toml` of a --quick run)"
            ),
            (Some(p), false) => crate::config_file::read_toml(p),
            (None, true) => Ok(quick()),
            (None, false) => Ok(full()),
        }
    }
}

/// Settings shared by the grid-world commands.
#[derive(Debug, Args)]
pub struct StudyArgs {
    /// Environments (random goals).
    #[arg(long)]
    pub envs: Option<usize>,
    /// Evaluation starts per environment.
    #[arg(long)]
    pub trials: Option<usize>,
    /// Seed of worlds, demonstrations, fits and trials.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Study settings (TOML, the fields of `config.toml` in an output folder); flags override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// Arguments of `reproduce gridworld`.
#[derive(Debug, Args)]
pub struct GridworldArgs {
    /// Who demonstrates (`--demos` is an older name).
    #[arg(long, value_enum, alias = "demos")]
    pub demonstrator: DemosArg,
    /// Demonstrations per environment.
    #[arg(long)]
    pub demos_per_env: Option<usize>,
    /// Run only environments with `env % n == i`, written `i/n` (for job arrays; merge after).
    #[arg(long, value_parser = parse_shard)]
    pub shard: Option<(usize, usize)>,
    /// Shared settings.
    #[command(flatten)]
    pub study: StudyArgs,
}

/// What the sweep varies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SweepArg {
    /// Demonstration length (Fig. 7): 100 demonstrations sorted by length, subsets of 10.
    Length,
    /// Number of demonstrations (Fig. 8).
    Count,
}

/// Arguments of `reproduce gridworld-sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// What to vary.
    #[arg(long, value_enum)]
    pub by: SweepArg,
    /// Numbers of demonstrations for `--by count`, comma-separated (default
    /// 1,2,3,5,8,10,15,20).
    #[arg(long, value_delimiter = ',')]
    pub counts: Option<Vec<usize>>,
    /// Who demonstrates (default: the config's `demonstrator`, else exploratory).
    #[arg(long, value_enum)]
    pub demonstrator: Option<DemosArg>,
    /// Shared settings (default here: 10 environments, 100 trials, exploratory demonstrations).
    #[command(flatten)]
    pub study: StudyArgs,
}

/// Arguments of `reproduce merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Output folders of `reproduce gridworld --shard …`.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Folder for the merged `results.csv` and `summary.md`.
    #[arg(long)]
    pub out: PathBuf,
}

fn parse_shard(s: &str) -> std::result::Result<(usize, usize), String> {
    let (i, n) = s.split_once('/').ok_or_else(|| format!("`{s}`: write the shard as i/n, e.g. 0/4"))?;
    let i: usize = i.trim().parse().map_err(|_| format!("`{s}`: shard index is not a number"))?;
    let n: usize = n.trim().parse().map_err(|_| format!("`{s}`: shard count is not a number"))?;
    if n == 0 || i >= n {
        return Err(format!("`{s}`: need 0 ≤ i < n"));
    }
    Ok((i, n))
}

/// Runs a reproduce subcommand.
pub fn run(cmd: &ReproduceCommand) -> Result<()> {
    match cmd {
        ReproduceCommand::Gridworld(a) => run_gridworld(a),
        ReproduceCommand::GridworldSweep(a) => run_sweep(a),
        ReproduceCommand::Merge(a) => run_merge(a),
        ReproduceCommand::Ultrasound(a) => ultrasound::run(a),
        ReproduceCommand::Control(a) => control::run(a),
    }
}

fn study_from(args: &StudyArgs, demonstrator: Option<Demonstrator>) -> Result<GridStudy> {
    let mut s: GridStudy = match &args.config {
        Some(p) => crate::config_file::read_toml(p)?,
        None => GridStudy::default(),
    };
    if let Some(d) = demonstrator {
        s.demonstrator = d;
    }
    if let Some(e) = args.envs {
        s.envs = e;
    }
    if let Some(t) = args.trials {
        s.trials = t;
    }
    match &args.config {
        Some(p) => s.validate().with_context(|| format!("{}: invalid study", p.display()))?,
        None => s.validate()?,
    }
    Ok(s)
}

fn bar(label: &str, total: usize) -> ProgressBar {
    let bar = ProgressBar::new(total as u64);
    if let Ok(style) =
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} environments ({elapsed}, eta {eta})")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_prefix(label.to_string());
    bar
}

fn run_gridworld(args: &GridworldArgs) -> Result<()> {
    crate::output::folder(&args.study.out, &[args.study.config.as_deref()])?;
    let mut study = study_from(&args.study, Some(args.demonstrator.into()))?;
    if let Some(k) = args.demos_per_env {
        study.demos_per_env = k;
    }
    study.validate()?;
    let shard = args.shard.unwrap_or((0, 1));
    let n_here = (0..study.envs).filter(|e| e % shard.1 == shard.0).count();
    let pb = bar(&format!("grid world ({})", study.demonstrator.name()), n_here);
    let start = Instant::now();
    let outcomes = study.run(args.study.seed, shard, &|| pb.inc(1))?;
    pb.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    let header = format!(
        "# Grid world, {} demonstrations (seed {}, shard {}/{}, {secs:.0} s)",
        study.demonstrator.name(),
        args.study.seed,
        shard.0,
        shard.1
    );
    let out = &args.study.out;
    let written = write_study(out, &study, args.study.seed, &outcomes, &header)?;
    if written.failed_fits > 0 {
        eprintln!("{} fits failed (those methods acted on a flat reward there); see failures.txt", written.failed_fits);
    }
    println!("{}", written.summary);
    eprintln!("wrote {}/results.csv, summary.md, config.toml and reward maps in {secs:.1}s", out.display());
    Ok(())
}

fn run_sweep(args: &SweepArgs) -> Result<()> {
    crate::output::folder(&args.study.out, &[args.study.config.as_deref()])?;
    let mut study = study_from(&args.study, args.demonstrator.map(Demonstrator::from))?;
    if args.study.config.is_none() && args.study.envs.is_none() {
        study.envs = 10;
    }
    study.validate()?;
    if args.by == SweepArg::Length && args.counts.is_some() {
        bail!("--counts is for --by count; --by length sweeps 10 subsets of 100 demonstrations sorted by length");
    }
    let by = match args.by {
        SweepArg::Length => SweepBy::Length { pool: 100, subset: 10 },
        SweepArg::Count => {
            SweepBy::Count { counts: args.counts.clone().unwrap_or_else(|| vec![1, 2, 3, 5, 8, 10, 15, 20]) }
        }
    };
    let out = &args.study.out;
    let pb = bar("sweep", study.envs);
    let start = Instant::now();
    let rows = study.sweep(&by, args.study.seed, &|| pb.inc(1))?;
    pb.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    let md = write_sweep(out, &study, args.study.seed, &by, &rows, secs)?;
    println!("{md}");
    eprintln!("wrote {}/sweep.csv, sweep.md, sweep.png in {secs:.1}s", out.display());
    Ok(())
}

fn run_merge(args: &MergeArgs) -> Result<()> {
    let dirs: Vec<Option<&std::path::Path>> = args.dirs.iter().map(|d| Some(d.as_path())).collect();
    crate::output::folder(&args.out, &dirs)?;
    let shards = read_shards(&args.dirs)?;
    if shards.envs.len() != shards.study.envs {
        eprintln!("note: {} of the study's {} environments are present", shards.envs.len(), shards.study.envs);
    }
    let md = write_merged(&args.out, &shards)?;
    println!("{md}");
    Ok(())
}
