//! `rigd serve`, wired together: the store, the backends, the scheduler, the HTTP API and
//! the robot line server, and an orderly stop.
//!
//! ```text
//! Server::bind(config)   open the data directory (locked; reconciled), build the backends,
//!                        bind the HTTP and robot listeners
//! Server::run(shutdown)  start the scheduler and both servers; when `shutdown` completes:
//!                        stop accepting, end event streams, drain requests (bounded),
//!                        scheduler.shutdown() (the running capture is stopped, so every
//!                        LED goes off; reconstructions under way finish, bounded), then
//!                        the backends' own shutdown (LED controller: all off, link closed)
//! ```
//!
//! # Layout
//! - this file: [`Server`], [`ServeOptions`].
//! - [`backends`](mod@backends): [`Backends`], the one place that chooses hardware from the configuration.
//! - `open`: opening the LED controller and the camera it names (each behind its feature).
//! - `live_rig`: what `/v1/rig` says of the running rig.
//! - [`solvers`]: [`solvers::SolverSet`], the CNN and the classical solvers behind the scheduler.
//! - [`sim`]: the simulated rig (controller behind its pty, simulated camera).
//! - [`inputs`]: the robot's digital input on the LED controller starts captures.

pub mod backends;
pub mod inputs;
mod live_rig;
mod open;
pub mod sim;
pub mod solvers;

use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context as _;
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;

pub use backends::{Backends, backends};

use crate::capture::{Scheduler, SchedulerOptions};
use crate::config::Config;
use crate::http::{self, AppState, HttpOptions};
use crate::robot;
use crate::store::{Reconciliation, Store};

/// How long the stop may take, step by step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ServeOptions {
    /// Longest the HTTP server waits for requests in flight before it drops them.
    pub drain: Duration,
    /// Longest the scheduler waits for reconstructions under way.
    pub finish: Duration,
}

impl Default for ServeOptions {
    fn default() -> Self {
        ServeOptions {
            drain: Duration::from_secs(10),
            finish: Duration::from_secs(60),
        }
    }
}

/// A daemon with its data directory open and its listeners bound, not yet serving.
pub struct Server {
    config: Config,
    store: Arc<Store>,
    backends: Backends,
    http: TcpListener,
    robot: Option<TcpListener>,
    options: ServeOptions,
}

impl std::fmt::Debug for Server {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Server")
            .field("http", &self.http.local_addr().ok())
            .field(
                "robot",
                &self.robot.as_ref().and_then(|r| r.local_addr().ok()),
            )
            .field("data", &self.config.data)
            .finish()
    }
}

/// Logs what reconciling the data directory found.
fn log_reconciliation(r: &Reconciliation) {
    if r.is_clean() {
        tracing::info!("data directory consistent");
        return;
    }
    tracing::warn!(
        temporary_removed = r.temporary_removed,
        interrupted = r.interrupted.len(),
        completed = r.completed.len(),
        reindexed = r.reindexed.len(),
        missing = r.missing.len(),
        skipped = r.skipped.len(),
        quarantined = r.quarantined.len(),
        "data directory reconciled after an unclean stop"
    );
    for q in &r.quarantined {
        tracing::warn!(what = %q.what, reason = %q.reason, "set aside; rigd starts without it");
    }
    for id in &r.interrupted {
        tracing::warn!(%id, "capture was cut off by the last stop; marked failed (interrupted)");
    }
    for p in &r.skipped {
        tracing::warn!(path = %p.display(), "not a capture folder; left alone");
    }
}

impl Server {
    /// Opens the store, builds the backends that `config` names and binds the listeners.
    pub async fn bind(config: Config) -> anyhow::Result<Server> {
        let b = backends(&config).await?;
        Server::bind_with(config, b).await
    }

    /// As [`Server::bind`], with backends built elsewhere (tests, other front ends).
    pub async fn bind_with(config: Config, backends: Backends) -> anyhow::Result<Server> {
        for w in config.warnings() {
            tracing::warn!("{w}");
        }
        for w in &backends.warnings {
            tracing::warn!("{w}");
        }
        let data = config.data.clone();
        let (store, report) = tokio::task::spawn_blocking(move || Store::open(data))
            .await
            .context("opening the data directory")?
            .with_context(|| format!("opening the data directory {}", config.data.display()))?;
        tracing::info!(data = %config.data.display(), "data directory open");
        log_reconciliation(&report);
        let http = TcpListener::bind(config.listen)
            .await
            .with_context(|| format!("binding the HTTP address {}", config.listen))?;
        let robot = match config.robot_listen {
            Some(a) => Some(
                TcpListener::bind(a)
                    .await
                    .with_context(|| format!("binding the robot address {a}"))?,
            ),
            None => None,
        };
        Ok(Server {
            config,
            store: Arc::new(store),
            backends,
            http,
            robot,
            options: ServeOptions::default(),
        })
    }

    /// Changes the stop's time limits.
    pub fn with_options(mut self, options: ServeOptions) -> Server {
        self.options = options;
        self
    }

