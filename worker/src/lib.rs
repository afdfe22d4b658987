//! # worker — the run loop: claim → train → checkpoint → evaluate → report
//!
//! A pull worker: it asks the server for the oldest queued run, trains it
//! with `locomotion` in a local directory (resuming from the server's
//! checkpoint when the run was started elsewhere), renews its lease by
//! heartbeat from a second thread, streams the training log, uploads each
//! checkpoint, evaluates the policy under nominal dynamics and uploads one
//! record per episode, then completes the run. Every record carries an
//! idempotence key, so a batch re-sent after a lost answer is not stored
//! twice. A stop request (SIGTERM) ends the current update, checkpoints,
//! uploads and releases the run. Each run can be trained in a process of
//! its own ([`attempt`]), so that an allocation failure or a crash fails
//! that run, not the worker. Knows nothing of SQL.
#![deny(missing_docs)]

pub mod attempt;
pub mod client;
pub mod error;

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use locomotion::metrics::EpisodeRecord;
use locomotion::rollout::Rollout;
use locomotion::run::{self, Checkpointed, RunDir, RunSpec, UpdateLog};
use locomotion::spec::CommandSet;
use protocol::{Claim, EpisodeRow};

pub use client::Client;
pub use error::{Result, WorkerError};

/// How a worker runs.
#[derive(Clone, Debug)]
pub struct WorkerConfig {
    /// Server base URL (`http://127.0.0.1:8700`).
    pub server: String,
    /// The worker token.
    pub token: String,
    /// Where runs are trained (one `run-ID` directory each).
    pub work_dir: PathBuf,
    /// Threads for simulation and training.
    pub threads: usize,
    /// Name reported to the server.
    pub name: String,
    /// Pause between claims while nothing is queued.
    pub poll: Duration,
    /// Exit when a claim finds nothing queued.
    pub exit_when_idle: bool,
    /// Train each claimed run in a process of its own started so (see
    /// [`attempt`]); None trains it in this process.
    pub attempts: Option<attempt::AttemptCommand>,
    /// Writes rerun recordings, for runs whose scale asks for them
    /// (`rerun_recording`); None where this build has none.
    pub recorder: Option<Recorder>,
}

/// Encodes an evaluation episode as a rerun recording (the bytes of an
/// `.rrd` file). The `pdwlab` binary gives one when built with its `rerun`
/// feature; the worker itself stays free of the rerun SDK.
pub type Recorder = fn(&Rollout) -> std::result::Result<Vec<u8>, String>;

/// Why the worker loop ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Exit {
    /// A stop was requested (its run, if any, was checkpointed and released).
    Stopped,
    /// Nothing was queued and `exit_when_idle` was set.
    Idle,
}

/// The default worker name: host and process id.
pub fn default_name() -> String {
    let host = std::env::var("HOSTNAME")
        .ok()
        .or_else(|| std::fs::read_to_string("/etc/hostname").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "worker".into());
    format!("{host}-{}", std::process::id())
}

fn sleep_unless(stop: &AtomicBool, d: Duration) {
    let end = Instant::now() + d;
    while Instant::now() < end && !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(50).min(end - Instant::now()));
    }
}

/// Claims and works runs until `stop` is set (or, with `exit_when_idle`,
/// nothing is queued).
pub fn run(config: &WorkerConfig, stop: &AtomicBool) -> Result<Exit> {
    let client = Client::new(&config.server, &config.token);
    std::fs::create_dir_all(&config.work_dir).map_err(|e| io(&config.work_dir, e))?;
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(Exit::Stopped);
        }
        match client.claim(&config.name)? {
            None if config.exit_when_idle => return Ok(Exit::Idle),
            None => sleep_unless(stop, config.poll),
            Some(claim) => {
                tracing::info!(
                    "run {} claimed (attempt {}, checkpoint {:?})",
                    claim.run,
                    claim.attempt,
                    claim.checkpoint_update
                );
                match &config.attempts {
                    Some(command) => attempt::supervise(&client, config, command, &claim, stop)?,
                    None => work(&client, config, &claim, stop)?,
                }
            }
        }
    }
}

pub(crate) fn io(p: &Path, e: std::io::Error) -> WorkerError {
    WorkerError::Io {
        path: p.display().to_string(),
        source: e,
    }
}

/// What ended a run's attempt on this worker.
#[derive(Default)]
struct Signals {
    /// The server gave the run to someone else (lease lapsed).
    lost: AtomicBool,
    /// A user cancelled the run.
    cancelled: AtomicBool,
    /// The attempt is over: the heartbeat thread stops.
    done: AtomicBool,
}

