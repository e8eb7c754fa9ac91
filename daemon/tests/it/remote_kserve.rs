//! Remote inference against a real Open Inference Protocol server on loopback: KServe's
//! Python model server running the shipped ONNX through ONNX Runtime
//! (`deploy/kserve/serve_onnx.py`). Remote and local normals agree; a slow server, a server
//! killed mid-request and a wrong model give the documented behaviour.
//!
//! The server needs `kserve` (`pip install -r deploy/kserve/requirements.txt`) in
//! `$RIG_PYTHON` (default `python3`). Without it the tests are skipped with a line on
//! stderr, unless `RIG_REQUIRE_KSERVE=1` (as `.ci/run` sets), where that is a failure.

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use ndarray::Array3;
use rig_solve::nearfield;
use rig_solve::{Cnn, CnnOptions, Solver, SolverKind};
use rigd::infer::health::Failure;
use rigd::infer::{Encoding, Fallback, RemoteCnn, RemoteOptions};
use rigd::serve::solvers::SolverSet;

use crate::http_serve_bin::{capture_done, free_port, http, serve};
use crate::solver_paths::render;

const SERVER: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../deploy/kserve/serve_onnx.py"
);
const MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../model/weights/mtpscnn.onnx");

/// The Python with kserve, or `None` (skipped) when there is none and none is required.
fn python() -> Option<String> {
    let python = std::env::var("RIG_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = Command::new(&python)
        .args(["-c", "import kserve, onnxruntime"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if ok {
        return Some(python);
    }
    let msg = format!(
        "{python} cannot import kserve and onnxruntime (pip install -r deploy/kserve/requirements.txt, \
         or set RIG_PYTHON)"
    );
    if std::env::var("RIG_REQUIRE_KSERVE").is_ok_and(|v| v == "1") {
        panic!("{msg}; RIG_REQUIRE_KSERVE=1, so that is a failure");
    }
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr(), "skipped remote inference tests: {msg}");
    None
}

/// `serve_onnx.py` on a free loopback port, killed when dropped.
struct Server {
    child: Child,
    url: String,
}

impl Server {
    /// Serves `model` with `extra` flags; waits for its "serving ... on URL" line.
    fn start(python: &str, model: &Path, extra: &[&str]) -> Server {
        Self::start_on(python, model, &free_port().to_string(), extra)
    }

    /// As [`start`](Self::start), on `port`.
    fn start_on(python: &str, model: &Path, port: &str, extra: &[&str]) -> Server {
        let mut child = Command::new(python)
            .arg(SERVER)
            .arg("--model")
            .arg(model)
            .args(["--http-port", port])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("starting serve_onnx.py");
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if let Some((_, url)) = line.split_once(" on ") {
                    let _ = tx.send(url.trim().to_owned());
                }
            }
        });
        let url = rx
            .recv_timeout(Duration::from_secs(90))
            .expect("serve_onnx.py did not say it was serving");
        Server { child, url }
    }

    fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.kill();
    }
}

fn options(url: &str, timeout: Duration, encoding: Encoding) -> RemoteOptions {
    RemoteOptions {
        url: url.to_owned(),
        model: "mtpscnn".into(),
        version: None,
        timeout,
        token: None,
        ca_pem: None,
        encoding,
    }
}

fn local() -> Arc<Cnn> {
    Arc::new(
        rig_solve::load_cnn(None, &CnnOptions::default())
            .unwrap()
            .expect("the tests need the shipped model"),
    )
}

fn max_diff_over(a: &Array3<f32>, b: &Array3<f32>, mask: &ndarray::Array2<bool>) -> f32 {
    let mut d = 0.0f32;
    for ((y, x), &m) in mask.indexed_iter() {
        if m {
            for c in 0..3 {
                d = d.max((a[[y, x, c]] - b[[y, x, c]]).abs());
            }
        }
    }
    d
}

