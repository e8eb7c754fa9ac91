//! The HTTP API (axum), versioned under `/v1` and described by the OpenAPI document it
//! serves at `/v1/openapi.json`.
//!
//! ```text
//! POST   /v1/captures                        queue a capture          202 + Location
//! GET    /v1/captures                        list (tag, since, state, limit, cursor)
//! GET    /v1/captures/{id}                   state, timings, quality, links
//! DELETE /v1/captures/{id}                   cancel if running, then delete
//! GET    /v1/captures/{id}/normal.npy|.png|.exr, mask.png, meta.json, frames/{k}.png
//! GET    /v1/captures/{id}/ground-truth/normal.npy       simulated captures only
//! GET    /v1/captures/{id}/archive.tar       the DiLiGenT folder, streamed
//! POST   /v1/reconstructions                 upload a stack, get a normal map
//! GET    /v1/events                          server-sent events
//! GET    /v1/rig, /v1/openapi.json, /healthz, /readyz, /metrics
//! GET    /, /ui/{file}                       the web viewer (`ui`)
//! ```
//!
//! Every error is `{"error":{"code","message"}}` ([`AppError`]). With a token configured,
//! every request that is not GET or HEAD needs `Authorization: Bearer <token>`.
//!
//! # Layout
//! - [`error`]: [`AppError`], the one error type, and its JSON body.
//! - [`routes`]: the router, its route table and its layers (trace, timeout, auth, limits).
//! - `middleware`: auth, size limits, JSON bodies for bare errors, request metrics.
//! - `captures`: POST, GET, list and DELETE of captures, and their JSON views.
//! - `files`: a capture's files (normal map as npy/png/exr, frames, mask, meta, ground truth).
//! - `archive`: the capture folder as a streamed tar.
//! - `upload`: `POST /v1/reconstructions`, multipart stack in, normal map out.
//! - `events`: the server-sent event stream.
//! - [`rig`]: [`RigInfo`], what `/v1/rig` and `/readyz` ask of the backends; health.
//! - [`metrics`]: [`Metrics`], Prometheus text format.
//! - [`openapi`]: the OpenAPI 3 document.

mod archive;
mod captures;
pub mod error;
mod events;
mod exr;
mod files;
mod inspection;
mod lookup;
pub mod metrics;
mod middleware;
pub mod openapi;
pub mod rig;
pub mod routes;
mod rti;
mod ui;
mod upload;

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::server::graceful::GracefulShutdown;
use hyper_util::service::TowerToHyperService;
use tokio::net::TcpListener;
use tokio::sync::Semaphore;
use tokio_util::sync::CancellationToken;

pub use error::AppError;
pub use metrics::Metrics;
pub use rig::{Component, RigDescription, RigInfo, StaticRig};
pub use routes::app;

use crate::capture::Scheduler;

/// Limits and policies of the HTTP layer.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct HttpOptions {
    /// Bearer token for every mutating request; none means no authentication.
    pub token: Option<String>,
    /// Reads need the token too (see `middleware::auth`); only with a token.
    pub protect_reads: bool,
    /// Largest body of any request but uploads.
    pub max_request_bytes: u64,
    /// Largest body of `POST /v1/reconstructions`.
    pub max_upload_bytes: u64,
    /// Longest a request may take to be answered (the body of a streamed answer, such as
    /// events or an archive, is not counted); answered `408` with code `timeout`.
    pub request_timeout: Duration,
    /// How often an idle event stream gets a keep-alive comment.
    pub keep_alive: Duration,
    /// Answer only requests whose `Host` is a loopback name (`localhost`, `127.0.0.1`,
    /// `[::1]`, any port): set when listening on loopback, so that a page whose domain was
    /// re-pointed at 127.0.0.1 (DNS rebinding) cannot read the API.
    pub loopback_hosts_only: bool,
    /// Most connections served at once; further clients wait in the listen backlog until
    /// one closes, so a flood of sockets cannot exhaust the process's file descriptors.
    pub max_connections: usize,
    /// Longest a client may take to send a request's line and headers before the
    /// connection is closed (a client that dribbles bytes would otherwise hold it forever).
    pub header_read_timeout: Duration,
    /// Archives (`archive.tar`) streamed at once; one more is answered `429 busy`. Each
    /// holds every file of its capture open while it streams (one consistent state), so
    /// this and [`HttpOptions::max_archive_files`] bound the file descriptors archives take.
    pub max_archives: usize,
    /// Files all archives together hold open at once; an archive that would take more is
    /// answered `429 busy`. The default, 1024, is half the unit's `LimitNOFILE` (2048): eight
    /// archives of 260-file captures would otherwise take them all.
    pub max_archive_files: usize,
}

impl Default for HttpOptions {
    fn default() -> Self {
        HttpOptions {
            token: None,
            protect_reads: false,
            max_request_bytes: 1 << 20,
            max_upload_bytes: 256 << 20,
            request_timeout: Duration::from_secs(300),
            keep_alive: Duration::from_secs(15),
            loopback_hosts_only: false,
            max_connections: 512,
            header_read_timeout: Duration::from_secs(15),
            max_archives: 8,
            max_archive_files: 1024,
        }
    }
}

