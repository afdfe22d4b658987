//! The OpenAPI description served at `/api/openapi.json`. [`ROUTES`] is the
//! list it is built from; a test walks it against a live server, so a route
//! added to the router without a line here (or the reverse) fails.

use serde_json::{Value, json};

/// Who may call a route.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    /// Open on loopback; a token from elsewhere.
    Read,
    /// The submit token.
    Submit,
    /// The worker token.
    Worker,
}

/// One route: method, path (with `{param}`s), summary, access.
pub struct Route {
    /// HTTP method, lowercase.
    pub method: &'static str,
    /// Path template.
    pub path: &'static str,
    /// What it does.
    pub summary: &'static str,
    /// Who may call it.
    pub access: Access,
}

const fn r(
    method: &'static str,
    path: &'static str,
    summary: &'static str,
    access: Access,
) -> Route {
    Route {
        method,
        path,
        summary,
        access,
    }
}

/// Every route under `/api`.
pub const ROUTES: &[Route] = &[
    r(
        "get",
        "/api/health",
        "Liveness and database status",
        Access::Read,
    ),
    r("get", "/api/openapi.json", "This description", Access::Read),
    r(
        "get",
        "/api/studies",
        "Studies, newest first, with their run counts by status (pages: ?limit=N up to 1000, \
         ?before=ID; a full page names the next in the x-next-page header)",
        Access::Read,
    ),
    r(
        "post",
        "/api/studies",
        "Submit a study definition (TOML text or JSON object) and a seed sweep; queues one run per condition × seed (at most 1000 per submission); an Idempotency-Key header makes a resent submission answer its first study (200) instead of creating another",
        Access::Submit,
    ),
    r(
        "get",
        "/api/studies/{id}",
        "One study: conditions, labels, overrides, definition",
        Access::Read,
    ),
    r(
        "get",
        "/api/studies/{id}/traversals",
        "The hardware traversals imported with the study (condition, direction, name, recovery)",
        Access::Read,
    ),
    r(
        "post",
        "/api/studies/{id}/traversals",
        "Import hardware traversals ({rows: [{condition, direction, name, recovery}]}), all \
         or none; one already stored (same condition, direction, name) is skipped",
        Access::Submit,
    ),
    r(
        "get",
        "/api/studies/{id}/tables",
        "The tables the study offers, with CSV and LaTeX links",
        Access::Read,
    ),
    r(
        "get",
        "/api/studies/{id}/tables/{name}",
        "A table as JSON, CSV (?format=csv) or LaTeX (?format=latex)",
        Access::Read,
    ),
    r(
        "get",
        "/api/studies/{id}/figures",
        "The figures a study offers, with their SVG addresses",
        Access::Read,
    ),
    r(
        "get",
        "/api/studies/{id}/figures/{file}",
        "A figure, `NAME.svg`, drawn from the stored records (?download=1 to save it)",
        Access::Read,
    ),
    r(
        "get",
        "/api/runs",
        "Runs (filter with ?study=ID and ?status=S; pages: ?limit=N up to 1000, ?after=ID; a \
         full page names the next in the x-next-page header)",
        Access::Read,
    ),
    r(
        "get",
        "/api/runs/{id}",
        "One run with its progress",
        Access::Read,
    ),
    r(
        "post",
        "/api/runs/{id}/cancel",
        "Cancel a queued or running run",
        Access::Submit,
    ),
    r(
        "post",
        "/api/runs/{id}/retry",
        "Requeue a failed or cancelled run (it resumes from its checkpoint)",
        Access::Submit,
    ),
    r(
        "get",
        "/api/runs/{id}/curve",
        "The run's training log: one object per PPO update",
        Access::Read,
    ),
    r(
        "get",
        "/api/runs/{id}/episodes",
        "The run's evaluation episodes",
        Access::Read,
    ),
    r(
        "post",
        "/api/worker/claim",
        "Claim the oldest queued run under a lease (204: nothing queued)",
        Access::Worker,
    ),
    r(
        "post",
        "/api/worker/runs/{id}/heartbeat",
        "Renew the lease; says whether the run was cancelled",
        Access::Worker,
    ),
    r(
        "post",
        "/api/worker/runs/{id}/curve",
        "Append logged updates (idempotent per update)",
        Access::Worker,
    ),
    r(
        "post",
        "/api/worker/runs/{id}/episodes",
        "Append evaluation episodes (idempotent per protocol, speed, index)",
        Access::Worker,
    ),
    r(
        "put",
        "/api/worker/runs/{id}/checkpoint",
        "Upload the checkpoint after update ?update=N (body: the file; lease in x-pdwlab-lease)",
        Access::Worker,
    ),
    r(
        "get",
        "/api/worker/runs/{id}/checkpoint",
        "Download the run's latest checkpoint to resume it",
        Access::Worker,
    ),
    r(
        "post",
        "/api/worker/runs/{id}/complete",
        "Mark the run succeeded",
        Access::Worker,
    ),
    r(
        "post",
        "/api/worker/runs/{id}/fail",
        "Report a failed attempt (requeued while attempts remain)",
        Access::Worker,
    ),
    r(
        "post",
        "/api/worker/runs/{id}/release",
        "Give the run back without spending the attempt (shutdown)",
        Access::Worker,
    ),
];

/// The OpenAPI 3.1 document.
pub fn document() -> Value {
    let mut paths = serde_json::Map::new();
    for route in ROUTES {
        let params: Vec<Value> = route
            .path
            .split('/')
            .filter_map(|seg| seg.strip_prefix('{').and_then(|s| s.strip_suffix('}')))
            .map(|name| {
                json!({
                    "name": name, "in": "path", "required": true,
                    "schema": { "type": if name == "id" { "integer" } else { "string" } }
                })
            })
            .collect();
        let security = match route.access {
            Access::Read => json!([{}, { "submit": [] }, { "worker": [] }]),
            Access::Submit => json!([{ "submit": [] }]),
            Access::Worker => json!([{ "worker": [] }]),
        };
        let op = json!({
            "summary": route.summary,
            "parameters": params,
            "security": security,
            "responses": {
                "200": { "description": "OK" },
                "4XX": {
                    "description": "Refused: the body names the field and the problem",
                    "content": { "application/json": { "schema": { "$ref": "#/components/schemas/ApiError" } } }
                }
            }
        });
        let entry = paths
            .entry(route.path.to_string())
            .or_insert_with(|| json!({}));
        if let Some(obj) = entry.as_object_mut() {
            obj.insert(route.method.to_string(), op);
        }
    }
    json!({
        "openapi": "3.1.0",
        "info": {
            "title": "pdwlab",
            "version": env!("CARGO_PKG_VERSION"),
            "description": "Experiment orchestration for PDW-guided humanoid locomotion studies"
        },
        "paths": paths,
        "components": {
            "securitySchemes": {
                "submit": { "type": "http", "scheme": "bearer", "description": "DATA/tokens/submit" },
                "worker": { "type": "http", "scheme": "bearer", "description": "DATA/tokens/worker" }
            },
            "schemas": {
                "ApiError": {
                    "type": "object",
                    "required": ["error"],
                    "properties": { "error": { "type": "string" }, "field": { "type": "string" } }
                }
            }
        }
    })
}
