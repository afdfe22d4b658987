//! Studies: submission, listing, one study, and its hardware traversals.

use super::AppState;
use super::access::{ReadAccess, StudyId, SubmitToken, parse_id};
use super::{Shared, page, page_limit, parse_body};
use crate::error::{Result, ServerError};
use crate::store::{DEFAULT_MAX_ATTEMPTS, NewStudy, StudyDetail};
use axum::body::Bytes;
use axum::extract::{Query, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::IntoResponse;
use axum::response::Response;
use locomotion::Study;
use locomotion::hardware::Recovery;
use protocol::{
    IDEMPOTENCY_HEADER, StudyInfo, SubmitStudy, Submitted, TraversalBatch, TraversalRow,
};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// `/api/studies…`: reads for every reader, writes with the submit token.
pub(super) fn routes() -> OpenApiRouter<Arc<AppState>> {
    OpenApiRouter::new()
        .routes(routes!(list_studies, create_study))
        .routes(routes!(get_study))
        .routes(routes!(list_traversals, add_traversals))
}

/// Turns a submission's definition into (study, source text, format).
pub(super) fn parse_definition(def: &serde_json::Value) -> Result<(Study, String, &'static str)> {
    match def {
        serde_json::Value::String(text) => {
            let study = Study::parse(text, "definition")
                .map_err(|e| ServerError::from_spec("definition", e))?;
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
                .map_err(|e| ServerError::from_spec("definition", e))?;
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
pub(super) async fn add_traversals(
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
pub(super) struct TraversalsStored {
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
pub(super) async fn list_traversals(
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
pub(super) async fn create_study(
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
pub(super) struct StudiesQuery {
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
pub(super) async fn list_studies(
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
pub(super) async fn get_study(
    State(s): Shared,
    _read: ReadAccess,
    StudyId(id): StudyId,
) -> Result<Response> {
    Ok(axum::Json(s.store.study(id).await?).into_response())
}
