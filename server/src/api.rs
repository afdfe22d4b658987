//! The REST API under `/api`, the worker protocol under `/api/worker`, and
//! the dashboard's files.
//!
//! Bodies are parsed by hand from bytes so that every refusal is a JSON
//! [`protocol::ApiError`] naming the field; path ids likewise.

use std::net::SocketAddr;
use std::sync::Arc;

use axum::Router;
use axum::body::Bytes;
use axum::extract::{ConnectInfo, DefaultBodyLimit, Path, Query, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use locomotion::Study;
use protocol::{
    ApiError, Claim, ClaimRequest, CurveBatch, EpisodeBatch, EpisodeRow, FailRequest,
    HeartbeatReply, Lease, RunInfo, RunStatus, StudyInfo, SubmitStudy, Submitted, TraversalBatch,
    TraversalRow,
};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;
use utoipa_axum::router::{OpenApiRouter, UtoipaMethodRouterExt};
use utoipa_axum::routes;

use crate::error::{Result, ServerError};
use crate::openapi::{FigureFile, TableFormat, TableName};
use crate::store::{DEFAULT_MAX_ATTEMPTS, NewStudy, RunFilter, Store, StudyDetail, StudyEpisode};
use crate::{Tokens, figures, openapi, tables, web};
use locomotion::hardware::Recovery;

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

/// Every route under `/api`, each with its OpenAPI description: the
/// method and path come from the `#[utoipa::path]` on its handler, so the
/// router and the document are one list and cannot disagree.
fn api_routes(checkpoint_limit: usize) -> OpenApiRouter<Arc<AppState>> {
    use utoipa::OpenApi;
    OpenApiRouter::with_openapi(openapi::ApiDoc::openapi())
        .routes(routes!(health))
        .routes(routes!(openapi_doc))
        .routes(routes!(list_studies, create_study))
        .routes(routes!(get_study))
        .routes(routes!(list_traversals, add_traversals))
        .routes(routes!(list_tables))
        .routes(routes!(get_table))
        .routes(routes!(list_figures))
        .routes(routes!(get_figure))
        .routes(routes!(list_runs))
        .routes(routes!(get_run))
        .routes(routes!(cancel_run))
        .routes(routes!(retry_run))
        .routes(routes!(run_curve))
        .routes(routes!(run_episodes))
        .routes(routes!(claim))
        .routes(routes!(heartbeat))
        .routes(routes!(add_curve))
        .routes(routes!(add_episodes).layer(DefaultBodyLimit::max(protocol::MAX_JSON_BODY)))
        .routes(
            routes!(get_checkpoint, put_checkpoint).layer(DefaultBodyLimit::max(checkpoint_limit)),
        )
        .routes(routes!(complete))
        .routes(routes!(fail))
        .routes(routes!(release))
}

/// The OpenAPI document of [`api_routes`].
pub fn openapi_document() -> utoipa::openapi::OpenApi {
    api_routes(0).into_openapi()
}

/// The whole application.
pub fn router(state: Arc<AppState>) -> Router {
    let checkpoint_limit = state.max_checkpoint_bytes;
    let deadline = state.request_timeout;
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

/// Which token a route needs.
#[derive(Clone, Copy)]
enum Role {
    Submit,
    Worker,
}

fn bearer(headers: &HeaderMap) -> Option<&str> {
    headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .map(str::trim)
}

fn require(state: &AppState, headers: &HeaderMap, role: Role) -> Result<()> {
    let (want, name) = match role {
        Role::Submit => (&state.tokens.submit, "submit"),
        Role::Worker => (&state.tokens.worker, "worker"),
    };
    match bearer(headers) {
        Some(t) if constant_time_eq(t.as_bytes(), want.as_bytes()) => Ok(()),
        Some(_) => Err(ServerError::Unauthorized(format!(
            "wrong token: this call needs the {name} token (DATA/tokens/{name})"
        ))),
        None => Err(ServerError::Unauthorized(format!(
            "missing token: send `Authorization: Bearer <{name} token>` (DATA/tokens/{name})"
        ))),
    }
}

/// The worker token, checked from the request's headers by an extractor
/// that runs before any body is read: an unauthenticated upload is refused
/// without being received.
struct WorkerToken;

/// The submit token, likewise.
struct SubmitToken;

impl axum::extract::FromRequestParts<Arc<AppState>> for WorkerToken {
    type Rejection = ServerError;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        state: &Arc<AppState>,
    ) -> Result<Self> {
        require(state, &parts.headers, Role::Worker).map(|()| WorkerToken)
    }
}

impl axum::extract::FromRequestParts<Arc<AppState>> for SubmitToken {
    type Rejection = ServerError;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        state: &Arc<AppState>,
    ) -> Result<Self> {
        require(state, &parts.headers, Role::Submit).map(|()| SubmitToken)
    }
}

/// Read access, checked by an extractor: open on loopback, either token
/// from elsewhere.
struct ReadAccess;

impl axum::extract::FromRequestParts<Arc<AppState>> for ReadAccess {
    type Rejection = ServerError;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        state: &Arc<AppState>,
    ) -> Result<Self> {
        let peer = parts
            .extensions
            .get::<ConnectInfo<SocketAddr>>()
            .map(|c| c.0)
            .ok_or_else(|| ServerError::Unauthorized("no peer address".into()))?;
        require_read(state, peer, &parts.headers).map(|()| ReadAccess)
    }
}

