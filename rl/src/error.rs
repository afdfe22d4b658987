//! The crate's one error type.

/// Everything that can go wrong training.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RlError {
    /// A tensor operation failed (shape mismatch, dtype, …).
    #[error("tensor: {0}")]
    Tensor(#[from] candle_core::Error),
    /// A setting or input that names a field and what is wrong with it.
    #[error("{field}: {problem}")]
    Invalid {
        /// The offending field.
        field: String,
        /// What is wrong with it.
        problem: String,
    },
    /// Training produced a non-finite loss or value.
    #[error("training diverged at update {update}: {what} is not finite")]
    NonFinite {
        /// Update counter when it happened.
        update: u64,
        /// Which quantity.
        what: &'static str,
    },
    /// A checkpoint that cannot be read or written.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// The environment failed.
    #[error("environment: {0}")]
    Env(String),
    /// A learner thread could not be started.
    #[error("learner thread: {0}")]
    Thread(String),
}

impl RlError {
    pub(crate) fn invalid(field: impl Into<String>, problem: impl Into<String>) -> Self {
        RlError::Invalid {
            field: field.into(),
            problem: problem.into(),
        }
    }
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, RlError>;
