//! The worker's side of the protocol over plain HTTP, with retries that
//! outlast a server restart.

use std::time::{Duration, Instant};

use locomotion::metrics::EpisodeRecord;
use locomotion::run::UpdateLog;
use protocol::paths::{self, RunAction};
use protocol::{
    ApiError, Claim, ClaimRequest, CurveBatch, EpisodeBatch, EpisodeRow, FailRequest,
    HeartbeatReply, Lease,
};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{Result, WorkerError};

/// How long a call keeps retrying while the server cannot be reached.
const UNREACHABLE_PATIENCE: Duration = Duration::from_secs(300);

/// A connection to one server with one token.
pub struct Client {
    agent: ureq::Agent,
    base: String,
    token: String,
}

/// An answer's status and body.
struct Answer {
    status: u16,
    body: Vec<u8>,
}

impl Client {
    /// A client of `base` (`http://host:port`) with the worker `token`.
    pub fn new(base: &str, token: &str) -> Client {
        let config = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_global(Some(Duration::from_secs(120)))
            .build();
        Client {
            agent: config.into(),
            base: base.trim_end_matches('/').to_string(),
            token: token.to_string(),
        }
    }

    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// One request, retried while the server is unreachable or answers 5xx.
    fn send(
        &self,
        what: &str,
        mut attempt: impl FnMut() -> std::result::Result<ureq::http::Response<ureq::Body>, ureq::Error>,
    ) -> Result<Answer> {
        let start = Instant::now();
        let mut wait = Duration::from_millis(200);
        loop {
            let outcome = attempt();
            let retry_reason = match outcome {
                Ok(mut resp) => {
                    let status = resp.status().as_u16();
                    let body = resp
                        .body_mut()
                        .with_config()
                        .limit(1 << 30)
                        .read_to_vec()
                        .map_err(|e| WorkerError::Http {
                            what: what.into(),
                            problem: e.to_string(),
                        })?;
                    if status < 500 {
                        return Ok(Answer { status, body });
                    }
                    format!("server answered {status}")
                }
                Err(e) => e.to_string(),
            };
            if start.elapsed() > UNREACHABLE_PATIENCE {
                return Err(WorkerError::Http {
                    what: what.into(),
                    problem: format!(
                        "gave up after {:.0} s: {retry_reason}",
                        start.elapsed().as_secs_f64()
                    ),
                });
            }
            tracing::warn!(
                "{what}: {retry_reason}; retrying in {:.1} s",
                wait.as_secs_f64()
            );
            std::thread::sleep(wait);
            wait = (wait * 2).min(Duration::from_secs(5));
        }
    }

    fn post<B: Serialize>(&self, path: &str, body: &B) -> Result<Answer> {
        let url = self.url(path);
        let auth = format!("Bearer {}", self.token);
        self.send(path, || {
            self.agent
                .post(&url)
                .header("Authorization", &auth)
                .send_json(body)
        })
    }

    fn decode<T: DeserializeOwned>(what: &str, a: Answer) -> Result<T> {
        if a.status >= 400 {
            return Err(refusal(what, &a));
        }
        serde_json::from_slice(&a.body).map_err(|e| WorkerError::Http {
            what: what.into(),
            problem: format!("unreadable answer: {e}"),
        })
    }

    /// Claims a run; None when nothing is queued.
    pub fn claim(&self, worker: &str) -> Result<Option<Claim>> {
        let a = self.post(
            paths::WORKER_CLAIM,
            &ClaimRequest {
                worker: worker.into(),
            },
        )?;
        if a.status == 204 {
            return Ok(None);
        }
        Self::decode("claim", a).map(Some)
    }

    /// POSTs `body` to `/api/worker/runs/{run}/{action}` and decodes the answer.
    fn run_call<B: Serialize, T: DeserializeOwned>(
        &self,
        run: i64,
        action: RunAction,
        body: &B,
    ) -> Result<T> {
        let what = paths::worker_run(run, action);
        let a = self.post(&what, body)?;
        Self::decode(&what, a)
    }

    fn lease(lease: &str) -> Lease {
        Lease {
            lease: lease.into(),
        }
    }

    /// Renews the lease.
    pub fn heartbeat(&self, run: i64, lease: &str) -> Result<HeartbeatReply> {
        self.run_call(run, RunAction::Heartbeat, &Self::lease(lease))
    }

