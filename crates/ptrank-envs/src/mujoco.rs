//! gymnasium's MuJoCo locomotion tasks `Hopper-v5`, `HalfCheetah-v5` and `Ant-v5` (gymnasium
//! 1.4.0, `gymnasium/envs/mujoco/{mujoco_env,hopper_v5,half_cheetah_v5,ant_v5}.py`, each wrapped
//! in `TimeLimit(1000)` by `gym.make`), on MuJoCo 3.17.0 through `mujoco-rs`. Only with the
//! `mujoco` cargo feature; run `scripts/setup-mujoco.sh` first, which fetches `libmujoco.so` and
//! gymnasium's model XMLs into `third_party/mujoco/`.
//!
//! The physics is MuJoCo's own (the same library binary as the `mujoco==3.17.0` wheel), driven
//! exactly as gymnasium's `MujocoEnv` drives it, so a step from a given state gives gymnasium's
//! state and observation to the last bit (rewards to ~1e-16: NumPy sums Ant's 84 contact terms
//! pairwise, this code in order):
//! - **step**: `ctrl ← action` (unclipped; MuJoCo clamps it to the actuators' `ctrlrange`
//!   itself), `frame_skip` calls of `mj_step`, then `mj_rnePostConstraint` (which fills
//!   `cfrc_ext`); the forward velocity is the change of the task's x position over
//!   `dt = timestep · frame_skip`, the control cost `w · Σ aᵢ²` is taken on the unclipped action;
//! - **reset**: `mj_resetData`, then the task's noise around the model's `qpos0` and zero
//!   velocity, written in and `mj_forward`ed (gymnasium's `set_state`);
//! - the episode **terminates** on an unhealthy state (Hopper, Ant; never HalfCheetah) and is
//!   **truncated** after [`MujocoTask::max_episode_steps`] steps (1000, `gym.make`'s
//!   `TimeLimit`); the healthy reward of a step is 0 when that step ends unhealthy.
//!
//! The tasks ([`Hopper`], [`HalfCheetah`], [`Ant`]) hold gymnasium's v5 keyword arguments, their
//! [`Default`]s being `gym.make("…-v5")`; a [`MujocoEpisode`] of a task steps in place like a
//! gymnasium env, with [`MujocoEpisode::set_state`] as `env.unwrapped.set_state(qpos, qvel)`.
//! `tests/mujoco.rs` checks steps and rollouts against gymnasium's, recorded by
//! `bench/fixtures/make_mujoco_fixtures.py`.
//!
//! Two things differ by necessity:
//! - Resets draw their noise from the caller's RNG, so a seed gives other start states than
//!   gymnasium's `reset(seed=…)` (NumPy's PCG64 stream is not reproduced). To follow a recorded
//!   gymnasium episode, start from its recorded state.
//! - Actions are f64. gymnasium's action space is float32, and a float32 action makes NumPy
//!   compute the control cost in float32 (a relative error ~1e-7 of that term); the physics is
//!   the same either way, MuJoCo's `ctrl` being f64.
//!
//! Models are looked for in [`assets_dir`]: the runtime variable `PTRANK_MUJOCO_ASSETS`, else
//! the folder `.cargo/config.toml` compiled in (`third_party/mujoco/assets` of the workspace).
//!
//! ```no_run
//! use ptrank_core::rng_from_seed;
//! use ptrank_envs::mujoco::{Hopper, MujocoEpisode};
//!
//! let mut env = MujocoEpisode::new(Hopper::default())?;
//! let obs = env.reset(&mut rng_from_seed(0));
//! assert_eq!(obs.len(), 11);
//! let step = env.step(&[0.0, 0.0, 0.0])?;
//! assert!(!step.truncated);
//! # Ok::<(), ptrank_core::Error>(())
//! ```

mod ant;
mod half_cheetah;
mod hopper;

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use mujoco_rs::prelude::*;
use ptrank_core::{Error, Result};
use rand::{Rng, RngExt};

pub use ant::Ant;
pub use half_cheetah::HalfCheetah;
pub use hopper::Hopper;

/// The MuJoCo version `mujoco-rs` 7.0.0 binds and `scripts/setup-mujoco.sh` fetches.
pub const MUJOCO_VERSION: &str = "3.17.0";

/// The environment variable naming the folder of the model XMLs at run time.
pub const ASSETS_VAR: &str = "PTRANK_MUJOCO_ASSETS";

