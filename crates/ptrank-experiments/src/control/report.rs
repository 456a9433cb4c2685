//! The control study's output folder: `summary.md` beside Table 3, `results.csv`,
//! `curves.csv` + `curves.png` (learning curves), `config.toml`, the expert (`expert/`, a PPO
//! checkpoint `reproduce control --expert` and `simulate demos --expert` take) and its
//! demonstrations in ptrank's layout (`demos.npz`) and imitation's legacy one
//! (`demos-imitation.npz`).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use ptrank_core::io::npz::{write_imitation_npz, write_npz};
use ptrank_core::io::write_dir_atomically;
use ptrank_envs::control::ActionSpace;

use ptrank_rl::ppo::RewardTiming;

use super::probe::PendulumProbe;
use super::{ControlMethod, ControlResults, ControlStudy, MethodRun, RewardOutput, to_demonstrations};
use crate::plot::{Series, line_plot};

/// Best-of-seeds (by mean test return) and the mean and std of the seeds' means.
pub fn aggregate(runs: &[&MethodRun]) -> Option<(MethodRun, f64, f64)> {
    let best = runs.iter().max_by(|a, b| a.mean.total_cmp(&b.mean))?;
    let n = runs.len() as f64;
    let mean = runs.iter().map(|r| r.mean).sum::<f64>() / n;
    let std = (runs.iter().map(|r| (r.mean - mean).powi(2)).sum::<f64>() / n).sqrt();
    Some(((*best).clone(), mean, std))
}

fn runs_of(r: &ControlResults, m: ControlMethod) -> Vec<&MethodRun> {
    r.runs.iter().filter(|x| x.method == Some(m)).collect()
}

/// `summary.md`.
pub fn summary(study: &ControlStudy, seed: u64, r: &ControlResults) -> String {
    let paper = study.task.paper();
    let mut s = String::new();
    let _ = writeln!(s, "# Control study: {} (Table 3)\n", study.task.gym_id());
    if study.task.paper_id() != study.task.gym_id() {
        let _ = writeln!(
            s,
            "The paper's column is {} (mujoco-py); ours is gymnasium's {} on MuJoCo 3.17.0, so its returns are comparable in kind, not to the decimal.\n",
            study.task.paper_id(),
            study.task.gym_id()
        );
    }
    let expert = if r.given_expert {
        "a given PPO policy (`--expert`)".to_string()
    } else {
        format!("PPO on the true reward for {} steps", study.expert.total_timesteps)
    };
    let (agent_steps, ml_ptr_steps) = (study.agent.total_timesteps, study.ml_ptr_policy.ppo.total_timesteps);
    let has_ml_ptr = study.methods.contains(&ControlMethod::MlPtr);
    let adversarial = study.methods.iter().any(|m| *m != ControlMethod::MlPtr);
    let steps = match (has_ml_ptr, adversarial) {
        (true, true) if agent_steps != ml_ptr_steps => format!("{ml_ptr_steps} (ML-PTR) or {agent_steps} (GAIL, AIRL)"),
        (true, false) => ml_ptr_steps.to_string(),
        _ => agent_steps.to_string(),
    };
    let _ = writeln!(
        s,
        "Seed {seed}. Expert: {expert}; {} demonstrations ({} actions); each method: \
         {steps} env steps of PPO on its learned reward, {} seeds, {} deterministic test episodes per policy.\n",
        study.demos,
        if study.sample_demos { "sampled" } else { "deterministic" },
        study.seeds,
        study.test_episodes
    );
    let _ = writeln!(
        s,
        "| method | best of {} seeds (mean ± std) | mean over seeds ± std | paper (best of 3) |",
        study.seeds
    );
    let _ = writeln!(s, "|---|---|---|---|");
    let e = &r.expert;
    let _ = writeln!(
        s,
        "| Expert (PPO) | {:.1} ± {:.1} | (one expert) | {:.1} ± {:.1} |",
        e.mean, e.std, paper.expert.0, paper.expert.1
    );
    for m in &study.methods {
        let p = match m {
            ControlMethod::MlPtr => paper.ml_ptr,
            ControlMethod::Gail => paper.gail,
            ControlMethod::Airl => paper.airl,
        };
        if let Some((best, mean, std)) = aggregate(&runs_of(r, *m)) {
            let _ = writeln!(
                s,
                "| {} | {:.1} ± {:.1} (seed {}) | {mean:.1} ± {std:.1} | {:.1} ± {:.1} |",
                m.label(),
                best.mean,
                best.std,
                best.seed,
                p.0,
                p.1
            );
        }
    }
    let demo_mean = r.episodes.iter().map(|e| e.total_reward()).sum::<f64>() / r.episodes.len().max(1) as f64;
    let _ = writeln!(s, "\nMean return of the demonstrations: {demo_mean:.1}.");
    let p = &study.ml_ptr_policy;
    let _ = write!(
        s,
        "\nThe paper's runs used Stable-Baselines3 PPO and the `imitation` library; ours are their designs and \
         defaults in Rust (docs/RESULTS.md lists the differences)."
    );
    if has_ml_ptr {
        let _ = write!(
            s,
            " ML-PTR's reward scores {} and reaches PPO {}; its PPO: learning rate {}, batch {}, entropy coefficient \
             {}, observation normalisation {}.",
            match p.reward_timing {
                RewardTiming::State => "s_t (the state the action was chosen in)",
                RewardTiming::NextState => "s_{t+1} (the state the action led to)",
            },
            match p.reward_output {
                RewardOutput::Raw => "as the model outputs it",
                RewardOutput::Normalized => "standardised by running statistics of PPO's rollouts",
            },
            p.ppo.learning_rate,
            p.ppo.batch_size,
            p.ppo.ent_coef,
            if p.ppo.normalize_obs { "on" } else { "off" },
        );
    }
    s.push('\n');
    let probes: Vec<&MethodRun> = r.runs.iter().filter(|x| x.probe.is_some()).collect();
    if !probes.is_empty() {
        let _ = writeln!(
            s,
            "\n## What the ML-PTR reward prefers (θ = 0 upright, |θ̇| ≤ 8)\n\n\
             | seed | upright, still | upright, θ̇ = 8 | hanging, still | spinning at \\|θ̇\\| = 8 (mean over θ) | best (θ, θ̇) | balance margin | test return |\n\
             |---|---|---|---|---|---|---|---|"
        );
        for run in probes {
            let Some(p) = &run.probe else { continue };
            let _ = writeln!(
                s,
                "| {} | {:.3} | {:.3} | {:.3} | {:.3} | ({:.2}, {:.1}) | {:+.2} | {:.1} |",
                run.seed,
                p.upright_still,
                p.upright_fast,
                p.hanging_still,
                p.spin,
                p.best.0,
                p.best.1,
                p.balance_margin(),
                run.mean
            );
        }
        let _ = writeln!(
            s,
            "\nThe balance margin is (upright-still − spinning) in units of the reward's standard deviation over the \
             grid: negative means a full-speed spin pays more per step than balancing. The grids are in \
             `reward_map_seed*.csv`."
        );
    }
    let dead: Vec<String> = r.runs.iter().filter(|x| x.dead_head).map(|x| x.seed.to_string()).collect();
    if !dead.is_empty() {
        let _ = writeln!(
            s,
            "\nML-PTR seed {} learned nothing: the `relu-norm` head's ReLU was 0 on every demonstrated state (a dead \
             output unit), so the reward was the same everywhere and PPO saw a constant. The authors' head does this \
             at some seeds (docs/RESULTS.md); `[ml_ptr.mlp] output = \"linear\"` cannot.",
            dead.join(", ")
        );
    }
    s
}

