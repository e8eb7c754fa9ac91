//! The line server on port 0 against the fake rig.

use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::sync::oneshot;

use super::*;
use crate::capture::SchedulerOptions;
use crate::capture::fake::{FakeReconstructor, FakeSequencer};
use crate::record::{CaptureState, Trigger};
use crate::store::{CaptureId, Store};

struct Server {
    addr: std::net::SocketAddr,
    sched: Scheduler,
    stop: Option<oneshot::Sender<()>>,
    done: tokio::task::JoinHandle<std::io::Result<()>>,
    _dir: tempfile::TempDir,
}

async fn server(seq: FakeSequencer, opts: SchedulerOptions, robot: RobotOptions) -> Server {
    let dir = tempfile::tempdir().unwrap();
    let (store, _) = Store::open(dir.path()).unwrap();
    let sched = Scheduler::start(
        Arc::new(store),
        Arc::new(seq),
        Arc::new(FakeReconstructor::new()),
        opts,
    );
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (tx, rx) = oneshot::channel::<()>();
    let done = tokio::spawn(run(listener, sched.clone(), robot, async move {
        let _ = rx.await;
    }));
    Server {
        addr,
        sched,
        stop: Some(tx),
        done,
        _dir: dir,
    }
}

struct Client {
    rd: BufReader<OwnedReadHalf>,
    wr: OwnedWriteHalf,
}

impl Client {
    async fn connect(addr: std::net::SocketAddr) -> Client {
        let (rd, wr) = TcpStream::connect(addr).await.unwrap().into_split();
        Client {
            rd: BufReader::new(rd),
            wr,
        }
    }

    async fn send(&mut self, bytes: &[u8]) {
        self.wr.write_all(bytes).await.unwrap();
    }

    /// The next line, exactly as sent (terminator included); empty at end of stream.
    async fn line(&mut self) -> String {
        let mut s = String::new();
        tokio::time::timeout(Duration::from_secs(20), self.rd.read_line(&mut s))
            .await
            .expect("a reply within 20 s")
            .unwrap();
        s
    }
}

fn field(line: &str, k: usize) -> &str {
    line.split_ascii_whitespace().nth(k).unwrap()
}

#[tokio::test]
async fn a_capture_session_in_exact_bytes() {
    let s = server(
        FakeSequencer::new().with_frame_time(Duration::from_millis(1)),
        Default::default(),
        Default::default(),
    )
    .await;
    let mut c = Client::connect(s.addr).await;
    c.send(b"STATUS\r\n").await;
    assert_eq!(c.line().await, "STATUS idle 0 8 0\r\n");
    c.send(b"CAPTURE 41 412.5 -80 300.25 0 1 0 0 part-7\r\n")
        .await;
    let ack = c.line().await;
    assert!(
        ack.starts_with("ACK 41 ") && ack.ends_with("\r\n"),
        "{ack:?}"
    );
    let id = CaptureId::parse(field(&ack, 2)).unwrap();
    assert_eq!(c.line().await, "FRAMES 41\r\n");
    assert_eq!(c.line().await, format!("DONE 41 {id}\r\n"));
    let m = s.sched.store().get(&id).unwrap();
    assert_eq!(m.state, CaptureState::Done);
    assert_eq!(m.tag.as_deref(), Some("part-7"));
    let pose = m.pose.unwrap();
    assert_eq!(pose.position, [412.5, -80.0, 300.25]);
    assert_eq!(pose.orientation, [0.0, 1.0, 0.0, 0.0]);
    assert!(matches!(m.trigger, Trigger::Robot { seq: 41, .. }));
    // The seq is free again once DONE is read.
    c.send(b"CAPTURE 41 0 0 0 0 0 0 1\n").await;
    assert!(c.line().await.starts_with("ACK 41 "));
}

#[tokio::test]
async fn malformed_lines_get_err_and_the_connection_stays() {
    let s = server(
        FakeSequencer::new(),
        Default::default(),
        RobotOptions {
            max_line: 64,
            ..Default::default()
        },
    )
    .await;
    let mut c = Client::connect(s.addr).await;
    c.send(b"HELLO\r\n").await;
    assert_eq!(
        c.line().await,
        "ERR - bad-command unknown command \"HELLO\"; expected CAPTURE or STATUS\r\n"
    );
    c.send(b"CAPTURE 9 1 2\r\n").await;
    assert_eq!(
        c.line().await,
        "ERR 9 bad-syntax expected 7 pose numbers and an optional tag after the seq, got 2 words\r\n"
    );
    c.send(b"CAPTURE 10 1 2 3 0 0 0 3\r\n").await;
    assert_eq!(
        c.line().await,
        "ERR 10 bad-pose the orientation quaternion has length 3.0000, not 1 (order qx qy qz qw)\r\n"
    );
    c.send(&[b'A'; 200]).await;
    c.send(b"\r\n\xff\xfe\r\n\r\n\r\nSTATUS\r\n").await;
    assert_eq!(
        c.line().await,
        "ERR - line-too-long lines are at most 64 bytes\r\n"
    );
    assert_eq!(c.line().await, "ERR - bad-syntax the line is not UTF-8\r\n");
    assert_eq!(c.line().await, "STATUS idle 0 8 0\r\n");
    assert!(
        s.sched
            .store()
            .list(&Default::default())
            .unwrap()
            .items
            .is_empty()
    );
}

