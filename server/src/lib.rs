//! # server — pdwlab's experiment service
//!
//! An axum server over a SQLite store ([`store`]): studies are submitted
//! over REST ([`api`]), each condition × seed becomes a queued run, pull
//! workers claim runs under leases they renew by heartbeat, stream their
//! training logs, upload checkpoints and episodes, and complete the run. A
//! lapsed lease puts the run back in the queue, to resume from its last
//! checkpoint on the next worker. Tables and figures ([`results`]) are
//! built from the stored episodes with `analysis`. Knows nothing of physics: the worker
//! trains; the server keeps the books.
#![deny(missing_docs)]

pub mod api;
pub mod error;
pub mod openapi;
pub mod results;
pub mod store;
mod web;

use std::future::Future;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

pub use error::{Result, ServerError};
pub use store::Store;

/// The two access tokens of a data directory.
#[derive(Clone, Debug)]
pub struct Tokens {
    /// For submitting, cancelling and retrying.
    pub submit: String,
    /// For the worker protocol.
    pub worker: String,
}

impl Tokens {
    /// Reads `DATA/tokens/{submit,worker}`, creating them (mode 0600) on
    /// first start.
    pub fn load_or_create(data: &Path) -> Result<Tokens> {
        let dir = data.join("tokens");
        std::fs::create_dir_all(&dir).map_err(|e| ServerError::io(&dir, e))?;
        let get = |name: &str| -> Result<String> {
            let p = dir.join(name);
            if p.exists() {
                let t = std::fs::read_to_string(&p).map_err(|e| ServerError::io(&p, e))?;
                if !t.trim().is_empty() {
                    return Ok(t.trim().to_string());
                }
            }
            let t = store::random_token()?;
            write_private(&p, &t)?;
            Ok(t)
        };
        Ok(Tokens {
            submit: get("submit")?,
            worker: get("worker")?,
        })
    }
}

fn write_private(p: &Path, text: &str) -> Result<()> {
    use std::io::Write;
    #[cfg(unix)]
    use std::os::unix::fs::OpenOptionsExt;
    let mut o = std::fs::OpenOptions::new();
    o.write(true).create(true).truncate(true);
    #[cfg(unix)]
    o.mode(0o600);
    let mut f = o.open(p).map_err(|e| ServerError::io(p, e))?;
    f.write_all(text.as_bytes())
        .map_err(|e| ServerError::io(p, e))?;
    Ok(())
}

/// How to run the server.
#[derive(Clone, Debug)]
pub struct ServerConfig {
    /// Data directory: `pdwlab.sqlite`, `tokens/`, `artifacts/`.
    pub data: PathBuf,
    /// Address to listen on.
    pub bind: SocketAddr,
    /// Lease length [s]; a worker heartbeats at a third of it.
    pub lease_seconds: u64,
    /// The largest checkpoint upload the server reads [bytes]; larger ones
    /// are refused (413) as they arrive, after the token check.
    pub max_checkpoint_bytes: usize,
    /// How long one request may take, its body included [s]: a client that
    /// stops halfway is answered 408 and its connection closed.
    pub request_timeout_seconds: u64,
}

/// [`ServerConfig::request_timeout_seconds`] unless told: a paper-scale
/// checkpoint over a slow link, with room to spare.
pub const DEFAULT_REQUEST_TIMEOUT_SECONDS: u64 = 300;

/// [`ServerConfig::max_checkpoint_bytes`] unless told: a paper-scale
/// checkpoint (LSTM 256 with Adam moments) is tens of MB.
pub const DEFAULT_MAX_CHECKPOINT_BYTES: usize = 512 * 1024 * 1024;

/// A bound server: its address, tokens, and the future that serves until
/// `shutdown` resolves.
pub struct Bound {
    /// The address it listens on (the port resolved if 0 was asked).
    pub addr: SocketAddr,
    /// The data directory's tokens.
    pub tokens: Tokens,
    /// Serves until shutdown.
    pub serving: std::pin::Pin<Box<dyn Future<Output = Result<()>> + Send>>,
}

