//! Checkpoints: a folder with the nets (`policy.bpk`), Adam's state (`optimizer.bpk`) and
//! `ppo.json` (settings, spaces, seed, step counters, normaliser statistics), replaced
//! atomically. A loaded agent acts as the saved one did and, given the same envs, trains on
//! exactly as it would have.

use std::path::Path;

use burn::module::Module;
use burn::tensor::Device;
use ptrank_core::io::write_dir_atomically;
use ptrank_core::{Error, PTRANK_VERSION, Result};
use ptrank_nn::params;
use serde::{Deserialize, Serialize};

use super::{Normalizer, Ppo, PpoConfig, build_net, optimizer};
use ptrank_envs::control::ActionSpace;

const NET_FILE: &str = "policy.bpk";
const OPTIMIZER_FILE: &str = "optimizer.bpk";
const STATE_FILE: &str = "ppo.json";
/// The `kind` written into `ppo.json`, so another folder is refused by name.
const KIND: &str = "ptrank-ppo";

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct State {
    kind: String,
    ptrank_version: String,
    config: PpoConfig,
    obs_dim: usize,
    action_space: ActionSpace,
    seed: u64,
    num_timesteps: u64,
    rollouts: u64,
    learn_calls: u64,
    normalizer: Normalizer,
}

fn write_error(file: &str, e: impl std::fmt::Display) -> Error {
    Error::InvalidData(format!("cannot write {file}: {e}"))
}

impl Ppo {
    /// Writes the agent to the folder `dir` (replaced atomically).
    pub fn save(&self, dir: &Path) -> Result<()> {
        let state = State {
            kind: KIND.into(),
            ptrank_version: PTRANK_VERSION.into(),
            config: self.config.clone(),
            obs_dim: self.obs_dim,
            action_space: self.action_space.clone(),
            seed: self.seed,
            num_timesteps: self.num_timesteps,
            rollouts: self.rollouts,
            learn_calls: self.learn_calls,
            normalizer: self.normalizer.clone(),
        };
        let json = serde_json::to_string_pretty(&state).map_err(|e| write_error(STATE_FILE, e))?;
        write_dir_atomically(dir, |tmp| {
            self.policy.clone().save_file(tmp.join(NET_FILE)).map_err(|e| write_error(NET_FILE, e))?;
            self.optim.save(tmp.join(OPTIMIZER_FILE)).map_err(|e| write_error(OPTIMIZER_FILE, e))?;
            let path = tmp.join(STATE_FILE);
            std::fs::write(&path, json).map_err(|e| Error::io(&path, e))
        })
    }

    /// Reads an agent written by [`Ppo::save`].
    pub fn load(dir: &Path) -> Result<Self> {
        let spath = dir.join(STATE_FILE);
        let text = std::fs::read_to_string(&spath).map_err(|e| Error::io(&spath, e))?;
        let state: State = serde_json::from_str(&text)
            .map_err(|e| Error::format(&spath, format!("not a ptrank PPO checkpoint ({e})")))?;
        if state.kind != KIND {
            return Err(Error::format(&spath, format!("holds a `{}`, not a PPO agent", state.kind)));
        }
        state.config.validate().map_err(|e| Error::format(&spath, e.to_string()))?;
        state.action_space.validate().map_err(|e| Error::format(&spath, e.to_string()))?;
        let dims_ok =
            state.normalizer.obs.as_ref().is_none_or(|o| o.mean.len() == state.obs_dim && o.var.len() == state.obs_dim)
                && state.normalizer.returns.as_ref().is_none_or(|r| r.mean.len() == 1 && r.var.len() == 1);
        if state.obs_dim == 0 || !dims_ok {
            return Err(Error::format(&spath, "the normaliser's statistics do not fit the observations"));
        }
        let device = Device::flex().autodiff();
        // Any seed: every weight is replaced by the file's.
        let blank =
            params::seeded(state.seed, &device, |d| build_net(&state.config, state.obs_dim, &state.action_space, d));
        let npath = dir.join(NET_FILE);
        let net =
            blank.try_load_file(&npath).map_err(|e| Error::format(&npath, format!("cannot read the policy ({e})")))?;
        let opath = dir.join(OPTIMIZER_FILE);
        let optim = optimizer(&state.config)
            .load(&opath)
            .map_err(|e| Error::format(&opath, format!("cannot read the optimiser state ({e})")))?;
        let net = net.train();
        Ok(Self {
            policy: net.valid(),
            net,
            optim,
            normalizer: state.normalizer,
            config: state.config,
            obs_dim: state.obs_dim,
            action_space: state.action_space,
            seed: state.seed,
            device,
            infer_device: Device::flex(),
            num_timesteps: state.num_timesteps,
            rollouts: state.rollouts,
            learn_calls: state.learn_calls,
        })
    }
}
