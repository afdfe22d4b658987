//! The worker protocol under `/api/worker`: claim, heartbeat, uploads,
//! checkpoints and the run's end. Every route needs the worker token,
//! checked by the router's layer ([`routes`]) before any body is read.

use super::AppState;
use super::access::{RunId, WorkerToken};
use super::{Shared, parse_body};
use crate::error::{Result, ServerError};
use axum::body::Bytes;
use axum::extract::{DefaultBodyLimit, Query, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::IntoResponse;
use axum::response::Response;
use protocol::{
    ApiError, Claim, ClaimRequest, CurveBatch, EpisodeBatch, FailRequest, GaitInfo, HeartbeatReply,
    LEASE_HEADER, Lease, RecordingInfo, RunInfo,
};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use utoipa::ToSchema;
use utoipa_axum::router::{OpenApiRouter, UtoipaMethodRouter, UtoipaMethodRouterExt};
use utoipa_axum::routes;

/// `/api/worker/…`, every route behind the worker token ([`worker_only`]).
/// The uploads' body limits are per route: episodes under
/// [`protocol::MAX_JSON_BODY`], checkpoints under the server's
/// `checkpoint_limit`.
pub(super) fn routes(checkpoint_limit: usize) -> OpenApiRouter<Arc<AppState>> {
    OpenApiRouter::new()
        .routes(worker_only(routes!(claim)))
        .routes(worker_only(routes!(heartbeat)))
        .routes(worker_only(routes!(add_curve)))
        .routes(worker_only(
            routes!(add_episodes).layer(DefaultBodyLimit::max(protocol::MAX_JSON_BODY)),
        ))
        .routes(worker_only(
            routes!(get_checkpoint, put_checkpoint).layer(DefaultBodyLimit::max(checkpoint_limit)),
        ))
        .routes(worker_only(routes!(put_gait).layer(DefaultBodyLimit::max(
            locomotion::gait::MAX_TRACE_BYTES,
        ))))
        .routes(worker_only(
            routes!(put_recording).layer(DefaultBodyLimit::max(protocol::MAX_RECORDING_BYTES)),
        ))
        .routes(worker_only(routes!(complete)))
        .routes(worker_only(routes!(fail)))
        .routes(worker_only(routes!(release)))
}

/// A worker route: the token is checked from the headers before its
/// handler runs, so an unauthenticated upload is refused without its body
/// being read. The check wraps the route's methods only, so a wrong method
/// is still 405 whatever the token.
fn worker_only(route: UtoipaMethodRouter<Arc<AppState>>) -> UtoipaMethodRouter<Arc<AppState>> {
    route.map(|methods| methods.route_layer(axum::middleware::from_extractor::<WorkerToken>()))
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
pub(super) async fn claim(State(s): Shared, body: Bytes) -> Result<Response> {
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
pub(super) async fn heartbeat(State(s): Shared, RunId(id): RunId, body: Bytes) -> Result<Response> {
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
pub(super) async fn add_curve(State(s): Shared, RunId(id): RunId, body: Bytes) -> Result<Response> {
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
pub(super) async fn add_episodes(
    State(s): Shared,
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
pub(super) struct RowsStored {
    /// Rows stored now.
    stored: u64,
    /// Rows sent (those not stored were already).
    sent: usize,
}

/// The answer to a checkpoint upload.
#[derive(Serialize, ToSchema)]
pub(super) struct CheckpointStored {
    /// Its update.
    update: i64,
    /// Its size [bytes].
    bytes: usize,
}

pub(super) fn lease_header(headers: &HeaderMap) -> Result<String> {
    headers
        .get(LEASE_HEADER)
        .and_then(|v| v.to_str().ok())
        .map(str::to_string)
        .ok_or_else(|| ServerError::invalid(LEASE_HEADER, "missing: send the claim's lease"))
}

#[derive(Deserialize)]
pub(super) struct CheckpointQuery {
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
pub(super) async fn put_checkpoint(
    State(s): Shared,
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
    put, path = "/api/worker/runs/{id}/gait", tag = "worker",
    params(
        ("id" = i64, Path, description = "Run id", minimum = 1),
        ("x-pdwlab-lease" = String, Header, description = "The claim's lease (`protocol::LEASE_HEADER`)"),
    ),
    request_body(content = Object, content_type = "application/json", description = "One evaluation episode's pose trace (`locomotion::gait::GaitTrace`), at most 8 MiB; it replaces the run's trace of the same protocol and speed"),
    responses(
        (status = 200, description = "Stored", body = GaitInfo),
    ),
    security(("worker" = []))
)]
pub(super) async fn put_gait(
    State(s): Shared,
    headers: HeaderMap,
    RunId(id): RunId,
    body: Bytes,
) -> Result<Response> {
    let lease = lease_header(&headers)?;
    let info = s.store.save_gait(id, &lease, &body).await?;
    Ok(axum::Json(info).into_response())
}

#[utoipa::path(
    put, path = "/api/worker/runs/{id}/recording", tag = "worker",
    params(
        ("id" = i64, Path, description = "Run id", minimum = 1),
        ("x-pdwlab-lease" = String, Header, description = "The claim's lease (`protocol::LEASE_HEADER`)"),
        ("protocol" = String, Query, description = "The evaluation protocol whose first episode this is"),
        ("speed" = Option<f64>, Query, description = "Its commanded speed [m/s] (0, the default, where the protocol draws commands)"),
    ),
    request_body(content = Vec<u8>, content_type = "application/octet-stream", description = "One evaluation episode's rerun recording (an `.rrd` stream), at most 32 MiB; it replaces the run's recording of the same protocol and speed"),
    responses(
        (status = 200, description = "Stored", body = RecordingInfo),
    ),
    security(("worker" = []))
)]
pub(super) async fn put_recording(
    State(s): Shared,
    headers: HeaderMap,
    RunId(id): RunId,
    Query(q): Query<super::runs::EpisodeQuery>,
    body: Bytes,
) -> Result<Response> {
    let lease = lease_header(&headers)?;
    let (protocol, speed) = q.parse()?;
    let info = s
        .store
        .save_recording(id, &lease, &protocol, speed, &body)
        .await?;
    Ok(axum::Json(info).into_response())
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
pub(super) async fn get_checkpoint(
    State(s): Shared,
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
pub(super) async fn complete(State(s): Shared, RunId(id): RunId, body: Bytes) -> Result<Response> {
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
pub(super) async fn fail(State(s): Shared, RunId(id): RunId, body: Bytes) -> Result<Response> {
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
pub(super) async fn release(State(s): Shared, RunId(id): RunId, body: Bytes) -> Result<Response> {
    let l: Lease = parse_body(&body)?;
    s.store.release(id, &l.lease).await?;
    tracing::info!("run {id} released back to the queue");
    Ok(axum::Json(s.store.run(id).await?).into_response())
}
