//! The lease state machine in process: a real SQLite file under a clock the
//! test moves, every transition and every refusal of a run's life (claim,
//! heartbeat, lapse and requeue, release, complete, fail, cancel, retry,
//! stale and foreign leases), in milliseconds and without waiting. The
//! process-level tests (`pdwlab/tests/service.rs`) cover the same paths
//! through HTTP and real workers.

use std::path::PathBuf;

use locomotion::Study;
use locomotion::metrics::EpisodeRecord;
use locomotion::run::{RunSpec, UpdateLog};
use protocol::{Claim, EpisodeRow, RunStatus};
use server::ServerError;
use server::store::{Clock, NewStudy, Store};

const LEASE_S: u64 = 10;
const T0: i64 = 1_800_000_000_000;

fn forward_toml() -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../experiments/forward.toml");
    std::fs::read_to_string(p).unwrap()
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pdwlab-leases-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A store on a fresh data directory, its clock at `T0`, holding one smoke
/// study of `seeds.len()` Flat runs allowed `attempts` attempts each.
async fn store_with_runs(tag: &str, seeds: &[u64], attempts: u32) -> (Store, Clock, PathBuf) {
    let dir = temp_dir(tag);
    let clock = Clock::manual(T0);
    let store = Store::open_with_clock(&dir, clock.clone()).await.unwrap();
    add_study(&store, seeds, &["flat"], attempts).await;
    (store, clock, dir)
}

/// Submits the forward study's `conditions` × `seeds` at smoke scale.
async fn add_study(store: &Store, seeds: &[u64], conditions: &[&str], attempts: u32) {
    let source = forward_toml();
    let study = Study::parse(&source, "forward.toml").unwrap();
    store
        .create_study(NewStudy {
            study,
            source,
            source_format: "toml",
            scale: "smoke".into(),
            seeds: seeds.to_vec(),
            conditions: conditions.iter().map(|c| c.to_string()).collect(),
            overrides: vec![],
            max_attempts: attempts,
            idempotency: None,
        })
        .await
        .unwrap();
}

async fn claim(store: &Store) -> Claim {
    store
        .claim("w", LEASE_S)
        .await
        .unwrap()
        .expect("a queued run")
}

async fn status(store: &Store, id: i64) -> RunStatus {
    store.run(id).await.unwrap().status
}

fn conflict(e: ServerError) -> String {
    match e {
        ServerError::Conflict(m) => m,
        other => panic!("expected a conflict, got {other}"),
    }
}

fn run<F: std::future::Future>(f: F) -> F::Output {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
        .block_on(f)
}

#[test]
fn a_claim_takes_the_oldest_queued_run_once() {
    run(async {
        let (store, _, dir) = store_with_runs("claim", &[1, 2], 3).await;
        let a = claim(&store).await;
        let b = claim(&store).await;
        assert_eq!((a.run, b.run), (1, 2), "oldest first");
        assert_eq!((a.attempt, b.attempt), (1, 1));
        assert_ne!(a.lease, b.lease);
        assert_eq!(a.lease_seconds, LEASE_S);
        assert_eq!(a.checkpoint_update, None);
        assert!(store.claim("w", LEASE_S).await.unwrap().is_none());
        let info = store.run(1).await.unwrap();
        assert_eq!(info.status, RunStatus::Running);
        assert_eq!(info.worker.as_deref(), Some("w"));
        let _ = std::fs::remove_dir_all(dir);
    });
}

