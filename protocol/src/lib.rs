//! The words the server, its workers and the command line share: run states,
//! the REST bodies and the worker wire messages. Plain serde types, no I/O.
//!
//! Training-log lines and episode records travel as JSON objects: the
//! worker produces them from `locomotion`'s types, the server stores them
//! verbatim and reads the few fields it indexes (`update`; the episode's
//! protocol, commanded speed and index).

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// A run's life: queued → running → succeeded | failed | cancelled; a lapsed
/// lease or a retry puts it back to queued.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum RunStatus {
    /// Waiting for a worker.
    Queued,
    /// Held by a worker under a lease.
    Running,
    /// Trained, evaluated and reported.
    Succeeded,
    /// Failed for real, after the attempts allowed.
    Failed,
    /// Cancelled by a user.
    Cancelled,
}

impl RunStatus {
    /// Every status, in life order.
    pub const ALL: [RunStatus; 5] = [
        RunStatus::Queued,
        RunStatus::Running,
        RunStatus::Succeeded,
        RunStatus::Failed,
        RunStatus::Cancelled,
    ];

    /// The name stored and sent.
    pub fn as_str(self) -> &'static str {
        match self {
            RunStatus::Queued => "queued",
            RunStatus::Running => "running",
            RunStatus::Succeeded => "succeeded",
            RunStatus::Failed => "failed",
            RunStatus::Cancelled => "cancelled",
        }
    }

    /// Parses a stored or sent name.
    pub fn parse(s: &str) -> Option<RunStatus> {
        RunStatus::ALL.into_iter().find(|x| x.as_str() == s)
    }

    /// Whether the run has ended (nothing more will happen unless retried).
    pub fn is_final(self) -> bool {
        matches!(
            self,
            RunStatus::Succeeded | RunStatus::Failed | RunStatus::Cancelled
        )
    }
}

/// `POST /api/studies`: a study definition and the sweep to queue.
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SubmitStudy {
    /// The definition: a TOML document as a string, or the same structure as
    /// a JSON object.
    #[schema(schema_with = definition_schema)]
    pub definition: serde_json::Value,
    /// The scale every run uses (`paper`, `laptop`, `smoke`, or one the
    /// definition adds).
    #[schema(min_length = 1)]
    pub scale: String,
    /// Seeds; the definition's `seeds` when absent. Distinct, at most
    /// 2⁶³ − 1; with the conditions at most 1,000 runs.
    #[serde(default)]
    #[schema(min_items = 1)]
    pub seeds: Option<Vec<u64>>,
    /// Condition ids; all of the definition's when absent.
    #[serde(default)]
    #[schema(min_items = 1)]
    pub conditions: Option<Vec<String>>,
    /// `KEY=VALUE` overrides applied to every run.
    #[serde(default)]
    pub set: Vec<String>,
    /// Attempts a run gets before it is marked failed (default 3).
    #[serde(default)]
    #[schema(minimum = 1, maximum = 100)]
    pub max_attempts: Option<u32>,
}

/// [`SubmitStudy::definition`]'s schema: a string (TOML text) or an object.
fn definition_schema() -> utoipa::openapi::schema::Schema {
    use utoipa::openapi::schema::{ObjectBuilder, OneOfBuilder, Type};
    OneOfBuilder::new()
        .item(
            ObjectBuilder::new()
                .schema_type(Type::String)
                .description(Some("A study file's TOML text")),
        )
        .item(
            ObjectBuilder::new()
                .schema_type(Type::Object)
                .description(Some("The same structure as a JSON object")),
        )
        .build()
        .into()
}

/// The answer to a submission.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Submitted {
    /// The new study's id.
    pub study: i64,
    /// Runs queued.
    pub runs: usize,
}

/// Run counts by status.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Progress {
    /// Queued runs.
    pub queued: i64,
    /// Running runs.
    pub running: i64,
    /// Succeeded runs.
    pub succeeded: i64,
    /// Failed runs.
    pub failed: i64,
    /// Cancelled runs.
    pub cancelled: i64,
}

