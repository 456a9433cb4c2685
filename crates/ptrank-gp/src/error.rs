//! The error type of `ptrank-gp`.

/// What can go wrong in GP maths.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A covariance matrix stayed indefinite after adding the largest jitter tried.
    #[error("{matrix} is not positive definite (pivot {pivot} failed even with jitter {jitter:e})")]
    NotPositiveDefinite {
        /// Which matrix failed, e.g. "the PTR prior covariance K + Σ".
        matrix: &'static str,
        /// The first failing pivot of the last attempt.
        pivot: usize,
        /// The largest jitter added to the diagonal.
        jitter: f64,
    },
    /// Inputs of the wrong shape or with non-finite values.
    #[error("{0}")]
    InvalidInput(String),
    /// A configuration value out of range.
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    /// The optimiser produced a non-finite objective.
    #[error("optimisation diverged: {0}")]
    Diverged(String),
}

impl From<Error> for ptrank_core::Error {
    fn from(e: Error) -> Self {
        match e {
            Error::InvalidInput(m) => ptrank_core::Error::InvalidData(m),
            Error::InvalidConfig(m) => ptrank_core::Error::InvalidConfig(m),
            other => ptrank_core::Error::Numerical(other.to_string()),
        }
    }
}

/// Result with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
