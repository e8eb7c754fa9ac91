//! [`Metrics`] and `GET /metrics` in the Prometheus text format (version 0.0.4).
//!
//! # Format
//! ```text
//! rigd_captures{state="done"} 12                      captures in the catalogue, by state
//! rigd_queue_depth 0                                  captures waiting for the rig
//! rigd_queue_capacity 8
//! rigd_reconstructions_in_progress 1                  captures past frames-in, not finished
//! rigd_storage_free_bytes 52428800000                 free space of the data directory
//! rigd_storage_reserve_bytes 536870912                min_free_bytes
//! rigd_storage_ok 1                                   a capture may start
//! rigd_capture_duration_seconds_bucket{le="0.5"} 3    time the rig took for the frames
//! rigd_reconstruction_duration_seconds_bucket{source="capture",le="1"} 2
//! rigd_http_requests_total{route="/v1/captures/{id}",method="GET",status="200"} 5
//! rigd_events_missed_total 0                          events this follower lagged behind by
//! rigd_remote_up 1                                    with [remote]: the inference server
//! rigd_remote_failures_total{kind="timeout"} 0        (infer::RemoteHealth, a MetricsSource)
//! rigd_remote_request_duration_seconds_bucket{le="0.1"} 40
//! ```

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use axum::extract::State;
use axum::http::header;
use axum::response::IntoResponse;
use tokio::sync::broadcast::error::RecvError;
use tokio_util::sync::CancellationToken;

use super::{AppError, AppState};
use crate::capture::{Event, Scheduler};
pub use crate::prometheus::{Histogram, MetricsSource};
use crate::record::CaptureState;

/// Counters and histograms the daemon keeps; gauges are read when scraped.
#[derive(Debug, Default)]
pub struct Metrics {
    http: Mutex<BTreeMap<(String, String, u16), u64>>,
    capture: Mutex<Histogram>,
    reconstruct: Mutex<BTreeMap<&'static str, Histogram>>,
    events_missed: AtomicU64,
    sources: Mutex<Vec<Arc<dyn MetricsSource>>>,
}

impl Metrics {
    /// No observations yet.
    pub fn new() -> Metrics {
        Metrics::default()
    }

    /// Adds metrics kept elsewhere to every scrape.
    pub fn add_source(&self, source: Arc<dyn MetricsSource>) {
        self.sources.lock().expect("metrics lock").push(source);
    }

    /// Counts an answered request; `route` is the matched route template.
    pub fn http_request(&self, route: &str, method: &str, status: u16) {
        *self
            .http
            .lock()
            .expect("metrics lock")
            .entry((route.to_owned(), method.to_owned(), status))
            .or_default() += 1;
    }

    /// How many requests to `route` with `method` were answered with `status`.
    pub fn http_count(&self, route: &str, method: &str, status: u16) -> u64 {
        self.http
            .lock()
            .expect("metrics lock")
            .get(&(route.to_owned(), method.to_owned(), status))
            .copied()
            .unwrap_or(0)
    }

    /// Records how long the rig took for a capture's frames.
    pub fn capture_took(&self, secs: f64) {
        self.capture.lock().expect("metrics lock").observe(secs);
    }

    /// Records a reconstruction's duration; `source` is `capture` or `upload`.
    pub fn reconstruction_took(&self, source: &'static str, secs: f64) {
        self.reconstruct
            .lock()
            .expect("metrics lock")
            .entry(source)
            .or_default()
            .observe(secs);
    }

