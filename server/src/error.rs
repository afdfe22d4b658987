//! What the store and the API can refuse, and how each maps to HTTP.

use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use protocol::ApiError;

/// An error of the store or of a request.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The request is malformed or out of range: names the field.
    #[error("{field}: {problem}")]
    Invalid {
        /// The field (`scale`, `definition: condition.flat: tilt`, `seeds[2]`).
        field: String,
        /// What is wrong with it.
        problem: String,
    },
    /// No such study, run or table.
    #[error("{what} {id} not found")]
    NotFound {
        /// `study`, `run`, `table`, `route`.
        what: &'static str,
        /// The id asked for.
        id: String,
    },
    /// The request is valid but the run is in the wrong state, or the
    /// caller's lease is no longer the run's.
    #[error("{0}")]
    Conflict(String),
    /// A write route without the right bearer token.
    #[error("{0}")]
    Unauthorized(String),
    /// SQLite failed.
    #[error("database: {0}")]
    Db(#[from] sqlx::Error),
    /// A migration failed to apply.
    #[error("migrations: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    /// A file under the data directory could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A figure could not be drawn.
    #[error("figure: {0}")]
    Figure(String),
    /// A stored record does not read as the current type (a field missing
    /// or of the wrong type): names the record and the field.
    #[error("stored {what}: {problem}")]
    Stored {
        /// Which record (`run 3 episode fixed_speed 1.0 #2`).
        what: String,
        /// The field and what is wrong with it.
        problem: String,
    },
}

impl ServerError {
    /// A study definition's problem, named by where it is: the study
    /// parser's own place and key (`definition: condition.flat: tilt`)
    /// become the field, so that the place is not said twice; any other
    /// error is a problem of `field`.
    pub fn from_spec(field: &str, e: locomotion::LocoError) -> ServerError {
        match e {
            locomotion::LocoError::Spec { at, key, problem } => {
                // The parser names overrides as the CLI's `--set`; here they
                // are the request's `set`.
                let at = if at == locomotion::spec::OVERRIDES_ORIGIN {
                    "set".to_string()
                } else {
                    at
                };
                ServerError::Invalid {
                    field: if key.is_empty() {
                        at
                    } else {
                        format!("{at}: {key}")
                    },
                    problem,
                }
            }
            other => ServerError::invalid(field, other.to_string()),
        }
    }

    /// An invalid field.
    pub fn invalid(field: impl Into<String>, problem: impl Into<String>) -> ServerError {
        ServerError::Invalid {
            field: field.into(),
            problem: problem.into(),
        }
    }

    /// Something not found.
    pub fn not_found(what: &'static str, id: impl ToString) -> ServerError {
        ServerError::NotFound {
            what,
            id: id.to_string(),
        }
    }

    /// An I/O error on `path`.
    pub fn io(path: &std::path::Path, source: std::io::Error) -> ServerError {
        ServerError::Io {
            path: path.display().to_string(),
            source,
        }
    }

    fn status(&self) -> StatusCode {
        match self {
            ServerError::Invalid { .. } => StatusCode::UNPROCESSABLE_ENTITY,
            ServerError::NotFound { .. } => StatusCode::NOT_FOUND,
            ServerError::Conflict(_) => StatusCode::CONFLICT,
            ServerError::Unauthorized(_) => StatusCode::UNAUTHORIZED,
            ServerError::Db(_)
            | ServerError::Migrate(_)
            | ServerError::Io { .. }
            | ServerError::Figure(_)
            | ServerError::Stored { .. } => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }
}

impl IntoResponse for ServerError {
    fn into_response(self) -> Response {
        let status = self.status();
        if status.is_server_error() {
            tracing::error!("{self}");
        }
        let field = match &self {
            ServerError::Invalid { field, .. } => Some(field.clone()),
            _ => None,
        };
        let body = ApiError {
            error: self.to_string(),
            field,
        };
        (status, axum::Json(body)).into_response()
    }
}

/// Results of the store and the handlers.
pub type Result<T, E = ServerError> = std::result::Result<T, E>;