    /// The HTTP address (with the port the system chose for port 0).
    pub fn http_addr(&self) -> SocketAddr {
        self.http
            .local_addr()
            .expect("a bound listener has an address")
    }

    /// The robot address, if the robot server is on.
    pub fn robot_addr(&self) -> Option<SocketAddr> {
        self.robot.as_ref().and_then(|r| r.local_addr().ok())
    }

    /// Serves until `shutdown` completes, then stops in order (see the module docs).
    pub async fn run(self, shutdown: impl Future<Output = ()> + Send) -> anyhow::Result<()> {
        let Server {
            config,
            store,
            backends,
            http: http_listener,
            robot: robot_listener,
            options,
        } = self;
        let scheduler = Scheduler::start(
            store,
            backends.sequencer.clone(),
            backends.reconstructor.clone(),
            SchedulerOptions {
                queue_size: config.queue_size,
                capture_timeout: config.capture_timeout,
                workers: config.workers,
                inspection: config.inspection.clone(),
                min_free_bytes: config.min_free_bytes,
                upload_slots: config.queue_size,
                ..SchedulerOptions::default()
            },
        );
        let state = AppState::new(
            scheduler.clone(),
            backends.rig.clone(),
            http_options(&config),
        );
        for m in &backends.metrics {
            state.metrics().add_source(m.clone());
        }
        let stop = CancellationToken::new();
        let mut http_task = tokio::spawn(http::run(
            http_listener,
            state,
            stop.clone().cancelled_owned(),
        ));
        let robot_task = robot_listener.map(|l| {
            let s = stop.clone();
            tokio::spawn(robot::run(
                l,
                scheduler.clone(),
                config.robot.options(),
                async move { s.cancelled().await },
            ))
        });
        let robot_addr = robot_task
            .as_ref()
            .and(config.robot_listen)
            .map_or("off".to_owned(), |a| a.to_string());
        let input_task = backends
            .lights
            .clone()
            .map(|l| tokio::spawn(inputs::follow(l, scheduler.clone(), stop.clone())));
        let retention_task = tokio::spawn(crate::capture::retention::run(
            scheduler.clone(),
            config.retention.clone(),
            stop.clone(),
        ));
        tracing::info!(
            http = %config.listen,
            robot = %robot_addr,
            camera = %config.camera,
            lights = %config.lights,
            "rigd serving"
        );
        let mut failed = None;
        tokio::select! {
            _ = shutdown => tracing::info!("stopping"),
            r = &mut http_task => {
                failed = Some(match r {
                    Ok(Ok(())) => anyhow::anyhow!("the HTTP server stopped by itself"),
                    Ok(Err(e)) => anyhow::Error::new(e).context("the HTTP server failed"),
                    Err(e) => anyhow::Error::new(e).context("the HTTP server panicked"),
                });
            }
        }
        stop.cancel();
        if failed.is_none() {
            match tokio::time::timeout(options.drain, &mut http_task).await {
                Ok(Ok(Err(e))) => tracing::error!(error = %e, "HTTP server"),
                Ok(_) => {}
                Err(_) => {
                    tracing::warn!(drain = ?options.drain, "requests still in flight; dropping them");
                    http_task.abort();
                }
            }
        }
        if let Some(t) = robot_task {
            match tokio::time::timeout(options.drain, t).await {
                Ok(Ok(Err(e))) => tracing::error!(error = %e, "robot server"),
                Ok(_) => {}
                Err(_) => tracing::warn!("robot connections still open; dropping them"),
            }
        }
        if let Some(t) = input_task {
            let _ = t.await;
        }
        if tokio::time::timeout(options.drain, retention_task)
            .await
            .is_err()
        {
            tracing::warn!("the retention sweep is still deleting; leaving it");
        }
        if tokio::time::timeout(options.finish, scheduler.shutdown())
            .await
            .is_err()
        {
            tracing::warn!(finish = ?options.finish, "reconstructions still running; leaving them");
        }
        backends.close().await;
        tracing::info!("stopped; every LED is off");
        match failed {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}

/// Completes on SIGINT (Ctrl-C) or SIGTERM.
pub async fn signal() {
    let ctrl_c = async {
        if let Err(e) = tokio::signal::ctrl_c().await {
            tracing::error!(error = %e, "cannot listen for Ctrl-C");
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(e) => {
                tracing::error!(error = %e, "cannot listen for SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => tracing::info!("SIGINT"),
        _ = term => tracing::info!("SIGTERM"),
    }
}

/// The HTTP options the configuration sets; the rest default.
fn http_options(config: &Config) -> HttpOptions {
    HttpOptions {
        token: config.token.clone(),
        protect_reads: config.protect_reads,
        max_request_bytes: config.max_request_bytes,
        max_upload_bytes: config.max_upload_bytes,
        loopback_hosts_only: config.listen.ip().is_loopback(),
        ..HttpOptions::default()
    }
}