impl Progress {
    /// All runs.
    pub fn total(&self) -> i64 {
        self.queued + self.running + self.succeeded + self.failed + self.cancelled
    }
    /// Runs that have ended.
    pub fn ended(&self) -> i64 {
        self.succeeded + self.failed + self.cancelled
    }
}

/// A study as listed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct StudyInfo {
    /// Id.
    pub id: i64,
    /// The definition's name (`forward`, `omni`, …).
    pub name: String,
    /// The definition's title.
    pub title: String,
    /// The scale of its runs.
    pub scale: String,
    /// Condition ids, in the definition's order.
    pub conditions: Vec<String>,
    /// Seeds swept.
    pub seeds: Vec<u64>,
    /// Runs by status.
    pub progress: Progress,
    /// Submitted [unix seconds].
    pub created_at: i64,
    /// When the last run ended, once all have [unix seconds].
    pub finished_at: Option<i64>,
}

/// A run as listed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RunInfo {
    /// Id.
    pub id: i64,
    /// Study id.
    pub study: i64,
    /// Condition id.
    pub condition: String,
    /// Seed.
    pub seed: u64,
    /// Scale.
    pub scale: String,
    /// Status.
    pub status: RunStatus,
    /// Claims so far (a resume after a lapsed lease is another attempt).
    pub attempts: i64,
    /// Attempts allowed.
    pub max_attempts: i64,
    /// The worker holding it, while running.
    pub worker: Option<String>,
    /// Updates logged.
    pub updates_done: i64,
    /// Updates the run trains for.
    pub updates_total: i64,
    /// Environment steps logged.
    pub env_steps: i64,
    /// Update of the last uploaded checkpoint.
    pub checkpoint_update: Option<i64>,
    /// Training seconds of the current attempt, as last logged.
    pub elapsed_s: f64,
    /// Why the last attempt failed, or why the run was marked failed.
    pub error: Option<String>,
    /// Queued [unix seconds].
    pub created_at: i64,
    /// First claimed [unix seconds].
    pub started_at: Option<i64>,
    /// Ended [unix seconds].
    pub finished_at: Option<i64>,
}

/// `POST /api/worker/claim`.
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ClaimRequest {
    /// The worker's name (host and process), for the run's `worker` field.
    #[schema(min_length = 1)]
    pub worker: String,
}

/// A claimed run: what the worker needs to train, resume and evaluate it.
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct Claim {
    /// Run id.
    pub run: i64,
    /// This claim's attempt number (1 for the first).
    pub attempt: i64,
    /// The lease token: every later call for this run carries it, so a
    /// worker whose lease lapsed and was re-granted elsewhere is refused.
    pub lease: String,
    /// Seconds the lease lasts without a heartbeat.
    pub lease_seconds: u64,
    /// The resolved run (`locomotion::RunSpec` as JSON).
    pub spec: serde_json::Value,
    /// Update of the checkpoint to resume from, if the server holds one.
    pub checkpoint_update: Option<i64>,
}

/// Worker calls about a held run carry its lease.
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Lease {
    /// The token from [`Claim::lease`].
    pub lease: String,
}

/// The answer to a heartbeat.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct HeartbeatReply {
    /// When the lease now expires [unix ms].
    pub expires_ms: i64,
    /// The run was cancelled: stop, and do not report results.
    pub cancelled: bool,
}

/// `POST /api/worker/runs/{id}/curve`: logged updates, in order.
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(bound = "")]
pub struct CurveBatch<R = serde_json::Value> {
    /// The lease token.
    pub lease: String,
    /// One row per update (`locomotion::run::UpdateLog` on both ends of an
    /// upload), each with an integer `update`.
    #[schema(value_type = Vec<Object>)]
    pub rows: Vec<R>,
}

/// One evaluation episode as the server stores it. `R` is the record's
/// type: `locomotion::metrics::EpisodeRecord` on both ends of an upload
/// (this crate stays free of the simulator), raw JSON where a client only
/// passes records through.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[schema(bound = "")]
pub struct EpisodeRow<R = serde_json::Value> {
    /// The protocol (`fixed_speed`, …).
    pub protocol: String,
    /// Commanded forward speed [m/s] (0 where the protocol draws commands).
    pub speed: f64,
    /// Index within (protocol, speed).
    pub episode: i64,
    /// The record: `locomotion`'s episode summary plus its derived metrics.
    #[schema(value_type = Object)]
    pub record: R,
}