/// An episode of Hopper-v5.
pub type HopperEpisode = MujocoEpisode<Hopper>;
/// An episode of HalfCheetah-v5.
pub type HalfCheetahEpisode = MujocoEpisode<HalfCheetah>;
/// An episode of Ant-v5.
pub type AntEpisode = MujocoEpisode<Ant>;

/// The folder of gymnasium's model XMLs: `$PTRANK_MUJOCO_ASSETS` if set, else the one set at build
/// time (`.cargo/config.toml`: the workspace's `third_party/mujoco/assets`), else
/// `third_party/mujoco/assets` relative to the working directory.
pub fn assets_dir() -> PathBuf {
    match std::env::var_os(ASSETS_VAR) {
        Some(dir) if !dir.is_empty() => PathBuf::from(dir),
        _ => PathBuf::from(option_env!("PTRANK_MUJOCO_ASSETS").unwrap_or("third_party/mujoco/assets")),
    }
}

/// Checks the linked library's version and routes MuJoCo's messages to the `log` crate (instead
/// of stderr and a `MUJOCO_LOG.TXT` in the working directory), once per process.
fn init_mujoco() -> Result<()> {
    static INIT: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    INIT.get_or_init(|| {
        let linked = mujoco_rs::mujoco_version();
        if linked != MUJOCO_VERSION {
            return Err(format!(
                "the linked MuJoCo is {linked}, not {MUJOCO_VERSION}; run scripts/setup-mujoco.sh and rebuild"
            ));
        }
        // SAFETY: `install_logging_hook` must not run while another thread uses MuJoCo. Every use
        // of MuJoCo in this crate goes through a `MujocoEnv`, whose only constructor calls this
        // first, and `OnceLock` makes concurrent callers wait until the hook is in place.
        #[allow(unsafe_code)]
        unsafe {
            install_logging_hook()
        };
        Ok(())
    })
    .clone()
    .map_err(Error::InvalidConfig)
}

/// A loaded model and its simulation state: gymnasium's `MujocoEnv` (`model`, `data`,
/// `frame_skip`, `init_qpos`, `init_qvel`, `set_state`, `do_simulation`, `state_vector`).
pub struct MujocoEnv {
    xml: PathBuf,
    model: Arc<MjModel>,
    data: MjData<Arc<MjModel>>,
    frame_skip: usize,
    init_qpos: Vec<f64>,
    init_qvel: Vec<f64>,
}

impl fmt::Debug for MujocoEnv {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("MujocoEnv")
            .field("xml", &self.xml)
            .field("nq", &self.nq())
            .field("nv", &self.nv())
            .field("nu", &self.nu())
            .field("frame_skip", &self.frame_skip)
            .field("qpos", &self.qpos())
            .field("qvel", &self.qvel())
            .finish()
    }
}

impl MujocoEnv {
    /// Loads the model `xml` (MuJoCo's `mj_loadXML`); the data starts reset (`mj_resetData`) and
    /// forwarded. An error names the file and, when it is missing, how to fetch it.
    pub fn load(xml: &Path, frame_skip: usize) -> Result<Self> {
        if frame_skip == 0 {
            return Err(Error::InvalidConfig("frame_skip must be at least 1".into()));
        }
        if !xml.is_file() {
            return Err(Error::format(
                xml,
                format!(
                    "no such model file; run scripts/setup-mujoco.sh (or set {ASSETS_VAR} to a folder with gymnasium's MuJoCo XMLs)"
                ),
            ));
        }
        init_mujoco()?;
        let model = {
            // MuJoCo's XML parser is not documented as thread-safe; loads are rare, so serialise them.
            static LOAD: Mutex<()> = Mutex::new(());
            let _guard = LOAD.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
            MjModel::from_xml(xml)
        }
        .map_err(|e| Error::format(xml, format!("MuJoCo could not load the model: {}", one_line(&format!("{e:?}")))))?;
        let model = Arc::new(model);
        let mut data = MjData::new(model.clone());
        data.reset();
        data.forward();
        // gymnasium takes these right after `MjData(model)`: qpos0 and zeros.
        let init_qpos = data.qpos().to_vec();
        let init_qvel = data.qvel().to_vec();
        Ok(Self { xml: xml.to_path_buf(), model, data, frame_skip, init_qpos, init_qvel })
    }