#[test]
fn a_heartbeat_keeps_the_lease_and_silence_requeues_the_run() {
    run(async {
        let (store, clock, dir) = store_with_runs("lapse", &[1], 3).await;
        let c = claim(&store).await;
        // Within the lease nothing lapses; a heartbeat moves the expiry on.
        clock.advance(9_000);
        assert_eq!(store.requeue_expired().await.unwrap(), 0);
        let beat = store.heartbeat(c.run, &c.lease, LEASE_S).await.unwrap();
        assert!(!beat.cancelled);
        assert_eq!(beat.expires_ms, T0 + 9_000 + 10_000);
        clock.advance(9_000);
        assert_eq!(store.requeue_expired().await.unwrap(), 0);
        assert_eq!(status(&store, c.run).await, RunStatus::Running);
        // Expiry is exclusive: at the expiry instant the lease still holds.
        clock.advance(1_000);
        assert_eq!(store.requeue_expired().await.unwrap(), 0);
        clock.advance(1);
        assert_eq!(store.requeue_expired().await.unwrap(), 1);
        let info = store.run(c.run).await.unwrap();
        assert_eq!(info.status, RunStatus::Queued);
        assert_eq!(info.worker, None);
        assert!(info.error.unwrap().contains("lease lapsed"));
        // The old lease is refused as lapsed, everywhere.
        let e = store.heartbeat(c.run, &c.lease, LEASE_S).await.unwrap_err();
        assert!(conflict(e).contains("no longer the run's"));
        let e = store.complete(c.run, &c.lease).await.unwrap_err();
        assert!(conflict(e).contains("no longer the run's"));
        // The next claim is attempt 2, and the old lease stays refused.
        let again = claim(&store).await;
        assert_eq!((again.run, again.attempt), (c.run, 2));
        let row = UpdateLog {
            update: 1,
            ..Default::default()
        };
        let e = store.add_curve(c.run, &c.lease, &[row]).await.unwrap_err();
        assert!(conflict(e).contains("no longer the run's"));
        let _ = std::fs::remove_dir_all(dir);
    });
}

#[test]
fn a_claim_requeues_lapsed_leases_itself() {
    run(async {
        let (store, clock, dir) = store_with_runs("claim-sweeps", &[1], 3).await;
        let c = claim(&store).await;
        clock.advance(10_001);
        // No sweep ran: the claim itself finds the lapsed lease.
        let again = claim(&store).await;
        assert_eq!((again.run, again.attempt), (c.run, 2));
        let _ = std::fs::remove_dir_all(dir);
    });
}

#[test]
fn the_last_attempt_s_lapse_fails_the_run() {
    run(async {
        let (store, clock, dir) = store_with_runs("lapse-fails", &[1], 2).await;
        for attempt in 1..=2 {
            let c = claim(&store).await;
            assert_eq!(c.attempt, attempt);
            clock.advance(10_001);
            assert_eq!(store.requeue_expired().await.unwrap(), 1);
        }
        let info = store.run(1).await.unwrap();
        assert_eq!(info.status, RunStatus::Failed);
        assert!(info.error.unwrap().contains("each of the 2 attempts"));
        assert!(store.claim("w", LEASE_S).await.unwrap().is_none());
        let _ = std::fs::remove_dir_all(dir);
    });
}

#[test]
fn a_foreign_lease_is_refused_as_never_issued() {
    run(async {
        let (store, _, dir) = store_with_runs("foreign", &[1, 2], 3).await;
        let a = claim(&store).await;
        let b = claim(&store).await;
        let e = store.heartbeat(a.run, "0123", LEASE_S).await.unwrap_err();
        assert!(conflict(e).contains("never issued"));
        // Run 2's lease does not hold run 1.
        let e = store.heartbeat(a.run, &b.lease, LEASE_S).await.unwrap_err();
        assert!(conflict(e).contains("never issued"));
        assert_eq!(status(&store, a.run).await, RunStatus::Running);
        let _ = std::fs::remove_dir_all(dir);
    });
}

#[test]
fn release_gives_the_run_back_without_spending_the_attempt() {
    run(async {
        let (store, _, dir) = store_with_runs("release", &[1], 3).await;
        let c = claim(&store).await;
        store.release(c.run, &c.lease).await.unwrap();
        let info = store.run(c.run).await.unwrap();
        assert_eq!((info.status, info.attempts), (RunStatus::Queued, 0));
        let e = store.release(c.run, &c.lease).await.unwrap_err();
        assert!(conflict(e).contains("no longer the run's"));
        assert_eq!(claim(&store).await.attempt, 1);
        let _ = std::fs::remove_dir_all(dir);
    });
}

