//! The paper's control study ("General reinforcement learning environments", Table 3): a PPO
//! expert trained on the true reward gives 100 demonstrations; ML-PTR learns a state reward
//! from them (later frames are better), GAIL and AIRL learn from the same demonstrations'
//! transitions; PPO trains on each learned reward for 500 000 steps, and 100 test episodes of
//! the deterministic policy give the true return. Three seeds per method; the paper reports the
//! best.
//!
//! The expert and its demonstrations are made once from the study seed; each method's seed
//! `k` seeds both its reward learning and its PPO agent. Runs of different methods and seeds
//! are independent and run side by side (rayon); each is seeded, so the results do not depend on
//! the number of threads.

pub mod policy;
pub mod probe;
pub mod report;

use std::time::Instant;

use anyhow::{Context, Result, bail};
use ndarray::{Array1, Array2};
use ptrank_core::{Demonstrations, PairSampler, PairScheme, RewardLearner, Silent, Trajectory, rng_from_seed};
use ptrank_envs::control::{self, ActionSpace, ControlEnv};
use ptrank_learn::MlPtrConfig;
use ptrank_nn::MlpOutput;
use ptrank_rl::adversarial::{AdversarialConfig, AdversarialKind, AdversarialTrainer};
use ptrank_rl::ppo::{LearnLog, Ppo, PpoConfig};
use ptrank_rl::{ControlEpisode, record_episodes};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use policy::{PolicyConfig, PolicyReward, RewardOutput, TrainedPolicy, train_policy};
pub use probe::{PendulumProbe, pendulum_probe};

/// The control tasks of Table 3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControlTask {
    /// gymnasium's `Pendulum-v1`.
    Pendulum,
    /// gymnasium's `Acrobot-v1`.
    Acrobot,
    /// gymnasium's `Hopper` (MuJoCo; needs the `mujoco` feature).
    Hopper,
    /// gymnasium's `HalfCheetah` (MuJoCo; needs the `mujoco` feature).
    HalfCheetah,
    /// gymnasium's `Ant` (MuJoCo; needs the `mujoco` feature).
    Ant,
}

/// Table 3's returns (mean, std over 100 test episodes, best of 3 seeds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperRow {
    /// The PPO expert.
    pub expert: (f64, f64),
    /// PPO on the ML-PTR reward.
    pub ml_ptr: (f64, f64),
    /// GAIL.
    pub gail: (f64, f64),
    /// AIRL.
    pub airl: (f64, f64),
}

impl ControlTask {
    /// Every task.
    pub const ALL: [ControlTask; 5] =
        [ControlTask::Pendulum, ControlTask::Acrobot, ControlTask::Hopper, ControlTask::HalfCheetah, ControlTask::Ant];

