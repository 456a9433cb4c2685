//! Model folders: `model.json` (manifest) + `weights.safetensors` (arrays).
//!
//! The manifest records the format version, learner, resolved configuration, seed, observation
//! shape, ptrank version, a summary of the fit, and a checksum of the weights file. Loading checks
//! all of it and refuses unknown versions, missing or mismatched arrays and edited files with a
//! message naming the file.

use std::collections::BTreeMap;
use std::path::Path;

use ndarray::{Array1, Array2, ArrayD, Ix1, Ix2, IxDyn};
use ptrank_core::io::write_dir_atomically;
use ptrank_core::{Error, PTRANK_VERSION, Result};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// The manifest's `format` field.
pub const FORMAT: &str = "ptrank-model";
/// The only model-file version this build reads and writes.
pub const FORMAT_VERSION: u32 = 1;
/// Manifest file name.
pub const MANIFEST: &str = "model.json";
/// Arrays file name.
pub const WEIGHTS: &str = "weights.safetensors";

/// The JSON manifest of a model folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always [`FORMAT`].
    pub format: String,
    /// Model-file version.
    pub format_version: u32,
    /// Learner name, e.g. `gp-ptr`.
    pub learner: String,
    /// Version of ptrank that wrote the file.
    pub ptrank_version: String,
    /// Seed of the run, when known.
    pub seed: Option<u64>,
    /// Shape of one observation.
    pub obs_shape: Vec<usize>,
    /// The learner's resolved configuration.
    pub config: serde_json::Value,
    /// A summary of the fit (iterations, ELBO, sizes).
    pub fit: serde_json::Value,
    /// `fnv1a64:<hex>` of the weights file.
    pub weights_checksum: String,
}

/// Named arrays bound for (or read from) a safetensors file: f64 for GP and planning models,
/// f32 for network weights (stored as F32, half the size).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ArrayStore {
    arrays: BTreeMap<String, ArrayD<f64>>,
    arrays32: BTreeMap<String, ArrayD<f32>>,
}

impl ArrayStore {
    /// Adds an array.
    pub fn insert(&mut self, name: &str, a: ArrayD<f64>) {
        self.arrays.insert(name.to_string(), a);
    }

    /// Whether an f64 array of this name is present (for arrays newer versions added).
    pub fn contains(&self, name: &str) -> bool {
        self.arrays.contains_key(name)
    }

    /// Removes an array, unchecked.
    pub fn remove(&mut self, name: &str) -> Option<ArrayD<f64>> {
        self.arrays.remove(name)
    }

    /// Takes an array, checking its shape against `shape` (`None` entries match any length).
    pub fn take(&mut self, name: &str, shape: &[Option<usize>], path: &Path) -> Result<ArrayD<f64>> {
        let a = self.arrays.remove(name).ok_or_else(|| Error::format(path, format!("array `{name}` is missing")))?;
        let ok = a.ndim() == shape.len() && a.shape().iter().zip(shape).all(|(s, want)| want.is_none_or(|w| w == *s));
        if !ok {
            let want: Vec<String> = shape.iter().map(|s| s.map_or("_".into(), |v| v.to_string())).collect();
            return Err(Error::format(
                path,
                format!("array `{name}` has shape {:?}, expected [{}]", a.shape(), want.join(", ")),
            ));
        }
        if a.iter().any(|v| !v.is_finite()) {
            return Err(Error::format(path, format!("array `{name}` holds a non-finite value")));
        }
        Ok(a)
    }

    /// Adds an f32 array (network weights).
    pub fn insert_f32(&mut self, name: &str, a: ArrayD<f32>) {
        self.arrays32.insert(name.to_string(), a);
    }

    /// Takes every f32 array whose name starts with `prefix`, the prefix removed.
    pub fn take_f32_prefixed(&mut self, prefix: &str) -> BTreeMap<String, ArrayD<f32>> {
        let keys: Vec<String> = self.arrays32.keys().filter(|k| k.starts_with(prefix)).cloned().collect();
        keys.into_iter().filter_map(|k| self.arrays32.remove(&k).map(|a| (k[prefix.len()..].to_string(), a))).collect()
    }

    /// Moves every array of `other` in, under `prefix`.
    pub fn absorb(&mut self, prefix: &str, other: ArrayStore) {
        for (k, a) in other.arrays {
            self.arrays.insert(format!("{prefix}{k}"), a);
        }
        for (k, a) in other.arrays32 {
            self.arrays32.insert(format!("{prefix}{k}"), a);
        }
    }

