//! Errors of the crate: bad input is an [`Error`]; a solver outcome (feasible, infeasible,
//! inaccurate) is a status, not an error.

use thiserror::Error;

/// Everything that can be wrong with what a caller passed in.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum Error {
    /// A matrix or vector has the wrong shape.
    #[error("{field}: expected {expected}, got {got}")]
    Dimension {
        field: String,
        expected: String,
        got: String,
    },
    /// A value is NaN or infinite.
    #[error("{field}: contains a non-finite value")]
    NonFinite { field: String },
    /// A value is outside its allowed range.
    #[error("{field}: {message}")]
    Invalid { field: String, message: String },
    /// A name that is not known (system, method, ...).
    #[error("{field}: unknown {what} '{}' (known: {known})", name.escape_debug())]
    Unknown {
        field: String,
        what: String,
        name: String,
        known: String,
    },
    /// A system file that cannot be parsed.
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    /// The conic solver refused the problem data (a modelling bug, not an infeasibility).
    #[error("solver setup: {0}")]
    Solver(String),
    /// The input asks for more memory or time than a stated limit (see [`crate::limits`]).
    #[error("{field}: {message}")]
    Limit { field: String, message: String },
    /// The work was interrupted (Ctrl-C, SIGTERM) before it completed.
    #[error("interrupted")]
    Interrupted,
}

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid {
            field: field.into(),
            message: message.into(),
        }
    }
}

/// Result with the crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
