//! `POST /v1/reconstructions`: uploads of the fake sphere in each answer format, and
//! malformed or cut-off uploads, which get a clear 4xx and leave nothing behind.

use std::sync::Arc;

use crate::http_support;

use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use http_support::upload::Upload;
use http_support::{Api, Resp, npy};
use rig_diligent::ErrorStats;
use rigd::capture::SchedulerOptions;
use rigd::capture::fake::FakeReconstructor;
use rigd::http::HttpOptions;

async fn upload(api: &Api, u: &Upload, query: &str, accept: Option<&str>) -> Resp {
    let (body, ct) = u.build();
    let mut b =
        Request::post(format!("/v1/reconstructions{query}")).header(header::CONTENT_TYPE, ct);
    if let Some(a) = accept {
        b = b.header(header::ACCEPT, a);
    }
    api.call(b.body(Body::from(body)).unwrap()).await
}

/// Nothing was kept: no capture, no file under the data directory.
fn nothing_kept(api: &Api) {
    assert!(
        api.sched
            .store()
            .list(&Default::default())
            .unwrap()
            .items
            .is_empty()
    );
    let captures = std::fs::read_dir(api.dir.path().join("captures"))
        .unwrap()
        .count();
    let tmp = std::fs::read_dir(api.dir.path().join("tmp"))
        .unwrap()
        .count();
    assert_eq!((captures, tmp), (0, 0));
}

#[tokio::test]
async fn an_uploaded_stack_comes_back_as_a_normal_map() {
    let api = Api::new().await;
    let u = Upload::sphere(6);
    let r = upload(&api, &u, "", None).await;
    assert_eq!(r.status, StatusCode::OK, "{r:?}");
    assert_eq!(r.header(header::CONTENT_TYPE).unwrap(), "application/x-npy");
    let n = npy(&r.body);
    let e = ErrorStats::compare(&n, &u.ground_truth, &u.mask).unwrap();
    assert!(e.mean_deg < 0.5, "{e:?}");
    // The fake's `robust` (flat normals) is wrong on a sphere: the choice of solver is honoured.
    let r = upload(
        &api,
        &u.clone_with_text("solver", "robust"),
        "",
        Some("application/x-npy"),
    )
    .await;
    let flat = ErrorStats::compare(&npy(&r.body), &u.ground_truth, &u.mask).unwrap();
    assert!(flat.mean_deg > 10.0, "{flat:?}");
    let r = upload(&api, &u, "?solver=robust", None).await;
    let q = ErrorStats::compare(&npy(&r.body), &u.ground_truth, &u.mask).unwrap();
    assert_eq!(q.mean_deg, flat.mean_deg);
    // A PNG view by Accept or by query.
    for (query, accept) in [("", Some("image/png")), ("?format=png", None)] {
        let r = upload(&api, &u, query, accept).await;
        assert_eq!(r.status, StatusCode::OK);
        assert_eq!(r.header(header::CONTENT_TYPE).unwrap(), "image/png");
        let img = rig_diligent::png::decode_frame(&r.body, "normal.png".as_ref()).unwrap();
        assert_eq!(img.dim(), (24, 24, 3));
    }
    nothing_kept(&api);
    let r = upload(&api, &u, "", Some("text/html")).await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::NOT_ACCEPTABLE, "not_acceptable")
    );
}

