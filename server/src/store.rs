//! The SQLite store: studies, runs and their leases, curves, episodes and
//! checkpoint files under the data directory.
//!
//! Every write runs in one `BEGIN IMMEDIATE` transaction behind one async
//! lock, so a request either happens whole or not at all, and two claims can
//! never see the same queued run. Reads use the pool concurrently (WAL).

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;
use std::sync::atomic::{AtomicI64, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use locomotion::Study;
use locomotion::gait::GaitTrace;
use locomotion::hardware::Recovery;
use locomotion::metrics::EpisodeRecord;
use locomotion::run::{RunSpec, UpdateLog};
use protocol::{
    Claim, EpisodeRow, GaitInfo, HeartbeatReply, Progress, RecordingInfo, RunInfo, RunStatus,
    StudyInfo, Submitted, TraversalRow,
};
use serde_json::Value;
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteRow,
    SqliteSynchronous,
};
use sqlx::{Row, Sqlite, Transaction};
use tokio::sync::Mutex;

use crate::error::{Result, ServerError};

/// Attempts a run gets when the submission does not say.
pub const DEFAULT_MAX_ATTEMPTS: u32 = 3;

/// The most runs (conditions × seeds) one submission may create: the
/// paper's largest study is 30, a seed sweep of a few hundred is plausible;
/// 10⁵ seeds once took a minute of the server's CPU.
pub const MAX_RUNS_PER_SUBMISSION: usize = 1000;

/// The most runs the queue may hold at once; a submission that would pass
/// it is refused whole.
pub const MAX_QUEUED_RUNS: i64 = 10_000;

/// The store of one data directory.
pub struct Store {
    pool: SqlitePool,
    write: Mutex<()>,
    artifacts: PathBuf,
    clock: Clock,
}

/// The store's time [ms since the Unix epoch]: the system's, or one that
/// a test sets, so that the lease state machine (expiry, requeue) is tested
/// in process without waiting. Clones share the time.
#[derive(Clone, Debug, Default)]
pub struct Clock(Option<Arc<AtomicI64>>);

impl Clock {
    /// A clock that stands at `start_ms` until it is advanced.
    pub fn manual(start_ms: i64) -> Clock {
        Clock(Some(Arc::new(AtomicI64::new(start_ms))))
    }

    /// Moves a manual clock on by `ms` (the system clock ignores it).
    pub fn advance(&self, ms: i64) {
        if let Some(t) = &self.0 {
            t.fetch_add(ms, Ordering::SeqCst);
        }
    }

    /// Now [ms].
    pub fn now_ms(&self) -> i64 {
        match &self.0 {
            Some(t) => t.load(Ordering::SeqCst),
            None => SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map(|d| d.as_millis() as i64)
                .unwrap_or(0),
        }
    }

    /// Now [s].
    pub fn now_s(&self) -> i64 {
        self.now_ms() / 1000
    }
}

/// A study to create, already parsed and checked by the caller.
pub struct NewStudy {
    /// The parsed definition.
    pub study: Study,
    /// The definition as submitted.
    pub source: String,
    /// `toml` or `json`.
    pub source_format: &'static str,
    /// The scale.
    pub scale: String,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Condition ids, in definition order.
    pub conditions: Vec<String>,
    /// Overrides applied to every run.
    pub overrides: Vec<String>,
    /// Attempts per run.
    pub max_attempts: u32,
    /// The submission's `Idempotency-Key` and the SHA-256 of its body.
    pub idempotency: Option<(String, String)>,
}

/// A study with its conditions' labels.
#[derive(Clone, Debug, serde::Serialize, utoipa::ToSchema)]
pub struct StudyDetail {
    /// The listing.
    #[serde(flatten)]
    pub info: StudyInfo,
    /// (id, label) per condition, in definition order.
    #[schema(value_type = Vec<Vec<String>>)]
    pub condition_labels: Vec<(String, String)>,
    /// Overrides applied to every run.
    pub overrides: Vec<String>,
    /// The definition as submitted.
    pub source: String,
}

/// Which runs to list.
#[derive(Clone, Debug, Default)]
pub struct RunFilter {
    /// Only this study's.
    pub study: Option<i64>,
    /// Only runs in this state.
    pub status: Option<RunStatus>,
    /// Only runs with an id above this (the cursor of the previous page).
    pub after: Option<i64>,
    /// At most this many, in id order.
    pub limit: i64,
}

/// The most rows a list route answers per page (and its default): one
/// submission's runs fit in one.
pub const PAGE_LIMIT: i64 = 1000;

/// An episode with the run it belongs to.
#[derive(Clone, Debug)]
pub struct StudyEpisode {
    /// Condition id.
    pub condition: String,
    /// Seed.
    pub seed: u64,
    /// The episode, its record typed.
    pub row: EpisodeRow<EpisodeRecord>,
}