/// One claimed run. Errors returned here end the worker (the server is
/// gone or refuses the token); a run's own failure is reported and is not
/// an error of the worker.
pub(crate) fn work(
    client: &Client,
    config: &WorkerConfig,
    claim: &Claim,
    stop: &AtomicBool,
) -> Result<()> {
    let run_id = claim.run;
    let lease = claim.lease.as_str();
    let spec: RunSpec = match serde_json::from_value(claim.spec.clone()) {
        Ok(s) => s,
        Err(e) => {
            let reason = format!("the run's definition is unreadable by this worker: {e}");
            return report_failure(client, run_id, lease, &reason, true);
        }
    };
    let dir = config.work_dir.join(format!("run-{run_id}"));
    // The server is the source of truth: start from its checkpoint, or from
    // nothing, whatever an earlier attempt left here.
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(|e| io(&dir, e))?;
    }
    std::fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
    if claim.checkpoint_update.is_some() {
        match client.get_checkpoint(run_id, lease) {
            Ok(bytes) => {
                let p = RunDir::new(&dir).checkpoint();
                std::fs::write(&p, bytes).map_err(|e| io(&p, e))?;
            }
            Err(e) if e.lease_lost() => return Ok(()),
            Err(e) => return Err(e),
        }
    }
    let signals = Signals::default();
    let outcome = std::thread::scope(|scope| {
        scope.spawn(|| heartbeat(client, run_id, lease, claim.lease_seconds, &signals));
        let out = train_and_evaluate(client, config, run_id, lease, &spec, &dir, stop, &signals);
        signals.done.store(true, Ordering::Relaxed);
        out
    });
    if signals.lost.load(Ordering::Relaxed) {
        tracing::warn!("run {run_id}: lease lost; abandoning this attempt");
        return Ok(());
    }
    if signals.cancelled.load(Ordering::Relaxed) {
        tracing::info!("run {run_id}: cancelled");
        return Ok(());
    }
    match outcome {
        Ok(Attempt::Finished) => match client.complete(run_id, lease) {
            Err(e) if e.lease_lost() => Ok(()),
            other => other,
        },
        Ok(Attempt::Stopped) => match client.release(run_id, lease) {
            Err(e) if e.lease_lost() => Ok(()),
            Ok(()) => {
                tracing::info!("run {run_id}: stopped by a signal, checkpointed and released");
                Ok(())
            }
            other => other,
        },
        Err(WorkerError::Run(e)) => {
            let permanent = matches!(e, locomotion::LocoError::Spec { .. });
            report_failure(client, run_id, lease, &e.to_string(), permanent)
        }
        Err(e) if e.lease_lost() => Ok(()),
        Err(e @ WorkerError::Io { .. }) => {
            report_failure(client, run_id, lease, &e.to_string(), false)
        }
        Err(e) => Err(e),
    }
}

pub(crate) fn report_failure(
    client: &Client,
    run: i64,
    lease: &str,
    reason: &str,
    permanent: bool,
) -> Result<()> {
    tracing::warn!("run {run} failed: {reason}");
    match client.fail(run, lease, reason, permanent) {
        Err(e) if e.lease_lost() => Ok(()),
        other => other,
    }
}

