//! One enum over every saved learner, so `ptrank predict` loads any model folder.

use std::path::Path;

use ndarray::{Array1, ArrayView2};
use ptrank_core::{Error, Result, RewardModel, UncertainReward};

use crate::gp_ptr::{self, GpPtr};
use crate::model_file::{read_model, write_model};

/// A model loaded from (or bound for) a model folder.
#[derive(Debug, Clone)]
pub enum SavedModel {
    /// GP-PTR.
    GpPtr(GpPtr),
}

impl SavedModel {
    /// Loads and checks a model folder.
    pub fn load(dir: &Path) -> Result<Self> {
        let (manifest, store) = read_model(dir)?;
        match manifest.learner.as_str() {
            gp_ptr::LEARNER => Ok(SavedModel::GpPtr(GpPtr::from_files(&manifest, store, dir)?)),
            other => Err(Error::format(
                &dir.join(crate::model_file::MANIFEST),
                format!("unknown learner `{other}` (this build knows: {})", gp_ptr::LEARNER),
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
        };
        write_model(dir, manifest, &store, extras)
    }

    /// Shape of one observation the model expects.
    pub fn obs_shape(&self) -> &[usize] {
        match self {
            SavedModel::GpPtr(m) => m.obs_shape(),
        }
    }

    /// Learner name.
    pub fn learner(&self) -> &'static str {
        match self {
            SavedModel::GpPtr(_) => gp_ptr::LEARNER,
        }
    }
}

impl RewardModel for SavedModel {
    fn reward_batch(&self, x: ArrayView2<'_, f32>) -> Result<Array1<f64>> {
        match self {
            SavedModel::GpPtr(m) => m.reward_batch(x),
        }
    }
}

impl UncertainReward for SavedModel {
    fn reward_moments(&self, x: ArrayView2<'_, f32>) -> Result<(Array1<f64>, Array1<f64>)> {
        match self {
            SavedModel::GpPtr(m) => m.reward_moments(x),
        }
    }
}
