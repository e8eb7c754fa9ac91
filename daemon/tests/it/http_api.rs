//! Handler tests of the HTTP API over the capture fakes, in-process with `oneshot`:
//! captures and their files, listing, deletion, errors, path escapes, 429, auth, limits,
//! the timeout, rig and health, metrics, and the OpenAPI document against the router.

use crate::http_support;

use std::collections::BTreeSet;
use std::time::Duration;

use axum::body::Body;
use axum::http::{Method, Request, StatusCode, header};
use http_support::{Api, fakes, npy, request};
use rig_diligent::ErrorStats;
use rigd::capture::SchedulerOptions;
use rigd::capture::fake::{FakeReconstructor, FakeSequencer};
use rigd::http::HttpOptions;
use rigd::record::CaptureState;
use tower::ServiceExt;

#[tokio::test]
async fn a_capture_goes_to_done_and_serves_its_files() {
    let api = Api::new().await;
    let r = api
        .post_json(
            "/v1/captures",
            r#"{"tag":"bracket-7","lights":[0,2,4,6,1,3,5,7]}"#,
        )
        .await;
    assert_eq!(r.status, StatusCode::ACCEPTED);
    let v = r.json();
    let id = v["id"].as_str().unwrap().to_owned();
    assert_eq!(
        r.header(header::LOCATION).unwrap(),
        format!("/v1/captures/{id}")
    );
    assert_eq!(v["state"], "queued");
    assert_eq!(v["links"]["self"], format!("/v1/captures/{id}"));

    let meta = api
        .finished(&rigd::store::CaptureId::parse(&id).unwrap())
        .await;
    assert_eq!(meta.state, CaptureState::Done, "{meta:?}");

    let r = api.get(&format!("/v1/captures/{id}")).await;
    assert_eq!(r.status, StatusCode::OK);
    let v = r.json();
    assert_eq!(v["state"], "done");
    assert_eq!(v["tag"], "bracket-7");
    assert!(v["timings"]["capture_ms"].is_u64(), "{v}");
    assert!(v["timings"]["reconstruct_ms"].is_u64(), "{v}");
    assert_eq!(
        v["quality"]["object_pixels"],
        meta.quality.object_pixels.unwrap()
    );
    let reported = v["quality"]["ground_truth"]["mean_deg"].as_f64().unwrap();
    for link in [
        "normal_npy",
        "normal_png",
        "normal_exr",
        "mask",
        "archive",
        "ground_truth",
        "meta",
    ] {
        assert!(v["links"][link].is_string(), "no link {link}: {v}");
    }

    // The normal map against the saved ground truth, as a client would compute it.
    let n = api.get(&format!("/v1/captures/{id}/normal.npy")).await;
    assert_eq!(n.status, StatusCode::OK);
    assert_eq!(n.header(header::CONTENT_TYPE).unwrap(), "application/x-npy");
    assert_eq!(
        n.header(header::CONTENT_LENGTH).unwrap(),
        n.body.len().to_string()
    );
    let normals = npy(&n.body);
    let gt = api
        .get(&format!("/v1/captures/{id}/ground-truth/normal.npy"))
        .await;
    assert_eq!(gt.status, StatusCode::OK);
    let gt = npy(&gt.body);
    let mask = {
        let m = api.get(&format!("/v1/captures/{id}/mask.png")).await;
        assert_eq!(m.header(header::CONTENT_TYPE).unwrap(), "image/png");
        rig_diligent::png::decode_mask(&m.body, "mask.png".as_ref()).unwrap()
    };
    let e = ErrorStats::compare(&normals, &gt, &mask).unwrap();
    assert!(e.mean_deg < 0.5, "{e:?}");
    assert!(
        (e.mean_deg - reported).abs() < 1e-6,
        "{} vs {reported}",
        e.mean_deg
    );

    // EXR: the same floats.
    let x = api.get(&format!("/v1/captures/{id}/normal.exr")).await;
    assert_eq!(x.status, StatusCode::OK);
    assert_eq!(x.header(header::CONTENT_TYPE).unwrap(), "image/x-exr");
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("n.exr");
    std::fs::write(&p, &x.body).unwrap();
    let img = exr::prelude::read_first_rgba_layer_from_file(
        &p,
        |res, _| ndarray::Array3::<f32>::zeros((res.height(), res.width(), 3)),
        |a, pos, (r, g, b, _): (f32, f32, f32, f32)| {
            a[[pos.y(), pos.x(), 0]] = r;
            a[[pos.y(), pos.x(), 1]] = g;
            a[[pos.y(), pos.x(), 2]] = b;
        },
    )
    .unwrap();
    assert_eq!(img.layer_data.channel_data.pixels, normals);

    // PNG view, meta.json, frames.
    let png = api.get(&format!("/v1/captures/{id}/normal.png")).await;
    assert!(png.body.starts_with(b"\x89PNG"));
    let m = api.get(&format!("/v1/captures/{id}/meta.json")).await;
    assert_eq!(m.json()["id"], id);
    assert_eq!(m.json()["files"], v["files"]);
    let dark = api.get(&format!("/v1/captures/{id}/frames/0.png")).await;
    assert_eq!(dark.status, StatusCode::OK);
    let dark = rig_diligent::png::decode_frame(&dark.body, "0.png".as_ref()).unwrap();
    assert!(dark.iter().all(|&d| (d - 0.01).abs() < 1e-4));
    // Frame 3 was lit by LED 4 (the request's order), so it matches the fake's rendering.
    let f3 = api.get(&format!("/v1/captures/{id}/frames/3.png")).await;
    let f3 = rig_diligent::png::decode_frame(&f3.body, "3.png".as_ref()).unwrap();
    let l = rigd::capture::fake::ring_light(4, 8);
    let (y, x) = (12, 15);
    let s = gt[[y, x, 0]] * l[0] + gt[[y, x, 1]] * l[1] + gt[[y, x, 2]] * l[2];
    assert!((f3[[y, x, 0]] - (0.01 + 0.8 * s)).abs() < 1e-4);
    let r = api.get(&format!("/v1/captures/{id}/frames/9.png")).await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::NOT_FOUND, "no_such_file")
    );
    let r = api
        .get(&format!("/v1/captures/{id}/frames/first.png"))
        .await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::BAD_REQUEST, "invalid_path")
    );
}