/// One pose trace a run holds (`GET /api/runs/{id}/gaits`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct GaitInfo {
    /// The protocol (`fixed_speed`, …).
    pub protocol: String,
    /// Commanded forward speed [m/s] (0 where the protocol draws commands).
    pub speed: f64,
    /// Control steps recorded.
    pub frames: i64,
    /// The episode ended by a fall.
    pub fell: bool,
    /// Size of the trace [bytes].
    pub bytes: i64,
}

/// One rerun recording a run holds (`GET /api/runs/{id}/recordings`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RecordingInfo {
    /// The protocol (`fixed_speed`, …).
    pub protocol: String,
    /// Commanded forward speed [m/s] (0 where the protocol draws commands).
    pub speed: f64,
    /// Size of the `.rrd` file [bytes].
    pub bytes: i64,
}

/// Largest rerun recording a worker uploads and the server stores
/// [bytes]. Measured: a 20 s episode of the planar G1 is 1.2 MB.
pub const MAX_RECORDING_BYTES: usize = 32 * 1024 * 1024;

/// The first bytes of an `.rrd` stream (rerun's `RRF2` framing; the server
/// checks them without linking the rerun SDK).
pub const RRD_MAGIC: &[u8; 4] = b"RRF2";

/// The API's paths as clients build them. The server declares the same
/// templates in its route annotations (utoipa takes literals there); a
/// server test checks that every template here is a documented path of its
/// OpenAPI document, so the two cannot drift apart.
pub mod paths {
    /// `POST` a study, `GET` the list.
    pub const STUDIES: &str = "/api/studies";
    /// `GET` one study.
    pub fn study(id: i64) -> String {
        format!("{STUDIES}/{id}")
    }
    /// `GET` one table of a study, as `format` (json, csv or latex).
    pub fn study_table(id: i64, table: &str, format: &str) -> String {
        format!("{STUDIES}/{id}/tables/{table}?format={format}")
    }
    /// `POST` hardware traversals to a study, `GET` them.
    pub fn study_traversals(id: i64) -> String {
        format!("{STUDIES}/{id}/traversals")
    }
    /// `GET` the runs, of one study.
    pub fn runs_of_study(id: i64) -> String {
        format!("{RUNS}?study={id}")
    }
    /// The runs.
    pub const RUNS: &str = "/api/runs";
    /// `GET` the pose traces a run holds ([`crate::GaitInfo`] each).
    pub fn run_gaits(id: i64) -> String {
        format!("{RUNS}/{id}/gaits")
    }
    /// `GET` one pose trace of a run: its protocol's first episode at
    /// commanded speed `speed`.
    pub fn run_gait(id: i64, protocol: &str, speed: f64) -> String {
        format!("{RUNS}/{id}/gait?protocol={protocol}&speed={speed}")
    }
    /// `GET` the rerun recordings a run holds ([`crate::RecordingInfo`] each).
    pub fn run_recordings(id: i64) -> String {
        format!("{RUNS}/{id}/recordings")
    }
    /// `GET` one rerun recording of a run (an `.rrd` file): its protocol's
    /// first episode at commanded speed `speed`.
    pub fn run_recording(id: i64, protocol: &str, speed: f64) -> String {
        format!("{RUNS}/{id}/recording?protocol={protocol}&speed={speed}")
    }
    /// `POST` a claim.
    pub const WORKER_CLAIM: &str = "/api/worker/claim";

    /// What a worker does to a run it holds, each one path
    /// (`/api/worker/runs/{id}/ACTION`).
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub enum RunAction {
        /// Extend the lease; hear of a cancellation.
        Heartbeat,
        /// Upload training-curve rows.
        Curve,
        /// Upload evaluation episodes.
        Episodes,
        /// Upload (`PUT`) or download (`GET`) the checkpoint.
        Checkpoint,
        /// Upload (`PUT`) one evaluation episode's pose trace.
        Gait,
        /// Upload (`PUT`) one evaluation episode's rerun recording.
        Recording,
        /// The run succeeded.
        Complete,
        /// The attempt failed.
        Fail,
        /// Give the run back, the attempt unspent.
        Release,
    }

