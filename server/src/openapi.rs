//! The OpenAPI 3.1 document served at `/api/openapi.json`, derived rather
//! than kept: each route's method, path, parameters, bodies, responses and
//! security are the `#[utoipa::path]` on its handler in [`crate::api`],
//! whose router is built from the same annotations (`utoipa-axum`), and
//! the schemas are those of the wire types themselves (`protocol`'s, with
//! `utoipa::ToSchema`). What is here: the document's header, the two bearer
//! tokens, and the schemas of the names a path may hold (tables, figures,
//! formats), listed from the registries that serve them.

use std::borrow::Cow;
use std::sync::OnceLock;

use serde::{Deserialize, Serialize};
use utoipa::openapi::schema::{ObjectBuilder, Schema, Type};
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::openapi::{RefOr, Server};
use utoipa::{Modify, OpenApi, PartialSchema, ToSchema};

/// The document's header and shared parts; the paths come from the router.
#[derive(OpenApi)]
#[openapi(
    info(
        title = "pdwlab",
        description = "Experiment orchestration for PDW-guided humanoid locomotion studies: \
                       studies and their runs, the results as tables and figures, and the \
                       worker protocol. Reads are open on the server's own machine and need \
                       either token from elsewhere; every refusal is an `ApiError` naming the \
                       field and the problem."
    ),
    components(schemas(protocol::ApiError, TableName, FigureFile, TableFormat)),
    modifiers(&Tokens),
    tags(
        (name = "service", description = "Health and this document"),
        (name = "studies", description = "Studies and their submission"),
        (name = "runs", description = "Runs, their training curves and episodes"),
        (name = "results", description = "Tables and figures of a study"),
        (name = "hardware", description = "Hardware traversals imported with a study"),
        (name = "worker", description = "The worker protocol: claim, heartbeat, uploads, reports"),
    )
)]
pub struct ApiDoc;

/// The two bearer tokens (`DATA/tokens/submit`, `DATA/tokens/worker`).
struct Tokens;

impl Modify for Tokens {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        for (name, file) in [
            ("submit", "DATA/tokens/submit"),
            ("worker", "DATA/tokens/worker"),
        ] {
            components.add_security_scheme(
                name,
                SecurityScheme::Http(
                    HttpBuilder::new()
                        .scheme(HttpAuthScheme::Bearer)
                        .description(Some(format!("The {name} token ({file})")))
                        .build(),
                ),
            );
        }
        openapi.servers = Some(vec![Server::new("/")]);
    }
}

/// A string schema of the given values.
fn one_of(values: Vec<String>) -> RefOr<Schema> {
    ObjectBuilder::new()
        .schema_type(Type::String)
        .enum_values(Some(values))
        .into()
}

/// A table's name in a path: ours or one of the paper's (`tables::TABLES`).
pub struct TableName;

impl PartialSchema for TableName {
    fn schema() -> RefOr<Schema> {
        let ours = crate::results::tables::TABLES
            .iter()
            .map(|t| t.name.to_string());
        let paper = crate::results::tables::TABLES
            .iter()
            .flat_map(|t| t.paper_names.iter().map(|p| p.to_string()));
        one_of(ours.chain(paper).collect())
    }
}

impl ToSchema for TableName {
    fn name() -> Cow<'static, str> {
        "TableName".into()
    }
}

/// A figure's file in a path: its name (`figures::FIGURES`), with or without `.svg`.
pub struct FigureFile;

impl PartialSchema for FigureFile {
    fn schema() -> RefOr<Schema> {
        let names = crate::results::figures::FIGURES.iter().map(|f| f.name);
        one_of(
            names
                .flat_map(|n| [n.to_string(), format!("{n}.svg")])
                .collect(),
        )
    }
}

impl ToSchema for FigureFile {
    fn name() -> Cow<'static, str> {
        "FigureFile".into()
    }
}