/// An archive whose client has the answer's head and reads its body slowly: the stream
/// holds its files and its slot until the body is read or dropped.
async fn held_archive(api: &Api, uri: &str) -> axum::response::Response {
    let slow = api
        .router()
        .oneshot(Request::get(uri).body(Body::empty()).unwrap())
        .await
        .unwrap();
    assert_eq!(slow.status(), StatusCode::OK);
    slow
}

/// `GET uri` is `429 busy` with `Retry-After`; its message.
async fn busy(api: &Api, uri: &str) -> String {
    let r = api.get(uri).await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::TOO_MANY_REQUESTS, "busy"),
        "{:?}",
        r.json()
    );
    assert!(r.header(header::RETRY_AFTER).is_some());
    r.json()["error"]["message"].as_str().unwrap().to_owned()
}

#[tokio::test]
async fn archives_streaming_at_once_are_bounded() {
    let (seq, rec) = fakes();
    let hopts = HttpOptions {
        max_archives: 1,
        ..HttpOptions::default()
    };
    let api = Api::with(seq, rec, SchedulerOptions::default(), hopts).await;
    let id = api.capture("{}").await;
    api.finished(&id).await;
    let uri = format!("/v1/captures/{id}/archive.tar");
    let slow = held_archive(&api, &uri).await;
    busy(&api, &uri).await;
    // Read to the end (or dropped), the stream gives its slot back.
    let body = http_body_util::BodyExt::collect(slow.into_body())
        .await
        .unwrap()
        .to_bytes();
    assert!(!body.is_empty());
    let r = api.get(&uri).await;
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(r.body, body);
}