    /// The model file.
    pub fn xml(&self) -> &Path {
        &self.xml
    }

    /// Number of generalised coordinates, `model.nq`.
    pub fn nq(&self) -> usize {
        self.init_qpos.len()
    }

    /// Number of degrees of freedom, `model.nv`.
    pub fn nv(&self) -> usize {
        self.init_qvel.len()
    }

    /// Number of actuators (the action's length), `model.nu`.
    pub fn nu(&self) -> usize {
        self.model.actuator_ctrlrange().len()
    }

    /// Number of bodies including the world body 0, `model.nbody`.
    pub fn nbody(&self) -> usize {
        self.data.cfrc_ext().len()
    }

    /// Simulation steps per env step.
    pub fn frame_skip(&self) -> usize {
        self.frame_skip
    }

    /// The env's time step, `model.opt.timestep · frame_skip` (gymnasium's `dt`), s.
    pub fn dt(&self) -> f64 {
        self.model.opt().timestep * self.frame_skip as f64
    }

    /// Each actuator's `[low, high]` control range, `model.actuator_ctrlrange`.
    pub fn ctrl_range(&self) -> Vec<[f64; 2]> {
        self.model.actuator_ctrlrange().to_vec()
    }

    /// The positions resets start around, the model's `qpos0`.
    pub fn init_qpos(&self) -> &[f64] {
        &self.init_qpos
    }

    /// The velocities resets start around, zeros.
    pub fn init_qvel(&self) -> &[f64] {
        &self.init_qvel
    }

    /// `data.qpos`.
    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    /// `data.qvel`.
    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    /// `data.xpos[body]`, the body frame's position (as of the last simulation stage that computed
    /// it: after a step, the kinematics of the last `mj_step`'s start, as in gymnasium).
    pub fn xpos(&self, body: usize) -> [f64; 3] {
        self.data.xpos()[body]
    }

    /// `data.cfrc_ext`, one 6-vector per body (torque, force), filled by the step's
    /// `mj_rnePostConstraint`.
    pub fn cfrc_ext(&self) -> &[[f64; 6]] {
        self.data.cfrc_ext()
    }

    /// `qpos ++ qvel`, gymnasium's `state_vector()`.
    pub fn state_vector(&self) -> Vec<f64> {
        let mut s = self.qpos().to_vec();
        s.extend_from_slice(self.qvel());
        s
    }

    /// `mj_resetData`: time, controls, warm start and everything else back to the model's defaults.
    pub fn reset_data(&mut self) {
        self.data.reset();
    }

    /// gymnasium's `set_state`: writes `qpos` and `qvel`, then `mj_forward`. Nothing else (time,
    /// controls, the solver's warm start) changes.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<()> {
        if qpos.len() != self.nq() || qvel.len() != self.nv() {
            return Err(Error::InvalidData(format!(
                "{}: a state needs {} positions and {} velocities, not {} and {}",
                self.xml.display(),
                self.nq(),
                self.nv(),
                qpos.len(),
                qvel.len()
            )));
        }
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        Ok(())
    }

    /// gymnasium's `do_simulation`: `ctrl ← ctrl`, `frame_skip` × `mj_step`, `mj_rnePostConstraint`.
    /// The action must have [`MujocoEnv::nu`] finite values.
    pub fn do_simulation(&mut self, ctrl: &[f64]) -> Result<()> {
        if ctrl.len() != self.nu() || !ctrl.iter().all(|c| c.is_finite()) {
            return Err(Error::InvalidData(format!(
                "{}: an action is {} finite numbers, not {ctrl:?}",
                self.xml.display(),
                self.nu()
            )));
        }
        self.data.ctrl_mut().copy_from_slice(ctrl);
        for _ in 0..self.frame_skip {
            self.data.step();
        }
        self.data.rne_post_constraint();
        Ok(())
    }
}

/// The first line of a (possibly multi-line) message, for one-line errors.
fn one_line(message: &str) -> String {
    message.lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join(" ")
}

/// The parts of a step's reward (gymnasium's `info`): reward = (forward + healthy) − (ctrl_cost +
/// contact_cost), the association gymnasium's `_get_rew` uses.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RewardTerms {
    /// `forward_reward_weight · x velocity` (`info["reward_forward"]`).
    pub forward: f64,
    /// The healthy reward, 0 when the state after the step is unhealthy or the task has none
    /// (`info["reward_survive"]`).
    pub healthy: f64,
    /// `ctrl_cost_weight · Σ aᵢ²` of the unclipped action (`−info["reward_ctrl"]`).
    pub ctrl_cost: f64,
    /// Ant's `contact_cost_weight · Σ clip(cfrc_ext)²`, else 0 (`−info["reward_contact"]`).
    pub contact_cost: f64,
}