/// How a table is sent (`?format=`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum TableFormat {
    /// The table as JSON (columns, rows of cells, styles, notes).
    Json,
    /// CSV, its caption as a `#` comment line.
    Csv,
    /// A LaTeX `table` in the paper's style.
    Latex,
    /// The same as `latex`.
    Tex,
}

impl TableFormat {
    /// Parses a `?format=` value.
    pub fn parse(s: &str) -> Option<TableFormat> {
        match s {
            "json" => Some(TableFormat::Json),
            "csv" => Some(TableFormat::Csv),
            "latex" => Some(TableFormat::Latex),
            "tex" => Some(TableFormat::Tex),
            _ => None,
        }
    }
}

/// The OpenAPI 3.1 document, built once.
pub fn document() -> &'static serde_json::Value {
    static DOC: OnceLock<serde_json::Value> = OnceLock::new();
    DOC.get_or_init(|| {
        let mut doc = crate::api::openapi_document();
        doc.info.version = env!("CARGO_PKG_VERSION").to_string();
        let mut doc = serde_json::to_value(&doc).unwrap_or_default();
        add_refusals(&mut doc);
        doc
    })
}

/// The refusals every operation of a given shape can answer, each an
/// `ApiError`, added where its annotation does not name them with a
/// description of its own: 401 where a token is required (the token
/// extractors), 404 and 422 where the path holds an id (`StudyId`,
/// `RunId`), 409 where a worker call names a run (its lease is checked),
/// 400 where there is a query string (a key given twice), 413 and
/// 422 where a body is read (`parse_body` and the body limits), 422 where a
/// parameter is checked.
fn add_refusals(doc: &mut serde_json::Value) {
    use serde_json::{Value, json};
    let refusal = |description: &str| {
        json!({
            "description": description,
            "content": { "application/json": { "schema": { "$ref": "#/components/schemas/ApiError" } } }
        })
    };
    let Some(paths) = doc.get_mut("paths").and_then(Value::as_object_mut) else {
        return;
    };
    for (path, item) in paths.iter_mut() {
        let Some(item) = item.as_object_mut() else {
            continue;
        };
        let missing = if path.starts_with("/api/studies/") {
            "No such study"
        } else {
            "No such run"
        };
        for op in item.values_mut() {
            let params: Vec<(String, String)> = op["parameters"]
                .as_array()
                .map(|ps| {
                    ps.iter()
                        .map(|p| {
                            let field = |k: &str| p[k].as_str().unwrap_or_default().to_string();
                            (field("name"), field("in"))
                        })
                        .collect()
                })
                .unwrap_or_default();
            let secured = op["security"].as_array().is_some_and(|reqs| {
                reqs.iter()
                    .all(|r| r.as_object().is_some_and(|o| !o.is_empty()))
            });
            let body = op.get("requestBody").is_some();
            let has_id = params.iter().any(|(n, at)| n == "id" && at == "path");
            let worker = secured
                && op["security"]
                    .as_array()
                    .is_some_and(|reqs| reqs.iter().all(|r| r.get("worker").is_some()));
            let mut add = Vec::new();
            if secured {
                add.push(("401", "No token, or the wrong one"));
            }
            if has_id {
                add.push(("404", missing));
            }
            if worker && has_id {
                add.push(("409", "The lease is not (or no longer) this run's"));
            }
            if params.iter().any(|(_, at)| at == "query") {
                add.push((
                    "400",
                    "A query string that cannot be read (a key given twice)",
                ));
            }
            if body {
                add.push(("413", "The body is larger than the route accepts"));
            }
            if body || !params.is_empty() {
                add.push(("422", "Refused: the error names the field and the problem"));
            }
            if let Some(responses) = op.get_mut("responses").and_then(Value::as_object_mut) {
                for (status, description) in add {
                    responses
                        .entry(status)
                        .or_insert_with(|| refusal(description));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use serde_json::Value;

    /// Every `$ref` in `v`.
    fn refs<'a>(v: &'a Value, out: &mut Vec<&'a str>) {
        match v {
            Value::Object(m) => {
                if let Some(Value::String(r)) = m.get("$ref") {
                    out.push(r);
                }
                m.values().for_each(|x| refs(x, out));
            }
            Value::Array(a) => a.iter().for_each(|x| refs(x, out)),
            _ => {}
        }
    }

    #[test]
    fn the_document_describes_every_operation_completely() {
        let doc = super::document();
        std::fs::write(
            std::env::temp_dir().join("pdwlab-openapi.json"),
            serde_json::to_string_pretty(doc).unwrap(),
        )
        .unwrap();
        assert_eq!(doc["openapi"].as_str().map(|v| &v[..3]), Some("3.1"));
        let mut ops = 0;
        for (path, item) in doc["paths"].as_object().unwrap() {
            let params_in_path: Vec<&str> = path
                .split('/')
                .filter_map(|s| s.strip_prefix('{').and_then(|s| s.strip_suffix('}')))
                .collect();
            for (method, op) in item.as_object().unwrap() {
                ops += 1;
                let at = format!("{method} {path}");
                assert!(
                    op["tags"].as_array().is_some_and(|t| !t.is_empty()),
                    "{at}: tags"
                );
                assert!(
                    op["security"].as_array().is_some_and(|s| !s.is_empty()),
                    "{at}: security"
                );
                let responses = op["responses"].as_object().unwrap();
                assert!(responses.keys().any(|k| k.starts_with('2')), "{at}: a 2xx");
                assert!(
                    responses.contains_key("422")
                        || path == "/api/health"
                        || path == "/api/openapi.json",
                    "{at}: 422"
                );
                for name in &params_in_path {
                    let p = op["parameters"]
                        .as_array()
                        .and_then(|ps| ps.iter().find(|p| p["name"] == *name && p["in"] == "path"))
                        .unwrap_or_else(|| panic!("{at}: path parameter {name}"));
                    if *name == "id" {
                        assert_eq!(p["schema"]["minimum"], 1, "{at}: ids start at 1");
                    }
                }
                let needs_body = matches!(method.as_str(), "post" | "put")
                    && !path.ends_with("/cancel")
                    && !path.ends_with("/retry");
                assert_eq!(
                    op.get("requestBody").is_some(),
                    needs_body,
                    "{at}: request body"
                );
                let authed = op["security"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .all(|s| s.as_object().is_some_and(|o| !o.is_empty()));
                assert_eq!(
                    authed,
                    responses.contains_key("401"),
                    "{at}: 401 where a token is needed"
                );
            }
        }
        assert_eq!(ops, 32, "every operation of the router");
        // The lease header is documented where the checkpoint routes read it.
        let put = &doc["paths"]["/api/worker/runs/{id}/checkpoint"]["put"];
        assert!(
            put["parameters"]
                .as_array()
                .unwrap()
                .iter()
                .any(|p| p["name"] == protocol::LEASE_HEADER && p["in"] == "header")
        );
        // Every reference resolves.
        let mut all = Vec::new();
        refs(doc, &mut all);
        assert!(!all.is_empty());
        for r in all {
            let name = r
                .strip_prefix("#/components/schemas/")
                .unwrap_or_else(|| panic!("{r}"));
            assert!(
                doc["components"]["schemas"].get(name).is_some(),
                "{r} does not resolve"
            );
        }
    }

    #[test]
    fn every_path_a_client_builds_is_a_documented_path() {
        let doc = super::document();
        let paths = doc["paths"].as_object().expect("paths");
        for t in protocol::paths::templates() {
            assert!(
                paths.contains_key(&t),
                "protocol::paths builds {t}, which is not served"
            );
        }
        // And the builders fill the templates they name.
        assert_eq!(protocol::paths::study(7), "/api/studies/7");
        assert_eq!(
            protocol::paths::worker_run(3, protocol::paths::RunAction::Checkpoint),
            "/api/worker/runs/3/checkpoint"
        );
    }
}
