//! The crate's one error type.

/// What can go wrong computing a statistic or reading its input.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AnalysisError {
    /// Input that names what is wrong with it.
    #[error("{what}: {problem}")]
    Invalid {
        /// The input (a column, a parameter).
        what: String,
        /// What is wrong.
        problem: String,
    },
    /// A CSV file that cannot be read.
    #[error("{path}: {problem}")]
    Csv {
        /// The file.
        path: String,
        /// What is wrong (column and row where known).
        problem: String,
    },
}

impl AnalysisError {
    pub(crate) fn invalid(what: impl Into<String>, problem: impl Into<String>) -> Self {
        AnalysisError::Invalid {
            what: what.into(),
            problem: problem.into(),
        }
    }
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, AnalysisError>;