#[tokio::test]
async fn a_full_queue_answers_busy_and_a_seq_in_flight_is_refused() {
    let (seq, gate) = FakeSequencer::new()
        .with_frame_time(Duration::from_millis(1))
        .gated();
    let opts = SchedulerOptions {
        queue_size: 1,
        ..Default::default()
    };
    let s = server(seq, opts, Default::default()).await;
    let mut c = Client::connect(s.addr).await;
    c.send(b"CAPTURE 1 0 0 0 0 0 0 1\r\n").await;
    assert!(c.line().await.starts_with("ACK 1 "));
    while s.sched.status().capturing.is_none() {
        tokio::task::yield_now().await;
    }
    c.send(b"CAPTURE 1 0 0 0 0 0 0 1\r\n").await;
    assert_eq!(
        c.line().await,
        "ERR 1 duplicate-seq seq 1 is still in flight on this connection\r\n"
    );
    c.send(b"CAPTURE 2 0 0 0 0 0 0 1\r\nCAPTURE 3 0 0 0 0 0 0 1\r\nSTATUS\r\n")
        .await;
    assert!(c.line().await.starts_with("ACK 2 "));
    assert_eq!(c.line().await, "BUSY 3\r\n");
    assert_eq!(c.line().await, "STATUS busy 1 1 0\r\n");
    gate.add_permits(2);
    let mut rest = Vec::new();
    for _ in 0..4 {
        rest.push(c.line().await);
    }
    let order: Vec<String> = rest
        .iter()
        .map(|l| format!("{} {}", field(l, 0), field(l, 1)))
        .collect();
    // Capture 2 takes its frames while 1 may still be reconstructing, so DONE 1 may come
    // on either side of FRAMES 2; each FRAMES comes before its DONE.
    assert_eq!(order[0], "FRAMES 1");
    let pos = |l: &str| {
        order
            .iter()
            .position(|o| o == l)
            .unwrap_or_else(|| panic!("{l} in {order:?}"))
    };
    assert!(pos("FRAMES 2") < pos("DONE 2"));
    assert!(pos("DONE 1") > pos("FRAMES 1"));
    assert_eq!(order.len(), 4);
}

#[tokio::test]
async fn a_failed_capture_is_err_without_frames() {
    let s = server(
        FakeSequencer::new().fail_on(0),
        Default::default(),
        Default::default(),
    )
    .await;
    let mut c = Client::connect(s.addr).await;
    c.send(b"CAPTURE 5 0 0 0 0 0 0 1\r\n").await;
    assert!(c.line().await.starts_with("ACK 5 "));
    assert_eq!(
        c.line().await,
        "ERR 5 sequencer camera: no frame within 1 s (unplugged?)\r\n"
    );
}

#[tokio::test]
async fn shutdown_closes_connections_and_returns() {
    let mut s = server(FakeSequencer::new(), Default::default(), Default::default()).await;
    let mut c = Client::connect(s.addr).await;
    c.send(b"STATUS\r\n").await;
    assert!(c.line().await.starts_with("STATUS "));
    s.stop.take().unwrap().send(()).unwrap();
    s.done.await.unwrap().unwrap();
    assert_eq!(c.line().await, "", "the server closed the connection");
}

#[tokio::test]
async fn connections_past_the_limit_are_told_and_closed() {
    let robot = RobotOptions {
        max_connections: 1,
        ..Default::default()
    };
    let s = server(FakeSequencer::new(), Default::default(), robot).await;
    let mut first = Client::connect(s.addr).await;
    first.send(b"STATUS\r\n").await;
    assert!(first.line().await.starts_with("STATUS "));
    let mut second = Client::connect(s.addr).await;
    assert_eq!(
        second.line().await,
        "ERR - busy too many robot connections (at most 1)\r\n"
    );
    assert_eq!(second.line().await, "");
}

#[tokio::test]
async fn addresses_outside_the_allow_list_are_told_and_closed() {
    let robot = RobotOptions {
        allow: vec!["10.0.0.0/8".parse().unwrap()],
        ..Default::default()
    };
    let s = server(FakeSequencer::new(), Default::default(), robot).await;
    let mut c = Client::connect(s.addr).await;
    assert_eq!(
        c.line().await,
        "ERR - forbidden 127.0.0.1 may not connect: it is not in robot.allow\r\n"
    );
    assert_eq!(c.line().await, "", "closed before a line is read");
    // Listed, the same client is served.
    let robot = RobotOptions {
        allow: vec![
            "10.0.0.0/8".parse().unwrap(),
            "127.0.0.1/32".parse().unwrap(),
        ],
        ..Default::default()
    };
    let s = server(FakeSequencer::new(), Default::default(), robot).await;
    let mut c = Client::connect(s.addr).await;
    c.send(b"STATUS\r\n").await;
    assert!(c.line().await.starts_with("STATUS "));
}

#[tokio::test]
async fn an_idle_connection_is_told_and_closed_but_not_while_a_capture_runs() {
    let robot = RobotOptions {
        idle_timeout: Duration::from_millis(300),
        ..Default::default()
    };
    // Frames slow enough that the capture outlasts the idle timeout.
    let seq = FakeSequencer::new().with_frame_time(Duration::from_millis(60));
    let s = server(seq, Default::default(), robot).await;
    let mut c = Client::connect(s.addr).await;
    c.send(b"CAPTURE 1 0 0 0 0 0 0 1\r\n").await;
    assert!(c.line().await.starts_with("ACK 1 "));
    assert!(c.line().await.starts_with("FRAMES 1"));
    assert!(
        c.line().await.starts_with("DONE 1 "),
        "kept open while it ran"
    );
    // Then silence: closed after the timeout, with a reason.
    assert_eq!(c.line().await, "ERR - idle no line for 0.3 s; closing\r\n");
    assert_eq!(c.line().await, "");
    // The slot is free again.
    let mut d = Client::connect(s.addr).await;
    d.send(b"STATUS\r\n").await;
    assert!(d.line().await.starts_with("STATUS "));
}
