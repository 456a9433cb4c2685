//! Model folders for the baselines (GP-LTR, GP-ME-IRL, T-REX, D-REX), in the same format as
//! GP-PTR's ([`crate::model_file`]).

use std::path::Path;

use ndarray::{Array1, Array2, ArrayD, Ix1, Ix2};
use ptrank_core::{Error, Result};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::maxent::GpMeIrl;
use crate::mlp::{Dense, Mlp};
use crate::model_file::{ArrayStore, MANIFEST, Manifest, WEIGHTS, manifest};
use crate::trex::{Standardizer, Trex};
use crate::{GpLtr, GpLtrConfig};

/// Learner name of GP-LTR model folders.
pub const GP_LTR: &str = "gp-ltr";
/// Learner name of GP-ME-IRL model folders.
pub const GP_ME_IRL: &str = "gp-me-irl";
/// Learner name of T-REX model folders.
pub const T_REX: &str = "t-rex";
/// Learner name of D-REX model folders (a T-REX network trained on D-REX's rollouts).
pub const D_REX: &str = "d-rex";

fn to_json<T: Serialize>(v: &T) -> Result<serde_json::Value> {
    serde_json::to_value(v).map_err(|e| Error::InvalidData(e.to_string()))
}

fn config_of<T: DeserializeOwned>(m: &Manifest, dir: &Path) -> Result<T> {
    serde_json::from_value(m.config.clone())
        .map_err(|e| Error::format(&dir.join(MANIFEST), format!("invalid {} configuration ({e})", m.learner)))
}

fn mat(a: ArrayD<f64>, path: &Path) -> Result<Array2<f64>> {
    a.into_dimensionality::<Ix2>().map_err(|e| Error::format(path, e.to_string()))
}

fn vec1(a: ArrayD<f64>, path: &Path) -> Result<Array1<f64>> {
    a.into_dimensionality::<Ix1>().map_err(|e| Error::format(path, e.to_string()))
}

fn dim_of(m: &Manifest) -> usize {
    m.obs_shape.iter().product()
}

/// GP-LTR: its distinct training states and targets (loading refits the deterministic GP).
pub fn gp_ltr_to_files(model: &GpLtr, seed: Option<u64>, obs_shape: &[usize]) -> Result<(Manifest, ArrayStore)> {
    let (x, y) = model.training();
    let mut store = ArrayStore::default();
    store.insert("states", x.clone().into_dyn());
    store.insert("targets", y.clone().into_dyn());
    let fit = serde_json::json!({ "unique_states": x.nrows() });
    Ok((manifest(GP_LTR, seed, obs_shape, to_json(model.config())?, fit), store))
}

/// Loads a GP-LTR model folder.
pub fn gp_ltr_from_files(m: &Manifest, mut store: ArrayStore, dir: &Path) -> Result<GpLtr> {
    let w = dir.join(WEIGHTS);
    let config: GpLtrConfig = config_of(m, dir)?;
    let x = mat(store.take("states", &[None, Some(dim_of(m))], &w)?, &w)?;
    let y = vec1(store.take("targets", &[Some(x.nrows())], &w)?, &w)?;
    GpLtr::from_training(config, x, y).map_err(|e| Error::format(&w, e.to_string()))
}

/// GP-ME-IRL: inducing states, mean weights and hyperparameters.
pub fn gp_me_irl_to_files<C: Serialize>(
    model: &GpMeIrl,
    config: &C,
    seed: Option<u64>,
    obs_shape: &[usize],
) -> Result<(Manifest, ArrayStore)> {
    let mut store = ArrayStore::default();
    store.insert("inducing", model.inducing.clone().into_dyn());
    store.insert("weights", model.weights.clone().into_dyn());
    store.insert("hyperparameters", Array1::from(vec![model.lengthscale, model.amplitude]).into_dyn());
    let fit = serde_json::json!({
        "inducing_points": model.inducing.nrows(),
        "lengthscale": model.lengthscale,
        "amplitude": model.amplitude,
        "final_objective": model.trace.last(),
    });
    Ok((manifest(GP_ME_IRL, seed, obs_shape, to_json(config)?, fit), store))
}

/// Loads a GP-ME-IRL model folder.
pub fn gp_me_irl_from_files(m: &Manifest, mut store: ArrayStore, dir: &Path) -> Result<GpMeIrl> {
    let w = dir.join(WEIGHTS);
    let _: crate::GpMeIrlConfig = config_of(m, dir)?;
    let inducing = mat(store.take("inducing", &[None, Some(dim_of(m))], &w)?, &w)?;
    let weights = vec1(store.take("weights", &[Some(inducing.nrows())], &w)?, &w)?;
    let h = vec1(store.take("hyperparameters", &[Some(2)], &w)?, &w)?;
    if !(h[0] > 0.0 && h[1] > 0.0) {
        return Err(Error::format(&w, "hyperparameters must be positive"));
    }
    Ok(GpMeIrl { inducing, weights, lengthscale: h[0], amplitude: h[1], trace: Vec::new() })
}

/// T-REX or D-REX (`learner`): the network layers and the input standardisation.
pub fn trex_to_files<C: Serialize>(
    learner: &str,
    model: &Trex,
    config: &C,
    seed: Option<u64>,
) -> Result<(Manifest, ArrayStore)> {
    let mut store = ArrayStore::default();
    for (k, l) in model.net.layers.iter().enumerate() {
        store.insert(&format!("layer{k}.w"), l.w.clone().into_dyn());
        store.insert(&format!("layer{k}.b"), l.b.clone().into_dyn());
    }
    store.insert("norm.mean", model.norm.mean.clone().into_dyn());
    store.insert("norm.sd", model.norm.sd.clone().into_dyn());
    let fit = serde_json::json!({ "layers": model.net.layers.len(), "final_loss": model.final_loss });
    Ok((manifest(learner, seed, model.obs_shape(), to_json(config)?, fit), store))
}

/// Loads a T-REX or D-REX model folder.
pub fn trex_from_files(m: &Manifest, mut store: ArrayStore, dir: &Path) -> Result<Trex> {
    let w = dir.join(WEIGHTS);
    let layers = m
        .fit
        .get("layers")
        .and_then(serde_json::Value::as_u64)
        .ok_or_else(|| Error::format(&dir.join(MANIFEST), "fit summary lacks the number of layers"))?
        as usize;
    if layers == 0 {
        return Err(Error::format(&dir.join(MANIFEST), "a network needs at least one layer"));
    }
    let dim = dim_of(m);
    let mut net = Vec::with_capacity(layers);
    let mut width = dim;
    for k in 0..layers {
        let wk = mat(store.take(&format!("layer{k}.w"), &[None, Some(width)], &w)?, &w)?;
        let bk = vec1(store.take(&format!("layer{k}.b"), &[Some(wk.nrows())], &w)?, &w)?;
        width = wk.nrows();
        net.push(Dense { w: wk, b: bk });
    }
    if width != 1 {
        return Err(Error::format(&w, format!("the last layer has {width} outputs, a reward has 1")));
    }
    let mean = vec1(store.take("norm.mean", &[Some(dim)], &w)?, &w)?;
    let sd = vec1(store.take("norm.sd", &[Some(dim)], &w)?, &w)?;
    if sd.iter().any(|v| *v <= 0.0) {
        return Err(Error::format(&w, "standardisation scales must be positive"));
    }
    let final_loss = m.fit.get("final_loss").and_then(serde_json::Value::as_f64).unwrap_or(f64::NAN);
    Ok(Trex::from_parts(Mlp { layers: net }, Standardizer { mean, sd }, final_loss, m.obs_shape.clone()))
}
