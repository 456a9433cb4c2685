//! The grid-world study's output folders: `reproduce gridworld` (Tables 1–2), `reproduce
//! gridworld-sweep` (Figs. 7–8) and `reproduce merge` (shards into one study). Each folder is
//! written to a temporary folder and renamed over the output, so a failed run leaves nothing
//! half-written.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use super::{
    DemoRow, EnvOutcome, GridStudy, Method, ResultRow, SweepBy, SweepRow, demo_rows, read_demo_rows, read_results,
    rows, summary, sweep_curves, sweep_table, write_csv, write_results,
};
use crate::plot::{Panel, Series, grid_panels, line_plot};

/// Fills a fresh temporary folder and renames it over `out`.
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

fn write_text(path: &Path, text: &str) -> Result<()> {
    ptrank_core::io::write_file_atomically(path, |w| {
        w.write_all(text.as_bytes()).map_err(|e| ptrank_core::Error::io(path, e))
    })?;
    Ok(())
}

/// The `config.toml` of an output folder: a comment line naming the version and seed, then the
/// study's settings.
pub fn config_text(study: &GridStudy, seed: u64) -> Result<String> {
    Ok(format!("# ptrank {} — seed {seed}\n{}", env!("CARGO_PKG_VERSION"), toml::to_string(study)?))
}

/// A written study: its markdown summary and how many fits failed (listed in `failures.txt`).
#[derive(Debug, Clone, PartialEq)]
pub struct Written {
    /// The summary (`summary.md` or `sweep.md`).
    pub summary: String,
    /// Fits that failed (those methods acted on a flat reward there).
    pub failed_fits: usize,
}

/// Writes the folder of one run of [`GridStudy::run`]: `results.csv`, `demos.csv`,
/// `config.toml`, `summary.md` (titled `header`), `failures.txt` when a fit failed, and the
/// reward maps of the first three environments (Figs. 5–6).
pub fn write_study(out: &Path, study: &GridStudy, seed: u64, outcomes: &[EnvOutcome], header: &str) -> Result<Written> {
    let rows = rows(outcomes);
    let demos = demo_rows(outcomes);
    let md = summary(&rows, &demos, study.demonstrator, header);
    let failures = failures(outcomes);
    write_folder(out, |dir| {
        write_results(&dir.join("results.csv"), &rows)?;
        write_csv(&dir.join("demos.csv"), &demos)?;
        write_text(&dir.join("config.toml"), &config_text(study, seed)?)?;
        write_text(&dir.join("summary.md"), &md)?;
        if !failures.is_empty() {
            write_text(&dir.join("failures.txt"), &failures)?;
        }
        for o in outcomes.iter().take(3) {
            reward_maps(&dir.join(format!("reward_maps_env{}.png", o.env)), o)?;
        }
        Ok(())
    })?;
    Ok(Written { summary: md, failed_fits: failures.lines().count() })
}