#[test]
fn failures_retry_until_the_attempts_are_spent_or_the_failure_is_permanent() {
    run(async {
        let (store, _, dir) = store_with_runs("fail", &[1, 2], 2).await;
        let c = claim(&store).await;
        let s = store.fail(c.run, &c.lease, "boom", false).await.unwrap();
        assert_eq!(s, RunStatus::Queued);
        assert!(
            store
                .run(c.run)
                .await
                .unwrap()
                .error
                .unwrap()
                .contains("retrying: boom")
        );
        let e = store
            .fail(c.run, &c.lease, "again", false)
            .await
            .unwrap_err();
        assert!(conflict(e).contains("no longer the run's"));
        // The requeued run is the oldest queued one again.
        let c2 = claim(&store).await;
        assert_eq!((c2.run, c2.attempt), (c.run, 2));
        let s = store.fail(c2.run, &c2.lease, "boom", false).await.unwrap();
        assert_eq!(s, RunStatus::Failed);
        let info = store.run(c.run).await.unwrap();
        assert_eq!(info.error.as_deref(), Some("attempt 2 of 2: boom"));
        assert!(info.finished_at.is_some());
        // A permanent failure ends the run at its first attempt.
        let d = claim(&store).await;
        assert_eq!((d.run, d.attempt), (2, 1));
        assert_eq!(
            store
                .fail(d.run, &d.lease, "unknown robot", true)
                .await
                .unwrap(),
            RunStatus::Failed
        );
        // Retry puts a failed run back with fresh attempts.
        let info = store.retry(d.run).await.unwrap();
        assert_eq!((info.status, info.attempts), (RunStatus::Queued, 0));
        assert_eq!(info.error, None);
        let e = store.retry(d.run).await.unwrap_err();
        assert!(conflict(e).contains("only failed or cancelled"));
        let _ = std::fs::remove_dir_all(dir);
    });
}

#[test]
fn a_cancelled_run_tells_its_worker_and_refuses_its_reports() {
    run(async {
        let (store, _, dir) = store_with_runs("cancel", &[1, 2], 3).await;
        let c = claim(&store).await;
        store.cancel(c.run).await.unwrap();
        let beat = store.heartbeat(c.run, &c.lease, LEASE_S).await.unwrap();
        assert!(beat.cancelled, "the worker learns at its next heartbeat");
        let e = store.complete(c.run, &c.lease).await.unwrap_err();
        assert!(conflict(e).contains("was cancelled"));
        let e = store.cancel(c.run).await.unwrap_err();
        assert!(conflict(e).contains("already cancelled"));
        // A queued run can be cancelled too, and is then never claimed.
        store.cancel(2).await.unwrap();
        assert!(store.claim("w", LEASE_S).await.unwrap().is_none());
        // Retried, it is claimable again.
        store.retry(2).await.unwrap();
        assert_eq!(claim(&store).await.run, 2);
        let _ = std::fs::remove_dir_all(dir);
    });
}

