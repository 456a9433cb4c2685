//! `ptrank reproduce ultrasound`: Figs. 10–13 on the simulated phantom.

use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use ptrank_experiments::ultrasound::report;
use ptrank_experiments::ultrasound::study::{UltrasoundStudy, run_study};

use super::QuickStudyArgs;

/// Arguments of `reproduce ultrasound`.
#[derive(Debug, Args)]
pub struct UltrasoundArgs {
    /// Quick run, seed, config and output.
    #[command(flatten)]
    pub run: QuickStudyArgs,
}

/// Runs `reproduce ultrasound`.
pub fn run(a: &UltrasoundArgs) -> Result<()> {
    let a = &a.run;
    let study = a.study(UltrasoundStudy::quick, UltrasoundStudy::default)?;
    let start = Instant::now();
    let say = |line: &str| eprintln!("[{:>6.1}s] {line}", start.elapsed().as_secs_f64());
    let results = run_study(&study, a.seed, &say).context("ultrasound study")?;
    report::write(&a.out, &study, a.seed, &results)?;
    print!("{}", report::summary(&study, a.seed, &results));
    println!("\nwritten to {} in {:.1}s", a.out.display(), start.elapsed().as_secs_f64());
    Ok(())
}
