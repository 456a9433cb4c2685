//! NumPy arrays in: observations as float32 (float32 as is, float64 checked against float32's
//! range, uint8 scaled by 1/255 as the frame readers do), indices as integers, scores as float64.

use ndarray::{Array2, ArrayD, IxDyn};
use numpy::{PyArrayDescrMethods, PyArrayDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use crate::errors::invalid;

/// `obj` as a NumPy array (`numpy.asarray` for lists and other array-likes); a ragged or otherwise
/// unreadable one is an `InvalidInputError` naming `what`.
pub fn as_array<'py>(obj: &Bound<'py, PyAny>, what: &str) -> PyResult<Bound<'py, PyUntypedArray>> {
    if let Ok(a) = obj.cast::<PyUntypedArray>() {
        return Ok(a.clone());
    }
    let py = obj.py();
    let a = py.import("numpy")?.call_method1("asarray", (obj,)).map_err(|e| {
        if e.is_instance_of::<PyValueError>(py) || e.is_instance_of::<PyTypeError>(py) {
            invalid(format!("{what}: cannot be read as one array ({})", e.value(py)))
        } else {
            e
        }
    })?;
    Ok(a.cast_into::<PyUntypedArray>()?)
}

fn dtype_name(a: &Bound<'_, PyUntypedArray>) -> String {
    a.dtype().str().map(|s| s.to_string()).unwrap_or_else(|_| "?".into())
}

/// Observations as float32, any shape. `what` names the array in errors ("demonstration 2").
pub fn f32_array(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<ArrayD<f32>> {
    let a = as_array(obj, what)?;
    if let Ok(a) = a.cast::<PyArrayDyn<f32>>() {
        return Ok(a.readonly().as_array().to_owned());
    }
    if let Ok(a) = a.cast::<PyArrayDyn<f64>>() {
        let view = a.readonly();
        let view = view.as_array();
        if let Some((i, v)) = view.iter().enumerate().find(|(_, v)| v.is_finite() && (**v as f32).is_infinite()) {
            return Err(invalid(format!(
                "{what}: value {v:e} (element {i}) is beyond float32's range (observations are float32)"
            )));
        }
        return Ok(view.mapv(|v| v as f32));
    }
    if let Ok(a) = a.cast::<PyArrayDyn<u8>>() {
        return Ok(a.readonly().as_array().mapv(|v| f32::from(v) / 255.0));
    }
    Err(invalid(format!(
        "{what}: dtype {} is not supported (float32, float64, or uint8 frames scaled by 1/255); convert with .astype(numpy.float32)",
        dtype_name(&a)
    )))
}

/// An integer array as int64 (bools and unsigned integers accepted; floats refused rather than
/// truncated).
pub fn i64_array(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<ArrayD<i64>> {
    let a = as_array(obj, what)?;
    let kind = a.dtype().kind();
    if !matches!(kind, b'i' | b'u' | b'b') {
        return Err(invalid(format!("{what}: dtype {} is not an integer type", dtype_name(&a))));
    }
    let a = a.call_method1("astype", ("int64",))?;
    let a = a.cast::<PyArrayDyn<i64>>()?;
    Ok(a.readonly().as_array().to_owned())
}

/// A float64 vector (any real dtype; flattened only when already 1-D).
pub fn f64_vec(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<f64>> {
    let a = as_array(obj, what)?;
    let kind = a.dtype().kind();
    if !matches!(kind, b'f' | b'i' | b'u' | b'b') {
        return Err(invalid(format!("{what}: dtype {} is not a real number type", dtype_name(&a))));
    }
    if a.ndim() != 1 {
        return Err(invalid(format!("{what}: expected a 1-D array, got shape {:?}", a.shape())));
    }
    let a = a.call_method1("astype", ("float64",))?;
    let a = a.cast::<PyArrayDyn<f64>>()?;
    Ok(a.readonly().as_array().iter().copied().collect())
}

/// Two equally long score vectors.
pub fn paired_f64(a: &Bound<'_, PyAny>, b: &Bound<'_, PyAny>) -> PyResult<(Vec<f64>, Vec<f64>)> {
    let (a, b) = (f64_vec(a, "a")?, f64_vec(b, "b")?);
    if a.len() != b.len() {
        return Err(invalid(format!("a has {} values but b has {}", a.len(), b.len())));
    }
    if let Some(v) = a.iter().chain(&b).find(|v| !v.is_finite()) {
        return Err(invalid(format!("scores must be finite, got {v}")));
    }
    Ok((a, b))
}

/// `[rows, *obs_shape]` flattened to `[rows, prod(obs_shape)]`.
pub fn flatten_rows(a: ArrayD<f32>, obs_shape: &[usize]) -> Array2<f32> {
    let rows = a.shape()[0];
    let dim: usize = obs_shape.iter().product();
    let a = a.as_standard_layout().into_owned();
    a.into_shape_with_order((rows, dim)).unwrap_or_else(|_| Array2::zeros((rows, dim)))
}

/// Rows `[T, dim]` shaped back to `[T, *obs_shape]`.
pub fn shape_rows(rows: Array2<f32>, obs_shape: &[usize]) -> ArrayD<f32> {
    let mut shape = vec![rows.nrows()];
    shape.extend_from_slice(obs_shape);
    let n: usize = shape.iter().product();
    let flat = rows.as_standard_layout().into_owned();
    ArrayD::from_shape_vec(IxDyn(&shape), flat.into_raw_vec_and_offset().0)
        .unwrap_or_else(|_| ArrayD::zeros(IxDyn(&[n])))
}

/// A `seed` argument: an integer from 0 to 2**64 − 1, refused with `InvalidInputError` (naming
/// `seed`) otherwise, instead of PyO3's bare `OverflowError`.
#[derive(Debug, Clone, Copy)]
pub struct Seed(pub u64);

impl<'a, 'py> FromPyObject<'a, 'py> for Seed {
    type Error = PyErr;

    fn extract(obj: pyo3::Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        obj.extract::<u64>().map(Seed).map_err(|_| {
            let shown = obj.repr().map(|r| r.to_string()).unwrap_or_else(|_| "a value without a repr".into());
            invalid(format!("seed must be an integer from 0 to 2**64 - 1, got {shown}"))
        })
    }
}

/// A count argument such as `pairs` or `min_gap`: an integer from 0 up, refused with
/// `InvalidInputError` naming the argument instead of PyO3's bare `OverflowError` or `TypeError`.
pub fn count(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<usize> {
    // Any integer (NumPy's too, through `__index__`), but not `bool`: `pairs=True` is a
    // mistake, not 1.
    let value = if obj.is_instance_of::<pyo3::types::PyBool>() { None } else { obj.extract::<usize>().ok() };
    value.ok_or_else(|| {
        let shown = obj.repr().map(|r| r.to_string()).unwrap_or_else(|_| "a value without a repr".into());
        invalid(format!("{name} must be a non-negative integer, got {shown}"))
    })
}
