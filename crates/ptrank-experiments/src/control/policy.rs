//! PPO on a reward of a control task: the env's true reward, or any reward model of states
//! (`ptrank fit` on state vectors). `ptrank train-policy` and the ML-PTR runs of
//! `reproduce control` both train through [`train_policy`], and `ptrank evaluate-policy` and
//! both test through [`test_policy`].
//!
//! A policy folder ([`write_policy_dir`]) holds `policy/` (the PPO checkpoint), `curves.csv` +
//! `curves.png` (learned and true return against env steps), `config.toml` (the settings and the
//! run) and `test_returns.csv` (one row per deterministic test episode on the true reward).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use ptrank_core::io::write_dir_atomically;
use ptrank_core::{Observer, RewardModel};
use ptrank_rl::ppo::{LearnLog, NormalizedReward, Ppo, PpoConfig, RewardTiming, StateReward};
use serde::{Deserialize, Serialize};

use super::ControlTask;
use crate::plot::{Series, line_plot};

/// How a learned reward's values reach PPO.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RewardOutput {
    /// The model's reward as it is (with `[mlp] output = "relu-norm"` that is already
    /// standardised, by statistics frozen when the reward was trained: the authors' variant).
    Raw,
    /// Standardised by the running mean and variance of the rewards given to PPO so far,
    /// updated on PPO's own rollouts (imitation's `NormalizedRewardNet`; not what the PTR
    /// authors ran).
    Normalized,
}

/// PPO's settings for a learned reward and how the reward is given to it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicyConfig {
    /// PPO (keys left out take [`PolicyConfig::author_ppo`]'s values, not SB3's defaults).
    #[serde(deserialize_with = "ppo_section")]
    pub ppo: PpoConfig,
    /// Which state of a transition the reward scores: `"s_t"` (the state the action was chosen
    /// in, as imitation's reward wrapper and the authors did) or `"s_next"`.
    pub reward_timing: RewardTiming,
    /// The model's values as they are, or standardised by running statistics on PPO's rollouts.
    pub reward_output: RewardOutput,
}

impl PolicyConfig {
    /// The PTR authors' PPO for a learned reward (PTR_RL, behind Table 3): SB3's `PPO("MlpPolicy")`
    /// with `ent_coef = 0.001`, `batch_size = 1024`, `learning_rate = 1e-4`, no observation
    /// normalisation, 500 000 steps.
    pub fn author_ppo() -> PpoConfig {
        PpoConfig {
            total_timesteps: 500_000,
            ent_coef: 0.001,
            batch_size: 1024,
            learning_rate: 1e-4,
            normalize_obs: false,
            ..PpoConfig::default()
        }
    }

    /// The default for `task`: the authors' recipe ([`Default`]), with Pendulum's PPO at the
    /// learning rate and minibatch the authors' training script names for it ("Pendulum - lr =
    /// 5e-4 batch_size = 4-96": 5e-4 and SB3's 64). With the generic 1e-4 and 1024, PPO does not
    /// learn Pendulum in 500 000 steps even on the true reward (ours −1166, Stable-Baselines3's
    /// −1127: docs/RESULTS.md).
    pub fn for_task(task: ControlTask) -> Self {
        let mut c = Self::default();
        if task == ControlTask::Pendulum {
            c.ppo.learning_rate = 5e-4;
            c.ppo.batch_size = 64;
        }
        c
    }

    /// Reads a config whose missing keys (at the top and in `[ppo]`) take `base`'s values.
    pub fn over(base: &Self, given: toml::Table) -> Result<Self> {
        let mut merged = toml::Table::try_from(base)?;
        for (key, value) in given {
            match (merged.get_mut(&key), value) {
                (Some(toml::Value::Table(have)), toml::Value::Table(more)) => have.extend(more),
                (_, value) => {
                    merged.insert(key, value);
                }
            }
        }
        let config: Self =
            toml::Value::Table(merged).try_into().map_err(|e: toml::de::Error| anyhow::anyhow!("{}", e.message()))?;
        config.validate()?;
        Ok(config)
    }

    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        self.ppo.validate().context("[ppo]")?;
        Ok(())
    }
}