    /// The text format, with the gauges given.
    fn render(&self, gauges: &Gauges) -> String {
        let mut out = String::new();
        out.push_str("# HELP rigd_captures Captures in the catalogue, by state.\n");
        out.push_str("# TYPE rigd_captures gauge\n");
        for s in CaptureState::ALL {
            let n = gauges.by_state.get(&s).copied().unwrap_or(0);
            let _ = writeln!(out, "rigd_captures{{state=\"{s}\"}} {n}");
        }
        for (name, help, v) in [
            (
                "rigd_queue_depth",
                "Captures waiting for the rig.",
                gauges.queued,
            ),
            (
                "rigd_queue_capacity",
                "Captures that may wait for the rig.",
                gauges.capacity,
            ),
            (
                "rigd_reconstructions_in_progress",
                "Captures past frames-in that are not finished.",
                gauges.reconstructing,
            ),
        ] {
            let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} gauge\n{name} {v}");
        }
        let s = &gauges.storage;
        for (name, help, v) in [
            (
                "rigd_storage_free_bytes",
                "Bytes free on the data directory's file system.",
                s.free_bytes,
            ),
            (
                "rigd_storage_reserve_bytes",
                "Bytes that must stay free for a capture to start (min_free_bytes).",
                Some(s.reserve_bytes),
            ),
            (
                "rigd_storage_ok",
                "1 when a capture may start (free space above the reserve).",
                Some(u64::from(s.ok)),
            ),
        ] {
            if let Some(v) = v {
                let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} gauge\n{name} {v}");
            }
        }
        out.push_str(
            "# HELP rigd_capture_duration_seconds Time the rig took for a capture's frames.\n",
        );
        out.push_str("# TYPE rigd_capture_duration_seconds histogram\n");
        self.capture.lock().expect("metrics lock").render(
            &mut out,
            "rigd_capture_duration_seconds",
            "",
        );
        out.push_str(
            "# HELP rigd_reconstruction_duration_seconds Time the solver took, by source (capture, upload).\n",
        );
        out.push_str("# TYPE rigd_reconstruction_duration_seconds histogram\n");
        {
            let r = self.reconstruct.lock().expect("metrics lock");
            for source in ["capture", "upload"] {
                let h = r.get(source).cloned().unwrap_or_default();
                h.render(
                    &mut out,
                    "rigd_reconstruction_duration_seconds",
                    &format!("source=\"{source}\""),
                );
            }
        }
        out.push_str("# HELP rigd_http_requests_total HTTP requests answered, by route, method and status.\n");
        out.push_str("# TYPE rigd_http_requests_total counter\n");
        for ((route, method, status), n) in self.http.lock().expect("metrics lock").iter() {
            let _ = writeln!(
                out,
                "rigd_http_requests_total{{route=\"{}\",method=\"{method}\",status=\"{status}\"}} {n}",
                escape(route)
            );
        }
        out.push_str(
            "# HELP rigd_events_missed_total Scheduler events the metrics follower missed.\n",
        );
        out.push_str("# TYPE rigd_events_missed_total counter\n");
        let _ = writeln!(
            out,
            "rigd_events_missed_total {}",
            self.events_missed.load(Ordering::Relaxed)
        );
        for source in self.sources.lock().expect("metrics lock").iter() {
            source.render(&mut out);
        }
        out
    }
}

fn escape(label: &str) -> String {
    label
        .replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

struct Gauges {
    by_state: std::collections::HashMap<CaptureState, u64>,
    queued: usize,
    capacity: usize,
    reconstructing: usize,
    storage: crate::capture::StorageStatus,
}

/// Follows the scheduler's events and records capture and reconstruction durations
/// (read from the catalogue, where the scheduler saved them before announcing).
pub(super) fn follow(metrics: Arc<Metrics>, scheduler: &Scheduler, stop: CancellationToken) {
    let mut events = scheduler.subscribe();
    let store = scheduler.store().clone();
    tokio::spawn(async move {
        loop {
            let ev = tokio::select! {
                e = events.recv() => e,
                _ = stop.cancelled() => return,
            };
            let (id, state) = match ev {
                Ok(Event::State { id, state, .. })
                    if matches!(state, CaptureState::Captured | CaptureState::Done) =>
                {
                    (id, state)
                }
                Ok(_) => continue,
                Err(RecvError::Lagged(n)) => {
                    metrics.events_missed.fetch_add(n, Ordering::Relaxed);
                    continue;
                }
                Err(RecvError::Closed) => return,
            };
            let store = store.clone();
            let Ok(Ok(meta)) = tokio::task::spawn_blocking(move || store.get(&id)).await else {
                continue;
            };
            let t = &meta.timings;
            match (state, t.capture_ms, t.reconstruct_ms) {
                (CaptureState::Captured, Some(ms), _) => metrics.capture_took(ms as f64 / 1e3),
                (CaptureState::Done, _, Some(ms)) => {
                    metrics.reconstruction_took("capture", ms as f64 / 1e3)
                }
                _ => {}
            }
        }
    });
}

/// `GET /metrics`.
pub(super) async fn metrics(State(st): State<AppState>) -> Result<impl IntoResponse, AppError> {
    let store = st.scheduler().store().clone();
    let counts = super::error::blocking(move || Ok(store.count_by_state()?)).await?;
    let status = st.scheduler().status();
    let gauges = Gauges {
        by_state: counts.into_iter().collect(),
        queued: status.queued,
        capacity: status.queue_size,
        reconstructing: status.reconstructing,
        storage: st.scheduler().storage(),
    };
    Ok((
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        st.metrics().render(&gauges),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histograms_are_cumulative() {
        let mut h = Histogram::default();
        h.observe(0.3);
        h.observe(7.0);
        let mut s = String::new();
        h.render(&mut s, "x", "a=\"b\"");
        assert!(s.contains("x_bucket{a=\"b\",le=\"0.25\"} 0\n"), "{s}");
        assert!(s.contains("x_bucket{a=\"b\",le=\"0.5\"} 1\n"), "{s}");
        assert!(s.contains("x_bucket{a=\"b\",le=\"10\"} 2\n"), "{s}");
        assert!(s.contains("x_bucket{a=\"b\",le=\"+Inf\"} 2\n"), "{s}");
        assert!(s.contains("x_sum{a=\"b\"} 7.3\n"), "{s}");
        assert!(s.contains("x_count{a=\"b\"} 2\n"), "{s}");
    }
}