    /// Splits off every array named `prefix…` into a store of its own, the prefix removed.
    pub fn split_off(&mut self, prefix: &str) -> ArrayStore {
        let mut out = ArrayStore::default();
        let keys: Vec<String> = self.arrays.keys().filter(|k| k.starts_with(prefix)).cloned().collect();
        for k in keys {
            if let Some(a) = self.arrays.remove(&k) {
                out.arrays.insert(k[prefix.len()..].to_string(), a);
            }
        }
        out.arrays32 = self.take_f32_prefixed(prefix).into_iter().collect();
        out
    }

    fn to_bytes(&self) -> Result<Vec<u8>> {
        let mut raw: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = self
            .arrays
            .iter()
            .map(|(k, a)| (k.clone(), Dtype::F64, a.shape().to_vec(), a.iter().flat_map(|v| v.to_le_bytes()).collect()))
            .collect();
        raw.extend(self.arrays32.iter().map(|(k, a)| {
            (k.clone(), Dtype::F32, a.shape().to_vec(), a.iter().flat_map(|v| v.to_le_bytes()).collect())
        }));
        let views = raw
            .iter()
            .map(|(k, dtype, shape, bytes)| {
                TensorView::new(*dtype, shape.clone(), bytes)
                    .map(|v| (k.clone(), v))
                    .map_err(|e| Error::InvalidData(format!("cannot build tensor `{k}`: {e}")))
            })
            .collect::<Result<Vec<_>>>()?;
        safetensors::serialize(views, None).map_err(|e| Error::InvalidData(format!("cannot serialise weights: {e}")))
    }

    fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| Error::format(path, format!("not a readable safetensors file ({e})")))?;
        let mut arrays = BTreeMap::new();
        let mut arrays32 = BTreeMap::new();
        for (name, view) in st.tensors() {
            if view.dtype() == Dtype::F32 {
                let values: Vec<f32> =
                    view.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
                if values.iter().any(|v| !v.is_finite()) {
                    return Err(Error::format(path, format!("array `{name}` holds a non-finite value")));
                }
                let a = ArrayD::from_shape_vec(IxDyn(view.shape()), values)
                    .map_err(|e| Error::format(path, format!("array `{name}`: {e}")))?;
                arrays32.insert(name, a);
                continue;
            }
            if view.dtype() != Dtype::F64 {
                return Err(Error::format(
                    path,
                    format!("array `{name}` has dtype {:?}, expected F64 (or F32 for network weights)", view.dtype()),
                ));
            }
            let values: Vec<f64> = view
                .data()
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
                .collect();
            if values.iter().any(|v| !v.is_finite()) {
                return Err(Error::format(path, format!("array `{name}` holds a non-finite value")));
            }
            let a = ArrayD::from_shape_vec(IxDyn(view.shape()), values)
                .map_err(|e| Error::format(path, format!("array `{name}`: {e}")))?;
            if let Some(problem) = out_of_domain(&name, &a) {
                return Err(Error::format(
                    path,
                    format!("array `{name}` {problem}: the file was edited or is corrupt"),
                ));
            }
            arrays.insert(name, a);
        }
        Ok(Self { arrays, arrays32 })
    }
}

impl ArrayStore {
    /// An error naming the first array that holds NaN or ±inf: the fitted `learner` model
    /// diverged, and nothing may be saved or returned as a success.
    pub fn check_finite(&self, learner: &str) -> Result<()> {
        let bad = self.arrays.iter().find(|(_, a)| a.iter().any(|v| !v.is_finite())).map(|(k, _)| k);
        let bad = bad.or_else(|| self.arrays32.iter().find(|(_, a)| a.iter().any(|v| !v.is_finite())).map(|(k, _)| k));
        match bad {
            None => Ok(()),
            Some(name) => Err(Error::Numerical(format!(
                "the fitted {learner} model holds a non-finite value in `{name}`: the fit diverged (try a lower learning rate); nothing was saved"
            ))),
        }
    }
}

