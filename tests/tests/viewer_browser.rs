//! The web viewer in a real browser: headless Chromium, driven over WebDriver
//! (`chromedriver`, with the `fantoccini` client), against `rigd serve` on the simulated rig
//! on ephemeral ports.
//!
//! Without `chromedriver` on `PATH` (or `RIG_CHROMEDRIVER`) the tests say so and pass, unless
//! `RIG_REQUIRE_BROWSER=1` (as in CI), where that is a failure. Each test takes screenshots
//! of the pages it visits into `RIG_SCREENSHOTS` (default: a folder under Cargo's target
//! directory); the README's come from `RIG_SCREENSHOTS=docs/screenshots`.

use std::net::{SocketAddr, TcpListener};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::{Client, ClientBuilder, Locator};
use rigd::config::Config;
use rigd::serve::Server;
use serde_json::{Value, json};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

const TOKEN: &str = "viewer-test-token";

/// `rigd serve` in-process on an ephemeral port.
struct Daemon {
    http: SocketAddr,
    data: PathBuf,
    stop: oneshot::Sender<()>,
    task: JoinHandle<()>,
}

async fn daemon(data: &Path, token: Option<&str>) -> Daemon {
    let mut c = Config::defaults(&|_| None);
    c.listen = "127.0.0.1:0".parse().unwrap();
    c.robot_listen = None;
    c.data = data.to_owned();
    c.token = token.map(str::to_owned);
    let server = Server::bind(c).await.expect("rigd binds");
    let http = server.http_addr();
    let (stop, rx) = oneshot::channel::<()>();
    let task = tokio::spawn(async move {
        server
            .run(async move {
                let _ = rx.await;
            })
            .await
            .expect("rigd runs");
    });
    Daemon {
        http,
        data: data.to_owned(),
        stop,
        task,
    }
}

impl Daemon {
    fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.http)
    }

    async fn json(&self, path: &str) -> Value {
        let r = reqwest::get(self.url(path)).await.unwrap();
        assert!(r.status().is_success(), "GET {path}: {}", r.status());
        r.json().await.unwrap()
    }

    async fn shutdown(self) {
        let _ = self.stop.send(());
        self.task.await.unwrap();
    }
}

/// chromedriver and one headless Chromium session.
struct Browser {
    driver: Child,
    webdriver: String,
    client: Client,
    shots: PathBuf,
}

fn chromedriver() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("RIG_CHROMEDRIVER") {
        return Some(PathBuf::from(p));
    }
    std::env::split_paths(&std::env::var_os("PATH")?)
        .map(|d| d.join("chromedriver"))
        .find(|p| p.is_file())
}

/// The browser, or `None` (and a note) where none is installed and none is required.
async fn browser() -> Option<Browser> {
    let Some(exe) = chromedriver() else {
        assert!(
            std::env::var("RIG_REQUIRE_BROWSER").as_deref() != Ok("1"),
            "RIG_REQUIRE_BROWSER=1 but no chromedriver on PATH (Debian: chromium chromium-driver)"
        );
        eprintln!(
            "skipped: no chromedriver on PATH (Debian: apt install chromium chromium-driver)"
        );
        return None;
    };
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let driver = Command::new(&exe)
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("starting {}: {e}", exe.display()));
    let webdriver = format!("http://127.0.0.1:{port}");
    let t0 = Instant::now();
    while reqwest::get(format!("{webdriver}/status")).await.is_err() {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "chromedriver did not start"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let mut chrome = json!({
        "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                 "--window-size=1280,1400", "--hide-scrollbars"],
    });
    if Path::new("/usr/bin/chromium").exists() {
        chrome["binary"] = json!("/usr/bin/chromium");
    }
    let caps = json!({
        "browserName": "chrome",
        "goog:chromeOptions": chrome,
        "goog:loggingPrefs": { "browser": "ALL" },
    });
    let client = ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
        .capabilities(caps.as_object().unwrap().clone())
        .connect(&webdriver)
        .await
        .expect("a Chromium session");
    let shots = std::env::var_os("RIG_SCREENSHOTS")
        .map(|p| {
            let p = PathBuf::from(p);
            if p.is_absolute() {
                p
            } else {
                Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(p)
            }
        })
        .unwrap_or_else(|| Path::new(env!("CARGO_TARGET_TMPDIR")).join("viewer-screenshots"));
    std::fs::create_dir_all(&shots).unwrap();
    Some(Browser {
        driver,
        webdriver,
        client,
        shots,
    })
}

