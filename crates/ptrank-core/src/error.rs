//! The error type of `ptrank-core`.

use std::path::{Path, PathBuf};

/// Everything that can go wrong while reading, validating or writing demonstrations.
///
/// Messages are one line and name the file involved, so the CLI can print them as they are.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The operating system refused a read or write.
    #[error("{path}: {cause}")]
    Io {
        /// The file or folder involved.
        path: PathBuf,
        /// What the OS said (not a `#[source]`: the message already includes it once).
        cause: std::io::Error,
    },
    /// A file exists but its content is not what the format requires.
    #[error("{path}: {message}")]
    Format {
        /// The file or folder involved.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// In-memory data that breaks an invariant (shapes, finiteness, lengths).
    #[error("{0}")]
    InvalidData(String),
    /// A configuration value out of its allowed range.
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    /// A numerical failure (e.g. a matrix that is not positive definite even with jitter).
    #[error("numerical failure: {0}")]
    Numerical(String),
}

impl Error {
    /// An [`Error::Io`] for `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io { path: path.to_path_buf(), cause: source }
    }

    /// An [`Error::Format`] for `path`.
    pub fn format(path: &Path, message: impl Into<String>) -> Self {
        Error::Format { path: path.to_path_buf(), message: message.into() }
    }

    /// Re-labels an [`Error::InvalidData`] as a problem of the file `path`.
    pub fn in_file(self, path: &Path) -> Self {
        match self {
            Error::InvalidData(message) => Error::format(path, message),
            other => other,
        }
    }
}

/// Result with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
