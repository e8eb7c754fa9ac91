//! `POST /v1/reconstructions` bodies: multipart uploads of a stack (frames, light files,
//! masks) through the daemon's router, over the fake rig and solver. Every body is answered
//! 2xx or 4xx with a JSON error, never 5xx and never a panic.
#![no_main]

use std::sync::{Arc, LazyLock};

use axum::body::Body;
use axum::http::{Request, header};
use libfuzzer_sys::fuzz_target;
use rigd::capture::fake::{FakeReconstructor, FakeSequencer};
use rigd::capture::{Scheduler, SchedulerOptions};
use rigd::http::{AppState, HttpOptions, StaticRig, app};
use rigd::store::Store;
use tower::ServiceExt as _;

/// The seeds' boundary; the body is the fuzzer's.
const BOUNDARY: &str = "rigdfuzz";

struct Daemon {
    rt: tokio::runtime::Runtime,
    router: axum::Router,
    _data: tempfile::TempDir,
}

static DAEMON: LazyLock<Daemon> = LazyLock::new(|| {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let data = tempfile::tempdir().unwrap();
    let router = rt.block_on(async {
        let (store, _) = Store::open(data.path()).unwrap();
        let sched = Scheduler::start(
            Arc::new(store),
            Arc::new(FakeSequencer::new()),
            Arc::new(FakeReconstructor::new()),
            SchedulerOptions::default(),
        );
        app(AppState::new(
            sched,
            StaticRig::fake(),
            HttpOptions::default(),
        ))
    });
    Daemon {
        rt,
        router,
        _data: data,
    }
});

fuzz_target!(|data: &[u8]| {
    let d = &*DAEMON;
    // npy: the normal map is answered, not kept, so the data directory does not grow.
    let req = Request::post("/v1/reconstructions?format=npy")
        .header(
            header::CONTENT_TYPE,
            format!("multipart/form-data; boundary={BOUNDARY}"),
        )
        .body(Body::from(data.to_vec()))
        .unwrap();
    let r = d.rt.block_on(d.router.clone().oneshot(req)).unwrap();
    assert!(!r.status().is_server_error(), "{}", r.status());
});