    /// gymnasium's id of the env we run (the paper ran the MuJoCo tasks as `-v3`, on mujoco-py;
    /// ours are gymnasium's `-v5` on MuJoCo 3.17.0).
    pub fn gym_id(self) -> &'static str {
        match self {
            ControlTask::Pendulum => "Pendulum-v1",
            ControlTask::Acrobot => "Acrobot-v1",
            ControlTask::Hopper => "Hopper-v5",
            ControlTask::HalfCheetah => "HalfCheetah-v5",
            ControlTask::Ant => "Ant-v5",
        }
    }

    /// The env's id in the paper's Table 3.
    pub fn paper_id(self) -> &'static str {
        match self {
            ControlTask::Pendulum => "Pendulum-v1",
            ControlTask::Acrobot => "Acrobot-v1",
            ControlTask::Hopper => "Hopper-v3",
            ControlTask::HalfCheetah => "HalfCheetah-v3",
            ControlTask::Ant => "Ant-v3",
        }
    }

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            ControlTask::Pendulum => "pendulum",
            ControlTask::Acrobot => "acrobot",
            ControlTask::Hopper => "hopper",
            ControlTask::HalfCheetah => "halfcheetah",
            ControlTask::Ant => "ant",
        }
    }

    /// The task whose [`ControlTask::name`] is `name`.
    pub fn from_name(name: &str) -> Option<ControlTask> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }

    /// One line on the task, for help texts.
    pub fn about(self) -> &'static str {
        match self {
            ControlTask::Pendulum => "Pendulum-v1: swing up and balance",
            ControlTask::Acrobot => "Acrobot-v1: swing the tip above the bar",
            ControlTask::Hopper => "Hopper-v5 (MuJoCo; needs --features mujoco)",
            ControlTask::HalfCheetah => "HalfCheetah-v5 (MuJoCo; needs --features mujoco)",
            ControlTask::Ant => "Ant-v5 (MuJoCo; needs --features mujoco)",
        }
    }

    /// A fresh env of the task.
    pub fn make_env(self) -> Result<Box<dyn ControlEnv>> {
        match self {
            ControlTask::Pendulum => Ok(control::pendulum()),
            ControlTask::Acrobot => Ok(control::acrobot()),
            _ => mujoco_env(self),
        }
    }

    /// The paper's Table 3.
    pub fn paper(self) -> PaperRow {
        match self {
            ControlTask::Pendulum => PaperRow {
                expert: (-150.4354, 88.1962),
                ml_ptr: (-189.2376, 112.5798),
                gail: (-315.1454, 193.8659),
                airl: (-948.4833, 107.4486),
            },
            ControlTask::Acrobot => PaperRow {
                expert: (-73.8100, 10.0297),
                ml_ptr: (-81.5600, 21.4487),
                gail: (-292.8000, 161.7387),
                airl: (-77.8600, 19.3111),
            },
            ControlTask::Hopper => PaperRow {
                expert: (3437.0038, 8.1665),
                ml_ptr: (183.4452, 1.8466),
                gail: (3415.7294, 1.9907),
                airl: (5.7232, 0.030),
            },
            ControlTask::HalfCheetah => PaperRow {
                expert: (1193.6989, 62.7869),
                ml_ptr: (130.8885, 46.1780),
                gail: (1220.1896, 92.7100),
                airl: (1000.2273, 63.5880),
            },
            ControlTask::Ant => PaperRow {
                expert: (800.8259, 85.1205),
                ml_ptr: (-1558.8640, 2.1768),
                gail: (886.3507, 25.8765),
                airl: (-15.4500, 21.4068),
            },
        }
    }

    /// Env steps for the expert by default: enough for SB3-default PPO to solve the task here
    /// (Pendulum with SB3's defaults learns slowly; Acrobot is solved in ≈ 100 000 steps).
    pub fn default_expert_steps(self) -> u64 {
        match self {
            ControlTask::Pendulum => 1_000_000,
            ControlTask::Acrobot => 200_000,
            _ => 1_000_000,
        }
    }
}

#[cfg(feature = "mujoco")]
fn mujoco_env(task: ControlTask) -> Result<Box<dyn ControlEnv>> {
    use ptrank_envs::control::mujoco;
    let env = match task {
        ControlTask::Hopper => mujoco::hopper(),
        ControlTask::HalfCheetah => mujoco::half_cheetah(),
        ControlTask::Ant => mujoco::ant(),
        _ => bail!("{} is not a MuJoCo task", task.name()),
    };
    env.with_context(|| format!("cannot load the MuJoCo model of {}", task.gym_id()))
}

#[cfg(not(feature = "mujoco"))]
fn mujoco_env(task: ControlTask) -> Result<Box<dyn ControlEnv>> {
    bail!(
        "{} needs MuJoCo: build ptrank with `--features mujoco` after `scripts/setup-mujoco.sh` (README, \"MuJoCo tasks\")",
        task.gym_id()
    )
}

/// A method of Table 3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControlMethod {
    /// PPO on the ML-PTR reward.
    MlPtr,
    /// GAIL.
    Gail,
    /// AIRL.
    Airl,
}

impl ControlMethod {
    /// Table 3's name.
    pub fn label(self) -> &'static str {
        match self {
            ControlMethod::MlPtr => "ML-PTR (PPO)",
            ControlMethod::Gail => "GAIL",
            ControlMethod::Airl => "AIRL",
        }
    }
}

/// The whole study's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlStudy {
    /// The task.
    pub task: ControlTask,
    /// The expert's PPO (its `total_timesteps` is the expert's training length).
    pub expert: PpoConfig,
    /// Demonstrations recorded from the expert (the paper: 100).
    pub demos: usize,
    /// Record the expert's sampled actions (imitation's `rollout` default) rather than its
    /// deterministic ones.
    pub sample_demos: bool,
    /// GAIL's and AIRL's generator (`total_timesteps`: the paper's 500 000).
    pub agent: PpoConfig,
    /// Seeds per method (the paper: 3).
    pub seeds: usize,
    /// Test episodes per trained policy (the paper: 100), deterministic actions.
    pub test_episodes: usize,
    /// The methods run.
    pub methods: Vec<ControlMethod>,
    /// ML-PTR's reward learning (the paper's RewardNet; its state settings apply).
    pub ml_ptr: MlPtrConfig,
    /// PPO on the ML-PTR reward (`ptrank train-policy`'s settings).
    pub ml_ptr_policy: PolicyConfig,
    /// GAIL and AIRL.
    pub adversarial: AdversarialConfig,
}