/// Reads are open on loopback; from elsewhere they need either token.
fn require_read(state: &AppState, peer: SocketAddr, headers: &HeaderMap) -> Result<()> {
    if peer.ip().is_loopback() {
        return Ok(());
    }
    match bearer(headers) {
        Some(t)
            if constant_time_eq(t.as_bytes(), state.tokens.submit.as_bytes())
                || constant_time_eq(t.as_bytes(), state.tokens.worker.as_bytes()) =>
        {
            Ok(())
        }
        _ => Err(ServerError::Unauthorized(
            "reads from outside this machine need a token".into(),
        )),
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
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

/// A study's id from the route's `{id}`: refused, naming `study`, unless a
/// positive integer.
struct StudyId(i64);

/// A run's id from the route's `{id}`, likewise (naming `run`).
struct RunId(i64);

/// The route's `{id}` as `what`'s id.
async fn path_id<S: Send + Sync>(
    parts: &mut axum::http::request::Parts,
    state: &S,
    what: &'static str,
) -> Result<i64> {
    use axum::extract::FromRequestParts;
    let Path(params) =
        Path::<std::collections::HashMap<String, String>>::from_request_parts(parts, state)
            .await
            .map_err(|e| ServerError::invalid(what, e.body_text()))?;
    let raw = params
        .get("id")
        .ok_or_else(|| ServerError::invalid(what, "the route has no id"))?;
    parse_id(what, raw)
}

impl<S: Send + Sync> axum::extract::FromRequestParts<S> for StudyId {
    type Rejection = ServerError;

    async fn from_request_parts(parts: &mut axum::http::request::Parts, state: &S) -> Result<Self> {
        path_id(parts, state, "study").await.map(StudyId)
    }
}

impl<S: Send + Sync> axum::extract::FromRequestParts<S> for RunId {
    type Rejection = ServerError;

    async fn from_request_parts(parts: &mut axum::http::request::Parts, state: &S) -> Result<Self> {
        path_id(parts, state, "run").await.map(RunId)
    }
}

fn parse_id(what: &'static str, raw: &str) -> Result<i64> {
    raw.parse::<i64>()
        .ok()
        .filter(|v| *v > 0)
        .ok_or_else(|| ServerError::invalid(what, format!("`{raw}` is not a positive integer id")))
}

/// `GET /api/health`.
#[derive(Serialize, ToSchema)]
struct Health {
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
async fn health(State(s): Shared) -> Response {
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
async fn openapi_doc() -> Response {
    axum::Json(openapi::document()).into_response()
}

/// Turns a submission's definition into (study, source text, format).
fn parse_definition(def: &serde_json::Value) -> Result<(Study, String, &'static str)> {
    match def {
        serde_json::Value::String(text) => {
            let study = Study::parse(text, "definition")
                .map_err(|e| ServerError::invalid("definition", e.to_string()))?;
            Ok((study, text.clone(), "toml"))
        }
        serde_json::Value::Object(_) => {
            // The same structure as a study file: convert to TOML and parse
            // it the one way, so errors read the same.
            let text = toml::to_string(def).map_err(|e| {
                ServerError::invalid(
                    "definition",
                    format!("cannot be expressed as a study file: {e}"),
                )
            })?;
            let study = Study::parse(&text, "definition")
                .map_err(|e| ServerError::invalid("definition", e.to_string()))?;
            let source = serde_json::to_string_pretty(def)
                .map_err(|e| ServerError::invalid("definition", e.to_string()))?;
            Ok((study, source, "json"))
        }
        _ => Err(ServerError::invalid(
            "definition",
            "must be a study file's TOML text (a string) or the same structure as an object",
        )),
    }
}

/// The header that makes a submission idempotent.
pub const IDEMPOTENCY_HEADER: &str = "idempotency-key";

/// `POST /api/studies/{id}/traversals`: hardware traversals, all stored or
/// none. Each row's direction, name and recovery are checked here, its
/// condition against the study in the store's transaction.
#[utoipa::path(
    post, path = "/api/studies/{id}/traversals", tag = "hardware",
    params(("id" = i64, Path, description = "Study id", minimum = 1)),
    request_body = TraversalBatch<Recovery>,
    responses(
        (status = 201, description = "Stored, all of them (one already stored is skipped)", body = TraversalsStored),
        (status = 200, description = "Every one was already stored: nothing new", body = TraversalsStored),
    ),
    security(("submit" = []))
)]
async fn add_traversals(
    State(s): Shared,
    _auth: SubmitToken,
    StudyId(id): StudyId,
    body: Bytes,
) -> Result<Response> {
    let batch: protocol::TraversalBatch<Recovery> = parse_body(&body)?;
    if batch.rows.is_empty() {
        return Err(ServerError::invalid(
            "rows",
            "empty; send at least one traversal",
        ));
    }
    for (i, r) in batch.rows.iter().enumerate() {
        let at = |f: &str| format!("rows[{i}].{f}");
        if !protocol::TRAVERSAL_DIRECTIONS.contains(&r.direction.as_str()) {
            return Err(ServerError::invalid(
                at("direction"),
                format!(
                    "`{}` is not one of {}",
                    r.direction,
                    protocol::TRAVERSAL_DIRECTIONS.join(", ")
                ),
            ));
        }
        if r.name.is_empty() {
            return Err(ServerError::invalid(at("name"), "must not be empty"));
        }
        locomotion::spec::check_text(&r.name).map_err(|p| ServerError::invalid(at("name"), p))?;
        let v = &r.recovery;
        for (f, x) in [
            ("recovery.distance", v.distance),
            ("recovery.seconds", v.seconds),
            ("recovery.work_pos", v.work_pos),
            ("recovery.work_neg", v.work_neg),
            ("recovery.speed", v.speed),
        ] {
            if !(x.is_finite() && x >= 0.0) {
                return Err(ServerError::invalid(
                    at(f),
                    format!("must be a finite number ≥ 0, got {x}"),
                ));
            }
        }
    }
    let (stored, already) = s.store.add_traversals(id, &batch.rows).await?;
    let status = if stored > 0 {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    Ok((
        status,
        axum::Json(TraversalsStored {
            stored,
            already_stored: already,
        }),
    )
        .into_response())
}

/// The answer to a traversal import.
#[derive(Serialize, ToSchema)]
struct TraversalsStored {
    /// Traversals stored now.
    stored: u64,
    /// Traversals that were already stored (skipped).
    already_stored: u64,
}

/// `GET /api/studies/{id}/traversals`.
#[utoipa::path(
    get, path = "/api/studies/{id}/traversals", tag = "hardware",
    params(("id" = i64, Path, description = "Study id", minimum = 1)),
    responses(
        (status = 200, description = "The hardware traversals imported with the study", body = [TraversalRow<Recovery>]),
    ),
    security((), ("submit" = []), ("worker" = []))
)]
async fn list_traversals(
    State(s): Shared,
    _read: ReadAccess,
    StudyId(id): StudyId,
) -> Result<Response> {
    s.store.study(id).await?;
    Ok(axum::Json(s.store.traversals(id).await?).into_response())
}

#[utoipa::path(
    post, path = "/api/studies", tag = "studies",
    request_body = SubmitStudy,
    params(("idempotency-key" = Option<String>, Header, description = "Makes the submission idempotent: the same key and body answer the first study (200), the same key with another body is refused")),
    responses(
        (status = 201, description = "The study and its runs, queued", body = Submitted),
        (status = 200, description = "The same keyed submission again: the study it made; nothing new", body = Submitted),
    ),
    security(("submit" = []))
)]
async fn create_study(
    State(s): Shared,
    _auth: SubmitToken,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response> {
    let key = match headers.get(IDEMPOTENCY_HEADER) {
        None => None,
        // The rule of every other printed name (no control characters, at
        // most 200 characters), and not empty.
        Some(v) => {
            let k = v
                .to_str()
                .ok()
                .map(str::trim)
                .filter(|k| !k.is_empty() && locomotion::spec::check_text(k).is_ok());
            Some(k.ok_or_else(|| {
                ServerError::invalid("Idempotency-Key", "must be 1 to 200 printable characters")
            })?)
        }
    };
    let sub: SubmitStudy = parse_body(&body)?;
    let (study, source, format) = parse_definition(&sub.definition)?;
    if sub.scale.trim().is_empty() {
        return Err(ServerError::invalid("scale", "must name a scale"));
    }
    if !study.scales.contains_key(&sub.scale) {
        let known: Vec<&str> = study.scales.keys().map(String::as_str).collect();
        return Err(ServerError::invalid(
            "scale",
            format!(
                "`{}` is not a scale of study `{}` (known: {})",
                sub.scale,
                study.name,
                known.join(", ")
            ),
        ));
    }
    let seeds = sub.seeds.clone().unwrap_or_else(|| study.seeds.clone());
    if seeds.is_empty() {
        return Err(ServerError::invalid("seeds", "must hold at least one seed"));
    }
    if let Some(i) = seeds.iter().position(|s| *s > i64::MAX as u64) {
        return Err(ServerError::invalid(
            format!("seeds[{i}]"),
            format!("must be at most {}", i64::MAX),
        ));
    }
    let mut seen = std::collections::HashSet::new();
    if let Some(d) = seeds.iter().find(|s| !seen.insert(**s)) {
        return Err(ServerError::invalid(
            "seeds",
            format!("seed {d} is listed twice"),
        ));
    }
    let all: Vec<String> = study.conditions.iter().map(|(c, _)| c.clone()).collect();
    let conditions = match &sub.conditions {
        None => all.clone(),
        Some(list) => {
            if list.is_empty() {
                return Err(ServerError::invalid(
                    "conditions",
                    "must hold at least one condition (or be left out for all)",
                ));
            }
            for (i, c) in list.iter().enumerate() {
                if !all.contains(c) {
                    return Err(ServerError::invalid(
                        format!("conditions[{i}]"),
                        format!(
                            "`{c}` is not a condition of study `{}` (known: {})",
                            study.name,
                            all.join(", ")
                        ),
                    ));
                }
            }
            let mut seen = std::collections::HashSet::new();
            if let Some(d) = list.iter().find(|c| !seen.insert(c.as_str())) {
                return Err(ServerError::invalid(
                    "conditions",
                    format!("`{d}` is listed twice"),
                ));
            }
            // Definition order, so tables read the same whatever the request's order.
            all.iter().filter(|c| list.contains(c)).cloned().collect()
        }
    };
    let max_attempts = sub.max_attempts.unwrap_or(DEFAULT_MAX_ATTEMPTS);
    if !(1..=100).contains(&max_attempts) {
        return Err(ServerError::invalid(
            "max_attempts",
            format!("must be between 1 and 100, got {max_attempts}"),
        ));
    }
    // Only a keyed submission needs its body's digest.
    let idempotency = key.map(|k| {
        use sha2::Digest;
        let sha: String = sha2::Sha256::digest(&body)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        (k.to_string(), sha)
    });
    let (out, created) = s
        .store
        .create_study(NewStudy {
            study,
            source,
            source_format: format,
            scale: sub.scale,
            seeds,
            conditions,
            overrides: sub.set,
            max_attempts,
            idempotency,
        })
        .await?;
    if !created {
        // The same submission again: the study it made, created nothing.
        return Ok((StatusCode::OK, axum::Json(out)).into_response());
    }
    tracing::info!("study {} submitted: {} runs", out.study, out.runs);
    Ok((StatusCode::CREATED, axum::Json(out)).into_response())
}

#[derive(Deserialize)]
struct StudiesQuery {
    before: Option<String>,
    limit: Option<String>,
}

#[utoipa::path(
    get, path = "/api/studies", tag = "studies",
    params(
        ("limit" = Option<i64>, Query, description = "Page size", minimum = 1, maximum = 1000),
        ("before" = Option<i64>, Query, description = "Only studies with a smaller id (the cursor of the previous page)", minimum = 1),
    ),
    responses(
        (status = 200, description = "Studies, newest first, with their run counts by status; a full page names the next in `x-next-page`", body = Vec<StudyInfo>,
            headers(("x-next-page" = String, description = "The query of the next page (`before=ID`)"))),
    ),
    security((), ("submit" = []), ("worker" = []))
)]
async fn list_studies(
    State(s): Shared,
    _read: ReadAccess,
    Query(q): Query<StudiesQuery>,
) -> Result<Response> {
    let before = q
        .before
        .as_deref()
        .map(|v| parse_id("before", v))
        .transpose()?;
    let limit = page_limit(q.limit.as_deref())?;
    let studies = s.store.studies(before, limit).await?;
    let next = studies.last().map(|st| format!("before={}", st.id));
    Ok(page(&studies, limit, next))
}

