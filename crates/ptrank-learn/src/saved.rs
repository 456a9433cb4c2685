//! One enum over every saved learner, so `ptrank predict` loads any model folder.

use std::path::Path;

use ndarray::{Array1, ArrayView2};
use ptrank_core::{Error, Result, RewardModel, UncertainReward};

use crate::baseline_files::{
    D_REX, GP_LTR, GP_ME_IRL, T_REX, gp_ltr_from_files, gp_ltr_to_files, gp_me_irl_from_files, gp_me_irl_to_files,
    trex_from_files, trex_to_files,
};
use crate::gp_ptr::{self, GpPtr};
use crate::latent::{DEEP_ME_VAE, GP_ME_VAE, GP_PTR_VAE, LTR_VAE, LatentKind, LatentModel, SERVO_VAE, TREX_VAE};
use crate::model_file::{read_model, write_model};
use crate::neural::{ML_PTR, ML_PTR_VAE, NeuralModel, VAE};
use crate::{GpLtr, GpMeIrl, GpMeIrlConfig, Trex};

/// A model loaded from (or bound for) a model folder.
// A handful of these exist per process; boxing the large variant would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum SavedModel {
    /// GP-PTR.
    GpPtr(GpPtr),
    /// GP-LTR, with the observation shape it was fitted on.
    GpLtr(GpLtr, Vec<usize>),
    /// GP-ME-IRL, with its configuration and observation shape.
    GpMeIrl(GpMeIrl, GpMeIrlConfig, Vec<usize>),
    /// T-REX or D-REX (the learner name), with its configuration as JSON.
    Trex(Trex, &'static str, serde_json::Value),
    /// ML-PTR, ML-PTR-VAE or a VAE.
    Neural(NeuralModel),
    /// GP-PTR-VAE*, LTR-VAE*, T-REX-VAE* or Servo-VAE*.
    Latent(LatentModel),
}

const KNOWN: [&str; 14] = [
    gp_ptr::LEARNER,
    GP_LTR,
    GP_ME_IRL,
    T_REX,
    D_REX,
    ML_PTR,
    ML_PTR_VAE,
    VAE,
    GP_PTR_VAE,
    LTR_VAE,
    TREX_VAE,
    SERVO_VAE,
    GP_ME_VAE,
    DEEP_ME_VAE,
];

impl SavedModel {
    /// Loads and checks a model folder.
    pub fn load(dir: &Path) -> Result<Self> {
        let (manifest, store) = read_model(dir)?;
        let shape = manifest.obs_shape.clone();
        match manifest.learner.as_str() {
            gp_ptr::LEARNER => Ok(SavedModel::GpPtr(GpPtr::from_files(&manifest, store, dir)?)),
            GP_LTR => Ok(SavedModel::GpLtr(gp_ltr_from_files(&manifest, store, dir)?, shape)),
            GP_ME_IRL => {
                let config: GpMeIrlConfig = serde_json::from_value(manifest.config.clone()).map_err(|e| {
                    Error::format(&dir.join(crate::model_file::MANIFEST), format!("invalid configuration ({e})"))
                })?;
                Ok(SavedModel::GpMeIrl(gp_me_irl_from_files(&manifest, store, dir)?, config, shape))
            }
            name @ (T_REX | D_REX) => {
                let learner = if name == T_REX { T_REX } else { D_REX };
                let config = manifest.config.clone();
                Ok(SavedModel::Trex(trex_from_files(&manifest, store, dir)?, learner, config))
            }
            ML_PTR => Ok(SavedModel::Neural(NeuralModel::from_files(ML_PTR, &manifest, store, dir)?)),
            ML_PTR_VAE => Ok(SavedModel::Neural(NeuralModel::from_files(ML_PTR_VAE, &manifest, store, dir)?)),
            VAE => Ok(SavedModel::Neural(NeuralModel::from_files(VAE, &manifest, store, dir)?)),
            GP_PTR_VAE => Ok(SavedModel::Latent(LatentModel::from_files(LatentKind::GpPtr, &manifest, store, dir)?)),
            LTR_VAE => Ok(SavedModel::Latent(LatentModel::from_files(LatentKind::Ltr, &manifest, store, dir)?)),
            TREX_VAE => Ok(SavedModel::Latent(LatentModel::from_files(LatentKind::Trex, &manifest, store, dir)?)),
            SERVO_VAE => Ok(SavedModel::Latent(LatentModel::from_files(LatentKind::Servo, &manifest, store, dir)?)),
            GP_ME_VAE => Ok(SavedModel::Latent(LatentModel::from_files(LatentKind::GpMe, &manifest, store, dir)?)),
            DEEP_ME_VAE => Ok(SavedModel::Latent(LatentModel::from_files(LatentKind::DeepMe, &manifest, store, dir)?)),
            other => Err(Error::format(
                &dir.join(crate::model_file::MANIFEST),
                format!("unknown learner `{other}` (this build knows: {})", KNOWN.join(", ")),
            )),
        }
    }