impl Default for PolicyConfig {
    /// The authors' recipe: [`PolicyConfig::author_ppo`], `r_t = R(s_t)`, the model's values as
    /// they are.
    fn default() -> Self {
        Self { ppo: Self::author_ppo(), reward_timing: RewardTiming::State, reward_output: RewardOutput::Raw }
    }
}

fn ppo_section<'de, D: serde::Deserializer<'de>>(d: D) -> Result<PpoConfig, D::Error> {
    ptrank_learn::neural::section_over(d, PolicyConfig::author_ppo())
}

/// What PPO trains on.
#[derive(Clone, Copy)]
pub enum PolicyReward<'a> {
    /// The env's own reward.
    True,
    /// A reward model of the env's observations, fitted on observations of `obs_shape`.
    Learned {
        /// The model.
        model: &'a dyn RewardModel,
        /// The observation shape it was fitted on.
        obs_shape: &'a [usize],
    },
}

impl std::fmt::Debug for PolicyReward<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PolicyReward::True => f.write_str("True"),
            PolicyReward::Learned { obs_shape, .. } => write!(f, "Learned {{ obs_shape: {obs_shape:?} }}"),
        }
    }
}

/// Refuses a reward model whose observations are not the task's: `what` names the model in
/// the error.
pub fn check_fits(task: ControlTask, obs_shape: &[usize], what: &str) -> Result<()> {
    let dim = task.make_env()?.obs_dim();
    if obs_shape != [dim] {
        bail!(
            "{what} was fitted on observations of shape {obs_shape:?}, but {} observations are vectors of {dim} (shape [{dim}])",
            task.gym_id()
        );
    }
    Ok(())
}

/// A trained policy and what training did.
pub struct TrainedPolicy {
    /// The agent.
    pub ppo: Ppo,
    /// Every episode and update.
    pub log: LearnLog,
    /// True return of each deterministic test episode.
    pub test_returns: Vec<f64>,
    /// Wall time of training and testing.
    pub seconds: f64,
}

impl TrainedPolicy {
    /// Mean and population std of the test returns.
    pub fn test_mean_std(&self) -> (f64, f64) {
        mean_std(&self.test_returns)
    }
}

/// Mean and population standard deviation.
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    (mean, (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt())
}

/// The seed of the test episodes of a policy trained or evaluated with `seed`.
pub fn test_seed(seed: u64) -> u64 {
    super::stage_seed(seed, "test", 0)
}

/// Trains PPO (weights and draws from `seed`) on `reward` in `task`, then runs
/// `test_episodes` deterministic test episodes on the true reward ([`test_policy`]).
pub fn train_policy(
    task: ControlTask,
    reward: PolicyReward<'_>,
    config: &PolicyConfig,
    seed: u64,
    test_episodes: usize,
    observer: &mut dyn Observer,
) -> Result<TrainedPolicy> {
    config.validate()?;
    if test_episodes == 0 {
        bail!("the number of test episodes must be at least 1");
    }
    if let PolicyReward::Learned { obs_shape, .. } = reward {
        check_fits(task, obs_shape, "the reward model")?;
    }
    let start = Instant::now();
    let envs = (0..config.ppo.n_envs).map(|_| task.make_env()).collect::<Result<Vec<_>>>()?;
    let mut ppo = Ppo::new(config.ppo.clone(), envs[0].obs_dim(), envs[0].action_space(), seed)?;
    let log = match reward {
        PolicyReward::True => ppo.learn_with(envs, None, observer)?,
        PolicyReward::Learned { model, .. } => match config.reward_output {
            RewardOutput::Raw => {
                ppo.learn_with(envs, Some(&mut StateReward::new(model, config.reward_timing)), observer)?
            }
            RewardOutput::Normalized => {
                ppo.learn_with(envs, Some(&mut NormalizedReward::new(model, config.reward_timing)), observer)?
            }
        },
    };
    let test_returns = test_policy(&ppo, task, test_episodes, seed)?;
    Ok(TrainedPolicy { ppo, log, test_returns, seconds: start.elapsed().as_secs_f64() })
}