#[utoipa::path(
    get, path = "/api/studies/{id}", tag = "studies",
    params(("id" = i64, Path, description = "Study id", minimum = 1)),
    responses(
        (status = 200, description = "The study, its condition labels, overrides and definition", body = StudyDetail),
    ),
    security((), ("submit" = []), ("worker" = []))
)]
async fn get_study(State(s): Shared, _read: ReadAccess, StudyId(id): StudyId) -> Result<Response> {
    Ok(axum::Json(s.store.study(id).await?).into_response())
}

#[utoipa::path(
    get, path = "/api/studies/{id}/tables", tag = "results",
    params(("id" = i64, Path, description = "Study id", minimum = 1)),
    responses(
        (status = 200, description = "The tables a study can be exported as", body = Vec<TableEntry>),
    ),
    security((), ("submit" = []), ("worker" = []))
)]
async fn list_tables(
    State(s): Shared,
    _read: ReadAccess,
    StudyId(id): StudyId,
) -> Result<Response> {
    s.store.study(id).await?;
    let list: Vec<_> = tables::TABLES
        .iter()
        .map(|t| TableEntry {
            name: t.name,
            description: t.description,
            paper_names: t.paper_names.to_vec(),
            csv: format!("/api/studies/{id}/tables/{}?format=csv", t.name),
            latex: format!("/api/studies/{id}/tables/{}?format=latex", t.name),
        })
        .collect();
    Ok(axum::Json(list).into_response())
}

