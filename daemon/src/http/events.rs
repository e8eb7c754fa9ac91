//! `GET /v1/events[?capture=<id>]`: the scheduler's events as server-sent events.
//!
//! # Format
//! ```text
//! event: state
//! data: {"type":"state","id":"20261214-101530-3fa9c2d1","state":"capturing","at":"..."}
//!
//! event: frame
//! data: {"type":"frame","id":"20261214-101530-3fa9c2d1","index":3,"total":17,"led":2}
//!
//! event: lagged
//! data: {"type":"lagged","missed":12}
//! ```
//! The event name is the JSON's `type`: `state`, `frame`, `deleted`, and `lagged` when this
//! subscriber fell so far behind that it missed `missed` events (re-read the captures it
//! follows). A comment line every `keep_alive` keeps proxies from closing an idle stream.
//! The stream ends when the daemon stops.

use std::convert::Infallible;

use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use futures_util::Stream;
use futures_util::stream;
use serde::Deserialize;
use serde_json::json;
use tokio::sync::broadcast::error::RecvError;

use super::{AppError, AppState};
use crate::capture::Event;
use crate::store::CaptureId;

/// The query of `GET /v1/events`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct EventParams {
    /// Only events of this capture.
    capture: Option<String>,
}

fn to_sse(e: &Event) -> SseEvent {
    let name = match e {
        Event::State { .. } => "state",
        Event::Frame { .. } => "frame",
        Event::Deleted { .. } => "deleted",
    };
    SseEvent::default()
        .event(name)
        .json_data(e)
        .unwrap_or_else(|_| SseEvent::default().comment("unserialisable event"))
}

/// `GET /v1/events`.
pub(super) async fn events(
    State(st): State<AppState>,
    params: Result<Query<EventParams>, QueryRejection>,
) -> Result<Sse<impl Stream<Item = Result<SseEvent, Infallible>>>, AppError> {
    let Query(params) = params?;
    let only = params
        .capture
        .as_deref()
        .map(CaptureId::parse)
        .transpose()?;
    let rx = st.scheduler().subscribe();
    let stop = st.stopping().clone();
    let stream = stream::unfold((rx, stop, only), |(mut rx, stop, only)| async move {
        loop {
            let got = tokio::select! {
                r = rx.recv() => r,
                _ = stop.cancelled() => return None,
            };
            let ev = match got {
                Ok(e) if only.as_ref().is_none_or(|id| e.id() == id) => to_sse(&e),
                Ok(_) => continue,
                Err(RecvError::Lagged(n)) => SseEvent::default()
                    .event("lagged")
                    .data(json!({ "type": "lagged", "missed": n }).to_string()),
                Err(RecvError::Closed) => return None,
            };
            return Some((Ok(ev), (rx, stop, only)));
        }
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(st.options().keep_alive)))
}