#[tokio::test]
async fn files_that_archives_hold_open_are_bounded() {
    // The files of one archive: meta.json and the rest its meta lists.
    let files = {
        let api = Api::new().await;
        let id = api.capture(r#"{"lights":[1,2]}"#).await;
        let m = api.finished(&id).await;
        1 + m.files.iter().filter(|f| *f != "meta.json").count()
    };
    // Room for one archive's files, not two; slots to spare.
    let hopts = HttpOptions {
        max_archive_files: 2 * files - 1,
        ..HttpOptions::default()
    };
    let (seq, rec) = fakes();
    let api = Api::with(seq, rec, SchedulerOptions::default(), hopts).await;
    let id = api.capture(r#"{"lights":[1,2]}"#).await;
    api.finished(&id).await;
    let uri = format!("/v1/captures/{id}/archive.tar");
    let slow = held_archive(&api, &uri).await;
    let message = busy(&api, &uri).await;
    assert!(message.contains(&format!("needs {files}")), "{message}");
    drop(slow);
    assert_eq!(api.get(&uri).await.status, StatusCode::OK);

    // A capture with more files than the whole budget still streams, alone.
    let (seq, rec) = fakes();
    let hopts = HttpOptions {
        max_archive_files: 1,
        ..HttpOptions::default()
    };
    let api = Api::with(seq, rec, SchedulerOptions::default(), hopts).await;
    let id = api.capture("{}").await;
    api.finished(&id).await;
    let r = api.get(&format!("/v1/captures/{id}/archive.tar")).await;
    assert_eq!(r.status, StatusCode::OK);
}

#[tokio::test]
async fn the_archive_is_the_capture_folder() {
    let api = Api::new().await;
    let id = api.capture(r#"{"lights":[1,5,3]}"#).await;
    api.finished(&id).await;
    let r = api.get(&format!("/v1/captures/{id}/archive.tar")).await;
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(r.header(header::CONTENT_TYPE).unwrap(), "application/x-tar");
    assert_eq!(
        r.header(header::CONTENT_LENGTH).unwrap(),
        r.body.len().to_string()
    );
    let meta = api.sched.store().get(&id).unwrap();
    let mut ar = tar::Archive::new(&r.body[..]);
    let mut names = BTreeSet::new();
    for entry in ar.entries().unwrap() {
        let mut entry = entry.unwrap();
        let path = entry.path().unwrap().to_string_lossy().into_owned();
        let rel = path
            .strip_prefix(&format!("{id}/"))
            .expect("under the id")
            .to_owned();
        if entry.header().entry_type().is_dir() {
            continue;
        }
        let mut got = Vec::new();
        std::io::Read::read_to_end(&mut entry, &mut got).unwrap();
        let want =
            std::fs::read(api.dir.path().join("captures").join(id.as_str()).join(&rel)).unwrap();
        assert_eq!(got, want, "{rel}");
        names.insert(rel);
    }
    let mut want: BTreeSet<String> = meta.files.iter().cloned().collect();
    want.insert("meta.json".into());
    assert_eq!(names, want);
    // It unpacks into a DiLiGenT folder that rig-diligent reads back.
    let dir = tempfile::tempdir().unwrap();
    tar::Archive::new(&r.body[..]).unpack(dir.path()).unwrap();
    let stack = rig_diligent::read_folder(&dir.path().join(id.as_str())).unwrap();
    assert_eq!(stack.len(), 3);
    assert!(stack.dark.is_some());
}

#[tokio::test]
async fn listing_pages_and_filters() {
    let api = Api::new().await;
    let mut ids = Vec::new();
    for k in 0..5 {
        let tag = if k % 2 == 0 { "even" } else { "odd" };
        let id = api
            .capture(&format!(r#"{{"tag":"{tag}","reconstruct":false}}"#))
            .await;
        api.finished(&id).await;
        ids.push(id.to_string());
    }
    ids.reverse(); // newest first
    let mut seen = Vec::new();
    let mut url = "/v1/captures?limit=2".to_owned();
    loop {
        let r = api.get(&url).await;
        assert_eq!(r.status, StatusCode::OK);
        let v = r.json();
        seen.extend(
            v["items"]
                .as_array()
                .unwrap()
                .iter()
                .map(|i| i["id"].as_str().unwrap().to_owned()),
        );
        match v["links"]["next"].as_str() {
            Some(next) => {
                assert_eq!(
                    r.header(header::LINK).unwrap(),
                    format!("<{next}>; rel=\"next\"")
                );
                url = next.to_owned();
            }
            None => {
                assert!(v["next"].is_null());
                break;
            }
        }
    }
    assert_eq!(seen, ids);
    let v = api.get("/v1/captures?tag=even&state=done").await.json();
    let even: Vec<_> = v["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["id"].as_str().unwrap().to_owned())
        .collect();
    assert_eq!(even, [ids[0].clone(), ids[2].clone(), ids[4].clone()]);
    let v = api
        .get("/v1/captures?since=2999-01-01T00:00:00Z")
        .await
        .json();
    assert_eq!(v["items"].as_array().unwrap().len(), 0);
    for bad in [
        "/v1/captures?limit=0",
        "/v1/captures?limit=many",
        "/v1/captures?since=yesterday",
        "/v1/captures?state=sleeping",
        "/v1/captures?tag=a%20b",
        "/v1/captures?cursor=nonsense",
        "/v1/captures?tga=even",
    ] {
        let r = api.get(bad).await;
        assert_eq!(
            (r.status, r.code().as_str()),
            (StatusCode::BAD_REQUEST, "invalid_query"),
            "{bad}"
        );
    }
}

#[tokio::test]
async fn delete_cancels_and_removes() {
    let (seq, gate) = FakeSequencer::new()
        .with_frame_time(Duration::from_millis(1))
        .gated();
    let api = Api::with(
        seq,
        FakeReconstructor::new(),
        SchedulerOptions::default(),
        HttpOptions::default(),
    )
    .await;
    let mut events = api.sched.subscribe();
    let running = api.capture("{}").await;
    Api::wait_state(&mut events, CaptureState::Capturing).await;
    // Still running: its normal map is not there yet.
    let r = api.get(&format!("/v1/captures/{running}/normal.npy")).await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::CONFLICT, "not_ready")
    );
    let r = api.delete(&format!("/v1/captures/{running}")).await;
    assert_eq!(r.status, StatusCode::NO_CONTENT);
    assert!(
        !api.dir
            .path()
            .join("captures")
            .join(running.as_str())
            .exists()
    );
    let r = api.get(&format!("/v1/captures/{running}")).await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::NOT_FOUND, "not_found")
    );
    let r = api.delete(&format!("/v1/captures/{running}")).await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::NOT_FOUND, "not_found")
    );

    gate.add_permits(1);
    let done = api.capture("{}").await;
    api.finished(&done).await;
    assert!(api.dir.path().join("captures").join(done.as_str()).is_dir());
    assert_eq!(
        api.delete(&format!("/v1/captures/{done}")).await.status,
        StatusCode::NO_CONTENT
    );
    assert!(!api.dir.path().join("captures").join(done.as_str()).exists());
}

