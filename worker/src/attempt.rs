//! Each claimed run is trained in a process of its own, so that what kills
//! a training — an allocation the machine cannot give (Rust aborts on it),
//! a panic, the kernel's OOM killer — ends that attempt, not the worker:
//! the worker reports the run failed with the reason (the attempt's last
//! words on stderr, or the signal that ended it) and claims the next one.
//!
//! The worker writes the claim to `WORK/run-ID.attempt.json` and starts the
//! attempt command (`pdwlab worker-attempt FILE`) with the token in
//! `PDWLAB_TOKEN`. The attempt holds the lease itself (heartbeats,
//! uploads, completion) exactly as an in-process attempt does. Its stdin is
//! a pipe from the worker: the line `stop` asks it to checkpoint and
//! release (the worker heard SIGTERM); the end of the pipe means the worker
//! is gone, and the attempt ends at once, as if it had died with it, so
//! that its lease lapses and the run is requeued as after any crash.

use std::collections::VecDeque;
use std::ffi::OsString;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use protocol::Claim;
use serde::{Deserialize, Serialize};

use crate::{Client, Result, WorkerConfig, WorkerError, io, report_failure, work};

/// The attempt process's exit status when the worker itself cannot go on
/// (the server unreachable, the token refused): the worker then ends too,
/// as an in-process attempt's error would end it.
pub const WORKER_ERROR_EXIT: i32 = 3;

/// A file's content that is not what it should be, as an I/O error of it
/// (a JSON problem with a local file is not the server's).
fn invalid(problem: String) -> std::io::Error {
    std::io::Error::new(std::io::ErrorKind::InvalidData, problem)
}

/// Lines of the attempt's stderr kept for the failure reason.
const TAIL_LINES: usize = 12;

/// What an attempt process is told: the claim and how to reach the server.
#[derive(Debug, Serialize, Deserialize)]
pub struct AttemptFile {
    /// Server base URL.
    pub server: String,
    /// The worker's name.
    pub name: String,
    /// Threads for simulation and training.
    pub threads: usize,
    /// Where runs are trained.
    pub work_dir: PathBuf,
    /// An address-space limit for the attempt [MiB], if the worker sets one.
    pub memory_limit_mb: Option<u64>,
    /// The claim.
    pub claim: Claim,
}

impl AttemptFile {
    /// Reads the file a worker wrote.
    pub fn read(path: &Path) -> Result<AttemptFile> {
        let text = std::fs::read_to_string(path).map_err(|e| io(path, e))?;
        serde_json::from_str(&text)
            .map_err(|e| io(path, invalid(format!("not an attempt file: {e}"))))
    }
}

/// How the worker starts an attempt: the program and its leading
/// arguments; the attempt file's path is appended.
#[derive(Clone, Debug)]
pub struct AttemptCommand {
    /// The program (the worker's own executable).
    pub program: PathBuf,
    /// Arguments before the file (`worker-attempt`).
    pub args: Vec<OsString>,
    /// An address-space limit for each attempt [MiB].
    pub memory_limit_mb: Option<u64>,
}