/// Renews the lease at a third of its length until the attempt is over.
fn heartbeat(client: &Client, run: i64, lease: &str, lease_seconds: u64, s: &Signals) {
    let every = Duration::from_millis((lease_seconds * 1000 / 3).max(200));
    loop {
        let next = Instant::now() + every;
        while Instant::now() < next {
            if s.done.load(Ordering::Relaxed) {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        match client.heartbeat(run, lease) {
            Ok(r) if r.cancelled => {
                s.cancelled.store(true, Ordering::Relaxed);
                return;
            }
            Ok(_) => {}
            Err(e) if e.lease_lost() => {
                s.lost.store(true, Ordering::Relaxed);
                return;
            }
            Err(e) => tracing::warn!("run {run}: heartbeat: {e}"),
        }
    }
}

enum Attempt {
    /// Trained, evaluated, uploaded: ready to complete.
    Finished,
    /// Stopped on request, checkpoint uploaded: ready to release.
    Stopped,
}

/// Whether an evaluation artifact of `bytes` is within the server's
/// `limit`; one over it is not sent (the run's episodes still are), and
/// the log says so.
fn fits(run_id: i64, protocol: run::Protocol, what: &str, bytes: &[u8], limit: usize) -> bool {
    let ok = bytes.len() <= limit;
    if !ok {
        tracing::warn!(
            "run {run_id}: the {} {what} is {} bytes, over the {limit} the server takes; not sent",
            protocol.name(),
            bytes.len()
        );
    }
    ok
}

#[allow(clippy::too_many_arguments)]
fn train_and_evaluate(
    client: &Client,
    config: &WorkerConfig,
    run_id: i64,
    lease: &str,
    spec: &RunSpec,
    dir: &Path,
    stop: &AtomicBool,
    signals: &Signals,
) -> Result<Attempt> {
    if spec.scale.rerun_recording && config.recorder.is_none() {
        // Before any training: the recording is asked for and cannot be made.
        return Err(WorkerError::Run(locomotion::LocoError::Spec {
            at: "scale".into(),
            key: "rerun_recording".into(),
            problem: "this worker's pdwlab was built without rerun recordings; build it with `cargo build --release --features rerun`, or set rerun_recording=false".into(),
        }));
    }
    let pending: Mutex<Vec<UpdateLog>> = Mutex::new(Vec::new());
    let upload_error: Mutex<Option<WorkerError>> = Mutex::new(None);
    let mut last_flush = Instant::now();
    let flush = |pending: &Mutex<Vec<UpdateLog>>| -> Result<()> {
        let rows = std::mem::take(&mut *pending.lock().unwrap_or_else(|p| p.into_inner()));
        if rows.is_empty() {
            return Ok(());
        }
        client.curve(run_id, lease, rows)
    };
    let upload_checkpoint = |update: u64| -> Result<()> {
        let p = RunDir::new(dir).checkpoint();
        let bytes = std::fs::read(&p).map_err(|e| io(&p, e))?;
        client.put_checkpoint(run_id, lease, update, &bytes)
    };
    let on_update = |line: &UpdateLog, ck: Checkpointed| {
        if upload_error.lock().map(|e| e.is_some()).unwrap_or(true) {
            return;
        }
        pending
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(line.clone());
        // The log streams about once a second, and always up to a checkpoint
        // before the checkpoint itself, so the server never holds a
        // checkpoint newer than its curve.
        if ck == Checkpointed::Yes || last_flush.elapsed() > Duration::from_secs(1) {
            last_flush = Instant::now();
            let r = flush(&pending).and_then(|_| {
                if ck == Checkpointed::Yes {
                    upload_checkpoint(line.update)
                } else {
                    Ok(())
                }
            });
            if let Err(e) = r
                && let Ok(mut slot) = upload_error.lock()
            {
                *slot = Some(e);
            }
        }
    };
    let should_stop = || {
        stop.load(Ordering::Relaxed)
            || signals.lost.load(Ordering::Relaxed)
            || signals.cancelled.load(Ordering::Relaxed)
            || upload_error.lock().map(|e| e.is_some()).unwrap_or(true)
    };
    let summary = run::train(spec, dir, config.threads, on_update, &should_stop)?;
    if let Some(e) = upload_error.lock().ok().and_then(|mut e| e.take()) {
        return Err(e);
    }
    flush(&pending)?;
    if signals.lost.load(Ordering::Relaxed) || signals.cancelled.load(Ordering::Relaxed) {
        return Ok(Attempt::Stopped);
    }
    if summary.updates < spec.scale.updates {
        // Stopped on request: `train` checkpointed the last update.
        upload_checkpoint(summary.updates)?;
        return Ok(Attempt::Stopped);
    }
    let sagittal = spec.condition.commands == CommandSet::Forward;
    let upload = |protocol: &str, speed: f64, records: Vec<_>, update: Option<u64>| -> Result<()> {
        // The summaries become the records (their stride bins are the bulk).
        let rows: Vec<EpisodeRow<EpisodeRecord>> = records
            .into_iter()
            .enumerate()
            .map(|(i, e)| EpisodeRow {
                protocol: protocol.into(),
                speed,
                episode: i as i64,
                record: EpisodeRecord {
                    checkpoint_update: update,
                    ..EpisodeRecord::new(e, sagittal)
                },
            })
            .collect();
        // Half the server's body limit leaves room for the envelope and for
        // rows that serialise a little longer on the wire.
        for batch in protocol::batches_under(&rows, protocol::MAX_JSON_BODY / 2) {
            client.episodes(run_id, lease, batch)?;
        }
        Ok(())
    };
    // The final checkpoint's CoT at the convergence check's speed.
    let mut final_cot = None;
    for (protocol, episodes) in spec.evaluation_plan() {
        if should_stop() {
            // The checkpoint is final; the next attempt only re-evaluates.
            return Ok(Attempt::Stopped);
        }
        let mut report = run::evaluate(
            dir,
            protocol,
            episodes,
            config.threads,
            spec.seed,
            None,
            run::Capture {
                gait: spec.scale.gait_trace,
                rollout: spec.scale.rerun_recording,
            },
        )?;
        upload(
            protocol.name(),
            protocol.speed(),
            std::mem::take(&mut report.records),
            None,
        )?;
        if protocol == run::Protocol::FixedSpeed(run::CONVERGENCE_SPEED) {
            final_cot = report.cot;
        }
        if let Some(trace) = report.gait.take() {
            let bytes = serde_json::to_vec(&trace)
                .map_err(|e| locomotion::LocoError::Unsupported(format!("gait trace: {e}")))?;
            if fits(
                run_id,
                protocol,
                "gait trace",
                &bytes,
                locomotion::gait::MAX_TRACE_BYTES,
            ) {
                client.put_gait(run_id, lease, &bytes)?;
            }
        }
        if let (Some(rollout), Some(encode)) = (report.rollout.take(), config.recorder) {
            let bytes = encode(&rollout)
                .map_err(|e| locomotion::LocoError::Unsupported(format!("rerun recording: {e}")))?;
            if fits(
                run_id,
                protocol,
                "rerun recording",
                &bytes,
                protocol::MAX_RECORDING_BYTES,
            ) {
                client.put_recording(run_id, lease, protocol.name(), protocol.speed(), &bytes)?;
            }
        }
        // Gait symmetry beside CoT: a policy that limps is not the walker
        // the paper compares.
        let at = match protocol {
            run::Protocol::FixedSpeed(v) | run::Protocol::PushRecovery(v) => format!(" at {v} m/s"),
            _ => String::new(),
        };
        tracing::info!(
            "run {run_id}: {}{at}: survival {:.2}, tracking error {:.3} m/s, CoT {}, gait symmetry {}",
            protocol.name(),
            report.survival,
            report.tracking_error,
            shown(report.cot, 3),
            shown(report.gait_symmetry, 2),
        );
    }
    check_convergence(spec, dir, config.threads, run_id, final_cot, &upload)?;
    Ok(Attempt::Finished)
}

/// A measure for the log: `digits` decimals, or "none".
fn shown(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "none".to_string(), |x| format!("{x:.digits$}"))
}

/// Stores one protocol's episodes: its stored name, commanded speed, the
/// summaries and the update of the checkpoint they evaluated where it is not
/// the last.
type Upload<'a> =
    dyn Fn(&str, f64, Vec<locomotion::episode::EpisodeSummary>, Option<u64>) -> Result<()> + 'a;

/// The convergence check: the checkpoint at the start of the last fifth of
/// training evaluated as the final one is at [`run::CONVERGENCE_SPEED`] (the
/// same episodes), stored under [`run::CONVERGENCE_PROTOCOL`]. A run resumed
/// here from the server's checkpoint has no earlier checkpoint and goes
/// without; the tables then show no convergence for it.
fn check_convergence(
    spec: &RunSpec,
    dir: &Path,
    threads: usize,
    run_id: i64,
    final_cot: Option<f64>,
    upload: &Upload,
) -> Result<()> {
    let Some(update) = spec.scale.convergence_update() else {
        return Ok(());
    };
    let earlier = RunDir::new(dir).convergence();
    if !RunDir::new(&earlier).checkpoint().exists() {
        tracing::warn!(
            "run {run_id}: no checkpoint of update {update} here (the run was resumed from a later \
             one); no convergence check"
        );
        return Ok(());
    }
    let report = run::evaluate(
        &earlier,
        run::Protocol::FixedSpeed(run::CONVERGENCE_SPEED),
        spec.scale.eval_episodes,
        threads,
        spec.seed,
        None,
        run::Capture::default(),
    )?;
    let change = match (report.cot, final_cot) {
        (Some(a), Some(b)) if a > 0.0 => {
            let c = b / a - 1.0;
            let verdict = if c.abs() < run::CONVERGED_CHANGE {
                "converged"
            } else {
                "not converged"
            };
            format!(" ({:+.1} %: {verdict})", 100.0 * c)
        }
        _ => String::new(),
    };
    tracing::info!(
        "run {run_id}: CoT at {} m/s {} at update {update}, {} at the end{change}",
        run::CONVERGENCE_SPEED,
        shown(report.cot, 3),
        shown(final_cot, 3),
    );
    upload(
        run::CONVERGENCE_PROTOCOL,
        run::CONVERGENCE_SPEED,
        report.records,
        Some(update),
    )
}