#[tokio::test]
async fn ids_that_could_leave_the_data_directory_are_refused() {
    let api = Api::new().await;
    // A file beside the data directory that an escape would reach.
    std::fs::write(api.dir.path().join("secret.npy"), b"secret").unwrap();
    for uri in [
        "/v1/captures/..%2F..%2Fetc%2Fpasswd",
        "/v1/captures/%2e%2e/normal.npy",
        "/v1/captures/..%2Fsecret/meta.json",
        "/v1/captures/a.b/mask.png",
        "/v1/captures/%2Fetc/archive.tar",
        "/v1/captures/.hidden/frames/1.png",
        "/v1/captures/x%00y",
    ] {
        let r = api.get(uri).await;
        assert_eq!(
            (r.status, r.code().as_str()),
            (StatusCode::BAD_REQUEST, "invalid_id"),
            "{uri}"
        );
        assert!(
            !String::from_utf8_lossy(&r.body).contains("secret\""),
            "{uri}"
        );
    }
    let r = api.delete("/v1/captures/..%2F..").await;
    assert_eq!(r.code(), "invalid_id");
    // Plain traversal never reaches a handler: the router normalises nothing, so it is no route.
    let r = api.get("/v1/captures/x/../../secret.npy").await;
    assert_eq!(r.status, StatusCode::NOT_FOUND);
    assert_eq!(r.code(), "no_route");
}

#[tokio::test]
async fn bad_requests_get_json_errors_with_stable_codes() {
    let api = Api::new().await;
    let cases: [(&str, Option<&str>, StatusCode, &str); 6] = [
        (
            "{not json",
            Some("application/json"),
            StatusCode::BAD_REQUEST,
            "invalid_json",
        ),
        (
            r#"{"tagg":"x"}"#,
            Some("application/json"),
            StatusCode::BAD_REQUEST,
            "invalid_json",
        ),
        (
            r#"{"tag":"x"}"#,
            Some("text/plain"),
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported_media_type",
        ),
        (
            r#"{"lights":[0,99]}"#,
            Some("application/json"),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_request",
        ),
        (
            r#"{"solver":"magic"}"#,
            Some("application/json"),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_request",
        ),
        (
            r#"{"exposure_us":0}"#,
            None,
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_request",
        ),
    ];
    for (body, ct, status, code) in cases {
        let mut b = Request::post("/v1/captures");
        if let Some(ct) = ct {
            b = b.header(header::CONTENT_TYPE, ct);
        }
        let r = api.call(b.body(Body::from(body)).unwrap()).await;
        assert_eq!((r.status, r.code().as_str()), (status, code), "{body}");
    }
    // An empty POST is the default request.
    let r = api
        .call(Request::post("/v1/captures").body(Body::empty()).unwrap())
        .await;
    assert_eq!(r.status, StatusCode::ACCEPTED);
    let r = api.get("/v1/nothing").await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::NOT_FOUND, "no_route")
    );
    let r = api
        .call(Request::put("/v1/captures").body(Body::empty()).unwrap())
        .await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::METHOD_NOT_ALLOWED, "method_not_allowed")
    );
    let r = api.get("/v1/captures/20261214-101530-3fa9c2d1").await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::NOT_FOUND, "not_found")
    );
}

#[tokio::test]
async fn a_full_queue_is_429_with_retry_after() {
    let (seq, gate) = FakeSequencer::new()
        .with_frame_time(Duration::from_millis(1))
        .gated();
    let opts = SchedulerOptions {
        queue_size: 1,
        ..Default::default()
    };
    let api = Api::with(seq, FakeReconstructor::new(), opts, HttpOptions::default()).await;
    let mut events = api.sched.subscribe();
    let first = api.capture("{}").await;
    Api::wait_state(&mut events, CaptureState::Capturing).await;
    let second = api.capture("{}").await;
    let r = api.post_json("/v1/captures", "{}").await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::TOO_MANY_REQUESTS, "busy")
    );
    let secs: u64 = r.header(header::RETRY_AFTER).unwrap().parse().unwrap();
    assert!(secs >= 1);
    // Nothing was queued for the refused request.
    let v = api.get("/v1/captures").await.json();
    assert_eq!(v["items"].as_array().unwrap().len(), 2);
    gate.add_permits(2);
    assert_eq!(api.finished(&first).await.state, CaptureState::Done);
    assert_eq!(api.finished(&second).await.state, CaptureState::Done);
    assert_eq!(
        api.post_json("/v1/captures", "{}").await.status,
        StatusCode::ACCEPTED
    );
}