/// True returns of `episodes` deterministic episodes of `ppo` on `task`, start states drawn
/// from [`test_seed`]`(seed)`. The agent must have been made for the task's spaces.
pub fn test_policy(ppo: &Ppo, task: ControlTask, episodes: usize, seed: u64) -> Result<Vec<f64>> {
    let mut env = task.make_env()?;
    if env.obs_dim() != ppo.obs_dim() || &env.action_space() != ppo.action_space() {
        bail!(
            "the policy acts on observations of length {} with actions {:?}; {} has {} and {:?}",
            ppo.obs_dim(),
            ppo.action_space(),
            task.gym_id(),
            env.obs_dim(),
            env.action_space()
        );
    }
    Ok(ppo.test_returns(env.as_mut(), episodes, test_seed(seed))?)
}

/// `(env steps, mean over the last 10 finished training episodes)` of `value` after each
/// rollout.
pub fn curve_of(log: &LearnLog, value: impl Fn(&ptrank_rl::ppo::EpisodeLog) -> Option<f64>) -> Vec<(u64, f64)> {
    let mut out = Vec::with_capacity(log.updates.len());
    let mut k = 0;
    for u in &log.updates {
        while k < log.episodes.len() && log.episodes[k].timestep <= u.timestep {
            k += 1;
        }
        let recent: Vec<f64> = log.episodes[k.saturating_sub(10)..k].iter().filter_map(&value).collect();
        if !recent.is_empty() {
            out.push((u.timestep, recent.iter().sum::<f64>() / recent.len() as f64));
        }
    }
    out
}

/// What a policy folder's `config.toml` records besides the settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyRunInfo {
    /// The task's command-line name.
    pub env: String,
    /// `"true"`, or the reward model folder.
    pub reward: String,
    /// The seed.
    pub seed: u64,
    /// Test episodes.
    pub episodes: usize,
}

/// A policy folder's `config.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyFile {
    /// The run.
    pub run: PolicyRunInfo,
    /// The settings.
    pub policy: PolicyConfig,
}

/// The PPO checkpoint inside a policy folder.
pub const POLICY_CHECKPOINT: &str = "policy";

