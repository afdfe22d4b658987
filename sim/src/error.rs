//! The crate's one error type.

/// Everything that can go wrong building or running a simulation.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A description file that is not valid TOML or does not match the format.
    #[error("robot description: {0}")]
    Parse(String),
    /// A value that names a field and what is wrong with it.
    #[error("{field}: {problem}")]
    Invalid {
        /// The offending field, as a dotted path.
        field: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A URDF file that cannot be read.
    #[error("URDF: {0}")]
    Urdf(String),
    /// The physics diverged (non-finite state).
    #[error("environment {env}: simulation diverged ({what} is not finite)")]
    Diverged {
        /// Index of the environment in its batch.
        env: usize,
        /// Which quantity went non-finite.
        what: &'static str,
    },
}

impl SimError {
    pub(crate) fn invalid(field: impl Into<String>, problem: impl Into<String>) -> Self {
        SimError::Invalid {
            field: field.into(),
            problem: problem.into(),
        }
    }
}