/// A page of another site cannot start or delete captures (its browser sends `Origin`), a
/// form post cannot pass as an empty capture request, and a loopback daemon answers only
/// loopback host names (DNS rebinding).
#[tokio::test]
async fn cross_site_requests_and_foreign_hosts_are_refused() {
    let (s, r) = fakes();
    let opts = HttpOptions {
        loopback_hosts_only: true,
        ..HttpOptions::default()
    };
    let api = Api::with(s, r, SchedulerOptions::default(), opts).await;
    let post = |origin: Option<&str>, host: &str, ct: Option<&str>| {
        let mut b = Request::post("/v1/captures").header(header::HOST, host);
        if let Some(o) = origin {
            b = b.header(header::ORIGIN, o);
        }
        if let Some(c) = ct {
            b = b.header(header::CONTENT_TYPE, c);
        }
        b.body(Body::empty()).unwrap()
    };
    for (origin, host, ct, status, code) in [
        // Another site's page.
        (
            Some("https://evil.example"),
            "127.0.0.1:8080",
            None,
            StatusCode::FORBIDDEN,
            "cross_origin",
        ),
        // Same host, other port: another origin.
        (
            Some("http://127.0.0.1:9999"),
            "127.0.0.1:8080",
            None,
            StatusCode::FORBIDDEN,
            "cross_origin",
        ),
        (
            Some("null"),
            "127.0.0.1:8080",
            None,
            StatusCode::FORBIDDEN,
            "cross_origin",
        ),
        // A rebound name pointing at 127.0.0.1.
        (
            None,
            "evil.example:8080",
            None,
            StatusCode::FORBIDDEN,
            "bad_host",
        ),
        // An HTML form's empty post.
        (
            None,
            "localhost:8080",
            Some("application/x-www-form-urlencoded"),
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported_media_type",
        ),
    ] {
        let r = api.call(post(origin, host, ct)).await;
        assert_eq!(
            (r.status, r.code().as_str()),
            (status, code),
            "{origin:?} {host}"
        );
    }
    assert!(
        api.sched
            .store()
            .list(&Default::default())
            .unwrap()
            .items
            .is_empty()
    );
    // Reads from a foreign host name are refused too (a rebinding page reads the data).
    let r = api
        .call(
            Request::get("/v1/captures")
                .header(header::HOST, "evil.example")
                .body(Body::empty())
                .unwrap(),
        )
        .await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::FORBIDDEN, "bad_host")
    );
    // The rig's own page (same origin), curl (no Origin) and IPv6 loopback still work.
    for (origin, host) in [
        (Some("http://127.0.0.1:8080"), "127.0.0.1:8080"),
        (Some("http://LOCALHOST:8080"), "localhost:8080"),
        (None, "[::1]:8080"),
        (None, "localhost"),
    ] {
        let r = api.call(post(origin, host, None)).await;
        assert_eq!(r.status, StatusCode::ACCEPTED, "{origin:?} {host}: {r:?}");
    }
}

#[tokio::test]
async fn a_token_guards_every_mutating_request() {
    let token = "0123456789abcdef-token";
    let (s, r) = fakes();
    let opts = HttpOptions {
        token: Some(token.into()),
        ..Default::default()
    };
    let api = Api::with(s, r, SchedulerOptions::default(), opts).await;
    let post = |auth: Option<&str>| {
        let mut b = Request::post("/v1/captures").header(header::CONTENT_TYPE, "application/json");
        if let Some(a) = auth {
            b = b.header(header::AUTHORIZATION, a);
        }
        b.body(Body::from("{}")).unwrap()
    };
    for auth in [
        None,
        Some("Bearer wrong-token-0123456789"),
        Some("Basic dXNlcjpwYXNz"),
        Some(token),
    ] {
        let r = api.call(post(auth)).await;
        assert_eq!(
            (r.status, r.code().as_str()),
            (StatusCode::UNAUTHORIZED, "unauthorized"),
            "{auth:?}"
        );
        assert_eq!(
            r.header(header::WWW_AUTHENTICATE).unwrap(),
            "Bearer realm=\"rigd\""
        );
    }
    assert_eq!(
        api.get("/v1/captures").await.json()["items"]
            .as_array()
            .unwrap()
            .len(),
        0
    );
    let r = api.call(post(Some(&format!("Bearer {token}")))).await;
    assert_eq!(r.status, StatusCode::ACCEPTED);
    let id = r.json()["id"].as_str().unwrap().to_owned();
    // Reads need no token.
    assert_eq!(
        api.get(&format!("/v1/captures/{id}")).await.status,
        StatusCode::OK
    );
    let r = api.delete(&format!("/v1/captures/{id}")).await;
    assert_eq!(r.status, StatusCode::UNAUTHORIZED);
    let r = api
        .call(
            Request::post("/v1/reconstructions")
                .body(Body::empty())
                .unwrap(),
        )
        .await;
    assert_eq!(r.status, StatusCode::UNAUTHORIZED);
    let r = api
        .call(
            Request::delete(format!("/v1/captures/{id}"))
                .header(header::AUTHORIZATION, format!("bearer {token}"))
                .body(Body::empty())
                .unwrap(),
        )
        .await;
    assert_eq!(r.status, StatusCode::NO_CONTENT);
}

