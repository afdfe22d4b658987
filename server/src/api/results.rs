//! A study's tables and figures (`crate::results`), as JSON, CSV, LaTeX and SVG.

use super::AppState;
use super::access::{ReadAccess, StudyId};
use super::{Shared, download};
use crate::error::{Result, ServerError};
use crate::openapi::{FigureFile, TableFormat, TableName};
use crate::results::records::StudyRecords;
use crate::results::{Reads, figures, tables};
use axum::extract::{Path, Query, State};
use axum::http::{HeaderValue, header};
use axum::response::IntoResponse;
use axum::response::Response;
use protocol::ApiError;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// `/api/studies/{id}/tables…` and `…/figures…`: reads.
pub(super) fn routes() -> OpenApiRouter<Arc<AppState>> {
    OpenApiRouter::new()
        .routes(routes!(list_tables))
        .routes(routes!(get_table))
        .routes(routes!(list_figures))
        .routes(routes!(get_figure))
}

#[utoipa::path(
    get, path = "/api/studies/{id}/tables", tag = "results",
    params(("id" = i64, Path, description = "Study id", minimum = 1)),
    responses(
        (status = 200, description = "The tables a study can be exported as", body = Vec<TableEntry>),
    ),
    security((), ("submit" = []), ("worker" = []))
)]
pub(super) async fn list_tables(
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
pub(super) struct TableEntry {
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
pub(super) struct TableQuery {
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
pub(super) async fn get_table(
    State(s): Shared,
    _read: ReadAccess,
    StudyId(id): StudyId,
    Path((_, name)): Path<(String, String)>,
    Query(q): Query<TableQuery>,
) -> Result<Response> {
    let detail = s.store.study(id).await?;
    // The paper's names (appf1, omni, …) are accepted as well as ours.
    let def = tables::resolve(&name).ok_or_else(|| ServerError::not_found("table", &name))?;
    let records = StudyRecords::load(&s.store, id, def.reads == Reads::Curves).await?;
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

#[utoipa::path(
    get, path = "/api/studies/{id}/figures", tag = "results",
    params(("id" = i64, Path, description = "Study id", minimum = 1)),
    responses(
        (status = 200, description = "The figures of a study", body = Vec<FigureEntry>),
    ),
    security((), ("submit" = []), ("worker" = []))
)]
pub(super) async fn list_figures(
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
pub(super) struct FigureEntry {
    /// Its name.
    name: &'static str,
    /// What it shows.
    description: &'static str,
    /// Its SVG.
    svg: String,
}

#[derive(Deserialize)]
pub(super) struct FigureQuery {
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
pub(super) async fn get_figure(
    State(s): Shared,
    _read: ReadAccess,
    StudyId(id): StudyId,
    Path((_, file)): Path<(String, String)>,
    Query(q): Query<FigureQuery>,
) -> Result<Response> {
    let name = file.strip_suffix(".svg").unwrap_or(&file);
    let def = figures::find(name).ok_or_else(|| ServerError::not_found("figure", name))?;
    let detail = s.store.study(id).await?;
    let records = StudyRecords::load(&s.store, id, def.reads == Reads::Curves).await?;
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
