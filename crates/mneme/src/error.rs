//! The library's one error type.

use std::path::PathBuf;

/// Result alias used throughout mneme.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in mneme, each variant saying what and where.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A configuration value is out of range or inconsistent.
    #[error("invalid config `{field}`: {reason}")]
    InvalidConfig {
        /// Dotted path of the offending field, e.g. `arm.link_lengths`.
        field: String,
        /// Why the value is rejected.
        reason: String,
    },
    /// A vector or matrix has the wrong size.
    #[error("dimension mismatch in {what}: expected {expected}, got {got}")]
    DimensionMismatch {
        /// Which quantity.
        what: String,
        /// Size required.
        expected: usize,
        /// Size given.
        got: usize,
    },
    /// A matrix that must be positive definite is not, even after jitter.
    #[error("{what} is not positive definite")]
    NotPositiveDefinite {
        /// Which matrix.
        what: String,
    },
    /// A NaN or infinity where a finite number is required.
    #[error("non-finite value in {what}")]
    NonFinite {
        /// Where the value was found (names the row or element when known).
        what: String,
    },
    /// A text input (CSV, TOML, ...) could not be parsed.
    #[error("{source_name}:{line}: {reason}")]
    Parse {
        /// File name or other label of the input.
        source_name: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong on that line.
        reason: String,
    },
    /// An operating-system I/O failure on a path.
    #[error("I/O error on {}: {source}", path.display())]
    Io {
        /// The file or directory involved.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A block id that the memory does not hold (never made, or from another memory).
    #[error("the memory has no block {id}")]
    NoBlock {
        /// The id asked for.
        id: usize,
    },
    /// A worker thread panicked (a bug: the work it was given is lost, the caller's state is not).
    #[error("{what}: a worker thread panicked")]
    WorkerPanicked {
        /// Which work.
        what: String,
    },
    /// A call the object's state does not allow now, e.g. ending an episode with no transition.
    #[error("{what}")]
    OutOfOrder {
        /// What was called and why it cannot run now.
        what: String,
    },
    /// A file exists but its content is not what mneme wrote.
    #[error("corrupt or foreign file {}: {reason}", path.display())]
    Corrupt {
        /// The offending file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
}

impl Error {
    /// Shorthand for [`Error::InvalidConfig`].
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidConfig {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// Shorthand for [`Error::DimensionMismatch`].
    pub fn dims(what: impl Into<String>, expected: usize, got: usize) -> Self {
        Self::DimensionMismatch {
            what: what.into(),
            expected,
            got,
        }
    }

    /// Whether this is a numerical fault of a model (a non-finite value, a matrix that does
    /// not factor): what the agent survives by skipping a block or sending a fallback action.
    pub fn is_numerical(&self) -> bool {
        matches!(
            self,
            Self::NonFinite { .. } | Self::NotPositiveDefinite { .. }
        )
    }

    /// Shorthand for [`Error::NonFinite`].
    pub fn non_finite(what: impl Into<String>) -> Self {
        Self::NonFinite { what: what.into() }
    }

    /// Shorthand for [`Error::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }
}

/// Checks that a slice has length `expected`.
pub(crate) fn check_len(what: &str, expected: usize, got: usize) -> Result<()> {
    if expected == got {
        Ok(())
    } else {
        Err(Error::dims(what, expected, got))
    }
}

/// Checks that every value in `values` is finite.
pub(crate) fn check_finite(what: &str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::non_finite(format!("{what}[{i}]"))),
    }
}