impl ControlStudy {
    /// The paper's protocol for `task`.
    pub fn new(task: ControlTask) -> Self {
        let expert = PpoConfig { total_timesteps: task.default_expert_steps(), ..PpoConfig::default() };
        let agent = PpoConfig { total_timesteps: 500_000, ..PpoConfig::default() };
        Self {
            task,
            expert,
            demos: 100,
            sample_demos: true,
            agent,
            seeds: 3,
            test_episodes: 100,
            methods: vec![ControlMethod::MlPtr, ControlMethod::Gail, ControlMethod::Airl],
            ml_ptr: Self::author_ml_ptr(),
            ml_ptr_policy: PolicyConfig::for_task(task),
            adversarial: AdversarialConfig::default(),
        }
    }

    /// The PTR authors' reward training for Table 3 (PTR_RL): 1000 AdamW steps (lr 1e-4) on
    /// fresh batches of 64 comparisons drawn by [`PairScheme::Forward`], through the RewardNet
    /// with the `relu-norm` output head.
    pub fn author_ml_ptr() -> MlPtrConfig {
        let mut c = MlPtrConfig {
            pairs: PairSampler { scheme: PairScheme::Forward, ..PairSampler::default() },
            steps: Some(1000),
            ..MlPtrConfig::default()
        };
        c.mlp.output = MlpOutput::ReluNorm;
        c
    }

    /// The first round's ML-PTR training (kept reachable by config): 1000 epochs over 20 000
    /// fixed uniform comparisons (≈ 313 000 steps), a linear output, PPO with SB3's defaults and
    /// observation normalisation, rewards `R(s_{t+1})` standardised on PPO's rollouts.
    pub fn first_round(task: ControlTask) -> Self {
        let mut s = Self::new(task);
        s.ml_ptr = MlPtrConfig::default();
        s.ml_ptr.pairs.count = Some(20_000);
        s.ml_ptr_policy = PolicyConfig {
            ppo: PpoConfig { total_timesteps: 500_000, ..PpoConfig::default() },
            reward_timing: ptrank_rl::ppo::RewardTiming::NextState,
            reward_output: RewardOutput::Normalized,
        };
        s
    }

    /// A CI-sized study: a barely trained expert, a few short demonstrations, two rollouts per
    /// method. It checks the pipeline, not the numbers.
    pub fn quick(task: ControlTask) -> Self {
        let mut s = Self::new(task);
        s.expert.total_timesteps = 4096;
        s.demos = 4;
        s.agent.total_timesteps = 4096;
        s.ml_ptr_policy.ppo.total_timesteps = 4096;
        s.seeds = 2;
        s.test_episodes = 2;
        s.ml_ptr.steps = Some(20);
        // Short MuJoCo episodes of an untrained expert can hold fewer than 128 transitions.
        s.adversarial.demo_batch_size = 32;
        s
    }

    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        self.expert.validate().context("[expert]")?;
        self.agent.validate().context("[agent]")?;
        self.ml_ptr_policy.validate().context("[ml_ptr_policy]")?;
        if self.demos == 0 || self.seeds == 0 || self.test_episodes == 0 {
            bail!("demos, seeds and test_episodes must be at least 1");
        }
        if self.methods.is_empty() {
            bail!("no methods to run");
        }
        self.adversarial.validate().context("[adversarial]")?;
        Ok(())
    }
}

/// One trained policy's test returns.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodRun {
    /// Which method (`None`: the expert).
    pub method: Option<ControlMethod>,
    /// The method's seed index.
    pub seed: usize,
    /// Mean true return over the test episodes.
    pub mean: f64,
    /// Population std of the test returns.
    pub std: f64,
    /// `(env steps, mean true return of the last 10 training episodes)` after each rollout.
    pub curve: Vec<(u64, f64)>,
    /// Wall time of the run (reward learning and PPO).
    pub seconds: f64,
    /// ML-PTR on Pendulum: what the learned reward prefers.
    pub probe: Option<PendulumProbe>,
    /// ML-PTR: the `relu-norm` head died in training (the reward is the same on every
    /// demonstrated state, so PPO learned from a constant).
    pub dead_head: bool,
}