impl Browser {
    /// Opens `url` and waits until the page says it has drawn `page`.
    async fn open(&self, url: &str, page: &str) {
        self.client.goto(url).await.unwrap();
        self.ready(page).await;
    }

    async fn ready(&self, page: &str) {
        self.until(
            &format!("return document.body.dataset.ready === {page:?}"),
            Duration::from_secs(60),
        )
        .await;
    }

    async fn js(&self, script: &str) -> Value {
        self.client.execute(script, vec![]).await.unwrap()
    }

    /// Polls `script` (returning a boolean) until it is true; panics with the page's
    /// banner and errors when it never is.
    async fn until(&self, script: &str, timeout: Duration) {
        let t0 = Instant::now();
        loop {
            if self.js(script).await == json!(true) {
                return;
            }
            if t0.elapsed() > timeout {
                let why = self
                    .js("return [document.body.dataset.page, document.getElementById('banner').innerText, window.rigErrors]")
                    .await;
                panic!("{script} never held (page, banner, errors: {why})");
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    async fn find(&self, css: &str) -> fantoccini::elements::Element {
        self.client.find(Locator::Css(css)).await.unwrap()
    }

    async fn click(&self, css: &str) {
        self.find(css).await.click().await.unwrap();
    }

    async fn screenshot(&self, name: &str) {
        self.js("window.scrollTo(0, 0); return true").await;
        let png = self.client.screenshot().await.unwrap();
        std::fs::write(self.shots.join(name), png).unwrap();
    }

    /// The browser's console since the last call, less what `allowed` accepts, and the
    /// page's own record of errors: both must be empty.
    async fn assert_no_errors(&self, allowed: impl Fn(&str) -> bool) {
        let recorded = self
            .js("return window.rigErrors || ['errors.js did not run']")
            .await;
        assert_eq!(recorded, json!([]), "the page recorded errors");
        let sid = self.client.session_id().await.unwrap().unwrap();
        let log: Value = reqwest::Client::new()
            .post(format!("{}/session/{sid}/se/log", self.webdriver))
            .json(&json!({ "type": "browser" }))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let bad: Vec<&Value> = log["value"]
            .as_array()
            .expect("chromedriver's browser log")
            .iter()
            .filter(|e| e["level"] == "SEVERE" || e["level"] == "WARNING")
            .filter(|e| !allowed(e["message"].as_str().unwrap_or_default()))
            .collect();
        assert!(bad.is_empty(), "console errors: {bad:#?}");
    }

    async fn close(mut self) {
        self.client.close().await.unwrap();
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}

/// The pixels of the image `css` as the page decoded them, RGBA.
async fn image_pixels(b: &Browser, css: &str) -> (u32, u32, Vec<u8>) {
    b.until(
        &format!("const i = document.querySelector({css:?}); return !!i && i.complete && i.naturalWidth > 0"),
        Duration::from_secs(30),
    )
    .await;
    let v = b
        .js(&format!(
            "const i = document.querySelector({css:?});
             const c = document.createElement('canvas');
             c.width = i.naturalWidth; c.height = i.naturalHeight;
             const x = c.getContext('2d'); x.drawImage(i, 0, 0);
             return [c.width, c.height, Array.from(x.getImageData(0, 0, c.width, c.height).data)];"
        ))
        .await;
    let px = v[2]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as u8)
        .collect();
    (
        v[0].as_u64().unwrap() as u32,
        v[1].as_u64().unwrap() as u32,
        px,
    )
}

/// A canvas's RGBA pixels.
async fn canvas_pixels(b: &Browser, id: &str) -> Vec<u8> {
    let v = b
        .js(&format!(
            "const c = document.getElementById({id:?});
             return Array.from(c.getContext('2d').getImageData(0, 0, c.width, c.height).data);"
        ))
        .await;
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as u8)
        .collect()
}

/// Pixels (of RGBA data) that are not black.
fn lit(px: &[u8]) -> usize {
    px.chunks(4)
        .filter(|p| p[..3].iter().any(|&c| c > 0))
        .count()
}

/// The RGBA pixels of a PNG (8-bit grey, RGB or RGBA).
fn decode_png(bytes: &[u8]) -> (u32, u32, Vec<u8>) {
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND);
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size().unwrap()];
    let info = r.next_frame(&mut buf).unwrap();
    assert_eq!(info.bit_depth, png::BitDepth::Eight, "an 8-bit view");
    let ch = info.color_type.samples();
    let mut rgba = Vec::new();
    for p in buf[..info.buffer_size()].chunks(ch) {
        match ch {
            1 => rgba.extend([p[0], p[0], p[0], 255]),
            2 => rgba.extend([p[0], p[0], p[0], p[1]]),
            3 => rgba.extend([p[0], p[1], p[2], 255]),
            _ => rgba.extend(&p[..4]),
        }
    }
    (info.width, info.height, rgba)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_viewer_captures_shows_relights_uploads_and_deletes() {
    let Some(b) = browser().await else { return };
    let dir = tempfile::tempdir().unwrap();
    let d = daemon(dir.path(), None).await;
    let none = |_: &str| false;

    // The rig page: every part up, live.
    b.open(&d.url("/"), "rig").await;
    let cards = b.find("#rig-cards").await.text().await.unwrap();
    for part in ["LED controller", "Camera", "Model", "Queue", "ready"] {
        assert!(cards.contains(part), "the rig page shows {part}: {cards}");
    }
    b.screenshot("rig.png").await;
    b.assert_no_errors(none).await;

    // A capture from the form, followed live to done.
    b.open(&d.url("/#/capture"), "capture").await;
    b.find("#cap-tag").await.send_keys("browser").await.unwrap();
    b.click("#capture-button").await;
    b.until(
        "const s = document.querySelector('#progress-state [data-state]'); return !!s && s.dataset.state === 'done'",
        Duration::from_secs(120),
    )
    .await;
    b.until(
        "const i = document.getElementById('progress-normal'); return !!i && i.complete && i.naturalWidth > 0",
        Duration::from_secs(30),
    )
    .await;
    b.screenshot("capture.png").await;
    let id = b.find("#progress-link").await.text().await.unwrap();
    let meta = d.json(&format!("/v1/captures/{id}")).await;
    assert_eq!(meta["state"], "done");
    assert_eq!(meta["tag"], "browser");
    let frames = meta["stack"]["frames"].as_u64().unwrap();
    let shown = b
        .js("return document.querySelectorAll('#progress-frames img').length")
        .await;
    assert_eq!(shown, json!(frames), "a thumbnail per frame");
    b.assert_no_errors(none).await;

    // The capture's page: the normal map is normal.png, pixel for pixel.
    b.open(&d.url(&format!("/#/captures/{id}")), "captures")
        .await;
    b.until(
        "return !!document.getElementById('relight')",
        Duration::from_secs(30),
    )
    .await;
    let png = reqwest::get(d.url(&format!("/v1/captures/{id}/normal.png")))
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    let want = decode_png(&png);
    let got = image_pixels(&b, "#normal-map").await;
    assert_eq!((got.0, got.1), (want.0, want.1), "the normal map's size");
    assert!(
        got.2 == want.2,
        "the page's normal map differs from normal.png"
    );

    // Relighting draws the object, and moving the light changes it.
    let object = meta["quality"]["object_pixels"].as_u64().unwrap() as usize;
    let before = canvas_pixels(&b, "relight").await;
    assert!(
        lit(&before) * 10 >= object * 8,
        "relighting lights {} of {object} object pixels",
        lit(&before)
    );
    let canvas = b.find("#relight").await;
    canvas.click().await.unwrap();
    let light0 = canvas.attr("data-light").await.unwrap();
    for _ in 0..12 {
        canvas.send_keys("\u{E014}").await.unwrap(); // ArrowRight
    }
    let light1 = canvas.attr("data-light").await.unwrap();
    assert_ne!(light0, light1, "the arrow keys move the light");
    let after = canvas_pixels(&b, "relight").await;
    let changed = before
        .chunks(4)
        .zip(after.chunks(4))
        .filter(|(a, b)| a[..3].iter().zip(&b[..3]).any(|(x, y)| x.abs_diff(*y) > 8))
        .count();
    assert!(
        changed * 2 >= object,
        "moving the light changed {changed} of {object} object pixels"
    );

    // The error map computed in the page agrees with the daemon's quality report.
    let mean: f64 = b
        .find("#error-map")
        .await
        .attr("data-mean")
        .await
        .unwrap()
        .unwrap()
        .parse()
        .unwrap();
    let reported = meta["quality"]["ground_truth"]["mean_deg"]
        .as_f64()
        .unwrap();
    assert!(
        (mean - reported).abs() < 0.05,
        "page mean error {mean} vs the daemon's {reported}"
    );
    assert!(
        lit(&canvas_pixels(&b, "depth-view").await) > 1000,
        "the 3D view draws the depth"
    );
    let strip = b
        .js("return document.querySelectorAll('#frame-strip button').length")
        .await;
    assert_eq!(strip, json!(frames + 1), "the frames and the dark frame");
    b.screenshot("capture-page.png").await;
    b.assert_no_errors(none).await;

    // Reconstruct: the stored capture's DiLiGenT folder, uploaded through the page.
    b.open(&d.url("/#/reconstruct"), "reconstruct").await;
    let folder = d.data.join("captures").join(&id);
    let mut files: Vec<String> = std::fs::read_dir(&folder)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .map(|p| p.to_str().unwrap().to_owned())
        .collect();
    files.sort();
    b.find("#upload-files")
        .await
        .send_keys(&files.join("\n"))
        .await
        .unwrap();
    b.until(
        &format!("return document.getElementById('upload-summary').textContent.startsWith('{frames} frames')"),
        Duration::from_secs(10),
    )
    .await;
    b.find("#upload-tag")
        .await
        .send_keys("uploaded")
        .await
        .unwrap();
    b.screenshot("reconstruct.png").await;
    b.click("#upload-button").await;
    b.until(
        &format!(
            "return location.hash.startsWith('#/captures/') && location.hash !== '#/captures/{id}'"
        ),
        Duration::from_secs(120),
    )
    .await;
    b.ready("captures").await;
    let up: String = b
        .js("return location.hash.slice('#/captures/'.length)")
        .await
        .as_str()
        .unwrap()
        .to_owned();
    let upm = d.json(&format!("/v1/captures/{up}")).await;
    assert_eq!(upm["tag"], "uploaded");
    assert_eq!(upm["trigger"]["kind"], "upload");
    image_pixels(&b, "#normal-map").await;
    b.assert_no_errors(none).await;

    // The list shows both with their normal maps; deleting asks first.
    b.open(&d.url("/#/captures"), "captures").await;
    b.until(
        "return Array.from(document.querySelectorAll('#captures-list img')).filter(i => i.complete && i.naturalWidth > 0).length === 2",
        Duration::from_secs(30),
    )
    .await;
    b.screenshot("captures.png").await;
    b.click(&format!("[data-id=\"{up}\"] button.delete")).await;
    b.until(
        "return document.getElementById('confirm-dialog').open",
        Duration::from_secs(5),
    )
    .await;
    b.click("#confirm-ok").await;
    b.until(
        &format!("return !document.querySelector('[data-id=\"{up}\"]') && document.querySelectorAll('#captures-list [data-id]').length === 1"),
        Duration::from_secs(20),
    )
    .await;
    let gone = reqwest::get(d.url(&format!("/v1/captures/{up}")))
        .await
        .unwrap()
        .status();
    assert_eq!(gone, 404, "the deleted capture is gone");
    b.assert_no_errors(none).await;

    // A tablet at the rig, upright: every page fits its width (no sideways scrolling).
    b.client.set_window_size(820, 1180).await.unwrap();
    for (hash, page) in [
        ("#/", "rig"),
        ("#/capture", "capture"),
        ("#/captures", "captures"),
        ("#/reconstruct", "reconstruct"),
        (&*format!("#/captures/{id}"), "captures"),
    ] {
        b.open(&d.url(&format!("/{hash}")), page).await;
        let fits = b
            .js("return document.documentElement.scrollWidth <= window.innerWidth")
            .await;
        assert_eq!(fits, json!(true), "{hash} is wider than a tablet");
    }
    b.screenshot("tablet.png").await;
    b.assert_no_errors(none).await;

    b.close().await;
    d.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_a_token_the_page_asks_for_it_and_shows_a_refusal() {
    let Some(b) = browser().await else { return };
    let dir = tempfile::tempdir().unwrap();
    let d = daemon(dir.path(), Some(TOKEN)).await;
    // The browser logs each refused request as a failed resource: those are expected here.
    let refused = |m: &str| m.contains("status of 401");

    b.open(&d.url("/#/capture"), "capture").await;
    b.click("#capture-button").await;
    b.until(
        "return document.getElementById('token-dialog').open",
        Duration::from_secs(10),
    )
    .await;
    let reason = b.find("#token-reason").await.text().await.unwrap();
    assert!(reason.contains("needs an access token"), "{reason}");
    b.screenshot("token.png").await;
    b.click("#token-cancel").await;
    b.until(
        "return !document.getElementById('banner').hidden",
        Duration::from_secs(10),
    )
    .await;
    let banner = b.find("#banner-text").await.text().await.unwrap();
    assert!(
        banner.contains("Refused") && banner.contains("access token"),
        "the refusal is shown: {banner}"
    );
    let list = d.json("/v1/captures").await;
    assert_eq!(
        list["items"],
        json!([]),
        "nothing was captured without the token"
    );

    // A wrong token is refused too, with its own message; the right one is kept and used.
    b.click("#capture-button").await;
    b.until(
        "return document.getElementById('token-dialog').open",
        Duration::from_secs(10),
    )
    .await;
    b.find("#token-input")
        .await
        .send_keys("wrong")
        .await
        .unwrap();
    b.click("#token-ok").await;
    b.until(
        "return document.getElementById('banner-text').textContent.includes('not accepted')",
        Duration::from_secs(10),
    )
    .await;
    b.js("sessionStorage.clear(); return true").await;
    b.click("#capture-button").await;
    b.until(
        "return document.getElementById('token-dialog').open",
        Duration::from_secs(10),
    )
    .await;
    b.find("#token-input").await.send_keys(TOKEN).await.unwrap();
    b.click("#token-ok").await;
    b.until(
        "const s = document.querySelector('#progress-state [data-state]'); return !!s && s.dataset.state === 'done'",
        Duration::from_secs(120),
    )
    .await;
    let list = d.json("/v1/captures").await;
    assert_eq!(list["items"].as_array().unwrap().len(), 1);
    b.assert_no_errors(refused).await;

    b.close().await;
    d.shutdown().await;
}