/// Writes the output folder atomically.
pub fn write(out: &Path, study: &ControlStudy, seed: u64, r: &ControlResults) -> Result<()> {
    let config = toml::to_string(study).context("cannot serialise the study config")?;
    let demos = to_demonstrations(&r.episodes)?;
    // imitation's rollouts mark every finished episode terminal, time limits included.
    let terminal = vec![true; r.episodes.len()];
    let discrete = matches!(study.task.make_env()?.action_space(), ActionSpace::Discrete(_));
    write_dir_atomically(out, |tmp| {
        let io = |p: &Path, e: std::io::Error| ptrank_core::Error::io(p, e);
        let put = |name: &str, text: String| std::fs::write(tmp.join(name), text).map_err(|e| io(&tmp.join(name), e));
        put("summary.md", summary(study, seed, r))?;
        put("config.toml", format!("# ptrank reproduce control, seed {seed}\n{config}"))?;
        let all: Vec<&MethodRun> = std::iter::once(&r.expert).chain(&r.runs).collect();
        let mut csv = String::from("method,seed,mean_return,std_return,seconds\n");
        let mut curves = String::from("method,seed,timestep,mean_return_last10\n");
        for run in &all {
            let _ = writeln!(csv, "{},{},{},{},{:.1}", run.label(), run.seed, run.mean, run.std, run.seconds);
            for (t, v) in &run.curve {
                let _ = writeln!(curves, "{},{},{t},{v}", run.label(), run.seed);
            }
        }
        put("results.csv", csv)?;
        for run in &r.runs {
            if let Some(p) = &run.probe {
                let mut map = String::from("theta,theta_dot,reward\n");
                for ((i, j), v) in p.grid.indexed_iter() {
                    let _ = writeln!(map, "{},{},{v}", PendulumProbe::theta(i), PendulumProbe::speed(j));
                }
                put(&format!("reward_map_seed{}.csv", run.seed), map)?;
            }
        }
        put("curves.csv", curves)?;
        let series: Vec<Series> = all
            .iter()
            .filter(|run| !run.curve.is_empty())
            .map(|run| Series {
                name: if run.method.is_some() { format!("{} s{}", run.label(), run.seed) } else { run.label().into() },
                points: run.curve.iter().map(|&(t, v)| (t as f64, v)).collect(),
            })
            .collect();
        if !series.is_empty() {
            line_plot(
                &tmp.join("curves.png"),
                &format!("{}: true return while training", study.task.gym_id()),
                "env steps",
                "mean true return (last 10 episodes)",
                &series,
            )
            .map_err(|e| ptrank_core::Error::InvalidData(format!("figure: {e}")))?;
        }
        r.expert_policy.save(&tmp.join("expert"))?;
        write_npz(&tmp.join("demos.npz"), &demos)?;
        write_imitation_npz(&tmp.join("demos-imitation.npz"), &demos, &terminal, discrete)?;
        Ok(())
    })?;
    Ok(())
}
