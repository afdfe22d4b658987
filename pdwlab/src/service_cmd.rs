//! The service commands: `serve`, `worker`, `up`, `submit`, `export`, `slurm`.

use std::io::{IsTerminal, Write};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result, anyhow, bail};
use protocol::{ApiError, StudyInfo, SubmitStudy, Submitted, SweepOutcome};

/// Where the server listens unless told otherwise.
pub const DEFAULT_BIND: &str = "127.0.0.1:8700";

/// Which token a command needs.
#[derive(Clone, Copy)]
pub enum TokenKind {
    /// Submitting, cancelling, retrying.
    Submit,
    /// The worker protocol.
    Worker,
}

/// `--token`, else `PDWLAB_TOKEN`, else `DATA/tokens/{submit,worker}`.
pub fn resolve_token(
    token: Option<String>,
    data: Option<&Path>,
    kind: TokenKind,
) -> Result<String> {
    if let Some(t) = token {
        return Ok(t);
    }
    if let Ok(t) = std::env::var("PDWLAB_TOKEN")
        && !t.trim().is_empty()
    {
        return Ok(t.trim().to_string());
    }
    let name = match kind {
        TokenKind::Submit => "submit",
        TokenKind::Worker => "worker",
    };
    if let Some(d) = data {
        let p = d.join("tokens").join(name);
        let t = std::fs::read_to_string(&p)
            .with_context(|| format!("reading the {name} token from {}", p.display()))?;
        return Ok(t.trim().to_string());
    }
    bail!(
        "no {name} token: pass --token, set PDWLAB_TOKEN, or pass --data DIR (the server's data directory)"
    )
}

fn runtime() -> Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?)
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
}

/// `pdwlab serve`.
pub fn serve(
    data: &Path,
    bind: SocketAddr,
    lease_seconds: u64,
    max_checkpoint_mb: usize,
    request_timeout_seconds: u64,
) -> Result<()> {
    let rt = runtime()?;
    rt.block_on(async {
        let bound = server::bind(
            server::ServerConfig {
                data: data.to_path_buf(),
                bind,
                lease_seconds,
                max_checkpoint_bytes: max_checkpoint_mb.saturating_mul(1024 * 1024),
                request_timeout_seconds,
            },
            shutdown_signal(),
        )
        .await?;
        println!(
            "pdwlab serving http://{} (data {})",
            bound.addr,
            data.display()
        );
        println!(
            "tokens: {}/tokens/submit, {}/tokens/worker",
            data.display(),
            data.display()
        );
        std::io::stdout().flush().ok();
        bound.serving.await?;
        Ok(())
    })
}

/// `pdwlab worker`: until SIGTERM/SIGINT (or idle, with `exit_when_idle`).
pub fn worker(config: worker::WorkerConfig) -> Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, stop.clone()).context("installing the signal handler")?;
    }
    let exit = worker::run(&config, &stop)?;
    tracing::info!("worker {} exits ({exit:?})", config.name);
    Ok(())
}

/// `pdwlab worker-attempt FILE`: one claimed run, in a process of its own
/// (`worker::attempt`). Exits with `worker::attempt::WORKER_ERROR_EXIT`
/// when the worker cannot go on (the server gone or the token refused).
pub fn worker_attempt(file: &Path) -> Result<()> {
    let attempt = worker::attempt::AttemptFile::read(file)?;
    let token = std::env::var("PDWLAB_TOKEN").context("PDWLAB_TOKEN (set by the worker)")?;
    if let Some(mb) = attempt.memory_limit_mb {
        let bytes = mb.saturating_mul(1024 * 1024) as libc::rlim_t;
        let limit = libc::rlimit {
            rlim_cur: bytes,
            rlim_max: bytes,
        };
        // SAFETY: setrlimit(2) reads the struct we pass and touches nothing else.
        if unsafe { libc::setrlimit(libc::RLIMIT_AS, &limit) } != 0 {
            anyhow::bail!(
                "--memory-limit-mb {mb}: setrlimit: {}",
                std::io::Error::last_os_error()
            );
        }
    }
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, stop.clone()).context("installing the signal handler")?;
    }
    let threads = attempt.threads;
    let out = crate::with_threads(threads, || {
        Ok(worker::attempt::attempt_main(
            &attempt,
            &token,
            stop,
            crate::RECORDER,
        ))
    })?;
    if let Err(e) = out {
        eprintln!("{e}");
        std::process::exit(worker::attempt::WORKER_ERROR_EXIT);
    }
    Ok(())
}