#[tokio::test]
async fn format_json_keeps_the_upload_as_a_capture() {
    let api = Api::new().await;
    let u = Upload::sphere(5).text("tag", "bench-upload");
    let r = upload(&api, &u, "?format=json", None).await;
    assert_eq!(r.status, StatusCode::CREATED, "{r:?}");
    let v = r.json();
    let id = v["id"].as_str().unwrap().to_owned();
    assert_eq!(
        r.header(header::LOCATION).unwrap(),
        format!("/v1/captures/{id}")
    );
    assert_eq!(v["state"], "done");
    assert_eq!(v["trigger"]["kind"], "upload");
    assert_eq!(v["tag"], "bench-upload");
    let n = api.get(v["links"]["normal_npy"].as_str().unwrap()).await;
    let e = ErrorStats::compare(&npy(&n.body), &u.ground_truth, &u.mask).unwrap();
    assert!(e.mean_deg < 0.5);
    let f = api.get(&format!("/v1/captures/{id}/frames/5.png")).await;
    assert_eq!(f.status, StatusCode::OK);
    // Listed like any capture; no ground truth for an upload.
    let list = api.get("/v1/captures?tag=bench-upload").await.json();
    assert_eq!(list["items"][0]["id"], id);
    let gt = api
        .get(&format!("/v1/captures/{id}/ground-truth/normal.npy"))
        .await;
    assert_eq!(
        (gt.status, gt.code().as_str()),
        (StatusCode::NOT_FOUND, "no_such_file")
    );
}

#[tokio::test]
async fn filenames_txt_orders_the_frames() {
    let api = Api::new().await;
    let mut u = Upload::sphere(4);
    // Upload order 4, 3, 2, 1; filenames.txt restores 1..4, matching the light file.
    let frames: Vec<_> = u.parts.drain(..4).rev().collect();
    u.parts.splice(0..0, frames);
    let unordered = upload(&api, &u, "", None).await;
    let bad = ErrorStats::compare(&npy(&unordered.body), &u.ground_truth, &u.mask).unwrap();
    let u = u.clone_with_file("filenames.txt", "001.png\n002.png\n003.png\n004.png\n");
    let r = upload(&api, &u, "", None).await;
    let good = ErrorStats::compare(&npy(&r.body), &u.ground_truth, &u.mask).unwrap();
    assert!(
        good.mean_deg < 0.5 && bad.mean_deg > 5.0,
        "{good:?} {bad:?}"
    );
    let u = u
        .without("filenames.txt")
        .clone_with_file("filenames.txt", "001.png\n002.png\n003.png\n009.png\n");
    let r = upload(&api, &u, "", None).await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::UNPROCESSABLE_ENTITY, "invalid_stack")
    );
    assert!(
        r.json()["error"]["message"]
            .as_str()
            .unwrap()
            .contains("009.png")
    );
}