#[test]
fn a_run_completes_only_with_every_update_and_episode_stored() {
    run(async {
        let (store, _, dir) = store_with_runs("complete", &[1], 3).await;
        let c = claim(&store).await;
        let spec: RunSpec = serde_json::from_value(c.spec.clone()).unwrap();
        let total = spec.scale.updates;
        let e = store.complete(c.run, &c.lease).await.unwrap_err();
        assert!(conflict(e).contains(&format!("0 of its {total} updates")));
        let rows: Vec<UpdateLog> = (1..=total)
            .map(|update| UpdateLog {
                update,
                ..Default::default()
            })
            .collect();
        assert_eq!(
            store.add_curve(c.run, &c.lease, &rows).await.unwrap(),
            total
        );
        let e = store.complete(c.run, &c.lease).await.unwrap_err();
        assert!(conflict(e).contains("episodes are stored"));
        for (protocol, want) in spec.expected_episodes() {
            let rows: Vec<EpisodeRow<EpisodeRecord>> = (0..want as i64)
                .map(|episode| EpisodeRow {
                    protocol: protocol.into(),
                    speed: 1.0,
                    episode,
                    record: EpisodeRecord::default(),
                })
                .collect();
            store.add_episodes(c.run, &c.lease, &rows).await.unwrap();
        }
        store.complete(c.run, &c.lease).await.unwrap();
        let info = store.run(c.run).await.unwrap();
        assert_eq!(info.status, RunStatus::Succeeded);
        assert_eq!(info.updates_done, total as i64);
        // A finished run holds no lease: every later report is refused.
        let e = store.heartbeat(c.run, &c.lease, LEASE_S).await.unwrap_err();
        assert!(conflict(e).contains("no longer the run's"));
        let e = store.cancel(c.run).await.unwrap_err();
        assert!(conflict(e).contains("already succeeded"));
        let _ = std::fs::remove_dir_all(dir);
    });
}

/// A request cancelled mid-write (its client gone: hyper drops the
/// handler's future) must not leave a transaction open on a pooled
/// connection: that one would hold SQLite's write lock, every later write
/// would wait out the busy timeout and fail "database is locked", and the
/// lease sweep with them. sqlx has such a window in `BEGIN IMMEDIATE`
/// (between the statement and its check that a transaction began), so
/// writes are cancelled here at every point from 0 to 400 µs, and after
/// each batch a write must still go through at once.
#[test]
fn writes_cancelled_at_any_point_leave_no_transaction_open() {
    run(async {
        let (store, _clock, dir) = store_with_runs("cancel-mid-write", &[1], 3).await;
        let c = claim(&store).await;
        for round in 0..20u64 {
            for k in 0..100u64 {
                let cancel_after = std::time::Duration::from_micros((k * 37 + round * 11) % 400);
                let _ =
                    tokio::time::timeout(cancel_after, store.heartbeat(c.run, &c.lease, LEASE_S))
                        .await;
            }
            let write = tokio::time::timeout(
                std::time::Duration::from_secs(5),
                store.heartbeat(c.run, &c.lease, LEASE_S),
            )
            .await;
            assert!(
                matches!(write, Ok(Ok(_))),
                "round {round}: a write after cancelled ones: {write:?}"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    });
}

/// The studies page reads each listed study's conditions and its runs'
/// counts by status (three queries for the whole page).
#[test]
fn the_studies_page_gives_each_study_its_conditions_and_progress() {
    run(async {
        let (store, _clock, dir) = store_with_runs("studies-page", &[1, 2], 3).await;
        add_study(&store, &[5], &["flat-vb", "slope-vb-pw"], 3).await;
        let c = claim(&store).await; // the first study's oldest run
        assert_eq!(store.run(c.run).await.unwrap().study, 1);
        let page = store.studies(None, 10).await.unwrap();
        assert_eq!(page.iter().map(|s| s.id).collect::<Vec<_>>(), [2, 1]);
        assert_eq!(page[0].conditions, ["flat-vb", "slope-vb-pw"]);
        assert_eq!((page[0].progress.queued, page[0].progress.running), (2, 0));
        assert_eq!(page[1].conditions, ["flat"]);
        assert_eq!((page[1].progress.queued, page[1].progress.running), (1, 1));
        assert_eq!(page[1].seeds, [1, 2]);
        assert_eq!(page[0].finished_at, None);
        // The same as each study read alone, and pages by `before`.
        for s in &page {
            assert_eq!(&store.study(s.id).await.unwrap().info, s);
        }
        assert_eq!(store.studies(Some(2), 10).await.unwrap(), page[1..]);
        assert_eq!(store.studies(None, 1).await.unwrap(), page[..1]);
        let _ = std::fs::remove_dir_all(&dir);
    });
}