impl MethodRun {
    /// Table 3's name.
    pub fn label(&self) -> &'static str {
        self.method.map_or("Expert (PPO)", ControlMethod::label)
    }
}

/// What the study produced.
#[derive(Debug, Clone)]
pub struct ControlResults {
    /// The expert's test returns.
    pub expert: MethodRun,
    /// The demonstrations (episodes of the expert).
    pub episodes: Vec<ControlEpisode>,
    /// Every method × seed.
    pub runs: Vec<MethodRun>,
    /// The expert policy (saved as `expert/` in the output folder).
    pub expert_policy: std::sync::Arc<Ppo>,
    /// The expert was given (`--expert`), not trained by this run.
    pub given_expert: bool,
}

/// `(steps, mean of the last 10 finished training episodes' true returns)` after each rollout.
pub fn learning_curve(log: &LearnLog) -> Vec<(u64, f64)> {
    policy::curve_of(log, |e| Some(e.true_return))
}

/// The expert's episodes as ptrank demonstrations: each episode's `T + 1` observations are the
/// frames, its actions and rewards one row per transition.
pub fn to_demonstrations(episodes: &[ControlEpisode]) -> Result<Demonstrations> {
    let mut trajs = Vec::with_capacity(episodes.len());
    for (i, e) in episodes.iter().enumerate() {
        e.validate().with_context(|| format!("episode {i}"))?;
        let obs = Array2::from_shape_vec((e.len() + 1, e.obs_dim), e.obs.clone())?;
        let acts = Array2::from_shape_vec((e.len(), e.action_dim), e.actions.clone())?;
        let t = Trajectory::from_states(obs)?.with_actions(acts)?.with_rewards(Array1::from(e.rewards.clone()))?;
        trajs.push(t);
    }
    Ok(Demonstrations::new(trajs)?)
}

/// Trains the expert on the true reward; returns it with its training log.
pub fn train_expert(study: &ControlStudy, seed: u64) -> Result<(Ppo, LearnLog)> {
    let envs = envs(study.task, study.expert.n_envs)?;
    let (dim, space) = (envs[0].obs_dim(), envs[0].action_space());
    let mut ppo = Ppo::new(study.expert.clone(), dim, space, seed)?;
    let log = ppo.learn(envs, None, &mut Silent)?;
    Ok((ppo, log))
}

/// Records `count` demonstrations of `expert` (seeded).
pub fn record_demos(study: &ControlStudy, expert: &Ppo, count: usize, seed: u64) -> Result<Vec<ControlEpisode>> {
    let mut env = study.task.make_env()?;
    Ok(record_episodes(expert, env.as_mut(), count, !study.sample_demos, seed)?)
}

fn envs(task: ControlTask, n: usize) -> Result<Vec<Box<dyn ControlEnv>>> {
    (0..n).map(|_| task.make_env()).collect()
}

/// Seeds of the stages, apart so that adding a stage or a seed shifts no other.
fn stage_seed(seed: u64, stage: &str, k: usize) -> u64 {
    let h = stage.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3));
    (seed ^ h).wrapping_add((k as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15))
}

fn run_method(
    study: &ControlStudy,
    method: ControlMethod,
    k: usize,
    seed: u64,
    episodes: &[ControlEpisode],
    demos: &Demonstrations,
) -> Result<MethodRun> {
    let start = Instant::now();
    let s = stage_seed(seed, method.label(), k);
    if method == ControlMethod::MlPtr {
        let model = study.ml_ptr.fit(demos, &mut rng_from_seed(s)).context("ML-PTR reward learning")?;
        let probe = if study.task == ControlTask::Pendulum { Some(pendulum_probe(&model)?) } else { None };
        let dead_head = model.is_dead_relu_head(demos.stacked_obs().view());
        let reward = PolicyReward::Learned { model: &model, obs_shape: model.obs_shape() };
        let t = train_policy(study.task, reward, &study.ml_ptr_policy, s, study.test_episodes, &mut Silent)?;
        let (mean, std) = t.test_mean_std();
        return Ok(MethodRun {
            method: Some(method),
            seed: k,
            mean,
            std,
            curve: learning_curve(&t.log),
            seconds: start.elapsed().as_secs_f64(),
            probe,
            dead_head,
        });
    }
    let envs = envs(study.task, study.agent.n_envs)?;
    let (dim, space): (usize, ActionSpace) = (envs[0].obs_dim(), envs[0].action_space());
    let mut ppo = Ppo::new(study.agent.clone(), dim, space.clone(), s)?;
    let kind = if method == ControlMethod::Gail { AdversarialKind::Gail } else { AdversarialKind::Airl };
    let mut trainer =
        AdversarialTrainer::new(study.adversarial.clone(), kind, dim, space, episodes, study.agent.gamma, s)?;
    let log = trainer.train(&mut ppo, envs, &mut Silent)?.0;
    let mut env = study.task.make_env()?;
    let (mean, std) = ppo.evaluate(env.as_mut(), study.test_episodes, stage_seed(seed, "test", k))?;
    Ok(MethodRun {
        method: Some(method),
        seed: k,
        mean,
        std,
        curve: learning_curve(&log),
        seconds: start.elapsed().as_secs_f64(),
        probe: None,
        dead_head: false,
    })
}

