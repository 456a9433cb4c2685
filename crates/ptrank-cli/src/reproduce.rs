//! `ptrank reproduce`: the paper's studies from the command line.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use ptrank_experiments::gridworld::{
    DemoRow, Demonstrator, EnvOutcome, GridStudy, Method, ResultRow, SweepBy, demo_rows, read_demo_rows, read_results,
    rows, summary, sweep_curves, sweep_table, write_csv, write_results,
};
use ptrank_experiments::plot::{Panel, Series, grid_panels, line_plot};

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
    Ultrasound(crate::ultrasound::UltrasoundArgs),
    /// Table 3: a PPO expert's demonstrations → ML-PTR / GAIL / AIRL → PPO on the learned reward.
    Control(crate::control::ControlArgs),
}

/// Demonstrators on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum DemosArg {
    /// Shortest paths to the goal (Table 1).
    Optimal,
    /// The GP-MPC explorer (Table 2).
    Exploratory,
}

impl From<DemosArg> for Demonstrator {
    fn from(d: DemosArg) -> Self {
        match d {
            DemosArg::Optimal => Demonstrator::Optimal,
            DemosArg::Exploratory => Demonstrator::Exploratory,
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
#[derive(Debug, Clone, Copy, ValueEnum)]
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
    /// Numbers of demonstrations for `--by count`, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,5,8,10,15,20")]
    pub counts: Vec<usize>,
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
        ReproduceCommand::Ultrasound(a) => crate::ultrasound::run_reproduce(a),
        ReproduceCommand::Control(a) => crate::control::run_reproduce_control(a),
    }
}

/// Fills a fresh temporary folder and renames it over `out`: a failed run leaves no partial
/// (or stale) output behind.
fn write_folder(out: &Path, fill: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let mut failure = None;
    let result = ptrank_core::io::write_dir_atomically(out, |tmp| {
        fill(tmp).map_err(|e| {
            let msg = format!("{e:#}");
            failure = Some(e);
            ptrank_core::Error::InvalidData(msg)
        })
    });
    match (result, failure) {
        (_, Some(e)) => Err(e),
        (Err(e), None) => Err(e.into()),
        (Ok(()), None) => Ok(()),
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

fn write_text(path: &Path, text: &str) -> Result<()> {
    ptrank_core::io::write_file_atomically(path, |w| {
        w.write_all(text.as_bytes()).map_err(|e| ptrank_core::Error::io(path, e))
    })?;
    Ok(())
}

fn config_text(study: &GridStudy, seed: u64) -> Result<String> {
    Ok(format!("# ptrank {} — seed {seed}\n{}", env!("CARGO_PKG_VERSION"), toml::to_string(study)?))
}

fn run_gridworld(args: &GridworldArgs) -> Result<()> {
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
    let rows = rows(&outcomes);
    let demos = demo_rows(&outcomes);
    let header = format!(
        "# Grid world, {} demonstrations (seed {}, shard {}/{}, {secs:.0} s)",
        study.demonstrator.name(),
        args.study.seed,
        shard.0,
        shard.1
    );
    let md = summary(&rows, &demos, study.demonstrator, &header);
    let out = &args.study.out;
    write_folder(out, |dir| {
        write_results(&dir.join("results.csv"), &rows)?;
        write_csv(&dir.join("demos.csv"), &demos)?;
        write_text(&dir.join("config.toml"), &config_text(&study, args.study.seed)?)?;
        write_text(&dir.join("summary.md"), &md)?;
        write_failures(dir, &outcomes)?;
        for o in outcomes.iter().take(3) {
            reward_maps(&dir.join(format!("reward_maps_env{}.png", o.env)), o)?;
        }
        Ok(())
    })?;
    println!("{md}");
    eprintln!("wrote {}/results.csv, summary.md, config.toml and reward maps in {secs:.1}s", out.display());
    Ok(())
}

fn write_failures(out: &Path, outcomes: &[EnvOutcome]) -> Result<()> {
    let mut text = String::new();
    for o in outcomes {
        for (m, e) in &o.failures {
            text.push_str(&format!("env {} {}: {e}\n", o.env, m.name()));
        }
    }
    if text.is_empty() {
        return Ok(());
    }
    let path = out.join("failures.txt");
    let n = text.lines().count();
    eprintln!("{n} fits failed (those methods acted on a flat reward there); see failures.txt");
    write_text(&path, &text)
}

/// Figs. 5–6: ground truth and each learned reward, demonstrations in red.
fn reward_maps(path: &Path, o: &EnvOutcome) -> Result<()> {
    let truth: Vec<f64> = o.world.cells().iter().map(|&c| o.world.reward(c)).collect();
    let mut panels = vec![Panel { title: "ground truth".into(), values: &truth }];
    for m in [Method::GpMeIrl, Method::GpPtr, Method::GpLtr, Method::Trex, Method::Drex] {
        if let Some(v) = o.maps.get(&m) {
            panels.push(Panel { title: m.name().into(), values: v });
        }
    }
    grid_panels(path, o.world.size, &panels, &o.demos, o.world.goal)
}

fn run_sweep(args: &SweepArgs) -> Result<()> {
    let mut study = study_from(&args.study, None)?;
    if args.study.config.is_none() && args.study.envs.is_none() {
        study.envs = 10;
    }
    study.validate()?;
    let by = match args.by {
        SweepArg::Length => SweepBy::Length { pool: 100, subset: 10 },
        SweepArg::Count => SweepBy::Count { counts: args.counts.clone() },
    };
    let out = &args.study.out;
    let pb = bar("sweep", study.envs);
    let start = Instant::now();
    let rows = study.sweep(&by, args.study.seed, &|| pb.inc(1))?;
    pb.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    let (x_name, title) = match args.by {
        SweepArg::Length => ("mean demonstration length (frames)", "Return vs demonstration length"),
        SweepArg::Count => ("demonstrations", "Return vs number of demonstrations"),
    };
    let table = sweep_table(&rows, x_name);
    let md = format!(
        "# Grid-world sweep by {} ({} demonstrations, {} environments × {} trials, seed {}, {secs:.0} s)\n\nMean true return ± standard error over environments.\n\n{table}",
        if matches!(args.by, SweepArg::Length) { "length" } else { "count" },
        study.demonstrator.name(),
        study.envs,
        study.trials,
        args.study.seed
    );
    let series: Vec<Series> = sweep_curves(&rows)
        .into_iter()
        .map(|(m, pts)| Series { name: m.name().into(), points: pts.iter().map(|p| (p.0, p.1)).collect() })
        .collect();
    write_folder(out, |dir| {
        write_csv(&dir.join("sweep.csv"), &rows)?;
        write_text(&dir.join("sweep.md"), &md)?;
        write_text(&dir.join("config.toml"), &config_text(&study, args.study.seed)?)?;
        line_plot(&dir.join("sweep.png"), title, x_name, "mean true return", &series)
    })?;
    println!("{md}");
    eprintln!("wrote {}/sweep.csv, sweep.md, sweep.png in {secs:.1}s", out.display());
    Ok(())
}

fn run_merge(args: &MergeArgs) -> Result<()> {
    let mut all: Vec<ResultRow> = Vec::new();
    let mut demos: Vec<DemoRow> = Vec::new();
    let mut config: Option<(PathBuf, String)> = None;
    for d in &args.dirs {
        let cfg_path = d.join("config.toml");
        let text =
            std::fs::read_to_string(&cfg_path).with_context(|| format!("{}: cannot read", cfg_path.display()))?;
        match &config {
            None => config = Some((cfg_path.clone(), text)),
            Some((first, t)) if *t != text => {
                bail!("{}: a different study from {} (configs or seeds differ)", cfg_path.display(), first.display())
            }
            _ => {}
        }
        all.extend(read_results(&d.join("results.csv"))?);
        if d.join("demos.csv").exists() {
            demos.extend(read_demo_rows(&d.join("demos.csv"))?);
        }
    }
    let Some((cfg_path, cfg_text)) = config else { bail!("no folders to merge") };
    let study: GridStudy = toml::from_str(cfg_text.lines().skip(1).collect::<Vec<_>>().join("\n").as_str())
        .with_context(|| format!("{}: invalid study config", cfg_path.display()))?;
    all.sort_by(|a, b| (a.env, &a.method, a.trial).cmp(&(b.env, &b.method, b.trial)));
    if let Some(w) =
        all.windows(2).find(|w| (w[0].env, &w[0].method, w[0].trial) == (w[1].env, &w[1].method, w[1].trial))
    {
        bail!("environment {} {} trial {} appears in more than one shard", w[0].env, w[0].method, w[0].trial);
    }
    let envs: std::collections::BTreeSet<usize> = all.iter().map(|r| r.env).collect();
    if envs.len() != study.envs {
        eprintln!("note: {} of the study's {} environments are present", envs.len(), study.envs);
    }
    demos.sort_by_key(|d| (d.env, d.demo));
    let header =
        format!("# Grid world, {} demonstrations (merged from {} shards)", study.demonstrator.name(), args.dirs.len());
    let md = summary(&all, &demos, study.demonstrator, &header);
    write_folder(&args.out, |dir| {
        write_results(&dir.join("results.csv"), &all)?;
        write_csv(&dir.join("demos.csv"), &demos)?;
        write_text(&dir.join("config.toml"), &cfg_text)?;
        write_text(&dir.join("summary.md"), &md)
    })?;
    println!("{md}");
    Ok(())
}
