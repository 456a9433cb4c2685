//! `ptrank evaluate`: rank agreement (Kendall τ-b, Spearman ρ) of a model's rewards with
//! ground truth, pooled and per demonstration.

use std::collections::HashMap;
use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;
use ptrank_core::io::read_truth_csv;
use ptrank_core::metrics::{kendall_tau_b, spearman_rho};
use serde::Serialize;

use crate::predict::{load, predict_rows};

/// Rank agreement of predicted rewards with ground truth.
#[derive(Debug, Args)]
pub struct EvaluateArgs {
    /// Model folder written by `ptrank fit`.
    #[arg(long)]
    pub model: PathBuf,
    /// Demonstrations: any path `fit --demos` takes (`--obs` is an older name).
    #[arg(long, alias = "obs")]
    pub demos: PathBuf,
    /// Ground truth, a `demo,t,value` CSV.
    #[arg(long)]
    pub truth: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Keep RGB frames as three channels.
    #[arg(long)]
    pub color: bool,
}

/// Agreement numbers.
#[derive(Debug, Serialize)]
pub struct Agreement {
    /// Which frames: `pooled` or a demonstration index.
    pub scope: String,
    /// Frames compared.
    pub frames: usize,
    /// Kendall τ-b (null when undefined).
    pub kendall_tau_b: Option<f64>,
    /// Spearman ρ (null when undefined).
    pub spearman_rho: Option<f64>,
}

/// Runs `ptrank evaluate`.
pub fn run(args: &EvaluateArgs) -> Result<()> {
    let (model, demos) = load(&args.model, &args.demos, args.color)?;
    let truth = read_truth_csv(&args.truth)?;
    let rows = predict_rows(&model, &demos)?;
    let pred: HashMap<(usize, usize), f64> = rows.iter().map(|r| ((r.demo, r.t), r.reward_mean)).collect();
    let mut per_demo: Vec<(Vec<f64>, Vec<f64>)> = vec![(Vec::new(), Vec::new()); demos.len()];
    for (i, t) in truth.iter().enumerate() {
        let Some(p) = pred.get(&(t.demo, t.t)) else {
            bail!(
                "{}: row {} names frame {} of demonstration {}, which does not exist in {}",
                args.truth.display(),
                i + 2,
                t.t,
                t.demo,
                args.demos.display()
            );
        };
        per_demo[t.demo].0.push(*p);
        per_demo[t.demo].1.push(t.value);
    }
    let agree = |scope: String, p: &[f64], v: &[f64]| Agreement {
        scope,
        frames: p.len(),
        kendall_tau_b: kendall_tau_b(p, v),
        spearman_rho: spearman_rho(p, v),
    };
    let all_p: Vec<f64> = per_demo.iter().flat_map(|(p, _)| p.clone()).collect();
    let all_v: Vec<f64> = per_demo.iter().flat_map(|(_, v)| v.clone()).collect();
    let mut results = vec![agree("pooled".into(), &all_p, &all_v)];
    for (d, (p, v)) in per_demo.iter().enumerate() {
        if !p.is_empty() {
            results.push(agree(d.to_string(), p, v));
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&results)?);
    } else {
        let f = |x: Option<f64>| x.map_or("n/a".to_string(), |v| format!("{v:.4}"));
        println!("{:<8} {:>7} {:>10} {:>10}", "scope", "frames", "kendall", "spearman");
        for r in &results {
            println!("{:<8} {:>7} {:>10} {:>10}", r.scope, r.frames, f(r.kendall_tau_b), f(r.spearman_rho));
        }
    }
    // A metric that could not be computed is a failure, not a number to read past.
    let undefined: Vec<&str> = results
        .iter()
        .filter(|r| r.kendall_tau_b.is_none() || r.spearman_rho.is_none())
        .map(|r| r.scope.as_str())
        .collect();
    if !undefined.is_empty() {
        bail!(
            "rank agreement is undefined for {} (fewer than 2 frames, or constant rewards or truth there)",
            undefined
                .iter()
                .map(|s| if *s == "pooled" { "the pooled frames".to_string() } else { format!("demonstration {s}") })
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    Ok(())
}