/// One table of `GET /api/studies/{id}/tables`.
#[derive(Serialize, ToSchema)]
struct TableEntry {
    /// Its name.
    name: &'static str,
    /// What it holds.
    description: &'static str,
    /// The paper's names for it.
    paper_names: Vec<&'static str>,
    /// Its CSV.
    csv: String,
    /// Its LaTeX.
    latex: String,
}

#[derive(Deserialize)]
struct TableQuery {
    format: Option<String>,
}

#[utoipa::path(
    get, path = "/api/studies/{id}/tables/{name}", tag = "results",
    params(
        ("id" = i64, Path, description = "Study id", minimum = 1),
        ("name" = TableName, Path, description = "A table of `GET /api/studies/{id}/tables` (or one of the paper's names for it)"),
        ("format" = Option<TableFormat>, Query, description = "json (the default), csv or latex"),
    ),
    responses(
        (status = 200, description = "The table", content(
            (Object = "application/json"),
            (String = "text/csv"),
            (String = "application/x-latex"),
        )),
        (status = 404, description = "No such study or table", body = ApiError),
    ),
    security((), ("submit" = []), ("worker" = []))
)]
async fn get_table(
    State(s): Shared,
    _read: ReadAccess,
    StudyId(id): StudyId,
    Path((_, name)): Path<(String, String)>,
    Query(q): Query<TableQuery>,
) -> Result<Response> {
    let detail = s.store.study(id).await?;
    // The paper's names (appf1, omni, …) are accepted as well as ours.
    let def = tables::resolve(&name).ok_or_else(|| ServerError::not_found("table", &name))?;
    let records = StudyRecords::load(&s.store, id, def.reads == tables::Reads::Curves).await?;
    let name = def.name;
    let table = tables::build(
        name,
        &detail.info.name,
        &detail.condition_labels,
        &records.inputs(),
    )
    .ok_or_else(|| ServerError::not_found("table", name))?;
    let format = match q.format.as_deref() {
        None => TableFormat::Json,
        Some(raw) => TableFormat::parse(raw).ok_or_else(|| {
            ServerError::invalid("format", format!("`{raw}` is not one of csv, latex, json"))
        })?,
    };
    let (body, kind, ext) = match format {
        TableFormat::Csv => (table.to_csv(), "text/csv; charset=utf-8", "csv"),
        TableFormat::Latex | TableFormat::Tex => (
            table.to_latex(),
            "application/x-latex; charset=utf-8",
            "tex",
        ),
        TableFormat::Json => return Ok(axum::Json(table).into_response()),
    };
    Ok(download(body, kind, &format!("{}.{ext}", table.name)))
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

/// What a study's tables and figures are built from: its episodes, or its
/// step curves for those that read them, and each condition's θ_init.
struct StudyRecords {
    episodes: Vec<StudyEpisode>,
    curves: Vec<(String, u64, u64, analysis::emergence::Curve)>,
    tilts: std::collections::BTreeMap<String, f64>,
    factors: std::collections::BTreeMap<String, (bool, bool)>,
    full: Option<String>,
    tilt_pairs: Vec<(String, String)>,
    amp_rewards: std::collections::BTreeMap<String, locomotion::spec::AmpReward>,
    traversals: Vec<protocol::TraversalRow<locomotion::hardware::Recovery>>,
}

impl StudyRecords {
    async fn load(store: &Store, id: i64, curves: bool) -> Result<StudyRecords> {
        let (episodes, curves) = if curves {
            (Vec::new(), store.study_step_curves(id).await?)
        } else {
            (store.study_episodes(id).await?, Vec::new())
        };
        let definition = store.study_definition(id).await?;
        let (tilts, factors) = (definition.tilts(), definition.factors());
        let full = definition.full_method().map(str::to_string);
        let (tilt_pairs, amp_rewards) =
            (definition.tilt_isolating_pairs(), definition.amp_rewards());
        Ok(StudyRecords {
            episodes,
            curves,
            tilts,
            factors,
            full,
            tilt_pairs,
            amp_rewards,
            traversals: store.traversals(id).await?,
        })
    }

    fn inputs(&self) -> tables::Inputs<'_> {
        tables::Inputs {
            episodes: &self.episodes,
            curves: &self.curves,
            tilts: &self.tilts,
            factors: &self.factors,
            full: self.full.as_deref(),
            tilt_pairs: &self.tilt_pairs,
            amp_rewards: &self.amp_rewards,
            traversals: &self.traversals,
        }
    }
}