/// What every handler sees. Cheap to clone.
#[derive(Clone)]
pub struct AppState {
    inner: Arc<Inner>,
}

struct Inner {
    scheduler: Scheduler,
    rig: Arc<dyn RigInfo>,
    options: HttpOptions,
    metrics: Arc<Metrics>,
    stopping: CancellationToken,
    archives: Arc<tokio::sync::Semaphore>,
    archive_files: Arc<tokio::sync::Semaphore>,
}

impl std::fmt::Debug for AppState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AppState")
            .field("scheduler", &self.inner.scheduler)
            .field("options", &self.inner.options)
            .finish()
    }
}

impl AppState {
    /// State over `scheduler` (and its store and solvers) and the rig's description. Starts
    /// the task that follows the scheduler's events for the metrics, so call it inside a
    /// Tokio runtime.
    pub fn new(scheduler: Scheduler, rig: Arc<dyn RigInfo>, options: HttpOptions) -> AppState {
        let stopping = CancellationToken::new();
        let metrics = Arc::new(Metrics::new());
        metrics::follow(metrics.clone(), &scheduler, stopping.clone());
        AppState {
            inner: Arc::new(Inner {
                scheduler,
                rig,
                archives: Arc::new(tokio::sync::Semaphore::new(options.max_archives.max(1))),
                archive_files: Arc::new(tokio::sync::Semaphore::new(
                    options.max_archive_files.max(1),
                )),
                options,
                metrics,
                stopping,
            }),
        }
    }

    /// The scheduler.
    pub fn scheduler(&self) -> &Scheduler {
        &self.inner.scheduler
    }

    /// The rig's description and readiness.
    pub fn rig(&self) -> &Arc<dyn RigInfo> {
        &self.inner.rig
    }

    /// The options.
    pub fn options(&self) -> &HttpOptions {
        &self.inner.options
    }

    /// A place for one more streaming archive ([`HttpOptions::max_archives`]), held by its
    /// body until the stream ends.
    pub(crate) fn archive_slot(&self) -> Option<tokio::sync::OwnedSemaphorePermit> {
        self.inner.archives.clone().try_acquire_owned().ok()
    }

    /// Room for `files` more open files in archives ([`HttpOptions::max_archive_files`]),
    /// held by the archive's body until the stream ends. An archive with more files than
    /// the whole budget takes all of it rather than never streaming.
    pub(crate) fn archive_files(&self, files: usize) -> Option<tokio::sync::OwnedSemaphorePermit> {
        let n = files.clamp(1, self.inner.options.max_archive_files.max(1));
        let n = u32::try_from(n).unwrap_or(u32::MAX);
        self.inner
            .archive_files
            .clone()
            .try_acquire_many_owned(n)
            .ok()
    }

    /// The metrics.
    pub fn metrics(&self) -> &Arc<Metrics> {
        &self.inner.metrics
    }

    /// Fires when the server starts to stop: event streams end, `/readyz` says no.
    pub fn stopping(&self) -> &CancellationToken {
        &self.inner.stopping
    }
}

/// Serves the API on `listener` until `shutdown` completes; then stops accepting, ends the
/// event streams, and returns once the requests in flight are answered (each is bounded
/// by [`HttpOptions::request_timeout`]).
///
/// HTTP/1.1 through hyper, with what `axum::serve` leaves out: at most
/// [`HttpOptions::max_connections`] connections at once and a
/// [`HttpOptions::header_read_timeout`] on every request's head.
pub async fn run(
    listener: TcpListener,
    state: AppState,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    if let Ok(addr) = listener.local_addr() {
        tracing::info!(%addr, "HTTP API listening");
    }
    let opts = state.options().clone();
    let stopping = state.stopping().clone();
    let router = app(state);
    let graceful = GracefulShutdown::new();
    let slots = Arc::new(Semaphore::new(opts.max_connections.max(1)));
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        let slot = tokio::select! {
            s = slots.clone().acquire_owned() => s.expect("the semaphore is never closed"),
            () = &mut shutdown => break,
        };
        let (stream, remote) = tokio::select! {
            r = listener.accept() => match r {
                Ok(c) => c,
                Err(e) => {
                    // Out of descriptors and the like: wait rather than spin.
                    tracing::warn!(error = %e, "accepting an HTTP connection failed");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        let _ = stream.set_nodelay(true);
        let conn = hyper::server::conn::http1::Builder::new()
            .timer(TokioTimer::new())
            .header_read_timeout(opts.header_read_timeout)
            .serve_connection(
                TokioIo::new(stream),
                TowerToHyperService::new(router.clone()),
            );
        let conn = graceful.watch(conn);
        tokio::spawn(async move {
            if let Err(e) = conn.await {
                tracing::debug!(%remote, error = %e, "HTTP connection ended");
            }
            drop(slot);
        });
    }
    drop(listener);
    stopping.cancel();
    graceful.shutdown().await;
    Ok(())
}