    /// Writes the model folder atomically.
    pub fn save(&self, dir: &Path, seed: Option<u64>) -> Result<()> {
        self.save_with(dir, seed, &[])
    }

    /// Writes the model folder atomically, with extra text files beside the model.
    pub fn save_with(&self, dir: &Path, seed: Option<u64>, extras: &[(&str, String)]) -> Result<()> {
        let (manifest, store) = match self {
            SavedModel::GpPtr(m) => m.to_files(seed)?,
            SavedModel::GpLtr(m, shape) => gp_ltr_to_files(m, seed, shape)?,
            SavedModel::GpMeIrl(m, c, shape) => gp_me_irl_to_files(m, c, seed, shape)?,
            SavedModel::Trex(m, learner, c) => trex_to_files(learner, m, c, seed)?,
            SavedModel::Neural(m) => m.to_files(seed)?,
            SavedModel::Latent(m) => m.to_files(seed)?,
        };
        write_model(dir, manifest, &store, extras)
    }

    /// Shape of one observation the model expects.
    pub fn obs_shape(&self) -> &[usize] {
        match self {
            SavedModel::GpPtr(m) => m.obs_shape(),
            SavedModel::GpLtr(_, s) | SavedModel::GpMeIrl(_, _, s) => s,
            SavedModel::Trex(m, _, _) => m.obs_shape(),
            SavedModel::Neural(m) => m.obs_shape(),
            SavedModel::Latent(m) => m.obs_shape(),
        }
    }

    /// Learner name.
    pub fn learner(&self) -> &'static str {
        match self {
            SavedModel::GpPtr(_) => gp_ptr::LEARNER,
            SavedModel::GpLtr(..) => GP_LTR,
            SavedModel::GpMeIrl(..) => GP_ME_IRL,
            SavedModel::Trex(_, l, _) => l,
            SavedModel::Neural(m) => m.learner(),
            SavedModel::Latent(m) => m.learner(),
        }
    }
}

impl RewardModel for SavedModel {
    fn reward_batch(&self, x: ArrayView2<'_, f32>) -> Result<Array1<f64>> {
        match self {
            SavedModel::GpPtr(m) => m.reward_batch(x),
            SavedModel::GpLtr(m, _) => m.reward_batch(x),
            SavedModel::GpMeIrl(m, _, _) => m.reward_batch(x),
            SavedModel::Trex(m, _, _) => m.reward_batch(x),
            SavedModel::Neural(m) => m.reward_batch(x),
            SavedModel::Latent(m) => m.reward_batch(x),
        }
    }
}

impl UncertainReward for SavedModel {
    /// GP models give their predictive variance; the networks and GP-ME-IRL's posterior-mean
    /// reward are deterministic, with variance 0.
    fn reward_moments(&self, x: ArrayView2<'_, f32>) -> Result<(Array1<f64>, Array1<f64>)> {
        match self {
            SavedModel::GpPtr(m) => m.reward_moments(x),
            SavedModel::GpLtr(m, _) => m.reward_moments(x),
            SavedModel::Latent(m) => m.reward_moments(x),
            other => {
                let r = other.reward_batch(x)?;
                let zeros = Array1::zeros(r.len());
                Ok((r, zeros))
            }
        }
    }
}
