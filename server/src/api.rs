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
use axum::routing::{get, post};
use locomotion::Study;
use protocol::{
    ClaimRequest, CurveBatch, EpisodeBatch, FailRequest, Lease, RunStatus, SubmitStudy,
};
use serde::Deserialize;
use serde::de::DeserializeOwned;
use serde_json::json;

use crate::error::{Result, ServerError};
use crate::store::{DEFAULT_MAX_ATTEMPTS, NewStudy, RunFilter, Store, StudyEpisode};
use crate::{Tokens, figures, openapi, tables, web};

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

/// The whole application.
pub fn router(state: Arc<AppState>) -> Router {
    let checkpoint_limit = state.max_checkpoint_bytes;
    let deadline = state.request_timeout;
    Router::new()
        .route("/api/health", get(health))
        .route("/api/openapi.json", get(openapi_doc))
        .route("/api/studies", get(list_studies).post(create_study))
        .route("/api/studies/{id}", get(get_study))
        .route(
            "/api/studies/{id}/traversals",
            get(list_traversals).post(add_traversals),
        )
        .route("/api/studies/{id}/tables", get(list_tables))
        .route("/api/studies/{id}/tables/{name}", get(get_table))
        .route("/api/studies/{id}/figures", get(list_figures))
        .route("/api/studies/{id}/figures/{file}", get(get_figure))
        .route("/api/runs", get(list_runs))
        .route("/api/runs/{id}", get(get_run))
        .route("/api/runs/{id}/cancel", post(cancel_run))
        .route("/api/runs/{id}/retry", post(retry_run))
        .route("/api/runs/{id}/curve", get(run_curve))
        .route("/api/runs/{id}/episodes", get(run_episodes))
        .route("/api/worker/claim", post(claim))
        .route("/api/worker/runs/{id}/heartbeat", post(heartbeat))
        .route("/api/worker/runs/{id}/curve", post(add_curve))
        .route(
            "/api/worker/runs/{id}/episodes",
            post(add_episodes).layer(DefaultBodyLimit::max(protocol::MAX_JSON_BODY)),
        )
        .route(
            "/api/worker/runs/{id}/checkpoint",
            get(get_checkpoint)
                .put(put_checkpoint)
                .layer(DefaultBodyLimit::max(checkpoint_limit)),
        )
        .route("/api/worker/runs/{id}/complete", post(complete))
        .route("/api/worker/runs/{id}/fail", post(fail))
        .route("/api/worker/runs/{id}/release", post(release))
        .route("/", get(web::index))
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

fn parse_id(what: &'static str, raw: &str) -> Result<i64> {
    raw.parse::<i64>()
        .ok()
        .filter(|v| *v > 0)
        .ok_or_else(|| ServerError::invalid(what, format!("`{raw}` is not a positive integer id")))
}

async fn health(State(s): Shared) -> Response {
    let db = s.store.healthy().await;
    let code = if db {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (
        code,
        axum::Json(json!({
            "status": if db { "ok" } else { "degraded" },
            "database": if db { "ok" } else { "unreachable" },
            "version": env!("CARGO_PKG_VERSION"),
        })),
    )
        .into_response()
}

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
async fn add_traversals(
    State(s): Shared,
    _auth: SubmitToken,
    Path(id): Path<String>,
    body: Bytes,
) -> Result<Response> {
    use locomotion::hardware::Recovery;
    let id = parse_id("study", &id)?;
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
        axum::Json(json!({ "stored": stored, "already_stored": already })),
    )
        .into_response())
}

/// `GET /api/studies/{id}/traversals`.
async fn list_traversals(
    State(s): Shared,
    _read: ReadAccess,
    Path(id): Path<String>,
) -> Result<Response> {
    let id = parse_id("study", &id)?;
    s.store.study(id).await?;
    Ok(axum::Json(s.store.traversals(id).await?).into_response())
}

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

async fn get_study(
    State(s): Shared,
    _read: ReadAccess,
    Path(id): Path<String>,
) -> Result<Response> {
    let id = parse_id("study", &id)?;
    Ok(axum::Json(s.store.study(id).await?).into_response())
}

async fn list_tables(
    State(s): Shared,
    _read: ReadAccess,
    Path(id): Path<String>,
) -> Result<Response> {
    let id = parse_id("study", &id)?;
    s.store.study(id).await?;
    let list: Vec<_> = tables::TABLES
        .iter()
        .map(|(name, what)| {
            let paper: Vec<&str> = tables::PAPER_NAMES
                .iter()
                .filter(|(_, ours)| ours == name)
                .map(|(p, _)| *p)
                .collect();
            json!({
                "name": name,
                "description": what,
                "paper_names": paper,
                "csv": format!("/api/studies/{id}/tables/{name}?format=csv"),
                "latex": format!("/api/studies/{id}/tables/{name}?format=latex"),
            })
        })
        .collect();
    Ok(axum::Json(list).into_response())
}