/// A random 128-bit token in hex (leases, access tokens).
pub fn random_token() -> Result<String> {
    use rand::TryRngCore;
    let mut bytes = [0u8; 16];
    rand::rngs::OsRng.try_fill_bytes(&mut bytes).map_err(|e| {
        ServerError::io(
            Path::new("(os random source)"),
            std::io::Error::other(e.to_string()),
        )
    })?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

const RUN_COLUMNS: &str = "r.id, r.study_id, c.name AS condition, r.seed, r.scale, r.status, \
     r.attempts, r.max_attempts, r.lease_holder, r.updates_done, r.updates_total, r.env_steps, \
     r.checkpoint_update, r.elapsed_s, r.error, r.created_at, r.started_at, r.finished_at";

fn run_info(row: &SqliteRow) -> Result<RunInfo> {
    let status: String = row.try_get("status")?;
    Ok(RunInfo {
        id: row.try_get("id")?,
        study: row.try_get("study_id")?,
        condition: row.try_get("condition")?,
        seed: row.try_get::<i64, _>("seed")? as u64,
        scale: row.try_get("scale")?,
        status: RunStatus::parse(&status)
            .ok_or_else(|| ServerError::Conflict(format!("stored status `{status}` unknown")))?,
        attempts: row.try_get("attempts")?,
        max_attempts: row.try_get("max_attempts")?,
        worker: row.try_get("lease_holder")?,
        updates_done: row.try_get("updates_done")?,
        updates_total: row.try_get("updates_total")?,
        env_steps: row.try_get("env_steps")?,
        checkpoint_update: row.try_get("checkpoint_update")?,
        elapsed_s: row.try_get("elapsed_s")?,
        error: row.try_get("error")?,
        created_at: row.try_get("created_at")?,
        started_at: row.try_get("started_at")?,
        finished_at: row.try_get("finished_at")?,
    })
}

fn json_text(v: &impl serde::Serialize) -> Result<String> {
    serde_json::to_string(v).map_err(|e| ServerError::invalid("(json)", e.to_string()))
}

/// Runs `$body` (which sees `$tx: &mut Transaction`) in one
/// `BEGIN IMMEDIATE` transaction behind the store's write lock; commits
/// when it returns `Ok`, rolls back (on drop) when it returns `Err`.
macro_rules! write_tx {
    ($store:ident, |$tx:ident| $body:block) => {{
        let _guard = $store.write.lock().await;
        let mut transaction = $store.pool.begin_with("BEGIN IMMEDIATE").await?;
        let out: Result<_> = {
            let $tx = &mut transaction;
            async { $body }.await
        };
        let out = out?;
        transaction.commit().await?;
        Ok::<_, ServerError>(out)
    }};
}

impl Store {
    /// Opens (creating if needed) `DATA/pdwlab.sqlite` and applies the migrations.
    pub async fn open(data: &Path) -> Result<Store> {
        Self::open_with_clock(data, Clock::default()).await
    }

    /// `open` with the given clock (tests).
    pub async fn open_with_clock(data: &Path, clock: Clock) -> Result<Store> {
        std::fs::create_dir_all(data).map_err(|e| ServerError::io(data, e))?;
        let artifacts = data.join("artifacts");
        std::fs::create_dir_all(&artifacts).map_err(|e| ServerError::io(&artifacts, e))?;
        let file = data.join("pdwlab.sqlite");
        let options = SqliteConnectOptions::from_str("sqlite:")?
            .filename(&file)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(30));
        let pool = SqlitePoolOptions::new()
            .max_connections(8)
            // A future dropped inside sqlx's `BEGIN IMMEDIATE` (a request
            // whose client went away) can return its connection to the pool
            // with the transaction open and no `Transaction` to end it: it
            // would hold the write lock until every other write failed
            // "database is locked". Such a connection is closed instead
            // (closing rolls the transaction back); the test is
            // `writes_cancelled_at_any_point_leave_no_transaction_open`.
            .after_release(|conn, _| {
                Box::pin(async move { Ok(!sqlx::Connection::is_in_transaction(conn)) })
            })
            .connect_with(options)
            .await?;
        sqlx::migrate!("../migrations").run(&pool).await?;
        Ok(Store {
            pool,
            write: Mutex::new(()),
            artifacts,
            clock,
        })
    }

    /// Whether the database answers.
    pub async fn healthy(&self) -> bool {
        sqlx::query("SELECT 1").execute(&self.pool).await.is_ok()
    }

    /// Creates a study, its conditions and one queued run per (condition, seed).
    /// Creates the study and its runs: (what was submitted, whether it was
    /// created now). Under an idempotency key already used for the same
    /// body it creates nothing and answers the first study; the same key
    /// with another body is refused.
    pub async fn create_study(&self, new: NewStudy) -> Result<(Submitted, bool)> {
        let runs = new.conditions.len() * new.seeds.len();
        if runs > MAX_RUNS_PER_SUBMISSION {
            return Err(ServerError::invalid(
                "seeds",
                format!(
                    "{} conditions × {} seeds make {runs} runs; one submission may create at \
                     most {MAX_RUNS_PER_SUBMISSION}",
                    new.conditions.len(),
                    new.seeds.len()
                ),
            ));
        }
        // Resolve every run before writing anything: a bad override or
        // scale fails the whole submission. The seed plays no part in it,
        // so each condition is resolved (and its robot checked) once.
        let mut specs = Vec::with_capacity(runs);
        for c in &new.conditions {
            let Some((&first, _)) = new.seeds.split_first() else {
                continue;
            };
            let spec = RunSpec::resolve(&new.study, c, &new.scale, first, &new.overrides)
                .map_err(|e| ServerError::from_spec("definition", e))?;
            for &seed in &new.seeds {
                specs.push(RunSpec {
                    seed,
                    ..spec.clone()
                });
            }
        }
        let definition = json_text(&new.study)?;
        let seeds = json_text(&new.seeds)?;
        let overrides = json_text(&new.overrides)?;
        let created = self.clock.now_s();
        write_tx!(self, |tx| {
            if let Some((key, sha)) = &new.idempotency {
                let seen = sqlx::query(
                    "SELECT request_sha256, study_id, runs FROM submission_keys WHERE key = ?",
                )
                .bind(key)
                .fetch_optional(&mut **tx)
                .await?;
                if let Some(row) = seen {
                    let first: String = row.try_get(0)?;
                    if &first != sha {
                        return Err(ServerError::invalid(
                            "Idempotency-Key",
                            format!("`{key}` was used for a different submission"),
                        ));
                    }
                    let runs: i64 = row.try_get(2)?;
                    return Ok((
                        Submitted {
                            study: row.try_get(1)?,
                            runs: runs as usize,
                        },
                        false,
                    ));
                }
            }
            let queued: i64 = sqlx::query("SELECT COUNT(*) FROM runs WHERE status = 'queued'")
                .fetch_one(&mut **tx)
                .await?
                .try_get(0)?;
            if queued + specs.len() as i64 > MAX_QUEUED_RUNS {
                return Err(ServerError::invalid(
                    "seeds",
                    format!(
                        "the queue holds {queued} runs and this submission adds {}; it may hold \
                         at most {MAX_QUEUED_RUNS}",
                        specs.len()
                    ),
                ));
            }
            let study_id: i64 = sqlx::query(
                "INSERT INTO studies (name, title, scale, source, source_format, definition, \
                 seeds, overrides, created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
            )
            .bind(&new.study.name)
            .bind(&new.study.title)
            .bind(&new.scale)
            .bind(&new.source)
            .bind(new.source_format)
            .bind(&definition)
            .bind(&seeds)
            .bind(&overrides)
            .bind(created)
            .fetch_one(&mut **tx)
            .await?
            .try_get(0)?;
            let mut condition_ids = std::collections::HashMap::new();
            for (position, id) in new.conditions.iter().enumerate() {
                let cond = new
                    .study
                    .condition(id)
                    .map_err(|e| ServerError::invalid("conditions", e.to_string()))?;
                let cid: i64 = sqlx::query(
                    "INSERT INTO conditions (study_id, position, name, label, spec) \
                     VALUES (?, ?, ?, ?, ?) RETURNING id",
                )
                .bind(study_id)
                .bind(position as i64)
                .bind(id)
                .bind(&cond.label)
                .bind(json_text(cond)?)
                .fetch_one(&mut **tx)
                .await?
                .try_get(0)?;
                condition_ids.insert(id.clone(), cid);
            }
            for spec in &specs {
                let cid = condition_ids[&spec.condition_id];
                sqlx::query(
                    "INSERT INTO runs (study_id, condition_id, seed, scale, spec, max_attempts, \
                     updates_total, created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                )
                .bind(study_id)
                .bind(cid)
                .bind(spec.seed as i64)
                .bind(&spec.scale_name)
                .bind(json_text(spec)?)
                .bind(new.max_attempts as i64)
                .bind(spec.scale.updates as i64)
                .bind(created)
                .execute(&mut **tx)
                .await?;
            }
            if let Some((key, sha)) = &new.idempotency {
                sqlx::query(
                    "INSERT INTO submission_keys (key, request_sha256, study_id, runs, \
                     created_at) VALUES (?, ?, ?, ?, ?)",
                )
                .bind(key)
                .bind(sha)
                .bind(study_id)
                .bind(specs.len() as i64)
                .bind(created)
                .execute(&mut **tx)
                .await?;
            }
            Ok((
                Submitted {
                    study: study_id,
                    runs: specs.len(),
                },
                true,
            ))
        })
    }

    /// Rows of `studies` as listings, in three queries whatever their number:
    /// the studies, their conditions, their runs counted by status (the
    /// dashboard polls this every 2 s).
    async fn study_infos(&self, rows: &[SqliteRow]) -> Result<Vec<StudyInfo>> {
        let ids: Vec<i64> = rows
            .iter()
            .map(|r| r.try_get("id"))
            .collect::<std::result::Result<_, _>>()?;
        if ids.is_empty() {
            return Ok(Vec::new());
        }
        // Integers formatted by us: nothing a client sent reaches the SQL.
        let list = ids.iter().map(i64::to_string).collect::<Vec<_>>().join(",");
        let mut conditions: std::collections::BTreeMap<i64, Vec<String>> = Default::default();
        for r in sqlx::query(&format!(
            "SELECT study_id, name FROM conditions WHERE study_id IN ({list}) \
             ORDER BY study_id, position"
        ))
        .fetch_all(&self.pool)
        .await?
        {
            conditions
                .entry(r.try_get("study_id")?)
                .or_default()
                .push(r.try_get("name")?);
        }
        let mut progress: std::collections::BTreeMap<i64, (Progress, Option<i64>)> =
            Default::default();
        for r in sqlx::query(&format!(
            "SELECT study_id, status, COUNT(*) AS n, MAX(finished_at) AS last FROM runs \
             WHERE study_id IN ({list}) GROUP BY study_id, status"
        ))
        .fetch_all(&self.pool)
        .await?
        {
            let (p, last) = progress.entry(r.try_get("study_id")?).or_default();
            let status: String = r.try_get("status")?;
            let n: i64 = r.try_get("n")?;
            let l: Option<i64> = r.try_get("last")?;
            *last = (*last).max(l);
            match RunStatus::parse(&status) {
                Some(RunStatus::Queued) => p.queued = n,
                Some(RunStatus::Running) => p.running = n,
                Some(RunStatus::Succeeded) => p.succeeded = n,
                Some(RunStatus::Failed) => p.failed = n,
                Some(RunStatus::Cancelled) => p.cancelled = n,
                None => {}
            }
        }
        rows.iter()
            .zip(ids)
            .map(|(row, id)| {
                let seeds: String = row.try_get("seeds")?;
                let (progress, last) = progress.remove(&id).unwrap_or_default();
                let finished_at = (progress.total() > 0 && progress.ended() == progress.total())
                    .then_some(last)
                    .flatten();
                Ok(StudyInfo {
                    id,
                    name: row.try_get("name")?,
                    title: row.try_get("title")?,
                    scale: row.try_get("scale")?,
                    conditions: conditions.remove(&id).unwrap_or_default(),
                    seeds: serde_json::from_str(&seeds).unwrap_or_default(),
                    progress,
                    created_at: row.try_get("created_at")?,
                    finished_at,
                })
            })
            .collect()
    }

    /// Studies, newest first: at most `limit`, older than `before` when given.
    pub async fn studies(&self, before: Option<i64>, limit: i64) -> Result<Vec<StudyInfo>> {
        let rows = sqlx::query(
            "SELECT * FROM studies WHERE (?1 IS NULL OR id < ?1) ORDER BY id DESC LIMIT ?2",
        )
        .bind(before)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        self.study_infos(&rows).await
    }

    /// One study.
    pub async fn study(&self, id: i64) -> Result<StudyDetail> {
        let row = sqlx::query("SELECT * FROM studies WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?
            .ok_or_else(|| ServerError::not_found("study", id))?;
        let info = self
            .study_infos(std::slice::from_ref(&row))
            .await?
            .pop()
            .ok_or_else(|| ServerError::not_found("study", id))?;
        let labels =
            sqlx::query("SELECT name, label FROM conditions WHERE study_id = ? ORDER BY position")
                .bind(id)
                .fetch_all(&self.pool)
                .await?
                .iter()
                .map(|r| Ok((r.try_get("name")?, r.try_get("label")?)))
                .collect::<Result<Vec<(String, String)>>>()?;
        let overrides: String = row.try_get("overrides")?;
        Ok(StudyDetail {
            info,
            condition_labels: labels,
            overrides: serde_json::from_str(&overrides).unwrap_or_default(),
            source: row.try_get("source")?,
        })
    }

    /// The parsed definition of a study.
    pub async fn study_definition(&self, id: i64) -> Result<Study> {
        let text: String = sqlx::query_scalar("SELECT definition FROM studies WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?
            .ok_or_else(|| ServerError::not_found("study", id))?;
        serde_json::from_str(&text)
            .map_err(|e| ServerError::Conflict(format!("stored definition unreadable: {e}")))
    }

    /// Runs, by id.
    pub async fn runs(&self, filter: &RunFilter) -> Result<Vec<RunInfo>> {
        let sql = format!(
            "SELECT {RUN_COLUMNS} FROM runs r JOIN conditions c ON c.id = r.condition_id \
             WHERE (?1 IS NULL OR r.study_id = ?1) AND (?2 IS NULL OR r.status = ?2) \
             AND (?3 IS NULL OR r.id > ?3) ORDER BY r.id LIMIT ?4"
        );
        let rows = sqlx::query(&sql)
            .bind(filter.study)
            .bind(filter.status.map(RunStatus::as_str))
            .bind(filter.after)
            .bind(filter.limit)
            .fetch_all(&self.pool)
            .await?;
        rows.iter().map(run_info).collect()
    }

    /// One run.
    pub async fn run(&self, id: i64) -> Result<RunInfo> {
        let sql = format!(
            "SELECT {RUN_COLUMNS} FROM runs r JOIN conditions c ON c.id = r.condition_id \
             WHERE r.id = ?"
        );
        let row = sqlx::query(&sql)
            .bind(id)
            .fetch_optional(&self.pool)
            .await?
            .ok_or_else(|| ServerError::not_found("run", id))?;
        run_info(&row)
    }

    async fn status_in(
        tx: &mut Transaction<'static, Sqlite>,
        id: i64,
    ) -> Result<(RunStatus, Option<String>)> {
        let row = sqlx::query("SELECT status, lease_token FROM runs WHERE id = ?")
            .bind(id)
            .fetch_optional(&mut **tx)
            .await?
            .ok_or_else(|| ServerError::not_found("run", id))?;
        let s: String = row.try_get("status")?;
        let status = RunStatus::parse(&s)
            .ok_or_else(|| ServerError::Conflict(format!("stored status `{s}` unknown")))?;
        Ok((status, row.try_get("lease_token")?))
    }

    /// Cancels a queued or running run (its worker learns at its next heartbeat).
    pub async fn cancel(&self, id: i64) -> Result<RunInfo> {
        write_tx!(self, |tx| {
            let (status, _) = Self::status_in(tx, id).await?;
            if status.is_final() {
                return Err(ServerError::Conflict(format!(
                    "run {id} is already {}; only queued or running runs can be cancelled",
                    status.as_str()
                )));
            }
            sqlx::query(
                "UPDATE runs SET status = 'cancelled', lease_holder = NULL, lease_token = NULL, \
                 lease_expires_ms = NULL, finished_at = ? WHERE id = ?",
            )
            .bind(self.clock.now_s())
            .bind(id)
            .execute(&mut **tx)
            .await?;
            Ok(())
        })?;
        self.run(id).await
    }

    /// Puts a failed or cancelled run back in the queue with fresh attempts;
    /// it resumes from its last checkpoint.
    pub async fn retry(&self, id: i64) -> Result<RunInfo> {
        write_tx!(self, |tx| {
            let (status, _) = Self::status_in(tx, id).await?;
            if !matches!(status, RunStatus::Failed | RunStatus::Cancelled) {
                return Err(ServerError::Conflict(format!(
                    "run {id} is {}; only failed or cancelled runs can be retried",
                    status.as_str()
                )));
            }
            sqlx::query(
                "UPDATE runs SET status = 'queued', attempts = 0, error = NULL, \
                 finished_at = NULL WHERE id = ?",
            )
            .bind(id)
            .execute(&mut **tx)
            .await?;
            Ok(())
        })?;
        self.run(id).await
    }

    /// Puts runs whose lease lapsed back in the queue, or fails them when
    /// their attempts are spent. Returns how many it touched.
    pub async fn requeue_expired(&self) -> Result<u64> {
        let now = self.clock.now_ms();
        write_tx!(self, |tx| { Self::requeue_expired_in(tx, now).await })
    }

    async fn requeue_expired_in(tx: &mut Transaction<'static, Sqlite>, now: i64) -> Result<u64> {
        let failed = sqlx::query(
            "UPDATE runs SET status = 'failed', lease_holder = NULL, lease_token = NULL, \
             lease_expires_ms = NULL, finished_at = ?, \
             error = 'the worker stopped answering (lease lapsed) on each of the ' \
                     || attempts || ' attempts allowed' \
             WHERE status = 'running' AND lease_expires_ms < ? AND attempts >= max_attempts",
        )
        .bind(now / 1000)
        .bind(now)
        .execute(&mut **tx)
        .await?
        .rows_affected();
        let queued = sqlx::query(
            "UPDATE runs SET status = 'queued', lease_holder = NULL, lease_token = NULL, \
             lease_expires_ms = NULL, error = 'lease lapsed: the worker stopped answering' \
             WHERE status = 'running' AND lease_expires_ms < ?",
        )
        .bind(now)
        .execute(&mut **tx)
        .await?
        .rows_affected();
        if failed + queued > 0 {
            tracing::info!("lapsed leases: {queued} runs requeued, {failed} failed");
        }
        Ok(failed + queued)
    }

    /// Gives the oldest queued run to `worker` under a fresh lease. The
    /// previous attempt's curve rows past its last checkpoint, and any
    /// episodes, are dropped: the resumed training re-sends them.
    pub async fn claim(&self, worker: &str, lease_seconds: u64) -> Result<Option<Claim>> {
        let lease = random_token()?;
        write_tx!(self, |tx| {
            let now = self.clock.now_ms();
            Self::requeue_expired_in(tx, now).await?;
            let expires = now + (lease_seconds as i64) * 1000;
            let row = sqlx::query(
                "UPDATE runs SET status = 'running', attempts = attempts + 1, lease_holder = ?, \
                 lease_token = ?, lease_expires_ms = ?, started_at = COALESCE(started_at, ?) \
                 WHERE id = (SELECT id FROM runs WHERE status = 'queued' ORDER BY id LIMIT 1) \
                 RETURNING id, attempts, spec, checkpoint_update",
            )
            .bind(worker)
            .bind(&lease)
            .bind(expires)
            .bind(now / 1000)
            .fetch_optional(&mut **tx)
            .await?;
            let Some(row) = row else {
                return Ok(None);
            };
            let run: i64 = row.try_get("id")?;
            let checkpoint: Option<i64> = row.try_get("checkpoint_update")?;
            let spec: String = row.try_get("spec")?;
            sqlx::query("INSERT INTO issued_leases (token, run_id, issued_at) VALUES (?, ?, ?)")
                .bind(&lease)
                .bind(run)
                .bind(now / 1000)
                .execute(&mut **tx)
                .await?;
            sqlx::query("DELETE FROM curves WHERE run_id = ? AND \"update\" > ?")
                .bind(run)
                .bind(checkpoint.unwrap_or(0))
                .execute(&mut **tx)
                .await?;
            sqlx::query("DELETE FROM episodes WHERE run_id = ?")
                .bind(run)
                .execute(&mut **tx)
                .await?;
            sqlx::query(
                "UPDATE runs SET updates_done = COALESCE((SELECT MAX(\"update\") FROM curves \
                 WHERE run_id = ?1), 0) WHERE id = ?1",
            )
            .bind(run)
            .execute(&mut **tx)
            .await?;
            Ok(Some(Claim {
                run,
                attempt: row.try_get("attempts")?,
                lease: lease.clone(),
                lease_seconds,
                spec: serde_json::from_str(&spec)
                    .map_err(|e| ServerError::Conflict(format!("stored spec unreadable: {e}")))?,
                checkpoint_update: checkpoint,
            }))
        })
    }

    /// Checks that `lease` still holds run `id`.
    async fn check_lease(
        tx: &mut Transaction<'static, Sqlite>,
        id: i64,
        lease: &str,
    ) -> Result<RunStatus> {
        let (status, token) = Self::status_in(tx, id).await?;
        if status == RunStatus::Cancelled {
            return Err(ServerError::Conflict(format!("run {id} was cancelled")));
        }
        if status != RunStatus::Running || token.as_deref() != Some(lease) {
            let issued: Option<i64> =
                sqlx::query("SELECT run_id FROM issued_leases WHERE token = ? AND run_id = ?")
                    .bind(lease)
                    .bind(id)
                    .fetch_optional(&mut **tx)
                    .await?
                    .map(|r| r.try_get(0))
                    .transpose()?;
            return Err(ServerError::Conflict(if issued.is_some() {
                format!(
                    "run {id}: this lease is no longer the run's (it lapsed and the run was \
                     requeued or re-claimed); stop working on it"
                )
            } else {
                format!("run {id}: this lease was never issued for it; claim the run first")
            }));
        }
        Ok(status)
    }

    /// Renews a lease. A cancelled run answers `cancelled: true`.
    pub async fn heartbeat(
        &self,
        id: i64,
        lease: &str,
        lease_seconds: u64,
    ) -> Result<HeartbeatReply> {
        write_tx!(self, |tx| {
            let (status, token) = Self::status_in(tx, id).await?;
            if status == RunStatus::Cancelled {
                return Ok(HeartbeatReply {
                    expires_ms: 0,
                    cancelled: true,
                });
            }
            Self::check_lease(tx, id, lease).await?;
            debug_assert_eq!(token.as_deref(), Some(lease));
            let expires = self.clock.now_ms() + (lease_seconds as i64) * 1000;
            sqlx::query("UPDATE runs SET lease_expires_ms = ? WHERE id = ?")
                .bind(expires)
                .bind(id)
                .execute(&mut **tx)
                .await?;
            Ok(HeartbeatReply {
                expires_ms: expires,
                cancelled: false,
            })
        })
    }

    /// Stores logged updates; an update already stored is skipped. Returns
    /// how many rows were new.
    pub async fn add_curve(&self, id: i64, lease: &str, rows: &[UpdateLog]) -> Result<u64> {
        let mut parsed = Vec::with_capacity(rows.len());
        for (i, r) in rows.iter().enumerate() {
            let update = i64::try_from(r.update)
                .ok()
                .filter(|u| *u >= 1)
                .ok_or_else(|| {
                    ServerError::invalid(
                        format!("rows[{i}].update"),
                        "every row needs an integer `update` ≥ 1",
                    )
                })?;
            parsed.push((update, json_text(r)?, r));
        }
        write_tx!(self, |tx| {
            Self::check_lease(tx, id, lease).await?;
            let mut new = 0;
            for (update, text, _) in &parsed {
                new += sqlx::query(
                    "INSERT OR IGNORE INTO curves (run_id, \"update\", data) VALUES (?, ?, ?)",
                )
                .bind(id)
                .bind(update)
                .bind(text)
                .execute(&mut **tx)
                .await?
                .rows_affected();
            }
            if let Some((update, _, last)) = parsed.iter().max_by_key(|p| p.0) {
                sqlx::query(
                    "UPDATE runs SET updates_done = MAX(updates_done, ?), \
                     env_steps = COALESCE(?, env_steps), elapsed_s = COALESCE(?, elapsed_s) \
                     WHERE id = ?",
                )
                .bind(update)
                .bind(i64::try_from(last.env_steps).ok())
                .bind(last.elapsed_s)
                .bind(id)
                .execute(&mut **tx)
                .await?;
            }
            Ok(new)
        })
    }

    /// Stores hardware traversals with study `study`, all or none: every
    /// row's condition must be one of the study's. One already stored (same
    /// condition, direction and name) is left as it is. Returns (stored
    /// now, already there).
    pub async fn add_traversals(
        &self,
        study: i64,
        rows: &[TraversalRow<Recovery>],
    ) -> Result<(u64, u64)> {
        let now = self.clock.now_s();
        write_tx!(self, |tx| {
            let conditions: Vec<String> =
                sqlx::query_scalar("SELECT name FROM conditions WHERE study_id = ?")
                    .bind(study)
                    .fetch_all(&mut **tx)
                    .await?;
            if conditions.is_empty() {
                return Err(ServerError::not_found("study", study));
            }
            let mut new = 0;
            for (i, r) in rows.iter().enumerate() {
                if !conditions.contains(&r.condition) {
                    return Err(ServerError::invalid(
                        format!("rows[{i}].condition"),
                        format!(
                            "`{}` is not a condition of study {study} ({})",
                            r.condition,
                            conditions.join(", ")
                        ),
                    ));
                }
                new += sqlx::query(
                    "INSERT OR IGNORE INTO traversals (study_id, condition, direction, name, \
                     data, created_at) VALUES (?, ?, ?, ?, ?, ?)",
                )
                .bind(study)
                .bind(&r.condition)
                .bind(&r.direction)
                .bind(&r.name)
                .bind(json_text(&r.recovery)?)
                .bind(now)
                .execute(&mut **tx)
                .await?
                .rows_affected();
            }
            Ok((new, rows.len() as u64 - new))
        })
    }

    /// A study's hardware traversals, in import order.
    pub async fn traversals(&self, study: i64) -> Result<Vec<TraversalRow<Recovery>>> {
        let rows = sqlx::query(
            "SELECT condition, direction, name, data FROM traversals WHERE study_id = ? ORDER BY id",
        )
        .bind(study)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let name: String = r.try_get("name")?;
                let data: String = r.try_get("data")?;
                let recovery = serde_json::from_str(&data).map_err(|e| ServerError::Stored {
                    what: format!("traversal {name}"),
                    problem: e.to_string(),
                })?;
                Ok(TraversalRow {
                    condition: r.try_get("condition")?,
                    direction: r.try_get("direction")?,
                    name,
                    recovery,
                })
            })
            .collect()
    }

    /// Stores evaluation episodes; one already stored is skipped.
    pub async fn add_episodes(
        &self,
        id: i64,
        lease: &str,
        rows: &[EpisodeRow<EpisodeRecord>],
    ) -> Result<u64> {
        for (i, r) in rows.iter().enumerate() {
            if r.protocol.is_empty() {
                return Err(ServerError::invalid(
                    format!("rows[{i}].protocol"),
                    "must not be empty",
                ));
            }
            if !r.speed.is_finite() {
                return Err(ServerError::invalid(
                    format!("rows[{i}].speed"),
                    "must be a finite number",
                ));
            }
            if r.episode < 0 {
                return Err(ServerError::invalid(
                    format!("rows[{i}].episode"),
                    "must be ≥ 0",
                ));
            }
        }
        write_tx!(self, |tx| {
            Self::check_lease(tx, id, lease).await?;
            let mut new = 0;
            for r in rows {
                new += sqlx::query(
                    "INSERT OR IGNORE INTO episodes (run_id, protocol, speed, episode, data) \
                     VALUES (?, ?, ?, ?, ?)",
                )
                .bind(id)
                .bind(&r.protocol)
                .bind(r.speed)
                .bind(r.episode)
                .bind(json_text(&r.record)?)
                .execute(&mut **tx)
                .await?
                .rows_affected();
            }
            Ok(new)
        })
    }

    /// Writes a checkpoint file and makes it the run's resume point.
    pub async fn save_checkpoint(
        &self,
        id: i64,
        lease: &str,
        update: i64,
        bytes: &[u8],
    ) -> Result<()> {
        if update < 1 {
            return Err(ServerError::invalid("update", "must be ≥ 1"));
        }
        if bytes.is_empty() {
            return Err(ServerError::invalid("body", "the checkpoint is empty"));
        }
        // The body must be a checkpoint, of the update it claims to be:
        // it becomes the run's resume point and older ones are deleted.
        let written_after = locomotion::run::checkpoint_update(bytes)
            .map_err(|e| ServerError::invalid("body", e.to_string()))?;
        if written_after != update as u64 {
            return Err(ServerError::invalid(
                "update",
                format!("the checkpoint was written after update {written_after}, not {update}"),
            ));
        }
        let dir = self.artifacts.join(format!("run-{id}"));
        let path = dir.join(format!("checkpoint-{update:08}.safetensors"));
        write_tx!(self, |tx| {
            Self::check_lease(tx, id, lease).await?;
            let row = sqlx::query("SELECT updates_total, checkpoint_update FROM runs WHERE id = ?")
                .bind(id)
                .fetch_one(&mut **tx)
                .await?;
            let (total, last): (i64, Option<i64>) = (row.try_get(0)?, row.try_get(1)?);
            let last = last.unwrap_or(0);
            if update < last || update > total {
                return Err(ServerError::invalid(
                    "update",
                    format!(
                        "must lie in [{last}, {total}] (the last checkpoint, the run's updates), got {update}"
                    ),
                ));
            }
            write_whole(&path, bytes)?;
            sqlx::query(
                "INSERT INTO artifacts (run_id, kind, \"update\", path, bytes, created_at) \
                 VALUES (?, 'checkpoint', ?, ?, ?, ?) ON CONFLICT (run_id, kind, \"update\") \
                 DO UPDATE SET path = excluded.path, bytes = excluded.bytes",
            )
            .bind(id)
            .bind(update)
            .bind(path.display().to_string())
            .bind(bytes.len() as i64)
            .bind(self.clock.now_s())
            .execute(&mut **tx)
            .await?;
            sqlx::query(
                "UPDATE runs SET checkpoint_update = MAX(COALESCE(checkpoint_update, 0), ?) \
                 WHERE id = ?",
            )
            .bind(update)
            .bind(id)
            .execute(&mut **tx)
            .await?;
            Ok(())
        })?;
        // Older checkpoints of the run are no longer resume points.
        let old = sqlx::query(
            "SELECT path FROM artifacts WHERE run_id = ? AND kind = 'checkpoint' AND \"update\" < ?",
        )
        .bind(id)
        .bind(update)
        .fetch_all(&self.pool)
        .await?;
        for r in old {
            let p: String = r.try_get("path")?;
            let _ = std::fs::remove_file(&p);
        }
        write_tx!(self, |tx| {
            sqlx::query(
                "DELETE FROM artifacts WHERE run_id = ? AND kind = 'checkpoint' AND \"update\" < ?",
            )
            .bind(id)
            .bind(update)
            .execute(&mut **tx)
            .await?;
            Ok(())
        })
    }

    /// The run's latest checkpoint: (update, file).
    pub async fn checkpoint(&self, id: i64) -> Result<Option<(i64, PathBuf)>> {
        let row = sqlx::query(
            "SELECT \"update\", path FROM artifacts WHERE run_id = ? AND kind = 'checkpoint' \
             ORDER BY \"update\" DESC LIMIT 1",
        )
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(|r| -> Result<(i64, PathBuf)> {
            let p: String = r.try_get("path")?;
            Ok((r.try_get("update")?, PathBuf::from(p)))
        })
        .transpose()
    }

    /// Checks a worker's lease without changing anything.
    pub async fn verify_lease(&self, id: i64, lease: &str) -> Result<()> {
        write_tx!(self, |tx| {
            Self::check_lease(tx, id, lease).await.map(|_| ())
        })
    }

    /// Marks a run succeeded.
    pub async fn complete(&self, id: i64, lease: &str) -> Result<()> {
        write_tx!(self, |tx| {
            Self::check_lease(tx, id, lease).await?;
            // A run succeeds on what the server holds, not on the worker's
            // word: every update of its scale logged, every episode of its
            // evaluation plan stored.
            let row = sqlx::query("SELECT spec, updates_total FROM runs WHERE id = ?")
                .bind(id)
                .fetch_one(&mut **tx)
                .await?;
            let (spec, total): (String, i64) = (row.try_get(0)?, row.try_get(1)?);
            let logged: i64 = sqlx::query(
                "SELECT COUNT(*) FROM curves WHERE run_id = ? AND \"update\" BETWEEN 1 AND ?",
            )
            .bind(id)
            .bind(total)
            .fetch_one(&mut **tx)
            .await?
            .try_get(0)?;
            if logged < total {
                return Err(ServerError::Conflict(format!(
                    "run {id} cannot complete: {logged} of its {total} updates are logged"
                )));
            }
            let spec: RunSpec = serde_json::from_str(&spec).map_err(|e| ServerError::Stored {
                what: format!("spec of run {id}"),
                problem: e.to_string(),
            })?;
            for (protocol, want) in spec.expected_episodes() {
                let have: i64 =
                    sqlx::query("SELECT COUNT(*) FROM episodes WHERE run_id = ? AND protocol = ?")
                        .bind(id)
                        .bind(protocol)
                        .fetch_one(&mut **tx)
                        .await?
                        .try_get(0)?;
                if (have as usize) < want {
                    return Err(ServerError::Conflict(format!(
                        "run {id} cannot complete: {have} of its {want} {protocol} episodes are \
                         stored"
                    )));
                }
            }
            sqlx::query(
                "UPDATE runs SET status = 'succeeded', lease_holder = NULL, lease_token = NULL, \
                 lease_expires_ms = NULL, error = NULL, finished_at = ? WHERE id = ?",
            )
            .bind(self.clock.now_s())
            .bind(id)
            .execute(&mut **tx)
            .await?;
            Ok(())
        })
    }

    /// Records a failed attempt: back to the queue while attempts remain
    /// (and the failure is not permanent), failed otherwise.
    pub async fn fail(
        &self,
        id: i64,
        lease: &str,
        reason: &str,
        permanent: bool,
    ) -> Result<RunStatus> {
        write_tx!(self, |tx| {
            Self::check_lease(tx, id, lease).await?;
            let row = sqlx::query("SELECT attempts, max_attempts FROM runs WHERE id = ?")
                .bind(id)
                .fetch_one(&mut **tx)
                .await?;
            let (attempts, max): (i64, i64) = (row.try_get(0)?, row.try_get(1)?);
            let status = if permanent || attempts >= max {
                RunStatus::Failed
            } else {
                RunStatus::Queued
            };
            let error = if status == RunStatus::Failed {
                format!("attempt {attempts} of {max}: {reason}")
            } else {
                format!("attempt {attempts} of {max} failed, retrying: {reason}")
            };
            sqlx::query(
                "UPDATE runs SET status = ?, lease_holder = NULL, lease_token = NULL, \
                 lease_expires_ms = NULL, error = ?, finished_at = ? WHERE id = ?",
            )
            .bind(status.as_str())
            .bind(error)
            .bind((status == RunStatus::Failed).then(|| self.clock.now_s()))
            .bind(id)
            .execute(&mut **tx)
            .await?;
            Ok(status)
        })
    }

    /// Gives a run back without counting the attempt (a worker shutting
    /// down after checkpointing).
    pub async fn release(&self, id: i64, lease: &str) -> Result<()> {
        write_tx!(self, |tx| {
            Self::check_lease(tx, id, lease).await?;
            sqlx::query(
                "UPDATE runs SET status = 'queued', attempts = MAX(attempts - 1, 0), \
                 lease_holder = NULL, lease_token = NULL, lease_expires_ms = NULL WHERE id = ?",
            )
            .bind(id)
            .execute(&mut **tx)
            .await?;
            Ok(())
        })
    }

    /// The run's logged updates, in order.
    pub async fn curve(&self, id: i64) -> Result<Vec<Value>> {
        self.run(id).await?;
        let rows: Vec<String> =
            sqlx::query_scalar("SELECT data FROM curves WHERE run_id = ? ORDER BY \"update\"")
                .bind(id)
                .fetch_all(&self.pool)
                .await?;
        Ok(rows
            .iter()
            .filter_map(|t| serde_json::from_str(t).ok())
            .collect())
    }

    /// The run's evaluation episodes.
    pub async fn episodes(&self, id: i64) -> Result<Vec<EpisodeRow>> {
        self.run(id).await?;
        let rows = sqlx::query(
            "SELECT protocol, speed, episode, data FROM episodes WHERE run_id = ? \
             ORDER BY protocol, speed, episode",
        )
        .bind(id)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(episode_row).collect()
    }

    /// Stores one evaluation episode's pose trace of run `id` under its
    /// lease, replacing the one of the same protocol and speed (a
    /// re-evaluation after a lost lease records it again). The body must be
    /// a [`GaitTrace`] that passes its own checks.
    pub async fn save_gait(&self, id: i64, lease: &str, body: &[u8]) -> Result<GaitInfo> {
        let trace: GaitTrace = serde_json::from_slice(body)
            .map_err(|e| ServerError::invalid("body", format!("not a gait trace: {e}")))?;
        trace
            .validate()
            .map_err(|p| ServerError::invalid("body", p))?;
        let info = GaitInfo {
            protocol: trace.protocol.clone(),
            speed: trace.speed,
            frames: trace.frames.len() as i64,
            fell: trace.fell,
            bytes: body.len() as i64,
        };
        write_tx!(self, |tx| {
            Self::check_lease(tx, id, lease).await?;
            sqlx::query(
                "INSERT INTO gait_traces (run_id, protocol, speed, frames, fell, data, created_at) \
                 VALUES (?, ?, ?, ?, ?, ?, ?) ON CONFLICT (run_id, protocol, speed) DO UPDATE SET \
                 frames = excluded.frames, fell = excluded.fell, data = excluded.data, \
                 created_at = excluded.created_at",
            )
            .bind(id)
            .bind(&info.protocol)
            .bind(info.speed)
            .bind(info.frames)
            .bind(info.fell)
            .bind(body)
            .bind(self.clock.now_s())
            .execute(&mut **tx)
            .await?;
            Ok(())
        })?;
        Ok(info)
    }

    /// The pose traces run `id` holds, by protocol and speed.
    pub async fn gaits(&self, id: i64) -> Result<Vec<GaitInfo>> {
        self.run(id).await?;
        let rows = sqlx::query(
            "SELECT protocol, speed, frames, fell, LENGTH(data) AS bytes FROM gait_traces \
             WHERE run_id = ? ORDER BY protocol, speed",
        )
        .bind(id)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(GaitInfo {
                    protocol: r.try_get("protocol")?,
                    speed: r.try_get("speed")?,
                    frames: r.try_get("frames")?,
                    fell: r.try_get("fell")?,
                    bytes: r.try_get("bytes")?,
                })
            })
            .collect()
    }

    /// One pose trace of run `id`, as stored (JSON).
    pub async fn gait(&self, id: i64, protocol: &str, speed: f64) -> Result<Vec<u8>> {
        self.run(id).await?;
        let row = sqlx::query(
            "SELECT data FROM gait_traces WHERE run_id = ? AND protocol = ? AND speed = ?",
        )
        .bind(id)
        .bind(protocol)
        .bind(speed)
        .fetch_optional(&self.pool)
        .await?;
        match row {
            Some(r) => Ok(r.try_get("data")?),
            None => Err(ServerError::not_found(
                "gait trace of run",
                format!("{id} ({protocol} at {speed} m/s)"),
            )),
        }
    }

    /// Stores one evaluation episode's rerun recording of run `id` under
    /// its lease: the first episode of `protocol` at commanded speed
    /// `speed`, replacing the one stored for them (a re-evaluation after a
    /// lost lease records it again). The body must be an `.rrd` stream;
    /// the server checks its framing's magic bytes only (it does not link
    /// the rerun SDK).
    pub async fn save_recording(
        &self,
        id: i64,
        lease: &str,
        protocol: &str,
        speed: f64,
        body: &[u8],
    ) -> Result<RecordingInfo> {
        if !locomotion::run::Protocol::NAMES.contains(&protocol) {
            return Err(ServerError::invalid(
                "protocol",
                format!("`{protocol}` is not an evaluation protocol"),
            ));
        }
        if !body.starts_with(protocol::RRD_MAGIC) {
            return Err(ServerError::invalid(
                "body",
                "not a rerun recording (an .rrd stream begins with RRF2)",
            ));
        }
        let dir = self.artifacts.join(format!("run-{id}"));
        let path = dir.join(format!("recording-{protocol}-{speed}.rrd"));
        write_tx!(self, |tx| {
            Self::check_lease(tx, id, lease).await?;
            write_whole(&path, body)?;
            sqlx::query(
                "INSERT INTO recordings (run_id, protocol, speed, path, bytes, created_at) \
                 VALUES (?, ?, ?, ?, ?, ?) ON CONFLICT (run_id, protocol, speed) DO UPDATE SET \
                 path = excluded.path, bytes = excluded.bytes, created_at = excluded.created_at",
            )
            .bind(id)
            .bind(protocol)
            .bind(speed)
            .bind(path.display().to_string())
            .bind(body.len() as i64)
            .bind(self.clock.now_s())
            .execute(&mut **tx)
            .await?;
            Ok(())
        })?;
        Ok(RecordingInfo {
            protocol: protocol.into(),
            speed,
            bytes: body.len() as i64,
        })
    }

    /// The rerun recordings run `id` holds, by protocol and speed.
    pub async fn recordings(&self, id: i64) -> Result<Vec<RecordingInfo>> {
        self.run(id).await?;
        let rows = sqlx::query(
            "SELECT protocol, speed, bytes FROM recordings WHERE run_id = ? \
             ORDER BY protocol, speed",
        )
        .bind(id)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(RecordingInfo {
                    protocol: r.try_get("protocol")?,
                    speed: r.try_get("speed")?,
                    bytes: r.try_get("bytes")?,
                })
            })
            .collect()
    }

    /// One rerun recording of run `id`: the bytes of its `.rrd` file.
    pub async fn recording(&self, id: i64, protocol: &str, speed: f64) -> Result<Vec<u8>> {
        self.run(id).await?;
        let row = sqlx::query(
            "SELECT path FROM recordings WHERE run_id = ? AND protocol = ? AND speed = ?",
        )
        .bind(id)
        .bind(protocol)
        .bind(speed)
        .fetch_optional(&self.pool)
        .await?;
        match row {
            Some(r) => {
                let p: String = r.try_get("path")?;
                std::fs::read(&p).map_err(|e| ServerError::io(Path::new(&p), e))
            }
            None => Err(ServerError::not_found(
                "rerun recording of run",
                format!("{id} ({protocol} at {speed} m/s)"),
            )),
        }
    }

    /// Every episode of a study's succeeded runs.
    pub async fn study_episodes(&self, study: i64) -> Result<Vec<StudyEpisode>> {
        let rows = sqlx::query(
            "SELECT r.id AS run, c.name AS condition, r.seed, e.protocol, e.speed, e.episode, e.data \
             FROM episodes e JOIN runs r ON r.id = e.run_id JOIN conditions c ON c.id = \
             r.condition_id WHERE r.study_id = ? AND r.status = 'succeeded' \
             ORDER BY c.position, r.seed, e.protocol, e.speed, e.episode",
        )
        .bind(study)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let row = episode_row(r)?;
                let record = typed_record(r.try_get("run")?, &row)?;
                Ok(StudyEpisode {
                    condition: r.try_get("condition")?,
                    seed: r.try_get::<i64, _>("seed")? as u64,
                    row: EpisodeRow {
                        protocol: row.protocol,
                        speed: row.speed,
                        episode: row.episode,
                        record,
                    },
                })
            })
            .collect()
    }

    /// The step statistics of every succeeded run of a study, per run in
    /// update order: (condition, seed, updates_total, curve), read from each
    /// stored row as a typed `UpdateLog`.
    pub async fn study_step_curves(
        &self,
        study: i64,
    ) -> Result<Vec<(String, u64, u64, analysis::emergence::Curve)>> {
        let rows = sqlx::query(
            "SELECT r.id, c.name AS condition, r.seed, r.updates_total, u.\"update\", \
             u.data \
             FROM curves u JOIN runs r ON r.id = u.run_id JOIN conditions c ON c.id = \
             r.condition_id WHERE r.study_id = ? AND r.status = 'succeeded' \
             ORDER BY c.position, r.seed, u.\"update\"",
        )
        .bind(study)
        .fetch_all(&self.pool)
        .await?;
        let mut out: Vec<(i64, String, u64, u64, analysis::emergence::Curve)> = Vec::new();
        for r in rows {
            let id: i64 = r.try_get("id")?;
            if out.last().map(|o| o.0) != Some(id) {
                out.push((
                    id,
                    r.try_get("condition")?,
                    r.try_get::<i64, _>("seed")? as u64,
                    r.try_get::<i64, _>("updates_total")? as u64,
                    analysis::emergence::Curve::default(),
                ));
            }
            if let Some(last) = out.last_mut() {
                let c = &mut last.4;
                let update = r.try_get::<i64, _>("update")?;
                let data: String = r.try_get("data")?;
                let log: UpdateLog = serde_path_to_error::deserialize(
                    &mut serde_json::Deserializer::from_str(&data),
                )
                .map_err(|e| ServerError::Stored {
                    what: format!("curve row of run {id}, update {update}"),
                    problem: format!("{}: {}", e.path(), e.inner()),
                })?;
                c.updates.push(update as u64);
                c.step_events.push(log.rollout.step_events);
                c.fraction_five_steps.push(log.rollout.fraction_five_steps);
            }
        }
        Ok(out
            .into_iter()
            .map(|(_, c, s, u, k)| (c, s, u, k))
            .collect())
    }
}

/// A stored episode's record as the current [`EpisodeRecord`]: fields added
/// since it was stored read as their defaults; one it lacks or holds with
/// the wrong type is named in the error.
fn typed_record(run: i64, row: &EpisodeRow) -> Result<EpisodeRecord> {
    EpisodeRecord::from_json(&row.record).map_err(|problem| ServerError::Stored {
        what: format!(
            "episode record of run {run} ({} {} #{})",
            row.protocol, row.speed, row.episode
        ),
        problem,
    })
}

fn episode_row(r: &SqliteRow) -> Result<EpisodeRow> {
    let data: String = r.try_get("data")?;
    Ok(EpisodeRow {
        protocol: r.try_get("protocol")?,
        speed: r.try_get("speed")?,
        episode: r.try_get("episode")?,
        record: serde_json::from_str(&data).unwrap_or(Value::Null),
    })
}

/// Writes an artifact file (its directory created if need be) beside
/// its place, then renames it there: a reader never sees half a file.
fn write_whole(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| ServerError::io(dir, e))?;
    }
    let tmp = path.with_extension("partial");
    std::fs::write(&tmp, bytes).map_err(|e| ServerError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| ServerError::io(path, e))
}