#[utoipa::path(
    get, path = "/api/studies/{id}/figures", tag = "results",
    params(("id" = i64, Path, description = "Study id", minimum = 1)),
    responses(
        (status = 200, description = "The figures of a study", body = Vec<FigureEntry>),
    ),
    security((), ("submit" = []), ("worker" = []))
)]
async fn list_figures(
    State(s): Shared,
    _read: ReadAccess,
    StudyId(id): StudyId,
) -> Result<Response> {
    s.store.study(id).await?;
    let list: Vec<_> = figures::FIGURES
        .iter()
        .map(|f| FigureEntry {
            name: f.name,
            description: f.description,
            svg: format!("/api/studies/{id}/figures/{}.svg", f.name),
        })
        .collect();
    Ok(axum::Json(list).into_response())
}

/// One figure of `GET /api/studies/{id}/figures`.
#[derive(Serialize, ToSchema)]
struct FigureEntry {
    /// Its name.
    name: &'static str,
    /// What it shows.
    description: &'static str,
    /// Its SVG.
    svg: String,
}

#[derive(Deserialize)]
struct FigureQuery {
    download: Option<String>,
}

#[utoipa::path(
    get, path = "/api/studies/{id}/figures/{file}", tag = "results",
    params(
        ("id" = i64, Path, description = "Study id", minimum = 1),
        ("file" = FigureFile, Path, description = "A figure of `GET /api/studies/{id}/figures`, with or without `.svg`"),
        ("download" = Option<String>, Query, description = "Present: sent as an attachment"),
    ),
    responses(
        (status = 200, description = "The figure", content((String = "image/svg+xml"))),
        (status = 404, description = "No such study or figure", body = ApiError),
    ),
    security((), ("submit" = []), ("worker" = []))
)]
async fn get_figure(
    State(s): Shared,
    _read: ReadAccess,
    StudyId(id): StudyId,
    Path((_, file)): Path<(String, String)>,
    Query(q): Query<FigureQuery>,
) -> Result<Response> {
    let name = file.strip_suffix(".svg").unwrap_or(&file);
    let def = figures::find(name).ok_or_else(|| ServerError::not_found("figure", name))?;
    let detail = s.store.study(id).await?;
    let records = StudyRecords::load(&s.store, id, def.reads == tables::Reads::Curves).await?;
    let svg = figures::render(name, &detail.condition_labels, &records.inputs())
        .ok_or_else(|| ServerError::not_found("figure", name))?
        .map_err(ServerError::Figure)?;
    if q.download.is_some() {
        let file = format!("{}_{name}.svg", detail.info.name);
        return Ok(download(svg, "image/svg+xml", &file));
    }
    let mut resp = svg.into_response();
    resp.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("image/svg+xml"),
    );
    Ok(resp)
}