#[test]
fn remote_and_local_normals_agree_on_the_ball_and_a_rendered_stack() {
    let Some(python) = python() else { return };
    let ball = rig_diligent::require_data!("diligent-ball");
    let server = Server::start(&python, Path::new(MODEL), &["--threads", "2"]);
    // deploy/'s smoke test agrees (JSON and binary against ONNX Runtime, a bad input refused).
    let check = Command::new(&python)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../deploy/kserve/check_server.py"
        ))
        .args(["--url", &server.url, "--model", MODEL])
        .output()
        .unwrap();
    assert!(
        check.status.success(),
        "check_server.py: {}{}",
        String::from_utf8_lossy(&check.stdout),
        String::from_utf8_lossy(&check.stderr)
    );
    let local = local();
    let remote = RemoteCnn::new(
        local.clone(),
        options(&server.url, Duration::from_secs(120), Encoding::Binary),
        CnnOptions::default(),
        Fallback::None,
    )
    .unwrap();
    // The DiLiGenT ball: 96 distant lights, in subsets of the card's 32, tiled.
    let stack = rig_diligent::read_folder(&ball).unwrap();
    let a = local.solve(&stack).unwrap();
    let b = remote.solve(&stack).unwrap();
    let d = max_diff_over(&a, &b, &stack.mask);
    eprintln!("the ball: remote and local normals differ by at most {d:.2e}");
    assert!(d < 1e-4, "the ball: remote and local differ by {d}");
    assert!(remote.network().health().snapshot().requests >= 3);
    // A rendered stack under the rig's near LEDs (per-pixel light maps, near-field rounds),
    // once per encoding.
    let tmp = tempfile::tempdir().unwrap();
    render(tmp.path(), "lathe", "rig16", 48);
    let stack = rig_diligent::read_folder(tmp.path()).unwrap();
    let near = nearfield::Options::default();
    let want = nearfield::reconstruct(local.as_ref(), &stack, &near).unwrap();
    for encoding in [Encoding::Binary, Encoding::Json] {
        let remote = RemoteCnn::new(
            local.clone(),
            options(&server.url, Duration::from_secs(60), encoding),
            CnnOptions::default(),
            Fallback::None,
        )
        .unwrap();
        let (got, computed) = remote.reconstruct(&stack, &near, &|| false).unwrap();
        assert_eq!(computed.solver, SolverKind::Cnn);
        assert!(
            computed
                .inference
                .starts_with("remote: kserve-v2 http://127.0.0.1"),
            "{computed:?}"
        );
        let d = max_diff_over(&want.normals, &got.normals, &stack.mask);
        eprintln!("lathe, {encoding:?}: remote and local normals differ by at most {d:.2e}");
        assert!(
            d < 1e-4,
            "lathe, {encoding:?}: remote and local differ by {d}"
        );
    }
}

#[test]
fn a_slow_server_past_the_timeout_fails_or_falls_back_as_configured() {
    let Some(python) = python() else { return };
    let server = Server::start(&python, Path::new(MODEL), &["--delay-s", "3"]);
    let tmp = tempfile::tempdir().unwrap();
    render(tmp.path(), "sphere", "rig16", 32);
    let stack = rig_diligent::read_folder(tmp.path()).unwrap();
    let near = nearfield::Options::default();
    let slow = |fallback| {
        RemoteCnn::new(
            local(),
            options(&server.url, Duration::from_secs(1), Encoding::Binary),
            CnnOptions::default(),
            fallback,
        )
        .unwrap()
    };
    let r = slow(Fallback::None);
    let started = Instant::now();
    let e = r
        .reconstruct(&stack, &near, &|| false)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("did not answer within 1s") && e.contains("fallback = none"),
        "{e}"
    );
    assert!(
        started.elapsed() < Duration::from_secs(3),
        "{:?}",
        started.elapsed()
    );
    let h = r.network().health().snapshot();
    assert_eq!(h.up, Some(false));
    assert_eq!(h.failures.get(&Failure::Timeout), Some(&1));
    // With least squares behind it, the capture still gets normals, and says whose.
    let (rec, computed) = slow(Fallback::Ls)
        .reconstruct(&stack, &near, &|| false)
        .unwrap();
    assert_eq!(computed.solver, SolverKind::Ls);
    assert!(
        computed.inference.starts_with("ls fallback: "),
        "{computed:?}"
    );
    let want = nearfield::reconstruct(&rig_solve::Classical::least_squares(), &stack, &near)
        .unwrap()
        .normals;
    assert_eq!(rec.normals, want);
}

#[test]
fn a_server_killed_mid_request_falls_back_to_the_local_network() {
    let Some(python) = python() else { return };
    let mut server = Server::start(&python, Path::new(MODEL), &["--delay-s", "2"]);
    let tmp = tempfile::tempdir().unwrap();
    render(tmp.path(), "sphere", "rig16", 32);
    let stack = rig_diligent::read_folder(tmp.path()).unwrap();
    let near = nearfield::Options::default();
    let local = local();
    let r = RemoteCnn::new(
        local.clone(),
        options(&server.url, Duration::from_secs(30), Encoding::Binary),
        CnnOptions::default(),
        Fallback::Local,
    )
    .unwrap();
    // The metadata check first, so that the kill lands in the inference request.
    r.network().check().unwrap();
    let result = std::thread::scope(|s| {
        let job = s.spawn(|| r.reconstruct(&stack, &near, &|| false));
        std::thread::sleep(Duration::from_millis(700));
        server.kill();
        job.join().unwrap()
    });
    let (rec, computed) = result.unwrap();
    assert_eq!(computed.solver, SolverKind::Cnn);
    assert!(
        computed.inference.starts_with("local fallback: "),
        "{computed:?}"
    );
    let want = nearfield::reconstruct(local.as_ref(), &stack, &near).unwrap();
    assert_eq!(rec.normals, want.normals);
    let h = r.network().health().snapshot();
    assert_eq!(h.up, Some(false));
    assert_eq!(h.failures.get(&Failure::Connection), Some(&1), "{h:?}");
    // Known to be down: the next reconstruction falls back without asking the server.
    let (_, computed) = r.reconstruct(&stack, &near, &|| false).unwrap();
    assert!(
        computed
            .inference
            .starts_with("local fallback: the inference server is down ("),
        "{computed:?}"
    );
    assert_eq!(r.network().health().snapshot().failures.len(), 1);
    // Back on the same port: once a probe has seen it, captures run there again.
    let port = server.url.rsplit(':').next().unwrap().to_owned();
    let _back = Server::start_on(&python, Path::new(MODEL), &port, &[]);
    r.network().probe().unwrap();
    let (rec, computed) = r.reconstruct(&stack, &near, &|| false).unwrap();
    assert!(computed.inference.starts_with("remote: "), "{computed:?}");
    assert!(max_diff_over(&rec.normals, &want.normals, &stack.mask) < 1e-4);
}

