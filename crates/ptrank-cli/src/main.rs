//! `ptrank`: learn rewards from exploratory demonstrations by probabilistic temporal ranking.

mod args;
mod bench;
mod config_file;
mod demo;
mod evaluate;
mod fit;
mod output;
mod policy;
mod predict;
mod progress;
mod rate;
mod reproduce;
mod saliency;
mod scan;
mod simulate;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "ptrank",
    version,
    about = "Learn reward functions from exploratory demonstrations by probabilistic temporal ranking (PTR)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Fit a reward model to demonstrations and save it as a model folder.
    Fit(fit::FitArgs),
    /// Predict rewards (mean and standard deviation) for every frame.
    Predict(predict::PredictArgs),
    /// Kendall τ-b and Spearman ρ of predicted rewards against ground truth.
    Evaluate(evaluate::EvaluateArgs),
    /// Gradient-of-reward saliency maps over the frames, as PNG (image reward nets).
    Saliency(saliency::SaliencyArgs),
    /// Turn pairwise image comparisons into ratings (a Bayesian pairwise ranking model).
    Rate(rate::RateArgs),
    /// Simulators: demonstrations on the ultrasound phantom (exploratory scans) or a control task
    /// (Pendulum, Acrobot, Hopper, HalfCheetah, Ant: a PPO expert's episodes).
    #[command(subcommand)]
    Simulate(simulate::SimulateCommand),
    /// Train a PPO policy on a saved reward model of a control task (or on its true reward),
    /// then test it on the true reward.
    TrainPolicy(policy::TrainPolicyArgs),
    /// Re-run a trained policy's deterministic test episodes on the true reward.
    EvaluatePolicy(policy::EvaluatePolicyArgs),
    /// One BO-UCB scanning trial of a reward model on a simulated phantom.
    Scan(scan::ScanArgs),
    /// The built-in example: grid world, exploratory demonstrations, GP-PTR, figure.
    Demo(demo::DemoArgs),
    /// The paper's studies: grid-world tables and sweeps (Tables 1–2, Figs. 7–8), the ultrasound
    /// study (Figs. 10–13) and the control tasks (Table 3).
    #[command(subcommand)]
    Reproduce(reproduce::ReproduceCommand),
    /// Benchmarks (timings and memory for docs/PERFORMANCE.md).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Training steps free and re-allocate ≈ 1 GiB each; keep it instead of re-faulting it.
    ptrank_nn::memory::keep_freed_memory();
    quiet_on_closed_stdout();
    let result = match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(&cli.command))) {
        Ok(result) => result,
        // A `println!` to a closed pipe; what was being written was dropped (its temporary copy
        // removed) on the way here.
        Err(payload) if closed_stdout(payload.as_ref()) => return ExitCode::from(141),
        Err(payload) => std::panic::resume_unwind(payload),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // The reader went away (`ptrank predict … | head`): stop quietly, with the status of a
        // process SIGPIPE ended (128 + 13), as other Unix tools do.
        Err(e) if broken_pipe(&e) => ExitCode::from(141),
        Err(e) => {
            // One line: the chain joined, newlines folded.
            let msg = format!("{e:#}").replace('\n', " ");
            eprintln!("error: {msg}");
            ExitCode::FAILURE
        }
    }
}

fn run(command: &Command) -> anyhow::Result<()> {
    match command {
        Command::Fit(a) => fit::run(a),
        Command::Predict(a) => predict::run(a),
        Command::Evaluate(a) => evaluate::run(a),
        Command::Saliency(a) => saliency::run(a),
        Command::Rate(a) => rate::run(a),
        Command::Simulate(c) => simulate::run(c),
        Command::TrainPolicy(a) => policy::train(a),
        Command::EvaluatePolicy(a) => policy::evaluate(a),
        Command::Scan(a) => scan::run(a),
        Command::Demo(a) => demo::run(a),
        Command::Reproduce(r) => reproduce::run(r),
        Command::Bench(b) => bench::run(b),
    }
}

/// Whether a panic's payload is `println!`'s on a stdout whose reader has gone.
fn closed_stdout(payload: &(dyn std::any::Any + Send)) -> bool {
    let msg = payload
        .downcast_ref::<String>()
        .map(String::as_str)
        .or_else(|| payload.downcast_ref::<&str>().copied())
        .unwrap_or("");
    msg.starts_with("failed printing to stdout") && msg.contains("Broken pipe")
}

/// `println!` panics when stdout is a closed pipe; say nothing for that panic (`main` turns it
/// into the quiet exit of a closed pipe) and keep the default report for every other.
fn quiet_on_closed_stdout() {
    let report = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if !closed_stdout(info.payload()) {
            report(info);
        }
    }));
}

/// Whether `e` comes from writing to a pipe whose reader has closed it.
fn broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        let io = match c.downcast_ref::<ptrank_core::Error>() {
            Some(ptrank_core::Error::Io { cause, .. }) => Some(cause),
            _ => c.downcast_ref::<std::io::Error>(),
        };
        io.is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
