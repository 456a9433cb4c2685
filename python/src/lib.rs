//! `ptrank._ptrank`: the Python extension behind `import ptrank`.
//!
//! A thin layer over the library functions the CLI calls: demonstrations are built and read by
//! `ptrank_core`, every learner is fitted through the catalogue's one entry point
//! (`ptrank_learn::catalogue`, so the same demonstrations, learner, configuration and seed give
//! the same model bit for bit), models are read and written as the CLI's model folders, and the
//! scanning policy is `ptrank_plan::BayesOptUcb`. NumPy in, NumPy out.
//!
//! Long work (`fit`, `predict`, the BO-UCB refits) runs with the GIL released. `fit` runs on a
//! worker thread while the calling thread waits, relays progress to `sys.stderr` and checks for
//! Ctrl-C, so `KeyboardInterrupt` arrives within a fraction of a second. No Rust panic crosses
//! into Python as anything but a `ptrank.PtrankError`.

mod arrays;
mod bo;
mod config;
mod demos;
mod errors;
mod model;

use pyo3::prelude::*;

/// The `ptrank._ptrank` module.
#[pymodule]
fn _ptrank(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", ptrank_core::PTRANK_VERSION)?;
    m.add_class::<demos::PyDemonstrations>()?;
    m.add_class::<model::PyRewardModel>()?;
    m.add_class::<bo::PyBayesOptUcb>()?;
    m.add_function(wrap_pyfunction!(demos::load_demos, m)?)?;
    m.add_function(wrap_pyfunction!(demos::sample_pairs, m)?)?;
    m.add_function(wrap_pyfunction!(model::fit, m)?)?;
    m.add_function(wrap_pyfunction!(model::load_model, m)?)?;
    m.add_function(wrap_pyfunction!(model::learners, m)?)?;
    m.add_function(wrap_pyfunction!(metrics_kendall_tau, m)?)?;
    m.add_function(wrap_pyfunction!(metrics_spearman, m)?)?;
    Ok(())
}

/// Kendall's τ-b between two score vectors (ties handled as scipy's default); NaN when
/// undefined (fewer than two items, or a constant vector).
#[pyfunction(name = "kendall_tau")]
fn metrics_kendall_tau(a: &Bound<'_, PyAny>, b: &Bound<'_, PyAny>) -> PyResult<f64> {
    let (a, b) = arrays::paired_f64(a, b)?;
    Ok(ptrank_core::metrics::kendall_tau_b(&a, &b).unwrap_or(f64::NAN))
}

/// Spearman's ρ (Pearson correlation of average ranks) between two score vectors; NaN when
/// undefined.
#[pyfunction(name = "spearman")]
fn metrics_spearman(a: &Bound<'_, PyAny>, b: &Bound<'_, PyAny>) -> PyResult<f64> {
    let (a, b) = arrays::paired_f64(a, b)?;
    Ok(ptrank_core::metrics::spearman_rho(&a, &b).unwrap_or(f64::NAN))
}
