//! Shared by the `http_*` tests: the API over the capture fakes, called in-process with
//! `oneshot`, and small helpers for requests and answers.
#![allow(dead_code)]

pub mod upload;

use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use axum::body::{Body, Bytes};
use axum::http::{HeaderMap, Method, Request, StatusCode, header};
use http_body_util::BodyExt;
use rigd::capture::fake::{FakeReconstructor, FakeSequencer};
use rigd::capture::{Event, Reconstructor, Scheduler, SchedulerOptions};
use rigd::http::{AppState, HttpOptions, StaticRig, app};
use rigd::record::CaptureState;
use rigd::store::{CaptureId, CaptureMeta, Store};
use serde_json::Value;
use tower::ServiceExt;

/// The API over fakes, and what a test needs to look behind it.
pub struct Api {
    pub state: AppState,
    pub sched: Scheduler,
    pub rig: Arc<StaticRig>,
    pub dir: tempfile::TempDir,
}

/// An answer, read whole.
#[derive(Debug)]
pub struct Resp {
    pub status: StatusCode,
    pub headers: HeaderMap,
    pub body: Bytes,
}

impl Resp {
    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("not JSON ({e}): {:?}", String::from_utf8_lossy(&self.body)))
    }

    /// The stable code of an error answer, checking the error body's shape.
    pub fn code(&self) -> String {
        assert_eq!(
            self.headers.get(header::CONTENT_TYPE).map(|v| v.as_bytes()),
            Some(&b"application/json"[..]),
            "error answers are JSON: {self:?}"
        );
        let v = self.json();
        let e = &v["error"];
        assert!(
            e["message"].as_str().is_some_and(|m| !m.is_empty()),
            "error body without a message: {v}"
        );
        e["code"].as_str().expect("error.code").to_owned()
    }

    pub fn header(&self, name: header::HeaderName) -> Option<String> {
        self.headers
            .get(name)
            .map(|v| v.to_str().unwrap().to_owned())
    }
}

pub fn fakes() -> (FakeSequencer, FakeReconstructor) {
    (
        FakeSequencer::new().with_frame_time(Duration::from_millis(1)),
        FakeReconstructor::new(),
    )
}

impl Api {
    pub async fn new() -> Api {
        let (s, r) = fakes();
        Api::with(s, r, SchedulerOptions::default(), HttpOptions::default()).await
    }

    pub async fn with(
        seq: FakeSequencer,
        rec: FakeReconstructor,
        sopts: SchedulerOptions,
        hopts: HttpOptions,
    ) -> Api {
        Api::with_reconstructor(seq, Arc::new(rec), sopts, hopts).await
    }

    /// The API over the fake rig and any solver (the daemon's own `SolverSet`, say).
    pub async fn with_reconstructor(
        seq: FakeSequencer,
        rec: Arc<dyn Reconstructor>,
        sopts: SchedulerOptions,
        hopts: HttpOptions,
    ) -> Api {
        let dir = tempfile::tempdir().unwrap();
        let (store, _) = Store::open(dir.path()).unwrap();
        let sched = Scheduler::start(Arc::new(store), Arc::new(seq), rec, sopts);
        let rig = StaticRig::fake();
        let state = AppState::new(sched.clone(), rig.clone(), hopts);
        Api {
            state,
            sched,
            rig,
            dir,
        }
    }

    pub fn router(&self) -> Router {
        app(self.state.clone())
    }

    pub async fn call(&self, req: Request<Body>) -> Resp {
        let resp = self.router().oneshot(req).await.unwrap();
        let (parts, body) = resp.into_parts();
        let body = body.collect().await.expect("body").to_bytes();
        Resp {
            status: parts.status,
            headers: parts.headers,
            body,
        }
    }

    pub async fn get(&self, uri: &str) -> Resp {
        self.call(Request::get(uri).body(Body::empty()).unwrap())
            .await
    }

    pub async fn delete(&self, uri: &str) -> Resp {
        self.call(Request::delete(uri).body(Body::empty()).unwrap())
            .await
    }

    pub async fn post_json(&self, uri: &str, body: &str) -> Resp {
        self.call(
            Request::post(uri)
                .header(header::CONTENT_TYPE, "application/json")
                .body(Body::from(body.to_owned()))
                .unwrap(),
        )
        .await
    }

    /// POST /v1/captures and the new id.
    pub async fn capture(&self, body: &str) -> CaptureId {
        let r = self.post_json("/v1/captures", body).await;
        assert_eq!(r.status, StatusCode::ACCEPTED, "{:?}", r);
        CaptureId::parse(r.json()["id"].as_str().unwrap()).unwrap()
    }

    /// Waits for capture `id` to finish and returns it from the catalogue.
    pub async fn finished(&self, id: &CaptureId) -> CaptureMeta {
        if let Some(mut rx) = self.sched.watch(id) {
            let _ = rx.wait_for(|p| p.state.is_final()).await;
        }
        self.sched.store().get(id).unwrap()
    }

    /// Waits until some capture is in `state` (from the event stream).
    pub async fn wait_state(
        events: &mut tokio::sync::broadcast::Receiver<Event>,
        want: CaptureState,
    ) {
        loop {
            if let Ok(Event::State { state, .. }) = events.recv().await
                && state == want
            {
                return;
            }
        }
    }
}

pub fn request(method: Method, uri: &str) -> axum::http::request::Builder {
    Request::builder().method(method).uri(uri)
}

/// Reads a float32 H x W x 3 `.npy` from memory.
pub fn npy(bytes: &[u8]) -> ndarray::Array3<f32> {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("n.npy");
    std::fs::write(&p, bytes).unwrap();
    rig_diligent::npy::read_normals(&p).unwrap()
}