fn agent() -> ureq::Agent {
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs(120)))
        .build()
        .into()
}

fn refused(what: &str, status: u16, body: &str) -> anyhow::Error {
    let msg = serde_json::from_str::<ApiError>(body)
        .map(|e| e.error)
        .unwrap_or_else(|_| body.to_string());
    anyhow!("{what}: the server refused ({status}): {msg}")
}

fn get_text(server: &str, path: &str) -> Result<String> {
    let url = format!("{}{path}", server.trim_end_matches('/'));
    let mut resp = agent()
        .get(&url)
        .call()
        .with_context(|| format!("GET {url}"))?;
    let status = resp.status().as_u16();
    let body = resp.body_mut().read_to_string()?;
    if status >= 400 {
        return Err(refused(path, status, &body));
    }
    Ok(body)
}

/// What a study's `runs` table (as JSON) says of its policies: how many
/// runs walk like the paper's at each commanded speed and protocol, at all
/// of them, and under issue 18's check (every speed of
/// [`locomotion::run::FORWARD_WALK_SPEEDS`] and the forward-only protocol,
/// counted where the table has all four for a run), per condition; and,
/// unless every run walks at all of them, that the CoT
/// comparisons printed with it compare these policies, not walkers like the
/// paper's. None for a table without the columns it reads.
fn walker_statement(table: &serde_json::Value) -> Option<String> {
    use locomotion::run::{
        FORWARD_WALK_SPEEDS, FORWARD_WALK_SURVIVAL, FORWARD_WALK_SYMMETRY, FORWARD_WALK_TRACKING,
    };
    use server::results::tables::FORWARD_ONLY_LABEL;
    let [cond, seed, protocol, speed, walks] =
        columns(table, ["condition", "seed", "protocol", "speed", "walks"])?;
    // Per protocol and speed, per run (condition, seed) and per condition:
    // (key, yes, of), in the table's order.
    let mut blocks: Tally<String> = Vec::new();
    let mut runs: Tally<(String, String)> = Vec::new();
    // Per run, its rows of issue 18's check only.
    let mut checked: Tally<(String, String)> = Vec::new();
    for row in table["rows"].as_array()? {
        let text = |i: usize| match &row[i] {
            serde_json::Value::String(s) => s.clone(),
            v => v.to_string(),
        };
        let (label, in_check) = match row[speed].as_f64() {
            Some(v) => (format!("{v} m/s"), FORWARD_WALK_SPEEDS.contains(&v)),
            None => {
                let p = text(protocol);
                let in_check = p == FORWARD_ONLY_LABEL;
                (p, in_check)
            }
        };
        let walked = row[walks].as_str() == Some("yes");
        let run = (text(cond), text(seed));
        count(&mut blocks, label, walked);
        if in_check {
            count(&mut checked, run.clone(), walked);
        }
        count(&mut runs, run, walked);
    }
    if runs.is_empty() {
        return None;
    }
    let (all, conditions) = walking_everywhere(&runs);
    let mut out = format!(
        "runs that walk like the paper's policies (survival ≥ {FORWARD_WALK_SURVIVAL}, \
         tracking error < {FORWARD_WALK_TRACKING} m/s, gait symmetry ≥ {FORWARD_WALK_SYMMETRY}): {}; \
         at all of them {all} of {} ({})",
        listed(&blocks),
        runs.len(),
        listed(&conditions)
    );
    // Issue 18's check, over the runs evaluated at all four of its rows.
    let check_rows = FORWARD_WALK_SPEEDS.len() + 1;
    checked.retain(|r| r.2 == check_rows);
    if !checked.is_empty() {
        let (walking, per_condition) = walking_everywhere(&checked);
        let speeds: Vec<String> = FORWARD_WALK_SPEEDS.iter().map(|v| v.to_string()).collect();
        out.push_str(&format!(
            "; at {} m/s and forward-only (issue 18's check) {walking} of {} ({})",
            speeds.join(", "),
            checked.len(),
            listed(&per_condition)
        ));
    }
    if all < runs.len() {
        out.push_str(
            "\nthe CoT comparisons above compare these policies, not walkers like the paper's; \
             each run's numbers: the `runs` table",
        );
    }
    Some(out)
}

