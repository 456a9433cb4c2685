//! ptrank's errors as Python exceptions (classes defined in `ptrank/_errors.py`).
//!
//! | ptrank error | Python exception |
//! |---|---|
//! | the OS refused a read or write | `ptrank.FileError` (an `OSError`); a missing path is a `ptrank.MissingFileError` (a `FileNotFoundError`) |
//! | a file's content, in-memory data or a setting is wrong | `ptrank.InvalidInputError` (a `ValueError`) |
//! | a numerical failure (a diverged fit) | `ptrank.FitError` (a `RuntimeError`) |
//! | a panic (a bug) | `ptrank.PtrankError` |
//!
//! Every class derives from `ptrank.PtrankError`; the message is the CLI's one line.

use std::any::Any;
use std::path::Path;

use ptrank_core::Error;
use pyo3::prelude::*;

fn class<'py>(py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("ptrank._errors")?.getattr(name)
}

/// A `ptrank` exception of class `name` with `message`.
pub fn raise(py: Python<'_>, name: &str, message: String) -> PyErr {
    match class(py, name).and_then(|c| c.call1((message,))) {
        Ok(e) => PyErr::from_value(e),
        Err(e) => e,
    }
}

/// `ptrank.InvalidInputError(message)`.
pub fn invalid(message: impl Into<String>) -> PyErr {
    let message = message.into();
    Python::attach(|py| raise(py, "InvalidInputError", message))
}

fn file_error(py: Python<'_>, name: &str, message: String, path: &Path) -> PyErr {
    let err = raise(py, name, message);
    // OSError's `filename`, as Python's own file errors carry it.
    let _ = err.value(py).setattr("filename", path.to_string_lossy().into_owned());
    err
}

/// The Python exception for a ptrank error.
pub fn to_py(e: Error) -> PyErr {
    Python::attach(|py| {
        let message = e.to_string();
        match &e {
            Error::Io { path, cause } => {
                let name = if cause.kind() == std::io::ErrorKind::NotFound { "MissingFileError" } else { "FileError" };
                file_error(py, name, message, path)
            }
            // Readers report a missing input as a format problem of that path.
            Error::Format { path, .. } if std::fs::symlink_metadata(path).is_err() => {
                file_error(py, "MissingFileError", message, path)
            }
            Error::Format { .. } | Error::InvalidData(_) | Error::InvalidConfig(_) => {
                raise(py, "InvalidInputError", message)
            }
            Error::Numerical(_) => raise(py, "FitError", message),
        }
    })
}

/// Extension for `Result<T, ptrank_core::Error>`.
pub trait IntoPy<T> {
    /// The result with its error as a Python exception.
    fn py(self) -> PyResult<T>;
}

impl<T> IntoPy<T> for ptrank_core::Result<T> {
    fn py(self) -> PyResult<T> {
        self.map_err(to_py)
    }
}

/// The message of a panic payload.
pub fn panic_message(payload: &(dyn Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// A `ptrank.PtrankError` for a panic: a bug in ptrank, never an abort of the interpreter.
pub fn panic_error(payload: &(dyn Any + Send)) -> PyErr {
    let message = format!("internal error in ptrank (please report it): {}", panic_message(payload));
    Python::attach(|py| raise(py, "PtrankError", message))
}

/// Runs `f`, turning a panic into a `ptrank.PtrankError`.
pub fn guard<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => Err(panic_error(payload.as_ref())),
    }
}