/// Runs the study; `say` gets one line per stage.
pub fn run_control(study: &ControlStudy, seed: u64, say: &(dyn Fn(&str) + Sync)) -> Result<ControlResults> {
    run_control_with(study, seed, None, say)
}

/// [`run_control`] with a given expert (e.g. the `expert/` of an earlier run: the same
/// demonstrations for a study that changes only what follows them) instead of training one.
pub fn run_control_with(
    study: &ControlStudy,
    seed: u64,
    expert: Option<Ppo>,
    say: &(dyn Fn(&str) + Sync),
) -> Result<ControlResults> {
    study.validate()?;
    let start = Instant::now();
    let given_expert = expert.is_some();
    let (expert, log) = match expert {
        Some(e) => {
            let env = study.task.make_env()?;
            if e.obs_dim() != env.obs_dim() || e.action_space() != &env.action_space() {
                bail!("the given expert was not trained on {}", study.task.gym_id());
            }
            say("using the given expert");
            (e, LearnLog { episodes: Vec::new(), updates: Vec::new(), timesteps: 0, stopped_early: false })
        }
        None => {
            say(&format!(
                "training the PPO expert on {} for {} steps",
                study.task.gym_id(),
                study.expert.total_timesteps
            ));
            train_expert(study, stage_seed(seed, "expert", 0))?
        }
    };
    let mut env = study.task.make_env()?;
    let (mean, std) = expert.evaluate(env.as_mut(), study.test_episodes, stage_seed(seed, "test", 0))?;
    let expert_run = MethodRun {
        method: None,
        seed: 0,
        mean,
        std,
        curve: learning_curve(&log),
        seconds: start.elapsed().as_secs_f64(),
        probe: None,
        dead_head: false,
    };
    say(&format!("expert: {mean:.1} ± {std:.1} over {} test episodes", study.test_episodes));
    let episodes = record_demos(study, &expert, study.demos, stage_seed(seed, "demos", 0))?;
    let demos = to_demonstrations(&episodes)?;
    let transitions: usize = episodes.iter().map(ControlEpisode::len).sum();
    let adversarial = study.methods.iter().any(|m| *m != ControlMethod::MlPtr);
    if adversarial && transitions < study.adversarial.demo_batch_size {
        bail!(
            "the {} demonstrations hold {transitions} transitions, fewer than GAIL/AIRL's demo_batch_size {} (record more demonstrations or lower [adversarial] demo_batch_size)",
            episodes.len(),
            study.adversarial.demo_batch_size
        );
    }
    let mean_demo = episodes.iter().map(ControlEpisode::total_reward).sum::<f64>() / episodes.len() as f64;
    say(&format!("{} demonstrations, mean return {mean_demo:.1}", episodes.len()));
    let jobs: Vec<(ControlMethod, usize)> =
        study.methods.iter().flat_map(|&m| (0..study.seeds).map(move |k| (m, k))).collect();
    let runs = jobs
        .par_iter()
        .map(|&(m, k)| {
            let r = run_method(study, m, k, seed, &episodes, &demos).with_context(|| format!("{} seed {k}", m.label()));
            if let Ok(r) = &r {
                let probe = r.probe.as_ref().map_or(String::new(), |p| {
                    format!(
                        "; reward upright {:.2}, spinning {:.2}, margin {:+.2}",
                        p.upright_still,
                        p.spin,
                        p.balance_margin()
                    )
                });
                let dead = if r.dead_head { "; the relu-norm head died: the reward is constant" } else { "" };
                say(&format!("{} seed {k}: {:.1} ± {:.1} ({:.0} s){probe}{dead}", m.label(), r.mean, r.std, r.seconds));
            }
            r
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(ControlResults { expert: expert_run, episodes, runs, expert_policy: std::sync::Arc::new(expert), given_expert })
}