/// Runs `claim` in an attempt process and waits for it, forwarding a stop
/// request; reports the run failed if the process ends abnormally.
pub(crate) fn supervise(
    client: &Client,
    config: &WorkerConfig,
    command: &AttemptCommand,
    claim: &Claim,
    stop: &AtomicBool,
) -> Result<()> {
    let file = config
        .work_dir
        .join(format!("run-{}.attempt.json", claim.run));
    let attempt = AttemptFile {
        server: config.server.clone(),
        name: config.name.clone(),
        threads: config.threads,
        work_dir: config.work_dir.clone(),
        memory_limit_mb: command.memory_limit_mb,
        claim: claim.clone(),
    };
    let text = serde_json::to_string(&attempt).map_err(|e| io(&file, invalid(e.to_string())))?;
    std::fs::write(&file, text).map_err(|e| io(&file, e))?;
    let mut child = Command::new(&command.program)
        .args(&command.args)
        .arg(&file)
        .env("PDWLAB_TOKEN", &config.token)
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| io(&command.program, e))?;
    let mut stdin = child.stdin.take();
    let mut told = false;
    let tail: Mutex<VecDeque<String>> = Mutex::new(VecDeque::new());
    let status = std::thread::scope(|scope| -> Result<ExitStatus> {
        // The attempt's log passes through to ours; its last lines are kept.
        if let Some(err) = child.stderr.take() {
            let tail = &tail;
            scope.spawn(move || {
                for line in BufReader::new(err).lines().map_while(|l| l.ok()) {
                    // Not eprintln: a closed stderr must not end this
                    // reader, or the attempt would block on a full pipe.
                    let _ = writeln!(std::io::stderr(), "{line}");
                    let mut t = tail.lock().unwrap_or_else(|p| p.into_inner());
                    t.push_back(line);
                    if t.len() > TAIL_LINES {
                        t.pop_front();
                    }
                }
            });
        }
        loop {
            if let Some(status) = child.try_wait().map_err(|e| io(&command.program, e))? {
                return Ok(status);
            }
            if stop.load(Ordering::Relaxed)
                && !told
                && let Some(pipe) = stdin.as_mut()
            {
                // The pipe stays open: its end would tell the attempt we are
                // gone. A write that fails finds the attempt ending anyway.
                let _ = pipe.write_all(b"stop\n").and_then(|_| pipe.flush());
                told = true;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    })?;
    drop(stdin);
    let _ = std::fs::remove_file(&file);
    if status.success() {
        return Ok(());
    }
    let tail: Vec<String> = tail.into_inner().unwrap_or_else(|p| p.into_inner()).into();
    if status.code() == Some(WORKER_ERROR_EXIT) {
        return Err(WorkerError::Http {
            what: format!("run {}'s attempt", claim.run),
            problem: tail.last().cloned().unwrap_or_default(),
        });
    }
    let reason = abnormal_end(status, &tail);
    report_failure(client, claim.run, &claim.lease, &reason, false)
}

/// Why an attempt process ended abnormally, in words: the signal or exit
/// status, and what it said last (Rust's "memory allocation of N bytes
/// failed", a panic's message).
fn abnormal_end(status: ExitStatus, tail: &[String]) -> String {
    use std::os::unix::process::ExitStatusExt;
    let how = match (status.code(), status.signal()) {
        (_, Some(6)) => {
            "was aborted (SIGABRT; Rust aborts so when an allocation fails)".to_string()
        }
        (_, Some(9)) => "was killed (SIGKILL; the kernel's OOM killer sends it)".to_string(),
        (_, Some(s)) => format!("was killed by signal {s}"),
        (Some(c), None) => format!("exited with status {c}"),
        (None, None) => "ended".to_string(),
    };
    // The last lines that say something: a panic's message or the
    // allocator's, not the backtrace's frames.
    let said: Vec<&str> = tail
        .iter()
        .map(|l| l.trim())
        .filter(|l| {
            !l.is_empty()
                && !l.starts_with("note:")
                && !l.starts_with("stack backtrace")
                && !l.starts_with("at ")
                && !l.chars().next().is_some_and(|c| c.is_ascii_digit())
        })
        .collect();
    let last = said.iter().rev().take(2).rev().copied().collect::<Vec<_>>();
    if last.is_empty() {
        format!("the training process {how}")
    } else {
        format!("the training process {how}: {}", last.join(" / "))
    }
}

/// The attempt process's side: watches stdin for `stop` (and for the
/// worker's end, on which it exits at once), and carries the claim out.
pub fn attempt_main(
    file: &AttemptFile,
    token: &str,
    stop: Arc<AtomicBool>,
    recorder: Option<crate::Recorder>,
) -> Result<()> {
    let watched = stop.clone();
    // Detached: it blocks in read_line until the process ends.
    std::thread::spawn(move || {
        let mut line = String::new();
        let mut input = std::io::stdin().lock();
        loop {
            line.clear();
            match input.read_line(&mut line) {
                Ok(0) | Err(_) => {
                    // The worker is gone: end as if this process had died
                    // with it. Nothing is logged: the log went to the worker.
                    std::process::exit(WORKER_ERROR_EXIT);
                }
                Ok(_) if line.trim() == "stop" => watched.store(true, Ordering::Relaxed),
                Ok(_) => {}
            }
        }
    });
    let config = WorkerConfig {
        server: file.server.clone(),
        token: token.to_string(),
        work_dir: file.work_dir.clone(),
        threads: file.threads,
        name: file.name.clone(),
        poll: Duration::from_millis(500),
        exit_when_idle: true,
        attempts: None,
        recorder,
    };
    let client = Client::new(&config.server, &config.token);
    work(&client, &config, &file.claim, &stop)
}