/// Of runs tallied row by row ((condition, seed), walking rows, rows), how
/// many walk in every one of their rows, and that count per condition.
fn walking_everywhere(runs: &Tally<(String, String)>) -> (usize, Tally<String>) {
    let mut conditions: Tally<String> = Vec::new();
    for ((condition, _), yes, of) in runs {
        count(&mut conditions, condition.clone(), yes == of);
    }
    let all = conditions.iter().map(|c| c.1).sum();
    (all, conditions)
}

/// A sentence about a study read from one of its tables (as JSON).
type Statement = fn(&serde_json::Value) -> Option<String>;

/// What a study's `convergence` table (as JSON) says: per condition and in
/// all, how many of the runs checked have a CoT that changed by less than
/// 3 % over the last fifth of training, and that the others' CoT still
/// moved. None for a table without the columns it reads or no run checked.
fn convergence_statement(table: &serde_json::Value) -> Option<String> {
    let [cond, converged] = columns(table, ["condition", "converged"])?;
    let mut conditions: Tally<String> = Vec::new();
    for row in table["rows"].as_array()? {
        // The conditions' summary rows and unchecked runs have no verdict.
        let Some(verdict) = row[converged].as_str() else {
            continue;
        };
        let label = row[cond].as_str().unwrap_or_default().to_string();
        count(&mut conditions, label, verdict == "yes");
    }
    if conditions.is_empty() {
        return None;
    }
    let (yes, of) = conditions
        .iter()
        .fold((0, 0), |(y, n), (_, a, b)| (y + a, n + b));
    let mut out = format!(
        "runs whose CoT at {} m/s converged (changed by under {} % over the last fifth of \
         training): {yes} of {of} ({})",
        locomotion::run::CONVERGENCE_SPEED,
        100.0 * locomotion::run::CONVERGED_CHANGE,
        listed(&conditions)
    );
    if yes < of {
        out.push_str(
            "; the others' CoT still moved by more than that, so a difference between \
             conditions smaller than their changes says little (each run's change: the \
             `convergence` table)",
        );
    }
    Some(out)
}

/// The positions of `keys` among a table's (as JSON) columns; None if one is missing.
fn columns<const N: usize>(table: &serde_json::Value, keys: [&str; N]) -> Option<[usize; N]> {
    let have: Vec<&str> = table["columns"]
        .as_array()?
        .iter()
        .map(|c| c["key"].as_str().unwrap_or(""))
        .collect();
    let mut at = [0; N];
    for (slot, key) in at.iter_mut().zip(keys) {
        *slot = have.iter().position(|x| *x == key)?;
    }
    Some(at)
}