#[tokio::test]
async fn protected_reads_need_the_token_in_a_header_or_the_viewers_cookie() {
    // `;`, `%` and `=` in the token: the cookie carries it percent-encoded.
    let token = "0123456789abcdef;%=token";
    let cookie = "0123456789abcdef%3B%25%3Dtoken";
    let (s, r) = fakes();
    let opts = HttpOptions {
        token: Some(token.into()),
        protect_reads: true,
        ..Default::default()
    };
    let api = Api::with(s, r, SchedulerOptions::default(), opts).await;
    let id = api
        .sched
        .submit(Default::default(), rigd::record::Trigger::Http)
        .await
        .unwrap();
    let id = id.id().clone();
    api.finished(&id).await;
    let read = |uri: &str, header: Option<(header::HeaderName, String)>| {
        let mut b = Request::get(uri);
        if let Some((n, v)) = header {
            b = b.header(n, v);
        }
        b.body(Body::empty()).unwrap()
    };
    let reads = [
        "/v1/captures".to_owned(),
        format!("/v1/captures/{id}"),
        format!("/v1/captures/{id}/normal.png"),
        format!("/v1/captures/{id}/archive.tar"),
        "/v1/rig".to_owned(),
        "/v1/openapi.json".to_owned(),
        "/metrics".to_owned(),
    ];
    for uri in &reads {
        for wrong in [
            None,
            Some((
                header::AUTHORIZATION,
                "Bearer wrong-token-0123456789".to_owned(),
            )),
            Some((
                header::COOKIE,
                "rigd_token=wrong-token-0123456789".to_owned(),
            )),
            Some((header::COOKIE, format!("other={cookie}"))),
            Some((header::COOKIE, "rigd_token=%zz".to_owned())),
        ] {
            let r = api.call(read(uri, wrong.clone())).await;
            assert_eq!(
                (r.status, r.code().as_str()),
                (StatusCode::UNAUTHORIZED, "unauthorized"),
                "{uri} {wrong:?}"
            );
        }
        let by_header = (header::AUTHORIZATION, format!("Bearer {token}"));
        let by_cookie = (header::COOKIE, format!("theme=dark; rigd_token={cookie}"));
        for right in [by_header, by_cookie] {
            let r = api.call(read(uri, Some(right.clone()))).await;
            assert_eq!(r.status, StatusCode::OK, "{uri} {right:?}");
        }
    }
    // The probes and the viewer's own files stay open: they hold no data.
    for uri in ["/healthz", "/readyz", "/", "/ui/app.js"] {
        assert_eq!(api.get(uri).await.status, StatusCode::OK, "{uri}");
    }
    // A cookie never authorises a change: a browser sends it with forged requests too.
    let r = api
        .call(
            Request::delete(format!("/v1/captures/{id}"))
                .header(header::COOKIE, format!("rigd_token={cookie}"))
                .body(Body::empty())
                .unwrap(),
        )
        .await;
    assert_eq!(r.status, StatusCode::UNAUTHORIZED);
    assert!(api.sched.store().get(&id).is_ok());
}

#[tokio::test]
async fn bodies_past_the_limits_are_413() {
    let (s, r) = fakes();
    let opts = HttpOptions {
        max_request_bytes: 64,
        max_upload_bytes: 256,
        ..Default::default()
    };
    let api = Api::with(s, r, SchedulerOptions::default(), opts).await;
    let big = format!(r#"{{"tag":"{}"}}"#, "a".repeat(100));
    let r = api.post_json("/v1/captures", &big).await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::PAYLOAD_TOO_LARGE, "too_large")
    );
    // Without a declared length the body is cut as it is read.
    let chunks: Vec<Result<&'static [u8], std::io::Error>> =
        vec![Ok(b"{\"tag\":\""), Ok(&[b'a'; 80]), Ok(b"\"}")];
    let r = api
        .call(
            Request::post("/v1/captures")
                .header(header::CONTENT_TYPE, "application/json")
                .body(Body::from_stream(futures_util::stream::iter(chunks)))
                .unwrap(),
        )
        .await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::PAYLOAD_TOO_LARGE, "too_large")
    );
    // Uploads have their own limit.
    let r = api
        .call(
            Request::post("/v1/reconstructions")
                .header(header::CONTENT_TYPE, "multipart/form-data; boundary=x")
                .body(Body::from(vec![b'x'; 300]))
                .unwrap(),
        )
        .await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::PAYLOAD_TOO_LARGE, "too_large")
    );
    assert_eq!(
        api.get("/v1/captures").await.json()["items"]
            .as_array()
            .unwrap()
            .len(),
        0
    );
}

#[tokio::test]
async fn a_request_that_takes_too_long_is_answered_408() {
    let (rec, gate) = FakeReconstructor::new().gated();
    let opts = HttpOptions {
        request_timeout: Duration::from_millis(300),
        ..Default::default()
    };
    let api = Api::with(fakes().0, rec, SchedulerOptions::default(), opts).await;
    let (body, ct) = http_support::upload::Upload::sphere(3).build();
    let r = api
        .call(
            Request::post("/v1/reconstructions")
                .header(header::CONTENT_TYPE, ct)
                .body(Body::from(body))
                .unwrap(),
        )
        .await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::REQUEST_TIMEOUT, "timeout")
    );
    gate.open(1);
}