#[test]
fn a_wrong_model_is_refused_at_start_and_a_missing_one_shows_as_down() {
    let Some(python) = python() else { return };
    let data = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../solve/tests/data"));
    // A graph of the first contract (one light direction per frame) where the card is /2.
    let server = Server::start(&python, &data.join("tiny.onnx"), &[]);
    let o = options(&server.url, Duration::from_secs(10), Encoding::Binary);
    let e = SolverSet::load_with_remote(
        SolverKind::Cnn,
        None,
        Some((o, Fallback::None)),
        &Default::default(),
    )
    .err()
    .expect("a v1 graph behind a v2 card");
    let e = format!("{e:#}");
    assert!(
        e.contains("does not fit") && e.contains("mtpscnn-onnx/1"),
        "{e}"
    );
    drop(server);
    // An output named `normal`: the contract's names are checked too.
    let server = Server::start(&python, &data.join("output_named_normal.onnx"), &[]);
    let o = options(&server.url, Duration::from_secs(10), Encoding::Binary);
    let e = SolverSet::load_with_remote(
        SolverKind::Cnn,
        None,
        Some((o, Fallback::None)),
        &Default::default(),
    )
    .err()
    .expect("an output named normal");
    assert!(format!("{e:#}").contains("\"normals\""), "{e:#}");
    // A model name the server does not have: the daemon starts (the server may be loading
    // it), logs it, and is not ready while nothing can stand in.
    let mut o = options(&server.url, Duration::from_secs(10), Encoding::Binary);
    o.model = "other".into();
    let set = SolverSet::load_with_remote(
        SolverKind::Cnn,
        None,
        Some((o, Fallback::None)),
        &Default::default(),
    )
    .unwrap();
    let c = set.component();
    assert!(!c.up, "{c:?}");
    assert_eq!(c.details["remote"], "down");
    assert!(c.details["remote_last_error"].contains("404"), "{c:?}");
}

#[test]
fn serve_with_a_remote_table_reconstructs_there_and_reports_it() {
    let Some(python) = python() else { return };
    let server = Server::start(&python, Path::new(MODEL), &[]);
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("rigd.toml");
    std::fs::write(
        &config,
        format!(
            "[remote]\nurl = \"{}\"\ntimeout = \"60s\"\nfallback = \"none\"\n",
            server.url
        ),
    )
    .unwrap();
    let addr: SocketAddr = format!("127.0.0.1:{}", free_port()).parse().unwrap();
    let data = dir.path().join("data");
    let mut child = serve(addr, &data, &["--config", config.to_str().unwrap()]);
    let done = capture_done(addr, r#"{"tag":"remote"}"#);
    let inference = done["versions"]["inference"].as_str().unwrap_or_default();
    assert!(inference.starts_with("remote: kserve-v2 "), "{done}");
    let (status, body) = http(addr, "GET", "/v1/rig", "").unwrap();
    assert_eq!(status, 200);
    let rig: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(rig["model"]["details"]["remote"], "up", "{rig}");
    assert_eq!(rig["model"]["details"]["remote_fallback"], "none");
    let (status, metrics) = http(addr, "GET", "/metrics", "").unwrap();
    assert_eq!(status, 200);
    assert!(metrics.contains("rigd_remote_up 1"), "{metrics}");
    let count = metrics
        .lines()
        .find_map(|l| l.strip_prefix("rigd_remote_request_duration_seconds_count "))
        .and_then(|n| n.trim().parse::<u64>().ok());
    assert!(count.is_some_and(|n| n >= 1), "{metrics}");
    // The server goes away: without a fallback the daemon is not ready, and says why.
    drop(server);
    let t = Instant::now();
    loop {
        let (status, body) = http(addr, "GET", "/readyz", "").unwrap();
        if status == 503 {
            assert!(body.contains("model"), "{body}");
            break;
        }
        assert!(t.elapsed() < Duration::from_secs(40), "still ready: {body}");
        std::thread::sleep(Duration::from_millis(500));
    }
    let _ = child.kill();
    let _ = child.wait();
}