impl RewardTerms {
    /// The step's reward.
    pub fn total(&self) -> f64 {
        (self.forward + self.healthy) - (self.ctrl_cost + self.contact_cost)
    }
}

/// `w · Σ aᵢ²`, gymnasium's `control_cost`.
fn control_cost(weight: f64, action: &[f64]) -> f64 {
    weight * action.iter().map(|a| a * a).sum::<f64>()
}

/// `low + (high − low) · U[0, 1)` per element, the formula of NumPy's `uniform`.
fn uniform_around(center: &[f64], scale: f64, rng: &mut dyn Rng) -> Vec<f64> {
    center.iter().map(|c| c + (-scale + (scale - -scale) * rng.random::<f64>())).collect()
}

/// `center + scale · N(0, 1)` per element, gymnasium's velocity noise of HalfCheetah and Ant.
fn normal_around(center: &[f64], scale: f64, rng: &mut dyn Rng) -> Vec<f64> {
    center.iter().map(|c| c + scale * rng.sample::<f64, _>(rand_distr::StandardNormal)).collect()
}

/// What a task adds to the shared [`MujocoEnv`] core: its model, observation, reward and health.
pub trait MujocoTask: Clone + fmt::Debug + Send + Sync + 'static {
    /// gymnasium's id, e.g. `"Hopper-v5"`.
    const ID: &'static str;
    /// The model's file name in [`assets_dir`], e.g. `"hopper.xml"`.
    const XML: &'static str;

    /// Simulation steps per env step.
    fn frame_skip(&self) -> usize;
    /// Steps after which an episode is truncated (`gym.make`'s `TimeLimit`).
    fn max_episode_steps(&self) -> usize;
    /// Length of an observation of `sim`'s model.
    fn obs_dim(&self, sim: &MujocoEnv) -> usize;
    /// A start state `(qpos, qvel)` around [`MujocoEnv::init_qpos`] and
    /// [`MujocoEnv::init_qvel`], drawn from `rng` (gymnasium's `reset_model`); exactly `nq` and
    /// `nv` values ([`MujocoEpisode::reset`] panics otherwise).
    fn reset_state(&self, sim: &MujocoEnv, rng: &mut dyn Rng) -> (Vec<f64>, Vec<f64>);
    /// gymnasium's `_get_obs`.
    fn observation(&self, sim: &MujocoEnv) -> Vec<f64>;
    /// The position whose change over a step is the forward velocity.
    fn x_position(&self, sim: &MujocoEnv) -> f64;
    /// gymnasium's `is_healthy` (always true for a task without one).
    fn is_healthy(&self, sim: &MujocoEnv) -> bool;
    /// Whether an unhealthy state ends the episode.
    fn terminate_when_unhealthy(&self) -> bool;
    /// The reward terms of a step that moved forward at `x_velocity` with `action`, `sim` being
    /// the state after it and `healthy` its health.
    fn reward_terms(&self, sim: &MujocoEnv, x_velocity: f64, healthy: bool, action: &[f64]) -> RewardTerms;
}

/// What one step returns, gymnasium's `(obs, reward, terminated, truncated, info)`.
#[derive(Debug, Clone, PartialEq)]
pub struct MujocoStep {
    /// The observation after the step (f64, as gymnasium's).
    pub observation: Vec<f64>,
    /// The reward, [`RewardTerms::total`] of `terms`.
    pub reward: f64,
    /// The state after the step is unhealthy (and the task terminates on that).
    pub terminated: bool,
    /// The step limit is reached.
    pub truncated: bool,
    /// The forward velocity, `info["x_velocity"]`.
    pub x_velocity: f64,
    /// The reward's parts.
    pub terms: RewardTerms,
}

/// An episode of a MuJoCo task stepped in place, like a gymnasium env inside `gym.make`'s
/// `TimeLimit`. Owns its model and data; `Send`, not `Clone` (load another for another thread).
#[derive(Debug)]
pub struct MujocoEpisode<T: MujocoTask> {
    task: T,
    sim: MujocoEnv,
    elapsed: usize,
}