/// What is wrong with a stored array whose values have a domain: variances (`*_var`, the
/// diagonal of `*_cov`) are never negative, length scales are positive. A checksum only shows
/// that a file is as written, not that the values make sense.
fn out_of_domain(name: &str, a: &ArrayD<f64>) -> Option<String> {
    if name.ends_with("_var") {
        return a
            .iter()
            .enumerate()
            .find(|(_, v)| **v < 0.0)
            .map(|(i, v)| format!("holds a negative variance ({v} at element {i})"));
    }
    if name.ends_with("_cov") && a.ndim() == 2 {
        if a.shape()[0] != a.shape()[1] {
            return Some(format!("is a covariance of shape {:?}, not square", a.shape()));
        }
        return (0..a.shape()[0])
            .find(|&i| a[[i, i]] < 0.0)
            .map(|i| format!("holds a negative variance ({} on the diagonal, row {})", a[[i, i]], i + 1));
    }
    if name == "lengthscale" {
        return a
            .iter()
            .enumerate()
            .find(|(_, v)| **v <= 0.0)
            .map(|(i, v)| format!("holds a length scale that is not positive ({v} at element {i})"));
    }
    None
}

/// `fnv1a64:<hex>` of the weights: detects edited or truncated files.
fn fnv1a64(bytes: &[u8]) -> String {
    format!("fnv1a64:{:016x}", ptrank_core::io::fnv1a64(bytes))
}

/// Writes a model folder atomically, with optional extra text files (e.g. the resolved
/// `config.toml`).
pub fn write_model(dir: &Path, mut manifest: Manifest, arrays: &ArrayStore, extras: &[(&str, String)]) -> Result<()> {
    // A diverged fit is an error, not a model: nothing is written.
    arrays.check_finite(&manifest.learner)?;
    let bytes = arrays.to_bytes()?;
    manifest.weights_checksum = fnv1a64(&bytes);
    let json = serde_json::to_string_pretty(&manifest)
        .map_err(|e| Error::InvalidData(format!("cannot serialise manifest: {e}")))?;
    write_dir_atomically(dir, |tmp| {
        std::fs::write(tmp.join(WEIGHTS), &bytes).map_err(|e| Error::io(&tmp.join(WEIGHTS), e))?;
        for (name, text) in extras {
            std::fs::write(tmp.join(name), text.as_bytes()).map_err(|e| Error::io(&tmp.join(name), e))?;
        }
        std::fs::write(tmp.join(MANIFEST), json.as_bytes()).map_err(|e| Error::io(&tmp.join(MANIFEST), e))
    })
}

/// A new manifest for `learner` (checksum filled in by [`write_model`]).
pub fn manifest(
    learner: &str,
    seed: Option<u64>,
    obs_shape: &[usize],
    config: serde_json::Value,
    fit: serde_json::Value,
) -> Manifest {
    Manifest {
        format: FORMAT.into(),
        format_version: FORMAT_VERSION,
        learner: learner.into(),
        ptrank_version: PTRANK_VERSION.into(),
        seed,
        obs_shape: obs_shape.to_vec(),
        config,
        fit,
        weights_checksum: String::new(),
    }
}

/// Most values in one observation a model folder may declare (a 16 384 × 16 384 frame).
pub const MAX_OBS_VALUES: usize = 1 << 28;

/// Reads and checks a model folder's manifest and arrays.
pub fn read_model(dir: &Path) -> Result<(Manifest, ArrayStore)> {
    if !dir.is_dir() {
        let why = if dir.exists() {
            "is a file, not a model folder (a model is the folder `ptrank fit --out` writes)"
        } else {
            "no such model folder"
        };
        return Err(Error::format(dir, why));
    }
    let mpath = dir.join(MANIFEST);
    if !mpath.is_file() {
        return Err(Error::format(dir, format!("not a ptrank model folder (no {MANIFEST})")));
    }
    let text = std::fs::read_to_string(&mpath).map_err(|e| Error::io(&mpath, e))?;
    let manifest: Manifest =
        serde_json::from_str(&text).map_err(|e| Error::format(&mpath, format!("not a valid ptrank manifest ({e})")))?;
    if manifest.format != FORMAT {
        return Err(Error::format(&mpath, format!("format is `{}`, expected `{FORMAT}`", manifest.format)));
    }
    if manifest.format_version != FORMAT_VERSION {
        return Err(Error::format(
            &mpath,
            format!(
                "model-file version {} is not supported by ptrank {PTRANK_VERSION} (it reads version {FORMAT_VERSION})",
                manifest.format_version
            ),
        ));
    }
    if manifest.obs_shape.is_empty() || manifest.obs_shape.contains(&0) {
        return Err(Error::format(&mpath, format!("invalid observation shape {:?}", manifest.obs_shape)));
    }
    match manifest.obs_shape.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d)) {
        Some(n) if n <= MAX_OBS_VALUES => {}
        _ => {
            return Err(Error::format(
                &mpath,
                format!("observation shape {:?} holds over {MAX_OBS_VALUES} values", manifest.obs_shape),
            ));
        }
    }
    let wpath = dir.join(WEIGHTS);
    let bytes = std::fs::read(&wpath).map_err(|e| Error::io(&wpath, e))?;
    let sum = fnv1a64(&bytes);
    if sum != manifest.weights_checksum {
        return Err(Error::format(
            &wpath,
            format!(
                "checksum {sum} does not match the manifest's {}: the file was truncated or edited",
                manifest.weights_checksum
            ),
        ));
    }
    let arrays = ArrayStore::from_bytes(&bytes, &wpath)?;
    Ok((manifest, arrays))
}

