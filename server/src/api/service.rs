//! `/api/health` and `/api/openapi.json`.

use super::AppState;
use super::Shared;
use crate::openapi;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::IntoResponse;
use axum::response::Response;
use serde::Serialize;
use std::sync::Arc;
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// `/api/health` and `/api/openapi.json`: open to every reader.
pub(super) fn routes() -> OpenApiRouter<Arc<AppState>> {
    OpenApiRouter::new()
        .routes(routes!(health))
        .routes(routes!(openapi_doc))
}

/// `GET /api/health`.
#[derive(Serialize, ToSchema)]
pub(super) struct Health {
    /// `ok` or `degraded`.
    status: &'static str,
    /// `ok` or `unreachable`.
    database: &'static str,
    /// The server's version.
    version: &'static str,
}

#[utoipa::path(
    get, path = "/api/health", tag = "service",
    responses(
        (status = 200, description = "The service and its database answer", body = Health),
        (status = 503, description = "The database does not answer", body = Health),
    ),
    security((), ("submit" = []), ("worker" = []))
)]
pub(super) async fn health(State(s): Shared) -> Response {
    let db = s.store.healthy().await;
    let code = if db {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (
        code,
        axum::Json(Health {
            status: if db { "ok" } else { "degraded" },
            database: if db { "ok" } else { "unreachable" },
            version: env!("CARGO_PKG_VERSION"),
        }),
    )
        .into_response()
}

#[utoipa::path(
    get, path = "/api/openapi.json", tag = "service",
    responses((status = 200, description = "This OpenAPI 3.1 document", body = Object)),
    security((), ("submit" = []), ("worker" = []))
)]
pub(super) async fn openapi_doc() -> Response {
    axum::Json(openapi::document()).into_response()
}