fn failures(outcomes: &[EnvOutcome]) -> String {
    let mut text = String::new();
    for o in outcomes {
        for (m, e) in &o.failures {
            text.push_str(&format!("env {} {}: {e}\n", o.env, m.name()));
        }
    }
    text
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

/// Writes the folder of one [`GridStudy::sweep`]: `sweep.csv`, `sweep.md` (mean return ±
/// standard error per point), `config.toml` and `sweep.png`; `secs` is the run time the title
/// reports.
pub fn write_sweep(
    out: &Path,
    study: &GridStudy,
    seed: u64,
    by: &SweepBy,
    rows: &[SweepRow],
    secs: f64,
) -> Result<String> {
    let (kind, x_name, title) = match by {
        SweepBy::Length { .. } => ("length", "mean demonstration length (frames)", "Return vs demonstration length"),
        SweepBy::Count { .. } => ("count", "demonstrations", "Return vs number of demonstrations"),
    };
    let table = sweep_table(rows, x_name);
    let md = format!(
        "# Grid-world sweep by {kind} ({} demonstrations, {} environments × {} trials, seed {seed}, {secs:.0} s)\n\nMean true return ± standard error over environments.\n\n{table}",
        study.demonstrator.name(),
        study.envs,
        study.trials,
    );
    let series: Vec<Series> = sweep_curves(rows)
        .into_iter()
        .map(|(m, pts)| Series { name: m.name().into(), points: pts.iter().map(|p| (p.0, p.1)).collect() })
        .collect();
    write_folder(out, |dir| {
        write_csv(&dir.join("sweep.csv"), rows)?;
        write_text(&dir.join("sweep.md"), &md)?;
        write_text(&dir.join("config.toml"), &config_text(study, seed)?)?;
        line_plot(&dir.join("sweep.png"), title, x_name, "mean true return", &series)
    })?;
    Ok(md)
}

/// Shards of one study read back by [`read_shards`].
#[derive(Debug, Clone)]
pub struct Shards {
    /// Every shard's result rows, sorted by environment, method and trial.
    pub results: Vec<ResultRow>,
    /// Every shard's demonstration rows, sorted by environment and demonstration.
    pub demos: Vec<DemoRow>,
    /// The shared `config.toml`, as written.
    pub config_text: String,
    /// The study it describes.
    pub study: GridStudy,
    /// The environments present (a merge may hold fewer than `study.envs`).
    pub envs: BTreeSet<usize>,
    /// How many folders were read.
    pub folders: usize,
}

/// Reads the output folders of shards of one study (`reproduce gridworld --shard i/n`). Refused:
/// no folders, folders of different studies (their `config.toml` differ: settings or seed), and
/// an environment/method/trial present in two shards.
pub fn read_shards(dirs: &[PathBuf]) -> Result<Shards> {
    let mut results: Vec<ResultRow> = Vec::new();
    let mut demos: Vec<DemoRow> = Vec::new();
    // (path, first line, study): shards must agree on the study and the seed. They are compared
    // parsed, so shards written by versions that spell a config key differently still merge.
    let mut config: Option<(PathBuf, String, GridStudy)> = None;
    for d in dirs {
        let cfg_path = d.join("config.toml");
        let text =
            std::fs::read_to_string(&cfg_path).with_context(|| format!("{}: cannot read", cfg_path.display()))?;
        let (seed_line, body) = text.split_once('\n').unwrap_or((text.as_str(), ""));
        let study: GridStudy =
            toml::from_str(body).with_context(|| format!("{}: invalid study config", cfg_path.display()))?;
        match &config {
            None => config = Some((cfg_path.clone(), seed_line.to_string(), study)),
            Some((first, line, s)) if seed_of(line) != seed_of(seed_line) || *s != study => {
                bail!("{}: a different study from {} (configs or seeds differ)", cfg_path.display(), first.display())
            }
            _ => {}
        }
        results.extend(read_results(&d.join("results.csv"))?);
        if d.join("demos.csv").exists() {
            demos.extend(read_demo_rows(&d.join("demos.csv"))?);
        }
    }
    let Some((_, seed_line, study)) = config else { bail!("no folders to merge") };
    let config_text = format!("{seed_line}\n{}", toml::to_string(&study)?);
    results.sort_by(|a, b| (a.env, &a.method, a.trial).cmp(&(b.env, &b.method, b.trial)));
    if let Some(w) =
        results.windows(2).find(|w| (w[0].env, &w[0].method, w[0].trial) == (w[1].env, &w[1].method, w[1].trial))
    {
        bail!("environment {} {} trial {} appears in more than one shard", w[0].env, w[0].method, w[0].trial);
    }
    let envs = results.iter().map(|r| r.env).collect();
    demos.sort_by_key(|d| (d.env, d.demo));
    Ok(Shards { results, demos, config_text, study, envs, folders: dirs.len() })
}

/// The seed named on a `config.toml`'s first line (`# ptrank VERSION — seed N`).
fn seed_of(line: &str) -> Option<&str> {
    line.rsplit_once("seed ").map(|(_, s)| s.trim())
}

/// Writes merged shards as one study folder (`results.csv`, `demos.csv`, `config.toml`,
/// `summary.md`); returns the summary.
pub fn write_merged(out: &Path, shards: &Shards) -> Result<String> {
    let header = format!(
        "# Grid world, {} demonstrations (merged from {} shards)",
        shards.study.demonstrator.name(),
        shards.folders
    );
    let md = summary(&shards.results, &shards.demos, shards.study.demonstrator, &header);
    write_folder(out, |dir| {
        write_results(&dir.join("results.csv"), &shards.results)?;
        write_csv(&dir.join("demos.csv"), &shards.demos)?;
        write_text(&dir.join("config.toml"), &shards.config_text)?;
        write_text(&dir.join("summary.md"), &md)
    })?;
    Ok(md)
}