#[derive(Deserialize)]
struct RunsQuery {
    study: Option<String>,
    status: Option<String>,
    after: Option<String>,
    limit: Option<String>,
}

/// The name of the response header that carries the next page's cursor
/// (`after=` for runs, `before=` for studies) when a page is full.
pub const NEXT_PAGE_HEADER: &str = "x-next-page";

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

#[utoipa::path(
    get, path = "/api/runs", tag = "runs",
    params(
        ("study" = Option<i64>, Query, description = "Only this study's runs", minimum = 1),
        ("status" = Option<RunStatus>, Query, description = "Only runs in this state"),
        ("after" = Option<i64>, Query, description = "Only runs with a larger id (the cursor of the previous page)", minimum = 1),
        ("limit" = Option<i64>, Query, description = "Page size", minimum = 1, maximum = 1000),
    ),
    responses(
        (status = 200, description = "Runs, oldest first; a full page names the next in `x-next-page`", body = Vec<RunInfo>,
            headers(("x-next-page" = String, description = "The query of the next page (`after=ID`)"))),
    ),
    security((), ("submit" = []), ("worker" = []))
)]
async fn list_runs(
    State(s): Shared,
    _read: ReadAccess,
    Query(q): Query<RunsQuery>,
) -> Result<Response> {
    let study = q
        .study
        .as_deref()
        .map(|v| parse_id("study", v))
        .transpose()?;
    let status = match q.status.as_deref() {
        None => None,
        Some(v) => Some(RunStatus::parse(v).ok_or_else(|| {
            ServerError::invalid(
                "status",
                format!("`{v}` is not one of queued, running, succeeded, failed, cancelled"),
            )
        })?),
    };
    let after = q
        .after
        .as_deref()
        .map(|v| parse_id("after", v))
        .transpose()?;
    let limit = page_limit(q.limit.as_deref())?;
    let runs = s
        .store
        .runs(&RunFilter {
            study,
            status,
            after,
            limit,
        })
        .await?;
    let next = runs.last().map(|r| format!("after={}", r.id));
    Ok(page(&runs, limit, next))
}

#[utoipa::path(
    get, path = "/api/runs/{id}", tag = "runs",
    params(("id" = i64, Path, description = "Run id", minimum = 1)),
    responses((status = 200, description = "The run", body = RunInfo)),
    security((), ("submit" = []), ("worker" = []))
)]
async fn get_run(State(s): Shared, _read: ReadAccess, RunId(id): RunId) -> Result<Response> {
    Ok(axum::Json(s.store.run(id).await?).into_response())
}

#[utoipa::path(
    post, path = "/api/runs/{id}/cancel", tag = "runs",
    params(("id" = i64, Path, description = "Run id", minimum = 1)),
    responses(
        (status = 200, description = "Cancelled (its worker hears at its next heartbeat)", body = RunInfo), (status = 409, description = "The run has already ended", body = ApiError),
    ),
    security(("submit" = []))
)]
async fn cancel_run(State(s): Shared, _auth: SubmitToken, RunId(id): RunId) -> Result<Response> {
    Ok(axum::Json(s.store.cancel(id).await?).into_response())
}

#[utoipa::path(
    post, path = "/api/runs/{id}/retry", tag = "runs",
    params(("id" = i64, Path, description = "Run id", minimum = 1)),
    responses(
        (status = 200, description = "Queued again with fresh attempts", body = RunInfo), (status = 409, description = "The run has not failed or been cancelled", body = ApiError),
    ),
    security(("submit" = []))
)]
async fn retry_run(State(s): Shared, _auth: SubmitToken, RunId(id): RunId) -> Result<Response> {
    Ok(axum::Json(s.store.retry(id).await?).into_response())
}

#[utoipa::path(
    get, path = "/api/runs/{id}/curve", tag = "runs",
    params(("id" = i64, Path, description = "Run id", minimum = 1)),
    responses(
        (status = 200, description = "The training log, one object per update (`locomotion::run::UpdateLog`)", body = Vec<Object>),
    ),
    security((), ("submit" = []), ("worker" = []))
)]
async fn run_curve(State(s): Shared, _read: ReadAccess, RunId(id): RunId) -> Result<Response> {
    Ok(axum::Json(s.store.curve(id).await?).into_response())
}

#[utoipa::path(
    get, path = "/api/runs/{id}/episodes", tag = "runs",
    params(("id" = i64, Path, description = "Run id", minimum = 1)),
    responses(
        (status = 200, description = "The evaluation episodes, one record each", body = Vec<EpisodeRow>),
    ),
    security((), ("submit" = []), ("worker" = []))
)]
async fn run_episodes(State(s): Shared, _read: ReadAccess, RunId(id): RunId) -> Result<Response> {
    Ok(axum::Json(s.store.episodes(id).await?).into_response())
}

