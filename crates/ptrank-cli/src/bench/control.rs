//! `ptrank bench control`: env steps/s of the control tasks and PPO training steps/s.

use std::time::Instant;

use anyhow::Result;
use clap::Args;
use ptrank_envs::control::ActionSpace;
use ptrank_experiments::control::ControlTask;
use ptrank_rl::ppo::Ppo;

/// Arguments of `bench control`.
#[derive(Debug, Args)]
pub struct ControlBenchArgs {
    /// The task whose PPO training is timed.
    #[arg(long, default_value = "pendulum", value_parser = crate::args::task_parser())]
    pub env: ControlTask,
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
pub fn run(a: &ControlBenchArgs) -> Result<()> {
    use ptrank_envs::control::Action;
    use rand::RngExt;
    let mut tasks = vec![ControlTask::Pendulum, ControlTask::Acrobot];
    if !tasks.contains(&a.env) {
        tasks.push(a.env);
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
        super::report::print_line(
            "env",
            serde_json::json!({
                "env": task.gym_id(), "steps": a.env_steps, "episodes": episodes, "seconds": s,
                "steps_per_s": a.env_steps as f64 / s,
            }),
        );
    }
    let task = a.env;
    let env = task.make_env()?;
    let config = ptrank_rl::PpoConfig { total_timesteps: a.ppo_steps, ..ptrank_rl::PpoConfig::default() };
    let mut ppo = Ppo::new(config, env.obs_dim(), env.action_space(), a.seed)?;
    let start = Instant::now();
    let log = ppo.learn(vec![env], None, &mut ptrank_core::Silent)?;
    let s = start.elapsed().as_secs_f64();
    super::report::print_line(
        "ppo",
        serde_json::json!({
            "env": task.gym_id(), "steps": log.timesteps, "seconds": s,
            "steps_per_s": log.timesteps as f64 / s,
            "peak_rss_mib": super::report::peak_rss_mib(),
        }),
    );
    Ok(())
}