#[tokio::test]
async fn malformed_uploads_get_a_clear_4xx_and_change_nothing() {
    let api = Api::new().await;
    let cases: Vec<(Upload, StatusCode, &str, &str)> = vec![
        (
            Upload::sphere(4).without("light_directions.txt"),
            StatusCode::BAD_REQUEST,
            "malformed_upload",
            "light_directions.txt",
        ),
        (
            Upload::sphere(4).without("frames"),
            StatusCode::BAD_REQUEST,
            "malformed_upload",
            "no frames",
        ),
        (
            Upload::sphere(4).text("colour", "blue"),
            StatusCode::BAD_REQUEST,
            "malformed_upload",
            "colour",
        ),
        (
            Upload::sphere(4).replace("light_directions.txt", b"0 0 1\n0.5 0 0.8\n"),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_stack",
            "2 light directions",
        ),
        (
            Upload::sphere(4).replace("light_intensities.txt", b"1 1\n"),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_stack",
            "light_intensities.txt:1",
        ),
        (
            Upload::sphere(4).replace("frames", b"\x89PNG\r\n\x1a\nbroken"),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_stack",
            "001.png",
        ),
        (
            Upload::sphere(4).replace("mask.png", &[0u8; 3]),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_stack",
            "mask.png",
        ),
        (
            Upload::sphere(4).text("solver", "magic"),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_request",
            "magic",
        ),
        (
            Upload::sphere(4).text("tag", "no spaces"),
            StatusCode::BAD_REQUEST,
            "malformed_upload",
            "tag",
        ),
        // A frame named as the folder's own mask would overwrite it.
        (
            Upload::sphere(4).rename_frame(1, " mask.png"),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_stack",
            "mask.png is reserved",
        ),
        (
            Upload::sphere(4).rename_frame(0, "Normal.png"),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_stack",
            "reserved",
        ),
        // Sizes come from the headers, before anything is decoded.
        (
            Upload::sphere(4).replace_nth("frames", 2, &grey_png(30, 24)),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_stack",
            "003.png is 30x24, frame 001.png is 24x24",
        ),
        // A decompression bomb: 25 megapixels of black in a few kilobytes.
        (
            Upload::sphere(4).replace_nth("frames", 0, &grey_png(5001, 5000)),
            StatusCode::PAYLOAD_TOO_LARGE,
            "too_large",
            "more than 25000000 pixels",
        ),
        // Each frame allowed, the stack not: 200 frames of 2000 x 2000 decode to 9 GiB.
        (
            bomb_stack(200, 2000),
            StatusCode::PAYLOAD_TOO_LARGE,
            "too_large",
            "decode to 9155 MiB",
        ),
    ];
    for (u, status, code, needle) in cases {
        let r = upload(&api, &u, "?format=json", None).await;
        assert_eq!(
            (r.status, r.code().as_str()),
            (status, code),
            "{needle}: {r:?}"
        );
        let m = r.json()["error"]["message"].as_str().unwrap().to_owned();
        assert!(m.contains(needle), "{needle:?} not in {m:?}");
    }
    // Cut off half way: the client died mid-upload.
    let (body, ct) = Upload::sphere(4).build();
    let half = body[..body.len() / 2].to_vec();
    let r = api
        .call(
            Request::post("/v1/reconstructions?format=json")
                .header(header::CONTENT_TYPE, ct)
                .body(Body::from(half))
                .unwrap(),
        )
        .await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::BAD_REQUEST, "malformed_upload")
    );
    // Not multipart at all.
    let r = api
        .call(
            Request::post("/v1/reconstructions")
                .header(header::CONTENT_TYPE, "application/json")
                .body(Body::from("{}"))
                .unwrap(),
        )
        .await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::UNSUPPORTED_MEDIA_TYPE, "unsupported_media_type")
    );
    nothing_kept(&api);
    // And a good upload still works afterwards.
    let r = upload(&api, &Upload::sphere(4), "", None).await;
    assert_eq!(r.status, StatusCode::OK);
}

/// An 8-bit grey PNG of zeros (a few kilobytes whatever its size).
fn grey_png(w: u32, h: u32) -> Vec<u8> {
    let mut out = Vec::new();
    image::GrayImage::new(w, h)
        .write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
        .unwrap();
    out
}

/// `n` black frames of `size` x `size`, with light files to match.
fn bomb_stack(n: usize, size: u32) -> Upload {
    let frame = grey_png(size, size);
    let mut u = Upload::sphere(1).without("frames").without("mask.png");
    u.parts.retain(|p| !p.name.starts_with("light_"));
    for k in 0..n {
        u.parts.push(http_support::upload::Part {
            name: "frames".into(),
            file_name: Some(format!("{:03}.png", k + 1)),
            data: frame.clone(),
        });
    }
    u.text("light_directions.txt", &"0 0 1\n".repeat(n))
        .text("light_intensities.txt", &"1 1 1\n".repeat(n))
}

trait Extra {
    fn clone_with_text(&self, name: &str, value: &str) -> Upload;
    fn clone_with_file(self, name: &str, value: &str) -> Upload;
}

impl Extra for Upload {
    fn clone_with_text(&self, name: &str, value: &str) -> Upload {
        let mut u = Upload {
            parts: self
                .parts
                .iter()
                .map(|p| http_support::upload::Part {
                    name: p.name.clone(),
                    file_name: p.file_name.clone(),
                    data: p.data.clone(),
                })
                .collect(),
            ground_truth: self.ground_truth.clone(),
            mask: self.mask.clone(),
        };
        u = u.text(name, value);
        u
    }

    fn clone_with_file(mut self, name: &str, value: &str) -> Upload {
        self.parts.push(http_support::upload::Part {
            name: name.into(),
            file_name: Some(name.into()),
            data: value.as_bytes().to_vec(),
        });
        self
    }
}