/// Accepts connections until `shutdown`, then lets the open ones finish.
/// `axum::serve` sets no header-read timeout (hyper's needs a timer), so a
/// client that sends half its headers would hold its connection for ever;
/// this loop is `axum::serve` with that timeout.
async fn serve_connections(
    listener: tokio::net::TcpListener,
    router: axum::Router,
    header_timeout: Duration,
    shutdown: impl Future<Output = ()> + Send + 'static,
) {
    use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
    let mut builder = hyper_util::server::conn::auto::Builder::new(TokioExecutor::new());
    builder
        .http1()
        .timer(TokioTimer::new())
        .header_read_timeout(header_timeout);
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let mut open = tokio::task::JoinSet::new();
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        let (stream, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(a) => a,
                Err(e) => {
                    // Out of file descriptors and the like: wait, go on.
                    tracing::warn!("accept: {e}");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                    continue;
                }
            },
            _ = &mut shutdown => break,
        };
        // Reap the connections that have ended.
        while open.try_join_next().is_some() {}
        // The peer's address as `axum::serve` gives it to `ConnectInfo`:
        // an extension of each request.
        let service =
            hyper_util::service::TowerToHyperService::new(tower::ServiceExt::map_request(
                router.clone(),
                move |mut req: hyper::Request<hyper::body::Incoming>| {
                    req.extensions_mut()
                        .insert(axum::extract::ConnectInfo(peer));
                    req
                },
            ));
        let builder = builder.clone();
        let mut stop = stop_rx.clone();
        open.spawn(async move {
            let conn = builder.serve_connection_with_upgrades(TokioIo::new(stream), service);
            let mut conn = std::pin::pin!(conn);
            tokio::select! {
                r = conn.as_mut() => {
                    if let Err(e) = r {
                        tracing::debug!("connection from {peer}: {e}");
                    }
                    return;
                }
                _ = stop.changed() => {}
            }
            // Shutting down: the request in flight is answered, then the
            // connection closes.
            conn.as_mut().graceful_shutdown();
            if let Err(e) = conn.await {
                tracing::debug!("connection from {peer}: {e}");
            }
        });
    }
    let _ = stop_tx.send(true);
    while open.join_next().await.is_some() {}
}

/// Opens the store, binds the address and returns the serving future.
pub async fn bind(
    config: ServerConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<Bound> {
    if config.lease_seconds == 0 {
        return Err(ServerError::invalid("lease-seconds", "must be at least 1"));
    }
    let store = Store::open(&config.data).await?;
    let tokens = Tokens::load_or_create(&config.data)?;
    let listener = tokio::net::TcpListener::bind(config.bind)
        .await
        .map_err(|e| ServerError::io(Path::new(&config.bind.to_string()), e))?;
    let addr = listener
        .local_addr()
        .map_err(|e| ServerError::io(Path::new(&config.bind.to_string()), e))?;
    let state = Arc::new(api::AppState {
        store,
        tokens: tokens.clone(),
        lease_seconds: config.lease_seconds,
        max_checkpoint_bytes: config.max_checkpoint_bytes,
        request_timeout: Duration::from_secs(config.request_timeout_seconds.max(1)),
    });
    // Lapsed leases are requeued by every claim too; this sweep keeps the
    // dashboard honest when no worker is asking.
    let sweeper = {
        let state = state.clone();
        let every = Duration::from_millis((config.lease_seconds * 1000 / 4).clamp(250, 5000));
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(every);
            loop {
                tick.tick().await;
                if let Err(e) = state.store.requeue_expired().await {
                    tracing::warn!("lease sweep: {e}");
                }
            }
        })
    };
    // A client that stalls while sending its headers is cut off after this
    // (the request deadline covers the body and the handler).
    let header_timeout = Duration::from_secs(config.request_timeout_seconds.clamp(1, 30));
    let router = api::router(state);
    let serving = Box::pin(async move {
        serve_connections(listener, router, header_timeout, shutdown).await;
        sweeper.abort();
        Ok(())
    });
    Ok(Bound {
        addr,
        tokens,
        serving,
    })
}
