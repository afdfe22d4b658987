//! Runs: listing, one run, its curve and episodes, cancel and retry.

use super::AppState;
use super::access::{ReadAccess, RunId, SubmitToken, parse_id};
use super::{Shared, page, page_limit};
use crate::error::{Result, ServerError};
use crate::store::RunFilter;
use axum::extract::{Query, State};
use axum::response::IntoResponse;
use axum::response::Response;
use protocol::{ApiError, EpisodeRow, GaitInfo, RecordingInfo, RunInfo, RunStatus};
use serde::Deserialize;
use std::sync::Arc;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// `/api/runs…`: reads, and cancel and retry with the submit token.
pub(super) fn routes() -> OpenApiRouter<Arc<AppState>> {
    OpenApiRouter::new()
        .routes(routes!(list_runs))
        .routes(routes!(get_run))
        .routes(routes!(cancel_run))
        .routes(routes!(retry_run))
        .routes(routes!(run_curve))
        .routes(routes!(run_episodes))
        .routes(routes!(run_gaits))
        .routes(routes!(run_gait))
        .routes(routes!(run_recordings))
        .routes(routes!(run_recording))
}

#[derive(Deserialize)]
pub(super) struct RunsQuery {
    study: Option<String>,
    status: Option<String>,
    after: Option<String>,
    limit: Option<String>,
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
pub(super) async fn list_runs(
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
pub(super) async fn get_run(
    State(s): Shared,
    _read: ReadAccess,
    RunId(id): RunId,
) -> Result<Response> {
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
pub(super) async fn cancel_run(
    State(s): Shared,
    _auth: SubmitToken,
    RunId(id): RunId,
) -> Result<Response> {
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
pub(super) async fn retry_run(
    State(s): Shared,
    _auth: SubmitToken,
    RunId(id): RunId,
) -> Result<Response> {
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
pub(super) async fn run_curve(
    State(s): Shared,
    _read: ReadAccess,
    RunId(id): RunId,
) -> Result<Response> {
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
pub(super) async fn run_episodes(
    State(s): Shared,
    _read: ReadAccess,
    RunId(id): RunId,
) -> Result<Response> {
    Ok(axum::Json(s.store.episodes(id).await?).into_response())
}

#[utoipa::path(
    get, path = "/api/runs/{id}/gaits", tag = "runs",
    params(("id" = i64, Path, description = "Run id", minimum = 1)),
    responses(
        (status = 200, description = "The pose traces the run holds: the first evaluation episode of each protocol and speed", body = Vec<GaitInfo>),
    ),
    security((), ("submit" = []), ("worker" = []))
)]
pub(super) async fn run_gaits(
    State(s): Shared,
    _read: ReadAccess,
    RunId(id): RunId,
) -> Result<Response> {
    Ok(axum::Json(s.store.gaits(id).await?).into_response())
}

/// Which evaluation episode of a run: `?protocol=NAME&speed=V` (a pose
/// trace, a recording).
#[derive(Deserialize)]
pub(super) struct EpisodeQuery {
    protocol: Option<String>,
    speed: Option<String>,
}

impl EpisodeQuery {
    /// The protocol (required) and the commanded speed (0 by default).
    pub(super) fn parse(self) -> Result<(String, f64)> {
        let protocol = self
            .protocol
            .ok_or_else(|| ServerError::invalid("protocol", "missing: ?protocol=NAME"))?;
        let speed = match self.speed.as_deref() {
            None => 0.0,
            Some(v) => v
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| ServerError::invalid("speed", format!("`{v}` is not a number")))?,
        };
        Ok((protocol, speed))
    }
}

#[utoipa::path(
    get, path = "/api/runs/{id}/gait", tag = "runs",
    params(
        ("id" = i64, Path, description = "Run id", minimum = 1),
        ("protocol" = String, Query, description = "Evaluation protocol (`fixed_speed`, `forward_phase`, …)"),
        ("speed" = Option<f64>, Query, description = "Commanded speed [m/s] (0, the default, where the protocol draws commands)"),
    ),
    responses(
        (status = 200, description = "The trace (`locomotion::gait::GaitTrace`)", body = Object),
        (status = 404, description = "No such run or trace", body = ApiError),
    ),
    security((), ("submit" = []), ("worker" = []))
)]
pub(super) async fn run_gait(
    State(s): Shared,
    _read: ReadAccess,
    RunId(id): RunId,
    Query(q): Query<EpisodeQuery>,
) -> Result<Response> {
    let (protocol, speed) = q.parse()?;
    let bytes = s.store.gait(id, &protocol, speed).await?;
    Ok((
        [(axum::http::header::CONTENT_TYPE, "application/json")],
        bytes,
    )
        .into_response())
}

#[utoipa::path(
    get, path = "/api/runs/{id}/recordings", tag = "runs",
    params(("id" = i64, Path, description = "Run id", minimum = 1)),
    responses(
        (status = 200, description = "The rerun recordings the run holds: the first evaluation episode of each protocol and speed, where its scale set `rerun_recording`", body = Vec<RecordingInfo>),
    ),
    security((), ("submit" = []), ("worker" = []))
)]
pub(super) async fn run_recordings(
    State(s): Shared,
    _read: ReadAccess,
    RunId(id): RunId,
) -> Result<Response> {
    Ok(axum::Json(s.store.recordings(id).await?).into_response())
}

#[utoipa::path(
    get, path = "/api/runs/{id}/recording", tag = "runs",
    params(
        ("id" = i64, Path, description = "Run id", minimum = 1),
        ("protocol" = String, Query, description = "Evaluation protocol (`fixed_speed`, `forward_phase`, …)"),
        ("speed" = Option<f64>, Query, description = "Commanded speed [m/s] (0, the default, where the protocol draws commands)"),
    ),
    responses(
        (status = 200, description = "The `.rrd` file, for the rerun viewer (`rerun FILE.rrd`)", content_type = "application/octet-stream", body = Vec<u8>),
        (status = 404, description = "No such run or recording", body = ApiError),
    ),
    security((), ("submit" = []), ("worker" = []))
)]
pub(super) async fn run_recording(
    State(s): Shared,
    _read: ReadAccess,
    RunId(id): RunId,
    Query(q): Query<EpisodeQuery>,
) -> Result<Response> {
    let (protocol, speed) = q.parse()?;
    let bytes = s.store.recording(id, &protocol, speed).await?;
    // The name is ours (a protocol the store accepted, a number): safe in
    // the header.
    let disposition = format!("attachment; filename=\"run-{id}-{protocol}-{speed}.rrd\"");
    let disposition = axum::http::HeaderValue::from_str(&disposition)
        .map_err(|_| ServerError::invalid("protocol", "not a header-safe name"))?;
    Ok((
        [
            (
                axum::http::header::CONTENT_TYPE,
                axum::http::HeaderValue::from_static("application/octet-stream"),
            ),
            (axum::http::header::CONTENT_DISPOSITION, disposition),
        ],
        bytes,
    )
        .into_response())
}
