//! The crate's one error type.

/// Everything that can go wrong defining, training or evaluating a run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LocoError {
    /// A study file, condition, scale or override that is wrong: where, which key, what.
    #[error("{at}: {key}: {problem}")]
    Spec {
        /// File and table (`experiments/forward.toml: condition.flat`).
        at: String,
        /// The key.
        key: String,
        /// What is wrong.
        problem: String,
    },
    /// A file that cannot be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The simulator failed.
    #[error("simulator: {0}")]
    Sim(#[from] sim::SimError),
    /// The trainer failed.
    #[error("trainer: {0}")]
    Rl(#[from] rl::RlError),
    /// Something the run needs is not there or not implemented.
    #[error("{0}")]
    Unsupported(String),
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, LocoError>;
