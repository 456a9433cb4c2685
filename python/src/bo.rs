//! `ptrank.BayesOptUcb`: the scanning policy (GP-UCB over probe poses) as ask / tell.

use numpy::{IntoPyArray, PyArray1, PyArrayMethods};
use ptrank_plan::bayes_opt::{BayesOptConfig, BayesOptUcb, Pose};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use crate::arrays::{Seed, f64_vec};
use crate::config::{table, to_py};
use crate::errors::{IntoPy, guard, invalid};

fn pose(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Pose> {
    let v = f64_vec(obj, what)?;
    let p: Pose =
        v.as_slice().try_into().map_err(|_| invalid(format!("{what}: expected 3 values, got {}", v.len())))?;
    if p.iter().any(|x| !x.is_finite()) {
        return Err(invalid(format!("{what}: {p:?} is not finite")));
    }
    Ok(p)
}

/// Bayesian-optimisation UCB over a box of poses (the paper's ultrasound scanning policy): a
/// GP with an RBF kernel, its length scale fitted by bounded maximum likelihood after each
/// observation, and the next pose the argmax of ``mean + beta * std``.
///
/// ``BayesOptUcb(lower, upper, *, seed=0, **settings)``: ``lower``/``upper`` are the corners
/// of the search box (metres); the settings are the keys of a ``[scan]`` section
/// (``beta``, ``max_steps``, ``grid``, ``random_candidates``, ``initial_random``,
/// ``refine_tolerance``, ``incremental``, ``converge_window``, ``converge_radius``, ``gp``),
/// defaults the paper's.
#[pyclass(name = "BayesOptUcb", module = "ptrank")]
pub struct PyBayesOptUcb {
    inner: BayesOptUcb,
}

#[pymethods]
impl PyBayesOptUcb {
    #[new]
    #[pyo3(signature = (lower, upper, *, seed = Seed(0), **settings), text_signature = "(lower, upper, *, seed=0, **settings)")]
    fn new(
        lower: &Bound<'_, PyAny>,
        upper: &Bound<'_, PyAny>,
        seed: Seed,
        settings: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let mut t = match settings {
            Some(d) => table(d, "")?,
            None => toml::Table::new(),
        };
        for (key, value) in [("lower", pose(lower, "lower")?), ("upper", pose(upper, "upper")?)] {
            t.insert(key.into(), toml::Value::Array(value.iter().map(|&v| toml::Value::Float(v)).collect()));
        }
        let config: BayesOptConfig = toml::Value::Table(t)
            .try_into()
            .map_err(|e: toml::de::Error| invalid(format!("BayesOptUcb: {}", e.message().replace('\n', " "))))?;
        Ok(Self { inner: BayesOptUcb::new(config, seed.0).py()? })
    }

    /// The next pose to observe, float64 ``[3]``.
    fn ask<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let inner = &mut self.inner;
        let p = py.detach(|| guard(|| inner.ask().py()))?;
        Ok(p.to_vec().into_pyarray(py))
    }

    /// Records the reward observed at ``pose`` and refits the GP.
    fn tell(&mut self, py: Python<'_>, pose: &Bound<'_, PyAny>, reward: f64) -> PyResult<()> {
        let p = self::pose(pose, "pose")?;
        if !reward.is_finite() {
            return Err(invalid(format!("reward {reward} is not finite")));
        }
        let inner = &mut self.inner;
        py.detach(|| guard(|| inner.tell(p, reward).py()))
    }

    /// The visited pose with the highest posterior mean, and that mean; ``None`` before the
    /// first ``tell``.
    fn best<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyTuple>>> {
        match self.inner.best() {
            None => Ok(None),
            Some((p, m)) => {
                Ok(Some(PyTuple::new(py, [p.to_vec().into_pyarray(py).into_any(), m.into_pyobject(py)?.into_any()])?))
            }
        }
    }

    /// Posterior mean and standard deviation of the reward at ``poses`` ``[n, 3]``.
    fn posterior<'py>(&self, py: Python<'py>, poses: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyTuple>> {
        let a = crate::arrays::as_array(poses, "poses")?;
        if !matches!(numpy::PyArrayDescrMethods::kind(&numpy::PyUntypedArrayMethods::dtype(&a)), b'f' | b'i' | b'u') {
            return Err(invalid("poses: expected real numbers, shape [n, 3]"));
        }
        let a = a.call_method1("astype", ("float64",))?;
        let a = a.cast::<numpy::PyArrayDyn<f64>>()?.readonly();
        let a = a.as_array();
        if a.ndim() != 2 || a.shape()[1] != 3 {
            return Err(invalid(format!("poses: expected shape [n, 3], got {:?}", a.shape())));
        }
        let list: Vec<Pose> = a.outer_iter().map(|r| [r[0], r[1], r[2]]).collect();
        let inner = &self.inner;
        let (mean, std) = py.detach(|| guard(|| inner.posterior(&list).py()))?;
        PyTuple::new(py, [mean.into_pyarray(py), std.into_pyarray(py)])
    }

    /// True once the last ``converge_window`` asked poses lie within ``converge_radius`` of
    /// their mean.
    #[getter]
    fn converged(&self) -> bool {
        self.inner.converged()
    }

    /// Observations told so far.
    #[getter]
    fn steps(&self) -> usize {
        self.inner.steps()
    }

    /// Every pose told ``[n, 3]`` and its reward ``[n]``.
    fn history<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let h = self.inner.history();
        let poses = ndarray::Array2::from_shape_fn((h.len(), 3), |(i, d)| h[i].0[d]);
        let rewards: Vec<f64> = h.iter().map(|(_, r)| *r).collect();
        PyTuple::new(py, [poses.into_pyarray(py).into_any(), rewards.into_pyarray(py).into_any()])
    }

    /// The settings in force (every key, defaults filled in).
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let v = toml::Value::try_from(self.inner.config()).map_err(|e| invalid(format!("BayesOptUcb config: {e}")))?;
        to_py(py, &v)
    }

    fn __repr__(&self) -> String {
        let c = self.inner.config();
        format!("BayesOptUcb(lower={:?}, upper={:?}, steps={})", c.lower, c.upper, self.inner.steps())
    }
}