#[utoipa::path(
    post, path = "/api/worker/claim", tag = "worker",
    request_body = ClaimRequest,
    responses(
        (status = 200, description = "The oldest queued run, under a lease", body = Claim),
        (status = 204, description = "Nothing is queued"),
    ),
    security(("worker" = []))
)]
async fn claim(State(s): Shared, _auth: WorkerToken, body: Bytes) -> Result<Response> {
    let req: ClaimRequest = parse_body(&body)?;
    if req.worker.trim().is_empty() {
        return Err(ServerError::invalid("worker", "must name the worker"));
    }
    match s.store.claim(&req.worker, s.lease_seconds).await? {
        Some(c) => {
            tracing::info!(
                "run {} claimed by {} (attempt {})",
                c.run,
                req.worker,
                c.attempt
            );
            Ok(axum::Json(c).into_response())
        }
        None => Ok(StatusCode::NO_CONTENT.into_response()),
    }
}

#[utoipa::path(
    post, path = "/api/worker/runs/{id}/heartbeat", tag = "worker",
    params(("id" = i64, Path, description = "Run id", minimum = 1)),
    request_body = Lease,
    responses(
        (status = 200, description = "The lease renewed; whether the run was cancelled", body = HeartbeatReply),
    ),
    security(("worker" = []))
)]
async fn heartbeat(
    State(s): Shared,
    _auth: WorkerToken,
    RunId(id): RunId,
    body: Bytes,
) -> Result<Response> {
    let l: Lease = parse_body(&body)?;
    Ok(axum::Json(s.store.heartbeat(id, &l.lease, s.lease_seconds).await?).into_response())
}

