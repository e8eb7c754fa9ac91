//! The HTTP server's own limits, over real sockets: a client that dribbles its request's
//! head is cut off after the header-read timeout, and connections past the cap wait until
//! one closes.

use std::net::SocketAddr;
use std::time::Duration;

use rigd::capture::SchedulerOptions;
use rigd::http::HttpOptions;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

use crate::http_support::{Api, fakes};

async fn serve(opts: HttpOptions) -> (Api, SocketAddr, CancellationToken, JoinHandle<()>) {
    let (s, r) = fakes();
    let api = Api::with(s, r, SchedulerOptions::default(), opts).await;
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let stop = CancellationToken::new();
    let task = tokio::spawn(rigd::http::run(
        listener,
        api.state.clone(),
        stop.clone().cancelled_owned(),
    ));
    let task = tokio::spawn(async move { task.await.unwrap().unwrap() });
    (api, addr, stop, task)
}

const HEALTHZ: &[u8] = b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n";

/// Everything the server sends until it closes, or `None` if it says nothing for `wait`.
async fn answer(c: &mut TcpStream, wait: Duration) -> Option<String> {
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        match tokio::time::timeout(wait, c.read(&mut buf)).await {
            Err(_) => return None,
            Ok(Ok(0)) | Ok(Err(_)) => return Some(String::from_utf8_lossy(&out).into_owned()),
            Ok(Ok(n)) => out.extend_from_slice(&buf[..n]),
        }
    }
}

#[tokio::test]
async fn a_client_that_dribbles_its_headers_is_cut_off() {
    let (_api, addr, stop, task) = serve(HttpOptions {
        header_read_timeout: Duration::from_millis(300),
        ..HttpOptions::default()
    })
    .await;
    let mut slow = TcpStream::connect(addr).await.unwrap();
    slow.write_all(b"GET /healthz HTTP/1.1\r\nHost: 127.0")
        .await
        .unwrap();
    // Closed (hyper may first answer 408) well before the 10 s we wait.
    let got = answer(&mut slow, Duration::from_secs(10))
        .await
        .expect("the half-sent request is cut off");
    assert!(
        got.is_empty() || got.starts_with("HTTP/1.1 408"),
        "cut off, not served: {got:?}"
    );
    // A whole request is served as ever.
    let mut ok = TcpStream::connect(addr).await.unwrap();
    ok.write_all(HEALTHZ).await.unwrap();
    let got = answer(&mut ok, Duration::from_secs(10)).await.unwrap();
    assert!(got.starts_with("HTTP/1.1 200"), "{got:?}");
    stop.cancel();
    task.await.unwrap();
}

#[tokio::test]
async fn connections_past_the_cap_wait_for_a_free_slot() {
    let (_api, addr, stop, task) = serve(HttpOptions {
        max_connections: 2,
        ..HttpOptions::default()
    })
    .await;
    // Two open connections that have sent nothing take both slots.
    let held: Vec<TcpStream> = vec![
        TcpStream::connect(addr).await.unwrap(),
        TcpStream::connect(addr).await.unwrap(),
    ];
    tokio::time::sleep(Duration::from_millis(100)).await;
    let mut third = TcpStream::connect(addr).await.unwrap(); // the kernel's backlog
    third.write_all(HEALTHZ).await.unwrap();
    assert_eq!(
        answer(&mut third, Duration::from_millis(500)).await,
        None,
        "a third connection is not served while two hold the slots"
    );
    drop(held);
    let got = answer(&mut third, Duration::from_secs(10))
        .await
        .expect("served once a slot is free");
    assert!(got.starts_with("HTTP/1.1 200"), "{got:?}");
    stop.cancel();
    task.await.unwrap();
}

/// Reads into `seen` until it holds `needle`; the stream may not close or stall 10 s.
async fn read_until(c: &mut TcpStream, seen: &mut String, needle: &str) {
    let mut buf = [0u8; 4096];
    while !seen.contains(needle) {
        let n = tokio::time::timeout(Duration::from_secs(10), c.read(&mut buf))
            .await
            .unwrap_or_else(|_| panic!("no {needle:?} in 10 s: {seen:?}"))
            .unwrap();
        assert!(n > 0, "closed before {needle:?}: {seen:?}");
        seen.push_str(&String::from_utf8_lossy(&buf[..n]));
    }
}

#[tokio::test]
async fn an_event_stream_outlives_the_header_timeout() {
    let (api, addr, stop, task) = serve(HttpOptions {
        header_read_timeout: Duration::from_millis(200),
        keep_alive: Duration::from_secs(60),
        ..HttpOptions::default()
    })
    .await;
    let mut c = TcpStream::connect(addr).await.unwrap();
    c.write_all(b"GET /v1/events HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        .await
        .unwrap();
    let mut seen = String::new();
    read_until(&mut c, &mut seen, "\r\n\r\n").await;
    assert!(seen.starts_with("HTTP/1.1 200"), "{seen:?}");
    // Five header timeouts pass with nothing on the stream; it must still be open.
    tokio::time::sleep(Duration::from_secs(1)).await;
    api.capture("{}").await;
    read_until(&mut c, &mut seen, "event: state").await;
    drop(c);
    stop.cancel();
    task.await.unwrap();
}