impl<T: MujocoTask> MujocoEpisode<T> {
    /// An episode of `task` on the model `T::XML` in [`assets_dir`], at the model's default pose
    /// until the first [`MujocoEpisode::reset`].
    pub fn new(task: T) -> Result<Self> {
        Self::from_xml(task, &assets_dir().join(T::XML))
    }

    /// An episode of `task` on the model file `xml`.
    pub fn from_xml(task: T, xml: &Path) -> Result<Self> {
        let sim = MujocoEnv::load(xml, task.frame_skip())?;
        Ok(Self { task, sim, elapsed: 0 })
    }

    /// Starts over from a state drawn from `rng` (gymnasium's `reset`); returns its observation.
    pub fn reset(&mut self, rng: &mut dyn Rng) -> Vec<f64> {
        self.sim.reset_data();
        let (qpos, qvel) = self.task.reset_state(&self.sim, rng);
        // The task draws exactly nq and nv values, so this cannot fail.
        if let Err(e) = self.sim.set_state(&qpos, &qvel) {
            unreachable!("{}: reset_state drew a state of the wrong size: {e}", T::ID);
        }
        self.elapsed = 0;
        self.task.observation(&self.sim)
    }

    /// Applies `action` ([`MujocoEpisode::action_dim`] finite values; values outside the control
    /// range are clamped by MuJoCo, the control cost takes them as they are).
    pub fn step(&mut self, action: &[f64]) -> Result<MujocoStep> {
        let x_before = self.task.x_position(&self.sim);
        self.sim.do_simulation(action)?;
        let x_velocity = (self.task.x_position(&self.sim) - x_before) / self.sim.dt();
        let observation = self.task.observation(&self.sim);
        let healthy = self.task.is_healthy(&self.sim);
        let terms = self.task.reward_terms(&self.sim, x_velocity, healthy, action);
        self.elapsed += 1;
        Ok(MujocoStep {
            observation,
            reward: terms.total(),
            terminated: !healthy && self.task.terminate_when_unhealthy(),
            truncated: self.elapsed >= self.task.max_episode_steps(),
            x_velocity,
            terms,
        })
    }

    /// Moves the episode to `(qpos, qvel)`, gymnasium's `env.unwrapped.set_state`: no reset, the
    /// step count is kept.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<()> {
        self.sim.set_state(qpos, qvel)
    }

    /// The observation of the current state.
    pub fn observation(&self) -> Vec<f64> {
        self.task.observation(&self.sim)
    }

    /// Whether the current state is healthy.
    pub fn is_healthy(&self) -> bool {
        self.task.is_healthy(&self.sim)
    }

    /// `data.qpos`.
    pub fn qpos(&self) -> &[f64] {
        self.sim.qpos()
    }

    /// `data.qvel`.
    pub fn qvel(&self) -> &[f64] {
        self.sim.qvel()
    }

    /// Steps since the last reset.
    pub fn elapsed(&self) -> usize {
        self.elapsed
    }

    /// Length of an observation.
    pub fn obs_dim(&self) -> usize {
        self.task.obs_dim(&self.sim)
    }

    /// Length of an action, the number of actuators.
    pub fn action_dim(&self) -> usize {
        self.sim.nu()
    }

    /// The action bounds `(low, high)`, the actuators' control ranges (gymnasium's action space).
    pub fn action_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        self.sim.ctrl_range().into_iter().map(|[l, h]| (l, h)).unzip()
    }

    /// The task's parameters.
    pub fn task(&self) -> &T {
        &self.task
    }

    /// The simulation core (model, data).
    pub fn sim(&self) -> &MujocoEnv {
        &self.sim
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reward_total_associates_like_gymnasium() {
        let t = RewardTerms { forward: 0.1, healthy: 1.0, ctrl_cost: 0.3, contact_cost: 0.7 };
        assert_eq!(t.total(), (0.1 + 1.0) - (0.3 + 0.7));
        assert_eq!(control_cost(0.5, &[1.0, -2.0]), 2.5);
    }

    #[test]
    fn missing_model_says_how_to_fetch_it() {
        let e = MujocoEnv::load(Path::new("/nonexistent/hopper.xml"), 4).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/hopper.xml") && e.contains("scripts/setup-mujoco.sh"), "{e}");
        assert!(!e.contains('\n'));
    }
}
