//! What can stop a worker or one of its runs.

/// A worker error.
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    /// The server could not be reached, or answered something unreadable.
    #[error("{what}: {problem}")]
    Http {
        /// The call.
        what: String,
        /// What happened.
        problem: String,
    },
    /// The server refused the call (4xx).
    #[error("{what}: refused ({status}): {message}")]
    Refused {
        /// The call.
        what: String,
        /// HTTP status.
        status: u16,
        /// The server's message.
        message: String,
    },
    /// Training or evaluation failed.
    #[error(transparent)]
    Run(#[from] locomotion::LocoError),
    /// A local file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
}

impl WorkerError {
    /// Whether the server says this worker no longer holds the run (409).
    pub fn lease_lost(&self) -> bool {
        matches!(self, WorkerError::Refused { status: 409, .. })
    }
}

/// Results of the worker.
pub type Result<T, E = WorkerError> = std::result::Result<T, E>;
