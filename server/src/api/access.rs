//! Who may call what, and the ids in a route, as extractors that refuse
//! with the API's error before a handler runs (and before any body is read).

use std::net::SocketAddr;
use std::sync::Arc;

use axum::extract::{ConnectInfo, FromRequestParts, Path};
use axum::http::request::Parts;
use axum::http::{HeaderMap, header};

use crate::Tokens;
use crate::error::{Result, ServerError};

/// The data directory's tokens, which the router puts in every request's
/// extensions (`router`), so that the access extractors need no state and
/// the worker routes can check theirs in a layer.
#[derive(Clone)]
pub(super) struct TokensExt(pub(super) Arc<Tokens>);

fn tokens(parts: &Parts) -> Result<&Tokens> {
    parts
        .extensions
        .get::<TokensExt>()
        .map(|t| t.0.as_ref())
        // Fails closed: a router without tokens refuses every token.
        .ok_or_else(|| ServerError::Unauthorized("this server has no access tokens".into()))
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

fn require(parts: &Parts, role: Role) -> Result<()> {
    let tokens = tokens(parts)?;
    let (want, name) = match role {
        Role::Submit => (&tokens.submit, "submit"),
        Role::Worker => (&tokens.worker, "worker"),
    };
    match bearer(&parts.headers) {
        Some(t) if constant_time_eq(t.as_bytes(), want.as_bytes()) => Ok(()),
        Some(_) => Err(ServerError::Unauthorized(format!(
            "wrong token: this call needs the {name} token (DATA/tokens/{name})"
        ))),
        None => Err(ServerError::Unauthorized(format!(
            "missing token: send `Authorization: Bearer <{name} token>` (DATA/tokens/{name})"
        ))),
    }
}

/// The worker token, checked from the request's headers before any body
/// is read: an unauthenticated upload is refused without being received.
/// The worker router applies it to every route as a layer
/// (`worker::routes`).
pub(super) struct WorkerToken;

/// The submit token, likewise, taken by the handlers that need it.
pub(super) struct SubmitToken;

impl<S: Send + Sync> FromRequestParts<S> for WorkerToken {
    type Rejection = ServerError;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self> {
        require(parts, Role::Worker).map(|()| WorkerToken)
    }
}

impl<S: Send + Sync> FromRequestParts<S> for SubmitToken {
    type Rejection = ServerError;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self> {
        require(parts, Role::Submit).map(|()| SubmitToken)
    }
}

/// Read access: open on loopback; from elsewhere it needs either token.
pub(super) struct ReadAccess;

impl<S: Send + Sync> FromRequestParts<S> for ReadAccess {
    type Rejection = ServerError;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self> {
        let peer = parts
            .extensions
            .get::<ConnectInfo<SocketAddr>>()
            .map(|c| c.0)
            .ok_or_else(|| ServerError::Unauthorized("no peer address".into()))?;
        if peer.ip().is_loopback() {
            return Ok(ReadAccess);
        }
        let tokens = tokens(parts)?;
        match bearer(&parts.headers) {
            Some(t)
                if constant_time_eq(t.as_bytes(), tokens.submit.as_bytes())
                    || constant_time_eq(t.as_bytes(), tokens.worker.as_bytes()) =>
            {
                Ok(ReadAccess)
            }
            _ => Err(ServerError::Unauthorized(
                "reads from outside this machine need a token".into(),
            )),
        }
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// A study's id from the route's `{id}`: refused, naming `study`, unless a
/// positive integer.
pub(super) struct StudyId(pub(super) i64);

/// A run's id from the route's `{id}`, likewise (naming `run`).
pub(super) struct RunId(pub(super) i64);

/// The route's `{id}` as `what`'s id.
async fn path_id<S: Send + Sync>(parts: &mut Parts, state: &S, what: &'static str) -> Result<i64> {
    let Path(params) =
        Path::<std::collections::HashMap<String, String>>::from_request_parts(parts, state)
            .await
            .map_err(|e| ServerError::invalid(what, e.body_text()))?;
    let raw = params
        .get("id")
        .ok_or_else(|| ServerError::invalid(what, "the route has no id"))?;
    parse_id(what, raw)
}

impl<S: Send + Sync> FromRequestParts<S> for StudyId {
    type Rejection = ServerError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self> {
        path_id(parts, state, "study").await.map(StudyId)
    }
}

impl<S: Send + Sync> FromRequestParts<S> for RunId {
    type Rejection = ServerError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self> {
        path_id(parts, state, "run").await.map(RunId)
    }
}

pub(super) fn parse_id(what: &'static str, raw: &str) -> Result<i64> {
    raw.parse::<i64>()
        .ok()
        .filter(|v| *v > 0)
        .ok_or_else(|| ServerError::invalid(what, format!("`{raw}` is not a positive integer id")))
}
