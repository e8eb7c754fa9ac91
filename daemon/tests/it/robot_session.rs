//! The simulated robot (rig-sim) against the robot line server backed by the scheduler,
//! with the fake rig and solver: a walk over three poses, and BUSY when the queue is full.

use std::sync::Arc;
use std::time::Duration;

use rig_sim::robot::{Outcome, Pose, Reply, SimRobot};
use rigd::capture::fake::{FakeReconstructor, FakeSequencer};
use rigd::capture::{Event, Scheduler, SchedulerOptions};
use rigd::record::{CaptureState, Trigger};
use rigd::robot::{self, RobotOptions};
use rigd::store::{CaptureId, Store};
use tokio::net::TcpListener;

struct Rig {
    addr: std::net::SocketAddr,
    sched: Scheduler,
    _dir: tempfile::TempDir,
}

async fn rig(seq: FakeSequencer, rec: FakeReconstructor, opts: SchedulerOptions) -> Rig {
    let dir = tempfile::tempdir().unwrap();
    let (store, _) = Store::open(dir.path()).unwrap();
    let sched = Scheduler::start(Arc::new(store), Arc::new(seq), Arc::new(rec), opts);
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(robot::run(
        listener,
        sched.clone(),
        RobotOptions::default(),
        std::future::pending::<()>(),
    ));
    Rig {
        addr,
        sched,
        _dir: dir,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_walks_three_poses_moving_on_before_reconstruction_ends() {
    let (rec, gate) = FakeReconstructor::new().gated();
    let seq = FakeSequencer::new().with_frame_time(Duration::from_millis(2));
    let opts = SchedulerOptions {
        workers: 2,
        ..Default::default()
    };
    let r = rig(seq, rec, opts).await;
    // No reconstruction may finish until all three captures have their frames: the walk
    // can only get past every pose if FRAMES comes before DONE.
    let mut events = r.sched.subscribe();
    let opener = tokio::spawn(async move {
        let mut captured = 0;
        while captured < 3 {
            if let Ok(Event::State {
                state: CaptureState::Captured,
                ..
            }) = events.recv().await
            {
                captured += 1;
            }
        }
        gate.open(3);
    });
    let poses = [
        Pose::at(400.0, -50.0, 300.0),
        Pose {
            position: [420.0, -50.0, 300.0],
            orientation: [0.0, 0.0, 0.3826834, 0.9238795],
        },
        Pose::at(440.0, -50.0, 310.5),
    ];
    let addr = r.addr;
    let (steps, transcript) = tokio::task::spawn_blocking(move || {
        let mut robot = SimRobot::connect(addr).unwrap();
        let steps = robot.walk(&poses, Some("bracket-7")).unwrap();
        (steps, robot.transcript().to_vec())
    })
    .await
    .unwrap();
    opener.await.unwrap();
    println!("{}", transcript.join("\n"));

    assert_eq!(steps.len(), 3);
    for (step, pose) in steps.iter().zip(&poses) {
        let Outcome::Done { id } = &step.outcome else {
            panic!("{step:?}");
        };
        assert!(step.frames);
        let m = r.sched.store().get(&CaptureId::parse(id).unwrap()).unwrap();
        assert_eq!(m.state, CaptureState::Done);
        let stored = m.pose.unwrap();
        assert_eq!(stored.position, pose.position);
        assert_eq!(stored.orientation, pose.orientation);
        assert_eq!(m.tag.as_deref(), Some("bracket-7"));
        assert!(matches!(m.trigger, Trigger::Robot { seq, .. } if seq == step.seq));
        assert!(m.quality.ground_truth.unwrap().mean_deg < 0.5);
    }
    // Each FRAMES came before the next CAPTURE; the DONEs came only after the last one.
    let at = |prefix: &str| {
        transcript
            .iter()
            .position(|l| l.starts_with(prefix))
            .unwrap()
    };
    assert!(at("< FRAMES 1") < at("> CAPTURE 2"));
    assert!(at("< FRAMES 2") < at("> CAPTURE 3"));
    assert!(at("> CAPTURE 3") < at("< DONE 1"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_queue_answers_busy_over_tcp() {
    let (seq, gate) = FakeSequencer::new()
        .with_frame_time(Duration::from_millis(1))
        .gated();
    let opts = SchedulerOptions {
        queue_size: 1,
        ..Default::default()
    };
    let r = rig(seq, FakeReconstructor::new(), opts).await;
    let addr = r.addr;
    let sched = r.sched.clone();
    let (first, replies, status) = tokio::task::spawn_blocking(move || {
        let mut robot = SimRobot::connect(addr).unwrap();
        let first = robot.capture(&Pose::at(0.0, 0.0, 300.0), None).unwrap();
        let ack = robot.read_reply().unwrap();
        // Wait until the first capture holds the rig, so the second one queues.
        while sched.status().capturing.is_none() {
            std::thread::sleep(Duration::from_millis(1));
        }
        robot.capture(&Pose::at(1.0, 0.0, 300.0), None).unwrap();
        robot.capture(&Pose::at(2.0, 0.0, 300.0), None).unwrap();
        let replies = vec![
            ack,
            robot.read_reply().unwrap(),
            robot.read_reply().unwrap(),
        ];
        let mut other = SimRobot::connect(addr).unwrap();
        let status = other.status().unwrap();
        (first, replies, status)
    })
    .await
    .unwrap();
    assert!(matches!(&replies[0], Reply::Ack { seq, .. } if *seq == first));
    assert!(matches!(&replies[1], Reply::Ack { seq: 2, .. }));
    assert_eq!(replies[2], Reply::Busy { seq: 3 });
    assert_eq!(status, "busy 1 1 0");
    gate.add_permits(2);
    // Nothing was stored for the refused request.
    let mut done = 0;
    for _ in 0..200 {
        let page = r.sched.store().list(&Default::default()).unwrap();
        assert_eq!(page.items.len(), 2);
        done = page
            .items
            .iter()
            .filter(|m| m.state == CaptureState::Done)
            .count();
        if done == 2 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(done, 2);
}