#[utoipa::path(
    post, path = "/api/worker/runs/{id}/curve", tag = "worker",
    params(("id" = i64, Path, description = "Run id", minimum = 1)),
    request_body = CurveBatch,
    responses(
        (status = 200, description = "Stored (an update already stored is skipped)", body = RowsStored),
    ),
    security(("worker" = []))
)]
async fn add_curve(
    State(s): Shared,
    _auth: WorkerToken,
    RunId(id): RunId,
    body: Bytes,
) -> Result<Response> {
    let b: CurveBatch = parse_body(&body)?;
    let rows = b
        .rows
        .iter()
        .enumerate()
        .map(|(i, r)| {
            // `update` first: the row's key, and the one a client most
            // often gets wrong.
            if r.get("update")
                .and_then(serde_json::Value::as_i64)
                .is_none_or(|u| u < 1)
            {
                return Err(ServerError::invalid(
                    format!("rows[{i}].update"),
                    "every row needs an integer `update` ≥ 1",
                ));
            }
            serde_path_to_error::deserialize::<_, locomotion::run::UpdateLog>(r).map_err(|e| {
                let problem = match e.path().to_string() {
                    p if p == "." => e.inner().to_string(),
                    p => format!("{p}: {}", e.inner()),
                };
                ServerError::invalid(format!("rows[{i}]"), problem)
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let new = s.store.add_curve(id, &b.lease, &rows).await?;
    Ok(axum::Json(RowsStored {
        stored: new,
        sent: b.rows.len(),
    })
    .into_response())
}

#[utoipa::path(
    post, path = "/api/worker/runs/{id}/episodes", tag = "worker",
    params(("id" = i64, Path, description = "Run id", minimum = 1)),
    request_body = EpisodeBatch,
    responses(
        (status = 200, description = "Stored (an episode already stored is skipped)", body = RowsStored),
    ),
    security(("worker" = []))
)]
async fn add_episodes(
    State(s): Shared,
    _auth: WorkerToken,
    RunId(id): RunId,
    body: Bytes,
) -> Result<Response> {
    let b: EpisodeBatch = parse_body(&body)?;
    // Typed here, so a record the tables could not read is refused whole
    // (422 naming the row and field) before anything is written.
    let rows = b
        .rows
        .iter()
        .enumerate()
        .map(|(i, r)| {
            Ok(protocol::EpisodeRow {
                protocol: r.protocol.clone(),
                speed: r.speed,
                episode: r.episode,
                record: locomotion::metrics::EpisodeRecord::from_json(&r.record)
                    .map_err(|e| ServerError::invalid(format!("rows[{i}].record"), e))?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let new = s.store.add_episodes(id, &b.lease, &rows).await?;
    Ok(axum::Json(RowsStored {
        stored: new,
        sent: b.rows.len(),
    })
    .into_response())
}

/// The answer to a batch of curve rows or episodes.
#[derive(Serialize, ToSchema)]
struct RowsStored {
    /// Rows stored now.
    stored: u64,
    /// Rows sent (those not stored were already).
    sent: usize,
}

/// The answer to a checkpoint upload.
#[derive(Serialize, ToSchema)]
struct CheckpointStored {
    /// Its update.
    update: i64,
    /// Its size [bytes].
    bytes: usize,
}

use protocol::LEASE_HEADER;

fn lease_header(headers: &HeaderMap) -> Result<String> {
    headers
        .get(LEASE_HEADER)
        .and_then(|v| v.to_str().ok())
        .map(str::to_string)
        .ok_or_else(|| ServerError::invalid(LEASE_HEADER, "missing: send the claim's lease"))
}

#[derive(Deserialize)]
struct CheckpointQuery {
    update: Option<String>,
}

#[utoipa::path(
    put, path = "/api/worker/runs/{id}/checkpoint", tag = "worker",
    params(
        ("id" = i64, Path, description = "Run id", minimum = 1),
        ("x-pdwlab-lease" = String, Header, description = "The claim's lease (`protocol::LEASE_HEADER`)"),
        ("update" = i64, Query, description = "The update the checkpoint is of: within [the last checkpoint's, the scale's updates]", minimum = 1),
    ),
    request_body(content = Vec<u8>, content_type = "application/octet-stream", description = "The checkpoint (safetensors)"),
    responses(
        (status = 200, description = "Stored: the run's resume point", body = CheckpointStored),
    ),
    security(("worker" = []))
)]
async fn put_checkpoint(
    State(s): Shared,
    _auth: WorkerToken,
    headers: HeaderMap,
    RunId(id): RunId,
    Query(q): Query<CheckpointQuery>,
    body: Bytes,
) -> Result<Response> {
    let lease = lease_header(&headers)?;
    let raw = q
        .update
        .ok_or_else(|| ServerError::invalid("update", "missing: ?update=N"))?;
    let update = raw
        .parse::<i64>()
        .map_err(|_| ServerError::invalid("update", format!("`{raw}` is not an integer")))?;
    s.store.save_checkpoint(id, &lease, update, &body).await?;
    Ok(axum::Json(CheckpointStored {
        update,
        bytes: body.len(),
    })
    .into_response())
}

#[utoipa::path(
    get, path = "/api/worker/runs/{id}/checkpoint", tag = "worker",
    params(
        ("id" = i64, Path, description = "Run id", minimum = 1),
        ("x-pdwlab-lease" = String, Header, description = "The claim's lease (`protocol::LEASE_HEADER`)"),
    ),
    responses(
        (status = 200, description = "The run's latest checkpoint", content_type = "application/octet-stream", body = Vec<u8>,
            headers(("x-pdwlab-update" = i64, description = "Its update (`protocol::UPDATE_HEADER`)"))), (status = 404, description = "No such run or checkpoint", body = ApiError),
    ),
    security(("worker" = []))
)]
async fn get_checkpoint(
    State(s): Shared,
    _auth: WorkerToken,
    headers: HeaderMap,
    RunId(id): RunId,
) -> Result<Response> {
    let lease = lease_header(&headers)?;
    s.store.verify_lease(id, &lease).await?;
    let (update, path) = s
        .store
        .checkpoint(id)
        .await?
        .ok_or_else(|| ServerError::not_found("checkpoint of run", id))?;
    let bytes = tokio::fs::read(&path)
        .await
        .map_err(|e| ServerError::io(&path, e))?;
    let mut resp = bytes.into_response();
    resp.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/octet-stream"),
    );
    if let Ok(v) = HeaderValue::from_str(&update.to_string()) {
        resp.headers_mut().insert(protocol::UPDATE_HEADER, v);
    }
    Ok(resp)
}

#[utoipa::path(
    post, path = "/api/worker/runs/{id}/complete", tag = "worker",
    params(("id" = i64, Path, description = "Run id", minimum = 1)),
    request_body = Lease,
    responses(
        (status = 200, description = "Succeeded", body = RunInfo), (status = 409, description = "Not this lease's, or updates or episodes are missing", body = ApiError),
    ),
    security(("worker" = []))
)]
async fn complete(
    State(s): Shared,
    _auth: WorkerToken,
    RunId(id): RunId,
    body: Bytes,
) -> Result<Response> {
    let l: Lease = parse_body(&body)?;
    s.store.complete(id, &l.lease).await?;
    tracing::info!("run {id} succeeded");
    Ok(axum::Json(s.store.run(id).await?).into_response())
}

#[utoipa::path(
    post, path = "/api/worker/runs/{id}/fail", tag = "worker",
    params(("id" = i64, Path, description = "Run id", minimum = 1)),
    request_body = FailRequest,
    responses(
        (status = 200, description = "Queued again while attempts remain, else failed", body = RunInfo),
    ),
    security(("worker" = []))
)]
async fn fail(
    State(s): Shared,
    _auth: WorkerToken,
    RunId(id): RunId,
    body: Bytes,
) -> Result<Response> {
    let f: FailRequest = parse_body(&body)?;
    let status = s.store.fail(id, &f.lease, &f.reason, f.permanent).await?;
    tracing::warn!(
        "run {id} attempt failed ({}): {}",
        status.as_str(),
        f.reason
    );
    Ok(axum::Json(s.store.run(id).await?).into_response())
}

#[utoipa::path(
    post, path = "/api/worker/runs/{id}/release", tag = "worker",
    params(("id" = i64, Path, description = "Run id", minimum = 1)),
    request_body = Lease,
    responses(
        (status = 200, description = "Queued again, the attempt given back (a stopped worker)", body = RunInfo),
    ),
    security(("worker" = []))
)]
async fn release(
    State(s): Shared,
    _auth: WorkerToken,
    RunId(id): RunId,
    body: Bytes,
) -> Result<Response> {
    let l: Lease = parse_body(&body)?;
    s.store.release(id, &l.lease).await?;
    tracing::info!("run {id} released back to the queue");
    Ok(axum::Json(s.store.run(id).await?).into_response())
}