#[tokio::test]
async fn rig_health_and_readiness() {
    let api = Api::new().await;
    let v = api.get("/v1/rig").await.json();
    assert_eq!(v["solvers"], serde_json::json!(["ls", "robust"]));
    assert_eq!(v["default_solver"], "ls");
    assert_eq!(v["queue"]["state"], "idle");
    assert_eq!(v["versions"]["rigd"], env!("CARGO_PKG_VERSION"));
    assert_eq!(v["camera"]["driver"], "fake");
    assert_eq!(api.get("/healthz").await.status, StatusCode::OK);
    assert_eq!(api.get("/readyz").await.status, StatusCode::OK);
    api.rig.update(|d| d.camera.up = false);
    let r = api.get("/readyz").await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::SERVICE_UNAVAILABLE, "not_ready")
    );
    assert!(
        r.json()["error"]["message"]
            .as_str()
            .unwrap()
            .contains("camera")
    );
    assert_eq!(api.get("/healthz").await.status, StatusCode::OK);
    api.rig.update(|d| d.camera.up = true);
    api.state.stopping().cancel();
    let r = api.get("/readyz").await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::SERVICE_UNAVAILABLE, "shutting_down")
    );
}

#[tokio::test]
async fn metrics_count_captures_durations_and_requests() {
    let api = Api::new().await;
    let id = api.capture("{}").await;
    api.finished(&id).await;
    let _ = api.get("/v1/captures/nope-1").await;
    // The follower reads the durations after the event; give it a moment.
    let mut text = String::new();
    for _ in 0..100 {
        text = String::from_utf8(api.get("/metrics").await.body.to_vec()).unwrap();
        if text.contains("rigd_reconstruction_duration_seconds_count{source=\"capture\"} 1") {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    for want in [
        "rigd_captures{state=\"done\"} 1\n",
        "rigd_captures{state=\"failed\"} 0\n",
        "rigd_queue_depth 0\n",
        "rigd_queue_capacity 8\n",
        "rigd_capture_duration_seconds_count 1\n",
        "rigd_reconstruction_duration_seconds_count{source=\"capture\"} 1\n",
        "rigd_reconstruction_duration_seconds_count{source=\"upload\"} 0\n",
        "rigd_http_requests_total{route=\"/v1/captures\",method=\"POST\",status=\"202\"} 1\n",
        "rigd_http_requests_total{route=\"/v1/captures/{id}\",method=\"GET\",status=\"404\"} 1\n",
        "# TYPE rigd_http_requests_total counter\n",
    ] {
        assert!(text.contains(want), "{want:?} missing from\n{text}");
    }
    let r = api.get("/metrics").await;
    assert_eq!(
        r.header(header::CONTENT_TYPE).unwrap(),
        "text/plain; version=0.0.4; charset=utf-8"
    );
}

/// A data directory below its free-space reserve refuses captures before any LED fires,
/// and says so in `/readyz`, `/v1/rig` and `/metrics`.
#[tokio::test]
async fn a_full_disk_refuses_captures_before_the_leds_fire() {
    let (seq, rec) = fakes();
    let full = SchedulerOptions {
        min_free_bytes: u64::MAX,
        ..SchedulerOptions::default()
    };
    let api = Api::with(seq, rec, full, HttpOptions::default()).await;
    let r = api.post_json("/v1/captures", "{}").await;
    assert_eq!(
        (r.status, r.code().as_str()),
        (StatusCode::SERVICE_UNAVAILABLE, "no_space"),
        "{r:?}"
    );
    let m = r.json()["error"]["message"].as_str().unwrap().to_owned();
    assert!(m.contains("min_free_bytes"), "{m}");
    // Refused before it was queued: the sequencer never saw it.
    assert_eq!(api.sched.status().queued, 0);
    let ready = api.get("/readyz").await;
    assert_eq!(
        (ready.status, ready.code().as_str()),
        (StatusCode::SERVICE_UNAVAILABLE, "no_space")
    );
    let rig = api.get("/v1/rig").await.json();
    assert_eq!(rig["storage"]["ok"], false);
    assert!(rig["storage"]["free_bytes"].as_u64().unwrap() > 0);
    let text = String::from_utf8(api.get("/metrics").await.body.to_vec()).unwrap();
    assert!(text.contains("\nrigd_storage_ok 0\n"), "{text}");
    assert!(
        api.sched
            .store()
            .list(&Default::default())
            .unwrap()
            .items
            .is_empty()
    );

    // With room, the same request goes through.
    let (seq, rec) = fakes();
    let room = SchedulerOptions {
        min_free_bytes: 1,
        ..SchedulerOptions::default()
    };
    let api = Api::with(seq, rec, room, HttpOptions::default()).await;
    let id = api.capture("{}").await;
    api.finished(&id).await;
    assert_eq!(api.get("/readyz").await.status, StatusCode::OK);
    let text = String::from_utf8(api.get("/metrics").await.body.to_vec()).unwrap();
    assert!(text.contains("\nrigd_storage_ok 1\n"), "{text}");
}

/// Invented methods share one label: a client cannot grow `/metrics` without bound.
#[tokio::test]
async fn metrics_label_unknown_methods_as_other() {
    let api = Api::new().await;
    for m in ["FOO1", "FOO2", "BREW"] {
        let method = Method::from_bytes(m.as_bytes()).unwrap();
        let r = api
            .call(request(method, "/v1/captures").body(Body::empty()).unwrap())
            .await;
        assert_eq!(r.status, StatusCode::METHOD_NOT_ALLOWED, "{m}");
    }
    let text = String::from_utf8(api.get("/metrics").await.body.to_vec()).unwrap();
    assert!(
        text.contains(
            "rigd_http_requests_total{route=\"/v1/captures\",method=\"other\",status=\"405\"} 3\n"
        ),
        "{text}"
    );
    assert!(!text.contains("FOO1") && !text.contains("BREW"), "{text}");
}

#[tokio::test]
async fn the_openapi_document_lists_exactly_the_routes() {
    let api = Api::new().await;
    let doc = api.get("/v1/openapi.json").await.json();
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."));
    let mut documented = BTreeSet::new();
    for (path, ops) in doc["paths"].as_object().unwrap() {
        for method in ops.as_object().unwrap().keys() {
            documented.insert((method.to_uppercase(), path.clone()));
        }
    }
    let routed: BTreeSet<(String, String)> = rigd::http::routes::routes()
        .into_iter()
        .map(|r| (r.method.to_owned(), r.path.to_owned()))
        .collect();
    assert_eq!(documented, routed);
    // And the table is the router: each route answers from a handler, each other method
    // on its path is 405.
    let paths: BTreeSet<&String> = routed.iter().map(|(_, p)| p).collect();
    for path in paths {
        let concrete = path.replace("{id}", "nope-1").replace("{frame}", "1.png");
        for m in ["GET", "POST", "DELETE", "PUT", "PATCH"] {
            let method = Method::from_bytes(m.as_bytes()).unwrap();
            let req = Request::builder()
                .method(method)
                .uri(&concrete)
                .body(Body::empty())
                .unwrap();
            if concrete == "/v1/events" {
                // An event stream never ends by itself: look at the status only.
                let status = api.router().oneshot(req).await.unwrap().status();
                let want_ok = m == "GET";
                assert_eq!(
                    status == StatusCode::OK,
                    want_ok,
                    "{m} {concrete}: {status}"
                );
                continue;
            }
            let r = api.call(req).await;
            let code = r.code_or_none();
            if routed.contains(&(m.to_owned(), path.clone())) {
                assert!(
                    r.status != StatusCode::METHOD_NOT_ALLOWED
                        && code.as_deref() != Some("no_route"),
                    "{m} {concrete}: {r:?}"
                );
            } else {
                assert_eq!(r.status, StatusCode::METHOD_NOT_ALLOWED, "{m} {concrete}");
            }
        }
    }
}

trait CodeOrNone {
    fn code_or_none(&self) -> Option<String>;
}

impl CodeOrNone for http_support::Resp {
    fn code_or_none(&self) -> Option<String> {
        serde_json::from_slice::<serde_json::Value>(&self.body)
            .ok()
            .and_then(|v| v["error"]["code"].as_str().map(str::to_owned))
    }
}

#[tokio::test]
async fn a_capture_is_captured_only_once_its_frames_are_on_disk() {
    let api = Api::new().await;
    // A disk that refuses the capture folder: the scratch folder is a file.
    let tmp = api.dir.path().join("tmp");
    std::fs::remove_dir_all(&tmp).unwrap();
    std::fs::write(&tmp, b"not a folder").unwrap();
    let mut events = api.sched.subscribe();
    let id = api.capture("{}").await;
    let mut states = Vec::new();
    loop {
        let e = tokio::time::timeout(Duration::from_secs(30), events.recv())
            .await
            .expect("the capture ends")
            .unwrap();
        if let rigd::capture::Event::State { id: i, state, .. } = e
            && i == id
        {
            states.push(state);
            if state.is_final() {
                break;
            }
        }
    }
    // The robot was never told the frames were in (no `captured`, so no FRAMES): they are not
    // on disk.
    assert!(!states.contains(&CaptureState::Captured), "{states:?}");
    assert_eq!(states.last(), Some(&CaptureState::Failed));
    let meta = api.finished(&id).await;
    let e = meta.error.expect("a failure");
    assert_eq!(e.kind, rigd::record::FailureKind::Storage, "{e:?}");
    assert!(meta.timings.store_ms.is_some());
    // With a disk that takes it, `captured` comes with the folder written and synced.
    std::fs::remove_file(&tmp).unwrap();
    std::fs::create_dir(&tmp).unwrap();
    let id = api.capture("{}").await;
    let captured = loop {
        let e = tokio::time::timeout(Duration::from_secs(30), events.recv())
            .await
            .expect("the capture is captured")
            .unwrap();
        if let rigd::capture::Event::State {
            id: i,
            state: CaptureState::Captured,
            ..
        } = e
            && i == id
        {
            break api.sched.store().get(&id).unwrap();
        }
    };
    assert!(captured.timings.store_ms.is_some(), "{captured:?}");
    let dir = api.sched.store().folder(&id).unwrap().expect("its folder");
    for f in &captured.files {
        assert!(dir.join(f).is_file(), "{f} is not on disk at captured");
    }
}