/// A tally as prose: "key yes of of, …".
fn listed<K: std::fmt::Display>(tally: &Tally<K>) -> String {
    tally
        .iter()
        .map(|(k, yes, of)| format!("{k} {yes} of {of}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Counts per key, in first-seen order: (key, how many said yes, of how many).
type Tally<K> = Vec<(K, usize, usize)>;

/// Adds one `yes`/no to `key`'s count in `tally`.
fn count<K: PartialEq>(tally: &mut Tally<K>, key: K, yes: bool) {
    match tally.iter_mut().find(|t| t.0 == key) {
        Some(t) => {
            t.1 += usize::from(yes);
            t.2 += 1;
        }
        None => tally.push((key, usize::from(yes), 1)),
    }
}

/// The options of a sweep submission.
pub struct Sweep {
    /// Study file.
    pub file: PathBuf,
    /// Scale.
    pub scale: String,
    /// Seeds (the file's when empty).
    pub seeds: Vec<u64>,
    /// Conditions (all when empty).
    pub conditions: Vec<String>,
    /// Overrides.
    pub sets: Vec<String>,
}

fn submit_sweep(server: &str, token: &str, sweep: &Sweep) -> Result<Submitted> {
    let text = std::fs::read_to_string(&sweep.file)
        .with_context(|| format!("reading {}", sweep.file.display()))?;
    let body = SubmitStudy {
        definition: serde_json::Value::String(text),
        scale: sweep.scale.clone(),
        seeds: (!sweep.seeds.is_empty()).then(|| sweep.seeds.clone()),
        conditions: (!sweep.conditions.is_empty()).then(|| sweep.conditions.clone()),
        set: sweep.sets.clone(),
        max_attempts: None,
    };
    let text = post_json(
        server,
        protocol::paths::STUDIES,
        token,
        &body,
        &sweep.file.display().to_string(),
    )?;
    Ok(serde_json::from_str(&text)?)
}

/// POSTs `body` as JSON to `path` with `token`; the answer's text, or the
/// server's refusal as an error that names `what`.
pub fn post_json(
    server: &str,
    path: &str,
    token: &str,
    body: &impl serde::Serialize,
    what: &str,
) -> Result<String> {
    let url = format!("{}{path}", server.trim_end_matches('/'));
    let mut resp = agent()
        .post(&url)
        .header("Authorization", &format!("Bearer {token}"))
        .send_json(body)
        .with_context(|| format!("POST {url}"))?;
    let status = resp.status().as_u16();
    let text = resp.body_mut().read_to_string()?;
    if status >= 400 {
        return Err(refused(what, status, &text));
    }
    Ok(text)
}

/// Shows the study's progress until every run has ended: on a terminal an
/// `indicatif` bar (runs ended, elapsed time, ETA), elsewhere (a log file,
/// a pipe) one plain line per change. `check` runs once a second and ends
/// the wait with its error (for `up`: every worker gone).
fn wait(
    server: &str,
    study: i64,
    quiet: bool,
    check: &mut dyn FnMut() -> Result<()>,
) -> Result<StudyInfo> {
    let style = (!quiet && std::io::stderr().is_terminal()).then(|| {
        indicatif::ProgressStyle::with_template(
            "[{bar:30}] {pos}/{len} runs ended ({msg}), {elapsed} elapsed, ETA {eta}",
        )
        .map(|s| s.progress_chars("#>."))
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
    });
    // Made at the first poll, so that its first frame has the study's size.
    let mut bar: Option<indicatif::ProgressBar> = None;
    let mut last = String::new();
    loop {
        check()?;
        let info: StudyInfo =
            serde_json::from_str(&get_text(server, &protocol::paths::study(study))?)?;
        let p = &info.progress;
        let counts = format!(
            "{} running, {} queued, {} failed",
            p.running, p.queued, p.failed
        );
        if let Some(style) = &style {
            let bar = bar.get_or_insert_with(|| {
                indicatif::ProgressBar::new(p.total() as u64)
                    .with_style(style.clone())
                    .with_position(p.ended() as u64)
                    .with_message(counts.clone())
            });
            // The counts first: each setter may redraw the bar.
            bar.set_message(counts);
            bar.set_length(p.total() as u64);
            bar.set_position(p.ended() as u64);
        } else if !quiet {
            let width = 30usize;
            let filled = (p.ended() as usize * width) / p.total().max(1) as usize;
            let line = format!(
                "[{}{}] {}/{} runs ended ({counts})",
                "#".repeat(filled),
                ".".repeat(width - filled),
                p.ended(),
                p.total(),
            );
            if line != last {
                eprintln!("{line}");
                last = line;
            }
        }
        if p.total() > 0 && p.ended() == p.total() {
            if let Some(bar) = bar {
                bar.finish();
            }
            return Ok(info);
        }
        std::thread::sleep(Duration::from_secs(1));
    }
}

/// `pdwlab submit`.
pub fn submit(
    server: &str,
    token: &str,
    sweep: &Sweep,
    wait_for_end: bool,
    json: bool,
) -> Result<()> {
    let sub = submit_sweep(server, token, sweep)?;
    if !json {
        println!(
            "study {} submitted: {} runs ({}/api/studies/{})",
            sub.study, sub.runs, server, sub.study
        );
    }
    if !wait_for_end {
        if json {
            println!("{}", serde_json::to_string(&sub)?);
        }
        return Ok(());
    }
    let info = wait(server, sub.study, json, &mut || Ok(()))?;
    let out = SweepOutcome {
        study: sub.study,
        runs: info.progress.total(),
        succeeded: info.progress.succeeded,
        failed: info.progress.failed,
    };
    if json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!(
            "study {}: {} of {} runs succeeded, {} failed",
            out.study, out.succeeded, out.runs, out.failed
        );
    }
    if out.failed > 0 {
        bail!(
            "{} of {} runs failed (see {server}{})",
            out.failed,
            out.runs,
            protocol::paths::runs_of_study(out.study)
        );
    }
    Ok(())
}

/// `pdwlab export`: prints a table exactly as the server serves it.
pub fn export(server: &str, study: i64, table: &str, format: &str) -> Result<()> {
    if !matches!(format, "csv" | "latex") {
        bail!("--format: `{format}` is not csv or latex");
    }
    let text = get_text(server, &protocol::paths::study_table(study, table, format))?;
    print!("{text}");
    Ok(())
}

/// The options of `pdwlab slurm`.
pub struct Slurm {
    /// Server URL as the compute nodes reach it.
    pub server: String,
    /// Study id.
    pub study: i64,
    /// Array tasks.
    pub array: usize,
    /// CPUs per task.
    pub threads: usize,
    /// `--time` per task.
    pub time: String,
    /// The worker token's file on the cluster.
    pub token_file: String,
    /// The binary on the compute nodes (None: this one's path).
    pub pdwlab: Option<String>,
    /// SIGTERM this long before the time limit [s].
    pub signal_seconds: u32,
}

/// `pdwlab slurm`: prints an sbatch job-array script of workers. What a
/// real one-node cluster showed it needs (`pdwlab/tests/slurm.rs`): the
/// signal must go to the batch shell (`B:`), which `exec` makes the worker
/// itself: without it Slurm signals job steps only, and a worker started
/// without `srun` hears nothing until the time limit itself (then SIGTERM
/// and, `KillWait` later, SIGKILL); the binary by absolute path, since a
/// compute node's PATH need not hold it; the token file checked before the
/// worker starts, with a message naming it.
pub fn slurm(o: &Slurm) -> Result<()> {
    if o.array == 0 {
        bail!("--array must be at least 1");
    }
    if o.threads == 0 {
        bail!("--threads must be at least 1");
    }
    let info: StudyInfo =
        serde_json::from_str(&get_text(&o.server, &protocol::paths::study(o.study))?)?;
    let binary = match &o.pdwlab {
        Some(p) => p.clone(),
        None => std::env::current_exe()
            .context("finding this pdwlab binary (name one with --pdwlab)")?
            .display()
            .to_string(),
    };
    print!(
        r#"#!/bin/bash
# Workers for pdwlab study {study} ({name}, scale {scale}, {runs} runs).
# Each array task runs one pull worker: it claims queued runs until none is
# left, resuming from the server's checkpoints. A task killed by preemption
# loses at most the updates since its run's last checkpoint: the lease lapses
# and another task resumes the run. Submit with `sbatch THIS_FILE`; the logs
# are pdwlab-{study}-JOB_TASK.log in the directory sbatch runs from.
#SBATCH --job-name=pdwlab-{study}
#SBATCH --array=0-{last}
#SBATCH --cpus-per-task={threads}
#SBATCH --time={time}
#SBATCH --requeue
#SBATCH --signal=B:TERM@{signal}
#SBATCH --output=pdwlab-{study}-%A_%a.log
set -euo pipefail
TOKEN_FILE="{token_file}"
if [ ! -r "$TOKEN_FILE" ]; then
    echo "pdwlab: the worker token file $TOKEN_FILE is not readable on $(hostname)" >&2
    exit 2
fi
export PDWLAB_TOKEN="$(cat "$TOKEN_FILE")"
# SIGTERM ({signal} s before --time, preemption, or `scancel --signal=TERM
# --batch`): the worker ends its update, checkpoints, releases the run and
# exits 0; Slurm then records the task as completed.
exec "{binary}" worker --server {server} --threads {threads}     --work "${{TMPDIR:-/tmp}}/pdwlab-{study}-${{SLURM_ARRAY_JOB_ID}}-${{SLURM_ARRAY_TASK_ID}}" --exit-when-idle
"#,
        study = o.study,
        name = info.name,
        scale = info.scale,
        runs = info.progress.total(),
        last = o.array - 1,
        threads = o.threads,
        time = o.time,
        signal = o.signal_seconds,
        token_file = o.token_file,
        server = o.server,
    );
    Ok(())
}

/// The options of `pdwlab up`.
pub struct Up {
    /// Data directory.
    pub data: PathBuf,
    /// Local worker processes.
    pub workers: usize,
    /// Address.
    pub bind: SocketAddr,
    /// Lease length [s].
    pub lease_seconds: u64,
    /// Threads per worker (default: the cores shared out).
    pub threads: Option<usize>,
    /// A sweep to submit once the server is up.
    pub sweep: Option<Sweep>,
    /// Stop everything once the submitted sweep has ended.
    pub exit_when_done: bool,
}

fn stop_children(children: &mut [Child]) {
    for c in children.iter() {
        // SIGTERM: each worker checkpoints and releases its run.
        if let Ok(pid) = i32::try_from(c.id()) {
            // SAFETY: kill(2) with a child's pid and a valid signal number
            // touches no memory of ours.
            unsafe {
                libc::kill(pid, libc::SIGTERM);
            }
        }
    }
    for c in children.iter_mut() {
        let _ = c.wait();
    }
}

/// `pdwlab up`: the server, N local workers, and optionally a sweep.
pub fn up(opts: Up) -> Result<()> {
    let rt = runtime()?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, stop.clone()).context("installing the signal handler")?;
    }
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let bound = rt.block_on(server::bind(
        server::ServerConfig {
            data: opts.data.clone(),
            bind: opts.bind,
            lease_seconds: opts.lease_seconds,
            max_checkpoint_bytes: server::DEFAULT_MAX_CHECKPOINT_BYTES,
            request_timeout_seconds: server::DEFAULT_REQUEST_TIMEOUT_SECONDS,
        },
        async {
            let _ = rx.await;
        },
    ))?;
    let url = format!("http://{}", bound.addr);
    let serving = rt.spawn(bound.serving);
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let threads = opts
        .threads
        .unwrap_or_else(|| (cores / opts.workers.max(1)).max(1));
    let exe = std::env::current_exe().context("finding the pdwlab executable")?;
    let mut children = Vec::new();
    for i in 0..opts.workers {
        let work = opts.data.join("work").join(format!("worker-{i}"));
        let child = Command::new(&exe)
            .arg("worker")
            .arg("--server")
            .arg(&url)
            .arg("--threads")
            .arg(threads.to_string())
            .arg("--work")
            .arg(&work)
            .env("PDWLAB_TOKEN", &bound.tokens.worker)
            .spawn()
            .with_context(|| format!("starting worker {i}"))?;
        children.push(child);
    }
    println!(
        "pdwlab is up: dashboard {url}/ ({} workers × {threads} threads, data {})",
        opts.workers,
        opts.data.display()
    );
    std::io::stdout().flush().ok();
    let mut outcome = Ok(());
    if let Some(sweep) = &opts.sweep {
        let result = submit_sweep(&url, &bound.tokens.submit, sweep).and_then(|sub| {
            println!("study {} submitted: {} runs", sub.study, sub.runs);
            // Runs left queued with no worker alive would wait forever.
            let info = wait(&url, sub.study, false, &mut || {
                let mut alive = 0;
                for c in children.iter_mut() {
                    if matches!(c.try_wait(), Ok(None)) {
                        alive += 1;
                    }
                }
                if alive == 0 {
                    bail!(
                        "every worker has exited (their errors are above); the study's \
                         unfinished runs stay queued for `pdwlab worker --server {url}`"
                    );
                }
                Ok(())
            })?;
            Ok((sub, info))
        });
        match result {
            Ok((sub, info)) => {
                let p = &info.progress;
                println!(
                    "study {}: {} of {} runs succeeded, {} failed",
                    sub.study,
                    p.succeeded,
                    p.total(),
                    p.failed
                );
                // The summary (survival, tracking, CoT and gait symmetry side
                // by side), then the paired comparison against the baseline.
                for (table, what) in [
                    ("summary", "summary table"),
                    (
                        "cot_vs_baseline",
                        "CoT against the baseline, paired over seeds",
                    ),
                ] {
                    if let Ok(t) =
                        get_text(&url, &protocol::paths::study_table(sub.study, table, "csv"))
                    {
                        println!("\n{what} (CSV):\n{t}");
                    }
                }
                // Whether the policies walk like the paper's, and whether
                // their CoT has settled: what the comparisons above rest on.
                let statements: [(&str, Statement); 2] = [
                    ("runs", walker_statement),
                    ("convergence", convergence_statement),
                ];
                for (table, statement) in statements {
                    if let Some(s) = get_text(
                        &url,
                        &protocol::paths::study_table(sub.study, table, "json"),
                    )
                    .ok()
                    .and_then(|t| serde_json::from_str(&t).ok())
                    .and_then(|t| statement(&t))
                    {
                        println!("\n{s}");
                    }
                }
                println!(
                    "see the results: {url}/   (runs: {url}{})",
                    protocol::paths::runs_of_study(sub.study)
                );
                println!(
                    "export a table:  pdwlab export --server {url} --study {} --table summary --format latex",
                    sub.study
                );
                if p.failed > 0 {
                    outcome = Err(anyhow!("{} of {} runs failed", p.failed, p.total()));
                }
            }
            Err(e) => outcome = Err(e),
        }
        if opts.exit_when_done || outcome.is_err() {
            stop_children(&mut children);
            let _ = tx.send(());
            let _ = rt.block_on(serving);
            return outcome;
        }
    }
    println!("serving until Ctrl-C");
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(200));
    }
    stop_children(&mut children);
    let _ = tx.send(());
    let _ = rt.block_on(serving);
    outcome
}