    impl RunAction {
        /// Every action.
        pub const ALL: [RunAction; 9] = [
            RunAction::Heartbeat,
            RunAction::Curve,
            RunAction::Episodes,
            RunAction::Checkpoint,
            RunAction::Gait,
            RunAction::Recording,
            RunAction::Complete,
            RunAction::Fail,
            RunAction::Release,
        ];

        /// The path's last segment.
        pub fn as_str(self) -> &'static str {
            match self {
                RunAction::Heartbeat => "heartbeat",
                RunAction::Curve => "curve",
                RunAction::Episodes => "episodes",
                RunAction::Checkpoint => "checkpoint",
                RunAction::Gait => "gait",
                RunAction::Recording => "recording",
                RunAction::Complete => "complete",
                RunAction::Fail => "fail",
                RunAction::Release => "release",
            }
        }
    }

    /// The path of `action` on run `run`.
    pub fn worker_run(run: i64, action: RunAction) -> String {
        format!("/api/worker/runs/{run}/{}", action.as_str())
    }

    /// Every path template above, as the OpenAPI document spells it.
    pub fn templates() -> Vec<String> {
        let mut out = vec![
            STUDIES.to_string(),
            format!("{STUDIES}/{{id}}"),
            format!("{STUDIES}/{{id}}/tables/{{name}}"),
            format!("{STUDIES}/{{id}}/traversals"),
            RUNS.to_string(),
            format!("{RUNS}/{{id}}/gaits"),
            format!("{RUNS}/{{id}}/gait"),
            format!("{RUNS}/{{id}}/recordings"),
            format!("{RUNS}/{{id}}/recording"),
            WORKER_CLAIM.to_string(),
        ];
        out.extend(
            RunAction::ALL
                .iter()
                .map(|a| format!("/api/worker/runs/{{id}}/{}", a.as_str())),
        );
        out
    }
}

/// The header a checkpoint transfer carries its lease in (the body is the
/// file).
pub const LEASE_HEADER: &str = "x-pdwlab-lease";

/// The header a checkpoint download names its update in.
pub const UPDATE_HEADER: &str = "x-pdwlab-update";

/// The header that makes a study submission idempotent: a submission sent
/// again under the same key creates nothing more.
pub const IDEMPOTENCY_HEADER: &str = "idempotency-key";

/// The header that carries the next page's cursor (`after=` for runs,
/// `before=` for studies) when a list page is full.
pub const NEXT_PAGE_HEADER: &str = "x-next-page";

/// The largest JSON body the server reads on its routes other than the
/// checkpoint upload [bytes]; a worker sizes its episode batches under it.
pub const MAX_JSON_BODY: usize = 2 * 1024 * 1024;

/// Splits `rows` into consecutive batches whose serialised rows stay under
/// `max_bytes` together (an episode of the forward-phase protocol carries its
/// strides and is tens of kilobytes). A row over the limit alone is a batch of
/// its own, which the server then refuses with a 413 that names the route.
pub fn batches_under<R: Serialize + Clone>(
    rows: &[EpisodeRow<R>],
    max_bytes: usize,
) -> Vec<Vec<EpisodeRow<R>>> {
    let mut out: Vec<Vec<EpisodeRow<R>>> = Vec::new();
    let mut size = 0usize;
    for r in rows {
        // serde_json cannot fail on these (string keys, finite or null numbers).
        let n = serde_json::to_vec(r).map(|v| v.len()).unwrap_or(max_bytes) + 1;
        match out.last_mut() {
            Some(batch) if size + n <= max_bytes => {
                batch.push(r.clone());
                size += n;
            }
            _ => {
                out.push(vec![r.clone()]);
                size = n;
            }
        }
    }
    out
}

/// `POST /api/worker/runs/{id}/episodes`.
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(bound = "")]
pub struct EpisodeBatch<R = serde_json::Value> {
    /// The lease token.
    pub lease: String,
    /// Episodes; one already stored (same protocol, speed, index) is skipped.
    #[schema(value_type = Vec<EpisodeRow>)]
    pub rows: Vec<EpisodeRow<R>>,
}