/// A router call in its own task, as a client connection is.
fn spawn_upload(api: &Api, u: &Upload) -> tokio::task::JoinHandle<Resp> {
    let (body, ct) = u.build();
    let router = api.router();
    tokio::spawn(async move {
        let req = Request::post("/v1/reconstructions")
            .header(header::CONTENT_TYPE, ct)
            .body(Body::from(body))
            .unwrap();
        let resp = tower::ServiceExt::oneshot(router, req).await.unwrap();
        let (parts, body) = resp.into_parts();
        let body = http_body_util::BodyExt::collect(body)
            .await
            .unwrap()
            .to_bytes();
        Resp {
            status: parts.status,
            headers: parts.headers,
            body,
        }
    })
}

/// Waits until the fake reconstructor has been called `n` times.
async fn calls_reach(rec: &FakeReconstructor, n: usize) {
    let t = std::time::Instant::now();
    while rec.calls() < n {
        assert!(
            t.elapsed() < std::time::Duration::from_secs(20),
            "{} calls",
            rec.calls()
        );
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    }
}

#[tokio::test]
async fn uploads_past_the_slots_get_429_before_their_body_is_read() {
    let (seq, rec) = http_support::fakes();
    let (rec, gate) = rec.gated();
    let rec = Arc::new(rec);
    let sopts = SchedulerOptions {
        workers: 2,
        upload_slots: 2,
        ..SchedulerOptions::default()
    };
    let api = Api::with_reconstructor(seq, rec.clone(), sopts, HttpOptions::default()).await;
    let u = Upload::sphere(4);
    let a = spawn_upload(&api, &u);
    let b = spawn_upload(&api, &u);
    calls_reach(&rec, 2).await;
    // Both slots are taken (solving, held at the gate): the third is refused at once.
    let r = tokio::time::timeout(
        std::time::Duration::from_secs(10),
        upload(&api, &u, "", None),
    )
    .await
    .expect("the third upload waited instead of being refused");
    assert_eq!(r.status, StatusCode::TOO_MANY_REQUESTS, "{}", r.json());
    assert_eq!(r.code(), "busy");
    assert!(r.header(header::RETRY_AFTER).is_some());
    assert!(
        r.json()["error"]["message"]
            .as_str()
            .unwrap()
            .contains("2 uploads")
    );
    gate.open(2);
    for j in [a, b] {
        assert_eq!(j.await.unwrap().status, StatusCode::OK);
    }
    // Room again.
    gate.open(1);
    assert_eq!(upload(&api, &u, "", None).await.status, StatusCode::OK);
    assert_eq!(rec.calls(), 3);
}

#[tokio::test]
async fn an_abandoned_upload_keeps_its_worker_until_its_solve_stops_and_is_cancelled() {
    let (seq, rec) = http_support::fakes();
    let (rec, gate) = rec.gated();
    let rec = Arc::new(rec);
    let sopts = SchedulerOptions {
        workers: 1,
        ..SchedulerOptions::default()
    };
    let api = Api::with_reconstructor(seq, rec.clone(), sopts, HttpOptions::default()).await;
    let u = Upload::sphere(4);
    let a = spawn_upload(&api, &u);
    calls_reach(&rec, 1).await;
    // The client goes away while its solve runs.
    a.abort();
    assert!(a.await.unwrap_err().is_cancelled());
    // The next upload waits: the abandoned solve still has the only worker.
    let b = spawn_upload(&api, &u);
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    assert_eq!(
        rec.calls(),
        1,
        "a second solve started beside the abandoned one"
    );
    assert!(!b.is_finished());
    // The abandoned solve goes on to its next round, sees nobody waits, and stops.
    gate.open(1);
    calls_reach(&rec, 2).await;
    assert_eq!(rec.cancelled(), 1);
    gate.open(1);
    let r = b.await.unwrap();
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(rec.cancelled(), 1);
}