#[cfg(test)]
mod tests {
    use super::{convergence_statement, walker_statement};
    use serde_json::json;

    #[test]
    fn the_walker_statement_counts_runs_per_speed_and_at_every_speed() {
        let columns: Vec<_> = ["condition", "seed", "protocol", "speed", "walks"]
            .iter()
            .map(|k| json!({"key": k}))
            .collect();
        let row = |c: &str, seed: i64, speed: Option<f64>, walks: &str| {
            let protocol = if speed.is_some() {
                "fixed speed"
            } else {
                "forward-only"
            };
            json!([c, seed, protocol, speed, walks])
        };
        let table = json!({
            "columns": columns,
            "rows": [
                row("Flat", 1, Some(0.5), "yes"),
                row("Flat", 1, Some(1.0), "yes"),
                row("Flat", 1, None, "yes"),
                row("Flat", 2, Some(0.5), "yes"),
                row("Flat", 2, Some(1.0), "no"),
                row("Flat", 2, None, "yes"),
                row("Full", 1, Some(0.5), "no"),
                row("Full", 1, Some(1.0), "no"),
                row("Full", 1, None, "no"),
            ],
        });
        let s = walker_statement(&table).unwrap();
        assert!(
            s.contains("0.5 m/s 2 of 3, 1 m/s 1 of 3, forward-only 2 of 3; at all of them 1 of 3 (Flat 1 of 2, Full 0 of 1)"),
            "{s}"
        );
        assert!(
            s.contains("compare these policies, not walkers like the paper's"),
            "{s}"
        );
        // Every run walks: no warning.
        let table = json!({"columns": columns, "rows": [row("Flat", 1, Some(1.0), "yes")]});
        let s = walker_statement(&table).unwrap();
        assert!(s.ends_with("at all of them 1 of 1 (Flat 1 of 1)"), "{s}");
        // Not a runs table.
        assert!(walker_statement(&json!({"columns": [], "rows": []})).is_none());

        // Issue 18's check leaves 2.0 m/s out, and counts only the runs
        // evaluated at all four of its rows.
        let mut rows = Vec::new();
        for (c, seed, at_2, at_1_5) in [
            ("Flat", 1, "no", Some("yes")),
            ("Flat", 2, "yes", Some("no")),
            ("Full", 1, "yes", Some("yes")),
            ("Full", 2, "yes", None),
        ] {
            rows.push(row(c, seed, Some(0.5), "yes"));
            rows.push(row(c, seed, Some(1.0), "yes"));
            if let Some(w) = at_1_5 {
                rows.push(row(c, seed, Some(1.5), w));
            }
            rows.push(row(c, seed, Some(2.0), at_2));
            rows.push(row(c, seed, None, "yes"));
        }
        let s = walker_statement(&json!({"columns": columns, "rows": rows})).unwrap();
        assert!(
            s.contains(
                "at all of them 2 of 4 (Flat 0 of 2, Full 2 of 2); \
                 at 0.5, 1, 1.5 m/s and forward-only (issue 18's check) 2 of 3 \
                 (Flat 1 of 2, Full 1 of 1)"
            ),
            "{s}"
        );
    }

    #[test]
    fn the_convergence_statement_counts_converged_runs_per_condition() {
        let columns: Vec<_> = ["condition", "seed", "change_pct", "converged"]
            .iter()
            .map(|k| json!({"key": k}))
            .collect();
        let table = json!({
            "columns": columns,
            "rows": [
                ["Flat", 1, -1.0, "yes"],
                ["Flat", 2, -9.0, "no"],
                ["Flat (mean ± s.d.)", null, "-5.0 ± 5.7", null],
                ["Full", 1, null, null],
                ["Full", 2, 2.0, "yes"],
            ],
        });
        let s = convergence_statement(&table).unwrap();
        assert!(
            s.contains("over the last fifth of training): 2 of 3 (Flat 1 of 2, Full 1 of 1)")
                && s.contains("still moved"),
            "{s}"
        );
        let all = json!({"columns": columns, "rows": [["Flat", 1, 1.0, "yes"]]});
        assert!(!convergence_statement(&all).unwrap().contains("still moved"));
        // No run checked (a study evaluated before the check existed).
        let none = json!({"columns": columns, "rows": [["Flat", 1, null, null]]});
        assert!(convergence_statement(&none).is_none());
    }
}