/// A value as JSON (a configuration or fit summary for a manifest).
pub fn to_json<T: Serialize>(v: &T) -> Result<serde_json::Value> {
    serde_json::to_value(v).map_err(|e| Error::InvalidData(e.to_string()))
}

/// The manifest's configuration as the learner's config type.
pub fn config_of<T: DeserializeOwned>(m: &Manifest, dir: &Path) -> Result<T> {
    serde_json::from_value(m.config.clone())
        .map_err(|e| Error::format(&dir.join(MANIFEST), format!("invalid {} configuration ({e})", m.learner)))
}

/// A stored array as a matrix.
pub fn mat(a: ArrayD<f64>, path: &Path) -> Result<Array2<f64>> {
    a.into_dimensionality::<Ix2>().map_err(|e| Error::format(path, e.to_string()))
}

/// A stored array as a vector.
pub fn vec1(a: ArrayD<f64>, path: &Path) -> Result<Array1<f64>> {
    a.into_dimensionality::<Ix1>().map_err(|e| Error::format(path, e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_model_holding_nan_or_infinity_is_not_written() {
        let dir = tempfile::tempdir().unwrap();
        for (bad, value) in [("f64", f64::NAN), ("f32", f64::INFINITY)] {
            let mut store = ArrayStore::default();
            store.insert("fine", ndarray::arr1(&[1.0, 2.0]).into_dyn());
            if bad == "f64" {
                store.insert("weights", ndarray::arr1(&[0.5, value]).into_dyn());
            } else {
                store.insert_f32("weights", ndarray::arr1(&[value as f32]).into_dyn());
            }
            let out = dir.path().join(bad);
            let m = manifest("gp-ptr", Some(0), &[2], serde_json::Value::Null, serde_json::Value::Null);
            let err = write_model(&out, m, &store, &[]).unwrap_err().to_string();
            assert!(err.contains("non-finite value in `weights`") && err.contains("nothing was saved"), "{err}");
            assert!(!out.exists());
        }
    }

    #[test]
    fn stored_values_outside_their_domain_are_refused_on_load() {
        let dir = tempfile::tempdir().unwrap();
        let cases: [(&str, ArrayD<f64>, &str); 4] = [
            ("reward_var", ndarray::arr1(&[0.1, -1e-3]).into_dyn(), "negative variance (-0.001 at element 1)"),
            ("reward_cov", ndarray::arr2(&[[1.0, 0.0], [0.0, -2.0]]).into_dyn(), "diagonal, row 2"),
            ("reward_cov", ndarray::Array2::<f64>::zeros((2, 3)).into_dyn(), "not square"),
            ("lengthscale", ndarray::arr1(&[0.0]).into_dyn(), "not positive"),
        ];
        for (k, (name, array, want)) in cases.into_iter().enumerate() {
            let mut store = ArrayStore::default();
            store.insert(name, array);
            let out = dir.path().join(format!("m{k}"));
            let m = manifest("gp-ptr", Some(0), &[2], serde_json::Value::Null, serde_json::Value::Null);
            // The checksum is right: the values themselves are what is wrong.
            write_model(&out, m, &store, &[]).unwrap();
            let err = read_model(&out).unwrap_err().to_string();
            assert!(err.contains(name) && err.contains(want) && err.contains("weights.safetensors"), "{err}");
        }
        let mut fine = ArrayStore::default();
        fine.insert("reward_var", ndarray::arr1(&[0.0, 2.0]).into_dyn());
        let out = dir.path().join("fine");
        write_model(&out, manifest("gp-ptr", None, &[2], serde_json::Value::Null, serde_json::Value::Null), &fine, &[])
            .unwrap();
        assert!(read_model(&out).is_ok());
    }
}
