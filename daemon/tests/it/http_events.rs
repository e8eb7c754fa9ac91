//! `GET /v1/events`: server-sent events from the scheduler, filtered by capture, a
//! `lagged` event for a subscriber that fell behind, and the end of the stream on shutdown.

use crate::http_support;

use std::time::Duration;

use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use http_body_util::BodyExt;
use http_support::{Api, fakes};
use rigd::capture::SchedulerOptions;
use rigd::http::HttpOptions;
use serde_json::Value;
use tower::ServiceExt;

/// Reads SSE events (name, JSON data) from a body until `stop` says so or it ends.
async fn read_events(
    body: &mut Body,
    mut stop: impl FnMut(&str, &Value) -> bool,
) -> Vec<(String, Value)> {
    let mut buf = String::new();
    let mut out = Vec::new();
    loop {
        let frame = tokio::time::timeout(Duration::from_secs(10), body.frame())
            .await
            .expect("an event within 10 s");
        let Some(frame) = frame else { return out };
        let Ok(data) = frame.unwrap().into_data() else {
            continue;
        };
        buf.push_str(std::str::from_utf8(&data).unwrap());
        while let Some(end) = buf.find("\n\n") {
            let block: String = buf.drain(..end + 2).collect();
            let (mut name, mut data) = (String::new(), String::new());
            for line in block.lines() {
                if let Some(n) = line.strip_prefix("event: ") {
                    name = n.to_owned();
                } else if let Some(d) = line.strip_prefix("data: ") {
                    data.push_str(d);
                }
            }
            if name.is_empty() {
                continue; // a keep-alive comment
            }
            let v: Value = serde_json::from_str(&data).unwrap();
            let done = stop(&name, &v);
            out.push((name, v));
            if done {
                return out;
            }
        }
    }
}

#[tokio::test]
async fn events_follow_a_capture_to_done() {
    let api = Api::new().await;
    let other = api.capture(r#"{"reconstruct":false}"#).await;
    api.finished(&other).await;
    let id = {
        // Subscribe first, then capture: the stream has every event of it.
        let resp = api
            .router()
            .oneshot(Request::get("/v1/events").body(Body::empty()).unwrap())
            .await
            .unwrap();
        assert_eq!(resp.status(), StatusCode::OK);
        assert_eq!(resp.headers()[header::CONTENT_TYPE], "text/event-stream");
        let mut body = resp.into_body();
        let id = api.capture(r#"{"lights":[2,0,1]}"#).await.to_string();
        let want = id.clone();
        let evs = read_events(&mut body, |n, v| {
            n == "state" && v["state"] == "done" && v["id"] == want.as_str()
        })
        .await;
        let states: Vec<&str> = evs
            .iter()
            .filter(|(n, _)| n == "state")
            .map(|(_, v)| v["state"].as_str().unwrap())
            .collect();
        assert_eq!(
            states,
            ["queued", "capturing", "captured", "reconstructing", "done"]
        );
        let frames: Vec<(u64, Option<u64>)> = evs
            .iter()
            .filter(|(n, _)| n == "frame")
            .map(|(_, v)| (v["index"].as_u64().unwrap(), v["led"].as_u64()))
            .collect();
        assert_eq!(
            frames,
            [(0, None), (1, Some(2)), (2, Some(0)), (3, Some(1))]
        );
        for (n, v) in &evs {
            assert_eq!(v["type"], n.as_str());
            assert_eq!(v["id"], id.as_str());
        }
        id
    };
    // A filtered stream sees only its capture, deletions included.
    let resp = api
        .router()
        .oneshot(
            Request::get(format!("/v1/events?capture={id}"))
                .body(Body::empty())
                .unwrap(),
        )
        .await
        .unwrap();
    let mut body = resp.into_body();
    let noise = api.capture(r#"{"reconstruct":false}"#).await;
    api.finished(&noise).await;
    assert_eq!(
        api.delete(&format!("/v1/captures/{id}")).await.status,
        StatusCode::NO_CONTENT
    );
    let evs = read_events(&mut body, |n, _| n == "deleted").await;
    assert_eq!(evs.len(), 1, "{evs:?}");
    assert_eq!(evs[0].1, serde_json::json!({"type": "deleted", "id": id}));
    let r = api.get("/v1/events?capture=../x").await;
    assert_eq!(r.code(), "invalid_id");
}

#[tokio::test]
async fn a_subscriber_that_falls_behind_is_told_it_missed_events() {
    let (s, r) = fakes();
    let opts = SchedulerOptions {
        event_capacity: 16,
        ..Default::default()
    };
    let api = Api::with(s, r, opts, HttpOptions::default()).await;
    let resp = api
        .router()
        .oneshot(Request::get("/v1/events").body(Body::empty()).unwrap())
        .await
        .unwrap();
    let mut body = resp.into_body();
    // Three captures of 8 LEDs: 14 events each, far past 16, before the stream is read.
    for _ in 0..3 {
        let id = api.capture("{}").await;
        api.finished(&id).await;
    }
    let evs = read_events(&mut body, |_, _| true).await;
    assert_eq!(evs[0].0, "lagged");
    assert!(evs[0].1["missed"].as_u64().unwrap() >= 42 - 16, "{evs:?}");
    // After the gap the stream goes on with the events still buffered.
    let more = read_events(&mut body, |n, v| n == "state" && v["state"] == "done").await;
    assert!(!more.is_empty());
}

#[tokio::test]
async fn the_stream_ends_when_the_daemon_stops() {
    let api = Api::new().await;
    let resp = api
        .router()
        .oneshot(Request::get("/v1/events").body(Body::empty()).unwrap())
        .await
        .unwrap();
    let mut body = resp.into_body();
    api.state.stopping().cancel();
    let evs = read_events(&mut body, |_, _| false).await;
    assert!(evs.is_empty());
}

#[tokio::test(start_paused = true)]
async fn an_idle_stream_gets_keep_alives() {
    let (s, r) = fakes();
    let opts = HttpOptions {
        keep_alive: Duration::from_secs(15),
        ..Default::default()
    };
    let api = Api::with(s, r, SchedulerOptions::default(), opts).await;
    let resp = api
        .router()
        .oneshot(Request::get("/v1/events").body(Body::empty()).unwrap())
        .await
        .unwrap();
    let mut body = resp.into_body();
    let t = tokio::time::Instant::now();
    let frame = body.frame().await.unwrap().unwrap();
    let text = String::from_utf8(frame.into_data().unwrap().to_vec()).unwrap();
    assert!(text.starts_with(':'), "{text:?}");
    assert!(t.elapsed() >= Duration::from_secs(15));
}
