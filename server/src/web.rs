//! The dashboard's files from `web/`, embedded at build time so the binary
//! serves them wherever it runs.

use axum::extract::Path;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};

use crate::error::ServerError;

/// (name, content type, bytes) of every file in `web/`.
const FILES: &[(&str, &str, &str)] = &[
    (
        "index.html",
        "text/html; charset=utf-8",
        include_str!("../../web/index.html"),
    ),
    (
        "app.js",
        "text/javascript; charset=utf-8",
        include_str!("../../web/app.js"),
    ),
    (
        "style.css",
        "text/css; charset=utf-8",
        include_str!("../../web/style.css"),
    ),
];

fn serve(name: &str) -> Result<Response, ServerError> {
    let (_, kind, body) = FILES
        .iter()
        .find(|(n, _, _)| *n == name)
        .ok_or_else(|| ServerError::not_found("file", name))?;
    let mut resp = (*body).into_response();
    resp.headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static(kind));
    Ok(resp)
}

/// `GET /`.
pub async fn index() -> Result<Response, ServerError> {
    serve("index.html")
}

/// `GET /web/{file}`.
pub async fn file(Path(name): Path<String>) -> Result<Response, ServerError> {
    serve(&name)
}
