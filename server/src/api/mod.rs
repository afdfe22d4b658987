//! The REST API under `/api`, the worker protocol under `/api/worker`, and
//! the dashboard's files: one router per resource (`service`, `studies`,
//! `results`, `runs`, `worker`), each with its handlers' OpenAPI
//! descriptions, and the access rules as extractors (`access`).
//!
//! Bodies are parsed by hand from bytes so that every refusal is a JSON
//! [`protocol::ApiError`] naming the field; path ids likewise.

mod access;
mod results;
mod runs;
mod service;
mod studies;
mod worker;

use crate::error::{Result, ServerError};
use crate::store::Store;
use crate::{Tokens, openapi, web};
use axum::Router;
use axum::extract::State;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use protocol::NEXT_PAGE_HEADER;
use serde::de::DeserializeOwned;
use std::sync::Arc;
use utoipa_axum::router::OpenApiRouter;

/// What every handler shares.
pub struct AppState {
    /// The store.
    pub store: Store,
    /// Access tokens.
    pub tokens: Tokens,
    /// Lease length handed to workers [s].
    pub lease_seconds: u64,
    /// The largest checkpoint upload read [bytes].
    pub max_checkpoint_bytes: usize,
    /// The longest a request may take, its body included.
    pub request_timeout: std::time::Duration,
}

type Shared = State<Arc<AppState>>;

/// Every route under `/api`, by resource, each with its OpenAPI
/// description: the method and path come from the `#[utoipa::path]` on
/// its handler, so the router and the document are one list and cannot
/// disagree.
fn api_routes(checkpoint_limit: usize) -> OpenApiRouter<Arc<AppState>> {
    use utoipa::OpenApi;
    OpenApiRouter::with_openapi(openapi::ApiDoc::openapi())
        .merge(service::routes())
        .merge(studies::routes())
        .merge(results::routes())
        .merge(runs::routes())
        .merge(worker::routes(checkpoint_limit))
}

/// The OpenAPI document of [`api_routes`].
pub fn openapi_document() -> utoipa::openapi::OpenApi {
    api_routes(0).into_openapi()
}

/// The whole application.
pub fn router(state: Arc<AppState>) -> Router {
    let checkpoint_limit = state.max_checkpoint_bytes;
    let deadline = state.request_timeout;
    let tokens = access::TokensExt(Arc::new(state.tokens.clone()));
    let (api, _) = api_routes(checkpoint_limit).split_for_parts();
    api.route("/", get(web::index))
        .route("/web/{file}", get(web::file))
        .fallback(no_route)
        .layer(axum::middleware::from_fn(
            move |req: axum::extract::Request, next: axum::middleware::Next| async move {
                // A client that sends its body slowly, or stops, holds a
                // connection and a task only this long.
                match tokio::time::timeout(deadline, next.run(req)).await {
                    Ok(resp) => resp,
                    Err(_) => (
                        StatusCode::REQUEST_TIMEOUT,
                        [(header::CONNECTION, "close")],
                        axum::Json(protocol::ApiError {
                            error: format!("the request took longer than {} s", deadline.as_secs()),
                            field: None,
                        }),
                    )
                        .into_response(),
                }
            },
        ))
        .layer(axum::middleware::map_response(json_refusals))
        // Outermost, so that every access check (the worker routes' layer
        // included) finds the tokens.
        .layer(axum::Extension(tokens))
        .with_state(state)
}

/// Every refusal in the documented shape (`ApiError`): axum's own
/// rejections (a body over its limit, a method the route lacks, a query or
/// path it cannot decode) answer plain text or nothing, and are rewritten
/// here with their status kept.
async fn json_refusals(resp: Response) -> Response {
    let status = resp.status();
    let is_json = resp
        .headers()
        .get(header::CONTENT_TYPE)
        .is_some_and(|v| v.as_bytes().starts_with(b"application/json"));
    if !(status.is_client_error() || status.is_server_error()) || is_json {
        return resp;
    }
    let (parts, body) = resp.into_parts();
    // Rejection texts are a line or two; anything longer is not one.
    let text = axum::body::to_bytes(body, 64 * 1024)
        .await
        .ok()
        .map(|b| String::from_utf8_lossy(&b).trim().to_string())
        .filter(|t| !t.is_empty())
        .unwrap_or_else(|| status.canonical_reason().unwrap_or("refused").to_string());
    let mut out = (
        status,
        axum::Json(protocol::ApiError {
            error: text,
            field: None,
        }),
    )
        .into_response();
    // Keep what the refusal tells the client beyond its body (`Allow`).
    for (k, v) in parts.headers.iter() {
        if k != header::CONTENT_TYPE && k != header::CONTENT_LENGTH {
            out.headers_mut().insert(k.clone(), v.clone());
        }
    }
    out
}

async fn no_route(uri: axum::http::Uri) -> ServerError {
    ServerError::not_found("route", uri.path())
}

fn parse_body<T: DeserializeOwned>(body: &[u8]) -> Result<T> {
    if body.is_empty() {
        return Err(ServerError::invalid(
            "body",
            "empty; expected a JSON object",
        ));
    }
    let mut de = serde_json::Deserializer::from_slice(body);
    serde_path_to_error::deserialize(&mut de).map_err(|e| {
        // The path names the field (`seeds[0]`); serde's message names
        // unknown and missing ones (`unknown field `seedz``).
        let path = e.path().to_string();
        let field = if matches!(path.as_str(), "" | "." | "?") {
            "body".to_string()
        } else {
            path
        };
        ServerError::invalid(field, e.into_inner().to_string())
    })
}

/// A body the browser saves as `filename` (ASCII-safe characters only).
fn download(body: String, kind: &'static str, filename: &str) -> Response {
    let safe: String = filename
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "._-".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    let mut resp = body.into_response();
    resp.headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static(kind));
    if let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"{safe}\"")) {
        resp.headers_mut().insert(header::CONTENT_DISPOSITION, v);
    }
    resp
}

/// `limit` of a list route: 1 to `PAGE_LIMIT`, `PAGE_LIMIT` when absent.
fn page_limit(raw: Option<&str>) -> Result<i64> {
    match raw {
        None => Ok(crate::store::PAGE_LIMIT),
        Some(v) => v
            .parse::<i64>()
            .ok()
            .filter(|n| (1..=crate::store::PAGE_LIMIT).contains(n))
            .ok_or_else(|| {
                ServerError::invalid(
                    "limit",
                    format!(
                        "`{v}` is not a whole number from 1 to {}",
                        crate::store::PAGE_LIMIT
                    ),
                )
            }),
    }
}

/// A page as JSON, with the cursor of the next one when it is full.
fn page<T: serde::Serialize>(rows: &[T], limit: i64, cursor: Option<String>) -> Response {
    let mut resp = axum::Json(rows).into_response();
    if rows.len() as i64 == limit
        && let Some(c) = cursor
        && let Ok(v) = HeaderValue::from_str(&c)
    {
        resp.headers_mut().insert(NEXT_PAGE_HEADER, v);
    }
    resp
}