/// Writes a policy folder at `out`, atomically (see the module docs).
pub fn write_policy_dir(out: &Path, task: ControlTask, file: &PolicyFile, trained: &TrainedPolicy) -> Result<()> {
    let mut record = toml::Table::try_from(file).context("cannot serialise the policy config")?;
    if file.run.reward == "true"
        && let Some(toml::Value::Table(policy)) = record.get_mut("policy")
    {
        // Only what applied: the reward settings do not on the true reward.
        policy.remove("reward_timing");
        policy.remove("reward_output");
    }
    let config = toml::to_string(&record).context("cannot serialise the policy config")?;
    let true_curve = curve_of(&trained.log, |e| Some(e.true_return));
    let learned_curve = curve_of(&trained.log, |e| e.learned_return);
    write_dir_atomically(out, |tmp| {
        let put = |name: &str, text: String| {
            std::fs::write(tmp.join(name), text).map_err(|e| ptrank_core::Error::io(&tmp.join(name), e))
        };
        trained.ppo.save(&tmp.join(POLICY_CHECKPOINT))?;
        put("config.toml", format!("# ptrank train-policy\n{config}"))?;
        let mut csv = String::from("episode,true_return\n");
        for (i, r) in trained.test_returns.iter().enumerate() {
            let _ = writeln!(csv, "{i},{r}");
        }
        put("test_returns.csv", csv)?;
        let mut curves = String::from("timestep,true_return_last10,learned_return_last10\n");
        for (i, (t, v)) in true_curve.iter().enumerate() {
            let learned = learned_curve.get(i).filter(|(lt, _)| lt == t).map_or(String::new(), |(_, l)| l.to_string());
            let _ = writeln!(curves, "{t},{v},{learned}");
        }
        put("curves.csv", curves)?;
        let mut series = vec![Series {
            name: "true return".into(),
            points: true_curve.iter().map(|&(t, v)| (t as f64, v)).collect(),
        }];
        if !learned_curve.is_empty() {
            series.push(Series {
                name: "learned return".into(),
                points: learned_curve.iter().map(|&(t, v)| (t as f64, v)).collect(),
            });
        }
        if series.iter().any(|s| !s.points.is_empty()) {
            line_plot(
                &tmp.join("curves.png"),
                &format!(
                    "{}: PPO on the {} reward",
                    task.gym_id(),
                    if file.run.reward == "true" { "true" } else { "learned" }
                ),
                "env steps",
                "mean return (last 10 episodes)",
                &series,
            )
            .map_err(|e| ptrank_core::Error::InvalidData(format!("figure: {e}")))?;
        }
        Ok(())
    })?;
    Ok(())
}

/// The PPO checkpoint of a policy folder written by [`write_policy_dir`], or `dir` itself when it
/// is a checkpoint (`simulate demos --save-expert`), with the folder's run record if it has one.
pub fn load_policy(dir: &Path) -> Result<(Ppo, Option<PolicyFile>)> {
    let inner = dir.join(POLICY_CHECKPOINT);
    let (ckpt, config): (PathBuf, Option<PathBuf>) =
        if inner.is_dir() { (inner, Some(dir.join("config.toml"))) } else { (dir.to_path_buf(), None) };
    if !dir.exists() {
        bail!("{}: no such policy folder", dir.display());
    }
    let ppo = Ppo::load(&ckpt).with_context(|| format!("{}: cannot load the policy", dir.display()))?;
    let file = match config {
        Some(p) => {
            let text = std::fs::read_to_string(&p).with_context(|| format!("{}: cannot read", p.display()))?;
            let f: PolicyFile = toml::from_str(&text).map_err(|e| {
                anyhow::anyhow!("{}: not a policy config: {}", p.display(), e.message().replace('\n', " "))
            })?;
            Some(f)
        }
        None => None,
    };
    Ok((ppo, file))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_partial_config_keeps_the_tasks_defaults_for_what_it_leaves_out() {
        let base = PolicyConfig::for_task(ControlTask::Pendulum);
        let given: toml::Table =
            toml::from_str("reward_output = \"normalized\"\n[ppo]\ntotal_timesteps = 4096\n").unwrap();
        let c = PolicyConfig::over(&base, given).unwrap();
        assert_eq!(c.ppo.total_timesteps, 4096);
        assert_eq!((c.ppo.learning_rate, c.ppo.batch_size, c.ppo.ent_coef), (5e-4, 64, 0.001));
        assert!(!c.ppo.normalize_obs);
        assert_eq!((c.reward_output, c.reward_timing), (RewardOutput::Normalized, RewardTiming::State));
        // Acrobot keeps the authors' generic PPO.
        let a = PolicyConfig::for_task(ControlTask::Acrobot);
        assert_eq!((a.ppo.learning_rate, a.ppo.batch_size), (1e-4, 1024));
        // Unknown keys, at the top or in [ppo], and invalid values are refused.
        for bad in ["reward_timng = \"s_t\"", "[ppo]\nlearning_rat = 1.0", "[ppo]\nbatch_size = 0"] {
            assert!(PolicyConfig::over(&base, toml::from_str(bad).unwrap()).is_err(), "{bad}");
        }
    }
}
