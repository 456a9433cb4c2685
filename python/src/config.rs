//! Learner settings between Python dicts and TOML: a `config` dict has exactly the keys of the
//! learner's `config.toml`, so both are parsed by the same code (missing keys take defaults,
//! unknown keys are refused with the parser's message).

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use toml::Value;

use crate::errors::{invalid, to_py as py_error};

/// Deepest nesting of a `config` value (TOML documents are a few levels deep; a list that holds
/// itself would recurse forever).
const MAX_DEPTH: usize = 32;

/// A Python value as TOML, at `depth` levels of nesting. `key` names it in errors.
fn nested_toml(obj: &Bound<'_, PyAny>, key: &str, depth: usize) -> PyResult<Value> {
    if depth > MAX_DEPTH {
        return Err(invalid(format!("config `{key}` is nested more than {MAX_DEPTH} levels deep")));
    }
    if obj.is_none() {
        return Err(invalid(format!("config `{key}` is None: leave the key out to take its default")));
    }
    if obj.is_instance_of::<PyBool>() {
        return Ok(Value::Boolean(obj.extract()?));
    }
    if obj.is_instance_of::<PyInt>() {
        return obj
            .extract::<i64>()
            .map(Value::Integer)
            .map_err(|_| invalid(format!("config `{key}`: {obj} is out of range")));
    }
    if obj.is_instance_of::<PyFloat>() {
        return Ok(Value::Float(obj.extract()?));
    }
    if obj.is_instance_of::<PyString>() {
        return Ok(Value::String(obj.extract()?));
    }
    if let Some(d) = as_dict(obj)? {
        return Ok(Value::Table(nested_table(&d, key, depth + 1)?));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let items: PyResult<Vec<Value>> =
            obj.try_iter()?.enumerate().map(|(i, v)| nested_toml(&v?, &format!("{key}[{i}]"), depth + 1)).collect();
        return Ok(Value::Array(items?));
    }
    // NumPy scalars and 1-D arrays.
    if obj.hasattr("tolist")? {
        let plain = obj.call_method0("tolist")?;
        if !plain.is(obj) {
            return nested_toml(&plain, key, depth + 1);
        }
    }
    Err(invalid(format!("config `{key}`: a {} cannot be a setting", obj.get_type().name()?)))
}

/// `obj` as a dict when it is a mapping (a dict, or any `collections.abc.Mapping`).
fn as_dict<'py>(obj: &Bound<'py, PyAny>) -> PyResult<Option<Bound<'py, PyDict>>> {
    if let Ok(d) = obj.cast::<PyDict>() {
        return Ok(Some(d.clone()));
    }
    if obj.cast::<pyo3::types::PyMapping>().is_ok() {
        let d = obj.py().import("builtins")?.getattr("dict")?.call1((obj,))?;
        return Ok(Some(d.cast_into::<PyDict>()?));
    }
    Ok(None)
}

/// A dict of settings as a TOML table; `key` is its section ("" at the top).
pub fn table(d: &Bound<'_, PyDict>, key: &str) -> PyResult<toml::Table> {
    nested_table(d, key, 0)
}

fn nested_table(d: &Bound<'_, PyDict>, key: &str, depth: usize) -> PyResult<toml::Table> {
    let mut out = toml::Table::new();
    for (k, v) in d.iter() {
        let name: String = k.extract().map_err(|_| {
            invalid(format!(
                "config keys must be strings, got {}",
                k.repr().map_or_else(|_| "?".into(), |r| r.to_string())
            ))
        })?;
        let path = if key.is_empty() { name.clone() } else { format!("{key}.{name}") };
        out.insert(name, nested_toml(&v, &path, depth)?);
    }
    Ok(out)
}

/// TOML as Python values.
pub fn to_py<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::String(s) => s.into_pyobject(py)?.into_any(),
        Value::Integer(i) => i.into_pyobject(py)?.into_any(),
        Value::Float(f) => f.into_pyobject(py)?.into_any(),
        Value::Boolean(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Datetime(d) => d.to_string().into_pyobject(py)?.into_any(),
        Value::Array(a) => {
            let items: PyResult<Vec<Bound<'py, PyAny>>> = a.iter().map(|x| to_py(py, x)).collect();
            PyList::new(py, items?)?.into_any()
        }
        Value::Table(t) => {
            let d = PyDict::new(py);
            for (k, x) in t {
                d.set_item(k, to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// A TOML document as a dict.
pub fn toml_text_to_py<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    let t: toml::Table = toml::from_str(text).map_err(|e| invalid(format!("config.toml: {}", e.message())))?;
    to_py(py, &Value::Table(t))
}

/// Where a `config` argument came from, and its TOML text.
pub struct ConfigText {
    /// The TOML text.
    pub text: String,
    /// The file it was read from (`None`: a dict).
    pub path: Option<PathBuf>,
}

/// A `config` argument (a dict, or a path to a TOML file) as TOML text.
pub fn config_text(obj: &Bound<'_, PyAny>) -> PyResult<ConfigText> {
    if let Some(d) = as_dict(obj)? {
        let t = table(&d, "")?;
        let text = toml::to_string(&t).map_err(|e| invalid(format!("config: cannot be written as TOML ({e})")))?;
        return Ok(ConfigText { text, path: None });
    }
    let path: PathBuf = obj.extract().map_err(|_| {
        invalid(format!(
            "config must be a dict or a path to a TOML file, not {}",
            obj.get_type().name().map_or_else(|_| "?".into(), |n| n.to_string())
        ))
    })?;
    let text = std::fs::read_to_string(&path).map_err(|e| py_error(ptrank_core::Error::io(&path, e)))?;
    Ok(ConfigText { text, path: Some(path) })
}