/// The commanded directions of hardware traversals (Table hardware).
pub const TRAVERSAL_DIRECTIONS: [&str; 3] = ["forward", "backward", "lateral"];

/// One hardware traversal as imported: the condition of the study whose
/// policy walked it, the commanded direction, a name unique within those
/// (the log's file name), and what the distance recovery found
/// (`locomotion::hardware::Recovery`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TraversalRow<R = serde_json::Value> {
    /// Condition id within the study.
    #[schema(min_length = 1)]
    pub condition: String,
    /// `forward`, `backward` or `lateral` (left and right pooled).
    #[schema(pattern = "^(forward|backward|lateral)$")]
    pub direction: String,
    /// Unique within (condition, direction): importing it again is a no-op.
    #[schema(min_length = 1, max_length = 200)]
    pub name: String,
    /// The recovery (`locomotion::hardware::Recovery`).
    pub recovery: R,
}

/// `POST /api/studies/{id}/traversals`: stored whole or not at all.
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TraversalBatch<R = serde_json::Value> {
    /// The traversals.
    #[schema(min_items = 1)]
    pub rows: Vec<TraversalRow<R>>,
}

/// `POST /api/worker/runs/{id}/fail`.
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FailRequest {
    /// The lease token.
    pub lease: String,
    /// What went wrong.
    pub reason: String,
    /// Whether another attempt cannot help (a bad definition): fail now.
    #[serde(default)]
    pub permanent: bool,
}

/// The body of every 4xx/5xx answer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ApiError {
    /// What was wrong, naming the field.
    pub error: String,
    /// The field at fault, where one is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
}

/// Summary printed by `pdwlab submit --json` as its last line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SweepOutcome {
    /// Study id.
    pub study: i64,
    /// Runs.
    pub runs: i64,
    /// Succeeded runs.
    pub succeeded: i64,
    /// Failed runs.
    pub failed: i64,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 100 forward-phase-sized episodes (~40 kB each, 4 MB in all: the
    /// laptop study's first upload, which one batch of 200 rows sent past the
    /// server's limit) go in batches under the limit, in order, none lost.
    #[test]
    fn episode_batches_stay_under_the_body_limit() {
        let rows: Vec<EpisodeRow> = (0..100)
            .map(|i| EpisodeRow {
                protocol: "forward_phase".into(),
                speed: 0.0,
                episode: i,
                record: serde_json::json!({ "phase": vec![0.123456789f64; 2000] }),
            })
            .collect();
        let whole = serde_json::to_vec(&rows).unwrap().len();
        assert!(
            whole > MAX_JSON_BODY,
            "the rows together exceed the limit: {whole}"
        );
        let batches = batches_under(&rows, MAX_JSON_BODY / 2);
        assert!(batches.len() > 2);
        for b in &batches {
            let body = serde_json::to_vec(&EpisodeBatch {
                lease: "x".repeat(36),
                rows: b.clone(),
            })
            .unwrap();
            assert!(body.len() <= MAX_JSON_BODY / 2 + 64, "{}", body.len());
        }
        let flat: Vec<i64> = batches.iter().flatten().map(|r| r.episode).collect();
        assert_eq!(flat, (0..100).collect::<Vec<_>>());
    }

    #[test]
    fn statuses_round_trip_and_only_ended_ones_are_final() {
        for s in RunStatus::ALL {
            assert_eq!(RunStatus::parse(s.as_str()), Some(s));
            let json = serde_json::to_string(&s).unwrap();
            assert_eq!(json, format!("\"{}\"", s.as_str()));
        }
        assert_eq!(RunStatus::parse("done"), None);
        assert!(!RunStatus::Queued.is_final() && !RunStatus::Running.is_final());
        assert!(RunStatus::Succeeded.is_final() && RunStatus::Cancelled.is_final());
    }

    #[test]
    fn a_submission_with_an_unknown_field_is_refused() {
        let bad = r#"{"definition": "", "scale": "smoke", "seedz": [1]}"#;
        let err = serde_json::from_str::<SubmitStudy>(bad).unwrap_err();
        assert!(err.to_string().contains("seedz"), "{err}");
    }
}