    /// Sends logged updates.
    pub fn curve(&self, run: i64, lease: &str, rows: Vec<UpdateLog>) -> Result<()> {
        let body = CurveBatch {
            lease: lease.into(),
            rows,
        };
        self.run_call::<_, serde_json::Value>(run, RunAction::Curve, &body)
            .map(|_| ())
    }

    /// Sends evaluation episodes.
    pub fn episodes(
        &self,
        run: i64,
        lease: &str,
        rows: Vec<EpisodeRow<EpisodeRecord>>,
    ) -> Result<()> {
        let body = EpisodeBatch {
            lease: lease.into(),
            rows,
        };
        self.run_call::<_, serde_json::Value>(run, RunAction::Episodes, &body)
            .map(|_| ())
    }

    /// Uploads the checkpoint written after `update`.
    pub fn put_checkpoint(&self, run: i64, lease: &str, update: u64, bytes: &[u8]) -> Result<()> {
        self.put_body(
            run,
            RunAction::Checkpoint,
            &format!("?update={update}"),
            lease,
            "application/octet-stream",
            bytes,
        )
    }

    /// Uploads one evaluation episode's pose trace (JSON).
    pub fn put_gait(&self, run: i64, lease: &str, trace: &[u8]) -> Result<()> {
        self.put_body(run, RunAction::Gait, "", lease, "application/json", trace)
    }

    /// Uploads one evaluation episode's rerun recording (`.rrd` bytes), the
    /// first episode of `protocol` at commanded speed `speed`.
    pub fn put_recording(
        &self,
        run: i64,
        lease: &str,
        protocol: &str,
        speed: f64,
        rrd: &[u8],
    ) -> Result<()> {
        self.put_body(
            run,
            RunAction::Recording,
            &format!("?protocol={protocol}&speed={speed}"),
            lease,
            "application/octet-stream",
            rrd,
        )
    }

    /// `PUT`s `body` to `action` of run `run` (with `query` appended), the
    /// lease in its header rather than in the body, which is the file.
    fn put_body(
        &self,
        run: i64,
        action: RunAction,
        query: &str,
        lease: &str,
        content_type: &str,
        body: &[u8],
    ) -> Result<()> {
        let path = paths::worker_run(run, action);
        let url = format!("{}{query}", self.url(&path));
        let auth = format!("Bearer {}", self.token);
        let a = self.send(&path, || {
            self.agent
                .put(&url)
                .header("Authorization", &auth)
                .header(protocol::LEASE_HEADER, lease)
                .header("Content-Type", content_type)
                .send(body)
        })?;
        Self::decode::<serde_json::Value>(&path, a).map(|_| ())
    }

    /// Downloads the run's latest checkpoint.
    pub fn get_checkpoint(&self, run: i64, lease: &str) -> Result<Vec<u8>> {
        let path = paths::worker_run(run, RunAction::Checkpoint);
        let url = self.url(&path);
        let auth = format!("Bearer {}", self.token);
        let a = self.send(&path, || {
            self.agent
                .get(&url)
                .header("Authorization", &auth)
                .header(protocol::LEASE_HEADER, lease)
                .call()
        })?;
        if a.status >= 400 {
            return Err(refusal(&path, &a));
        }
        Ok(a.body)
    }

    /// Marks the run succeeded.
    pub fn complete(&self, run: i64, lease: &str) -> Result<()> {
        self.run_call::<_, serde_json::Value>(run, RunAction::Complete, &Self::lease(lease))
            .map(|_| ())
    }

    /// Reports a failed attempt.
    pub fn fail(&self, run: i64, lease: &str, reason: &str, permanent: bool) -> Result<()> {
        let body = FailRequest {
            lease: lease.into(),
            reason: reason.into(),
            permanent,
        };
        self.run_call::<_, serde_json::Value>(run, RunAction::Fail, &body)
            .map(|_| ())
    }

    /// Gives the run back without spending the attempt.
    pub fn release(&self, run: i64, lease: &str) -> Result<()> {
        self.run_call::<_, serde_json::Value>(run, RunAction::Release, &Self::lease(lease))
            .map(|_| ())
    }
}

fn refusal(what: &str, a: &Answer) -> WorkerError {
    let message = serde_json::from_slice::<ApiError>(&a.body)
        .map(|e| e.error)
        .unwrap_or_else(|_| String::from_utf8_lossy(&a.body).into_owned());
    WorkerError::Refused {
        what: what.into(),
        status: a.status,
        message,
    }
}
