//! Helpers shared by the service and browser tests: the real `pdwlab`
//! binary as server and workers, and plain HTTP calls to it.
#![allow(dead_code)] // each test binary uses its own subset

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

pub const BIN: &str = env!("CARGO_BIN_EXE_pdwlab");

/// Runs the binary with `args` under `RUST_LOG=rust_log`: (succeeded,
/// stdout, stderr).
pub fn pdwlab_logged(args: &[&str], rust_log: &str) -> (bool, String, String) {
    let out = Command::new(BIN)
        .args(args)
        .env("RUST_LOG", rust_log)
        .output()
        .expect("the pdwlab binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

pub fn forward_toml() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/forward.toml")
}

/// The omnidirectional 2 × 2 study file.
pub fn omni_toml() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/omni.toml")
}

pub fn temp_dir(tag: &str) -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let d = std::env::temp_dir().join(format!(
        "pdwlab-svc-{tag}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Reads lines of a child's stdout until one contains `marker`; returns it.
pub fn wait_for_line(child: &mut Child, marker: &str) -> String {
    let out = child.stdout.take().expect("piped stdout");
    let mut reader = BufReader::new(out);
    let mut line = String::new();
    loop {
        line.clear();
        let n = reader.read_line(&mut line).expect("reading stdout");
        assert!(n > 0, "the process ended before printing `{marker}`");
        if line.contains(marker) {
            // Keep draining in the background so the child never blocks on a full pipe.
            std::thread::spawn(move || {
                let mut sink = String::new();
                while reader.read_line(&mut sink).map(|n| n > 0).unwrap_or(false) {
                    sink.clear();
                }
            });
            return line;
        }
    }
}

pub fn url_in(line: &str) -> String {
    let start = line.find("http://").expect("a URL in the line");
    line[start..]
        .split(|c: char| c.is_whitespace() || c == ')')
        .next()
        .unwrap()
        .trim_end_matches('/')
        .to_string()
}

pub struct Server {
    pub child: Child,
    pub url: String,
    pub data: PathBuf,
}

impl Server {
    pub fn start(data: &Path, lease: u64, bind: &str) -> Server {
        Server::start_with(data, lease, bind, &[])
    }

    /// `start` with more `pdwlab serve` arguments.
    pub fn start_with(data: &Path, lease: u64, bind: &str, extra: &[&str]) -> Server {
        let mut child = Command::new(BIN)
            .args(["serve", "--data", data.to_str().unwrap(), "--bind", bind])
            .args(["--lease-seconds", &lease.to_string()])
            .args(extra)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::piped())
            .spawn()
            .expect("the server starts");
        let line = wait_for_line(&mut child, "pdwlab serving");
        Server {
            child,
            url: url_in(&line),
            data: data.to_path_buf(),
        }
    }

    pub fn token(&self, kind: &str) -> String {
        std::fs::read_to_string(self.data.join("tokens").join(kind))
            .unwrap()
            .trim()
            .to_string()
    }

    pub fn addr(&self) -> String {
        self.url.trim_start_matches("http://").to_string()
    }

    pub fn worker(&self, work: &Path, log: &Path) -> Child {
        self.worker_with(work, log, &[])
    }

    /// A worker with more options.
    pub fn worker_with(&self, work: &Path, log: &Path, extra: &[&str]) -> Child {
        Command::new(BIN)
            .args(["worker", "--server", &self.url, "--threads", "1"])
            .args(extra)
            .args(["--data", self.data.to_str().unwrap()])
            .args(["--work", work.to_str().unwrap()])
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(log).unwrap())
            .spawn()
            .expect("a worker starts")
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Kills children when a test ends, passed or not.
pub struct Reaper(pub Vec<Child>);

impl Drop for Reaper {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

pub fn agent() -> ureq::Agent {
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs(60)))
        .build()
        .into()
}

/// (status, body) of a request with an optional bearer token.
pub fn call(method: &str, url: &str, token: Option<&str>, body: Option<&[u8]>) -> (u16, String) {
    let a = agent();
    let auth = token.map(|t| format!("Bearer {t}"));
    let result = match method {
        "get" => {
            let mut r = a.get(url);
            if let Some(h) = &auth {
                r = r.header("Authorization", h);
            }
            r.call()
        }
        "post" | "put" => {
            let mut r = if method == "post" {
                a.post(url)
            } else {
                a.put(url)
            };
            if let Some(h) = &auth {
                r = r.header("Authorization", h);
            }
            r.header("Content-Type", "application/json")
                .send(body.unwrap_or(b""))
        }
        _ => panic!("method {method}"),
    };
    let mut resp = result.expect("the server answers");
    let status = resp.status().as_u16();
    // A long run's curve is tens of MB; ureq's default read limit is 10 MB.
    let body = resp
        .body_mut()
        .with_config()
        .limit(1 << 30)
        .read_to_string()
        .unwrap_or_default();
    (status, body)
}

pub fn get_json(url: &str) -> Value {
    let (status, body) = call("get", url, None, None);
    assert_eq!(status, 200, "GET {url}: {body}");
    serde_json::from_str(&body).unwrap()
}

pub fn submit(s: &Server, conditions: &[&str], seeds: &[u64], sets: &[&str]) -> i64 {
    let body = json!({
        "definition": std::fs::read_to_string(forward_toml()).unwrap(),
        "scale": "smoke",
        "conditions": conditions,
        "seeds": seeds,
        "set": sets,
    });
    let (status, text) = call(
        "post",
        &format!("{}/api/studies", s.url),
        Some(&s.token("submit")),
        Some(body.to_string().as_bytes()),
    );
    assert_eq!(status, 201, "{text}");
    serde_json::from_str::<Value>(&text).unwrap()["study"]
        .as_i64()
        .unwrap()
}

pub fn runs(s: &Server, study: i64) -> Vec<Value> {
    get_json(&format!("{}/api/runs?study={study}", s.url))
        .as_array()
        .unwrap()
        .clone()
}

pub fn wait_until(what: &str, limit: Duration, done: impl FnMut() -> bool) {
    wait_until_or(what, limit, done, String::new);
}

/// `wait_until`, and on timeout the panic also prints `state()`: what was
/// seen, so that a failure far away (in CI) says why.
pub fn wait_until_or(
    what: &str,
    limit: Duration,
    mut done: impl FnMut() -> bool,
    state: impl Fn() -> String,
) {
    let start = Instant::now();
    while !done() {
        if start.elapsed() >= limit {
            panic!("timed out waiting for {what} ({limit:?}); {}", state());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The last `n` lines of a log file, for a failure's message.
pub fn log_tail(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

pub fn all_ended(s: &Server, study: i64) -> bool {
    runs(s, study).iter().all(|r| {
        matches!(
            r["status"].as_str(),
            Some("succeeded" | "failed" | "cancelled")
        )
    })
}

/// Checks a run's stored curve holds updates 1..=n, each once.
pub fn assert_curve_complete(s: &Server, run: i64, n: u64) -> Vec<Value> {
    let curve = get_json(&format!("{}/api/runs/{run}/curve", s.url));
    let updates: Vec<u64> = curve
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["update"].as_u64().unwrap())
        .collect();
    assert_eq!(updates, (1..=n).collect::<Vec<_>>(), "run {run}'s curve");
    curve.as_array().unwrap().clone()
}

/// Every table of `study` as LaTeX, compiled in one document by pdflatex
/// (`analysis::report::latex_document`): what a researcher does with an
/// export. Where pdflatex is missing it says so and passes, unless
/// `PDWLAB_LATEX_TESTS=1` (set by `.ci/run`, which installs it).
pub fn assert_every_table_compiles(s: &Server, study: i64) {
    let demanded = std::env::var("PDWLAB_LATEX_TESTS").as_deref() == Ok("1");
    let found = Command::new("pdflatex")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !found {
        assert!(!demanded, "PDWLAB_LATEX_TESTS=1 but pdflatex is missing");
        eprintln!("skipped compiling the exported LaTeX: no pdflatex here");
        return;
    }
    let list = get_json(&format!("{}/api/studies/{study}/tables", s.url));
    let tables: Vec<String> = list
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            let (status, body) = call(
                "get",
                &format!("{}{}", s.url, t["latex"].as_str().unwrap()),
                None,
                None,
            );
            assert_eq!(status, 200, "{t}: {body}");
            body
        })
        .collect();
    let refs: Vec<&str> = tables.iter().map(String::as_str).collect();
    let dir = temp_dir("latex");
    std::fs::write(
        dir.join("tables.tex"),
        analysis::report::latex_document(&refs),
    )
    .unwrap();
    let out = Command::new("pdflatex")
        .args([
            "-interaction=nonstopmode",
            "-halt-on-error",
            "-no-shell-escape",
        ])
        .arg("tables.tex")
        .current_dir(&dir)
        .output()
        .unwrap();
    let log = std::fs::read_to_string(dir.join("tables.log")).unwrap_or_default();
    assert!(
        out.status.success(),
        "{} tables did not compile:\n{}",
        tables.len(),
        log
    );
    let _ = std::fs::remove_dir_all(&dir);
}