#[derive(Deserialize)]
struct TableQuery {
    format: Option<String>,
}

async fn get_table(
    State(s): Shared,
    _read: ReadAccess,
    Path((id, name)): Path<(String, String)>,
    Query(q): Query<TableQuery>,
) -> Result<Response> {
    let id = parse_id("study", &id)?;
    let detail = s.store.study(id).await?;
    // The paper's names (appf1, omni, …) are accepted as well as ours.
    let name = tables::resolve(&name).ok_or_else(|| ServerError::not_found("table", &name))?;
    let records = StudyRecords::load(&s.store, id, tables::needs_curves(name)).await?;
    let table = tables::build(
        name,
        &detail.info.name,
        &detail.condition_labels,
        &records.inputs(),
    )
    .ok_or_else(|| ServerError::not_found("table", name))?;
    let (body, kind, ext) = match q.format.as_deref().unwrap_or("json") {
        "csv" => (table.to_csv(), "text/csv; charset=utf-8", "csv"),
        "latex" | "tex" => (
            table.to_latex(),
            "application/x-latex; charset=utf-8",
            "tex",
        ),
        "json" => {
            return Ok(axum::Json(table).into_response());
        }
        other => {
            return Err(ServerError::invalid(
                "format",
                format!("`{other}` is not one of csv, latex, json"),
            ));
        }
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
        let conditions = &definition.conditions;
        // θ_init [deg], 0 without the tilted-gravity field.
        let tilts = conditions
            .iter()
            .map(|(cid, c)| (cid.clone(), if c.tilt { c.theta_init_deg } else { 0.0 }))
            .collect();
        // The 2 × 2 factors: any part of the PDW-inspired curriculum, and AMP.
        let factors = conditions
            .iter()
            .map(|(cid, c)| {
                let curriculum =
                    c.tilt || c.velocity_band || c.positive_work || c.command_curriculum;
                (cid.clone(), (curriculum, c.amp))
            })
            .collect();
        // The full method: tilt, band and positive-work penalty together,
        // other than the baseline (the first condition).
        let full = conditions
            .iter()
            .skip(1)
            .find(|(_, c)| c.tilt && c.velocity_band && c.positive_work)
            .map(|(cid, _)| cid.clone());
        // The tilt-isolating pairs (Sec. V-C): those the study file names, or
        // else each tilted condition with the one that is the same in
        // everything but the tilted-gravity field.
        let derived: Vec<(String, String)> = conditions
            .iter()
            .filter(|(_, c)| c.tilt)
            .filter_map(|(tid, t)| {
                let flat = locomotion::Condition {
                    tilt: false,
                    label: String::new(),
                    ..t.clone()
                };
                conditions
                    .iter()
                    .find(|(_, c)| {
                        !c.tilt
                            && locomotion::Condition {
                                label: String::new(),
                                // θ values are inert without the tilt.
                                theta_init_deg: t.theta_init_deg,
                                theta_back_deg: t.theta_back_deg,
                                ..c.clone()
                            } == flat
                    })
                    .map(|(fid, _)| (fid.clone(), tid.clone()))
            })
            .collect();
        let tilt_pairs = if definition.tilt_pairs.is_empty() {
            derived
        } else {
            definition.tilt_pairs.clone()
        };
        let amp_rewards = conditions
            .iter()
            .filter(|(_, c)| c.amp)
            .map(|(cid, c)| (cid.clone(), c.amp_reward))
            .collect();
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

async fn list_figures(
    State(s): Shared,
    _read: ReadAccess,
    Path(id): Path<String>,
) -> Result<Response> {
    let id = parse_id("study", &id)?;
    s.store.study(id).await?;
    let list: Vec<_> = figures::FIGURES
        .iter()
        .map(|(name, what)| {
            json!({
                "name": name,
                "description": what,
                "svg": format!("/api/studies/{id}/figures/{name}.svg"),
            })
        })
        .collect();
    Ok(axum::Json(list).into_response())
}

#[derive(Deserialize)]
struct FigureQuery {
    download: Option<String>,
}

async fn get_figure(
    State(s): Shared,
    _read: ReadAccess,
    Path((id, file)): Path<(String, String)>,
    Query(q): Query<FigureQuery>,
) -> Result<Response> {
    let id = parse_id("study", &id)?;
    let name = file.strip_suffix(".svg").unwrap_or(&file);
    if !figures::FIGURES.iter().any(|(n, _)| *n == name) {
        return Err(ServerError::not_found("figure", name));
    }
    let detail = s.store.study(id).await?;
    let records = StudyRecords::load(&s.store, id, figures::needs_curves(name)).await?;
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

async fn get_run(State(s): Shared, _read: ReadAccess, Path(id): Path<String>) -> Result<Response> {
    let id = parse_id("run", &id)?;
    Ok(axum::Json(s.store.run(id).await?).into_response())
}

async fn cancel_run(
    State(s): Shared,
    _auth: SubmitToken,
    Path(id): Path<String>,
) -> Result<Response> {
    let id = parse_id("run", &id)?;
    Ok(axum::Json(s.store.cancel(id).await?).into_response())
}

async fn retry_run(
    State(s): Shared,
    _auth: SubmitToken,
    Path(id): Path<String>,
) -> Result<Response> {
    let id = parse_id("run", &id)?;
    Ok(axum::Json(s.store.retry(id).await?).into_response())
}

async fn run_curve(
    State(s): Shared,
    _read: ReadAccess,
    Path(id): Path<String>,
) -> Result<Response> {
    let id = parse_id("run", &id)?;
    Ok(axum::Json(s.store.curve(id).await?).into_response())
}

async fn run_episodes(
    State(s): Shared,
    _read: ReadAccess,
    Path(id): Path<String>,
) -> Result<Response> {
    let id = parse_id("run", &id)?;
    Ok(axum::Json(s.store.episodes(id).await?).into_response())
}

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

async fn heartbeat(
    State(s): Shared,
    _auth: WorkerToken,
    Path(id): Path<String>,
    body: Bytes,
) -> Result<Response> {
    let id = parse_id("run", &id)?;
    let l: Lease = parse_body(&body)?;
    Ok(axum::Json(s.store.heartbeat(id, &l.lease, s.lease_seconds).await?).into_response())
}

async fn add_curve(
    State(s): Shared,
    _auth: WorkerToken,
    Path(id): Path<String>,
    body: Bytes,
) -> Result<Response> {
    let id = parse_id("run", &id)?;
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
    Ok(axum::Json(json!({ "stored": new, "sent": b.rows.len() })).into_response())
}

async fn add_episodes(
    State(s): Shared,
    _auth: WorkerToken,
    Path(id): Path<String>,
    body: Bytes,
) -> Result<Response> {
    let id = parse_id("run", &id)?;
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
    Ok(axum::Json(json!({ "stored": new, "sent": b.rows.len() })).into_response())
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

async fn put_checkpoint(
    State(s): Shared,
    _auth: WorkerToken,
    headers: HeaderMap,
    Path(id): Path<String>,
    Query(q): Query<CheckpointQuery>,
    body: Bytes,
) -> Result<Response> {
    let id = parse_id("run", &id)?;
    let lease = lease_header(&headers)?;
    let raw = q
        .update
        .ok_or_else(|| ServerError::invalid("update", "missing: ?update=N"))?;
    let update = raw
        .parse::<i64>()
        .map_err(|_| ServerError::invalid("update", format!("`{raw}` is not an integer")))?;
    s.store.save_checkpoint(id, &lease, update, &body).await?;
    Ok(axum::Json(json!({ "update": update, "bytes": body.len() })).into_response())
}

async fn get_checkpoint(
    State(s): Shared,
    _auth: WorkerToken,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Response> {
    let id = parse_id("run", &id)?;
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

async fn complete(
    State(s): Shared,
    _auth: WorkerToken,
    Path(id): Path<String>,
    body: Bytes,
) -> Result<Response> {
    let id = parse_id("run", &id)?;
    let l: Lease = parse_body(&body)?;
    s.store.complete(id, &l.lease).await?;
    tracing::info!("run {id} succeeded");
    Ok(axum::Json(s.store.run(id).await?).into_response())
}

async fn fail(
    State(s): Shared,
    _auth: WorkerToken,
    Path(id): Path<String>,
    body: Bytes,
) -> Result<Response> {
    let id = parse_id("run", &id)?;
    let f: FailRequest = parse_body(&body)?;
    let status = s.store.fail(id, &f.lease, &f.reason, f.permanent).await?;
    tracing::warn!(
        "run {id} attempt failed ({}): {}",
        status.as_str(),
        f.reason
    );
    Ok(axum::Json(s.store.run(id).await?).into_response())
}

async fn release(
    State(s): Shared,
    _auth: WorkerToken,
    Path(id): Path<String>,
    body: Bytes,
) -> Result<Response> {
    let id = parse_id("run", &id)?;
    let l: Lease = parse_body(&body)?;
    s.store.release(id, &l.lease).await?;
    tracing::info!("run {id} released back to the queue");
    Ok(axum::Json(s.store.run(id).await?).into_response())
}
