//! Scheduler tests against the fakes. Tests that only wait on virtual sleeps run with
//! paused time; tests that hold a capture at a gate run in real time (paused time would
//! jump to the capture timeout while the store's blocking threads work) and assert order,
//! never durations.

use std::collections::HashSet;
use std::sync::Arc;
use std::time::Duration;

use rig_solve::SolverKind;
use tokio::sync::broadcast;

use super::fake::{FakeReconstructor, FakeSequencer};
use super::*;
use crate::record::{CaptureRequest, CaptureState, FailureKind, Trigger};
use crate::store::{CaptureId, Store};

struct Rig {
    sched: Scheduler,
    seq: Arc<FakeSequencer>,
    rec: Arc<FakeReconstructor>,
    _dir: tempfile::TempDir,
}

fn rig(seq: FakeSequencer, rec: FakeReconstructor, opts: SchedulerOptions) -> Rig {
    let dir = tempfile::tempdir().unwrap();
    let (store, _) = Store::open(dir.path()).unwrap();
    let seq = Arc::new(seq);
    let rec = Arc::new(rec);
    let sched = Scheduler::start(Arc::new(store), seq.clone(), rec.clone(), opts);
    Rig {
        sched,
        seq,
        rec,
        _dir: dir,
    }
}

fn tagged(tag: &str) -> CaptureRequest {
    CaptureRequest {
        tag: Some(tag.into()),
        ..Default::default()
    }
}

/// Events until every capture in `ids` is final.
async fn until_final(rx: &mut broadcast::Receiver<Event>, ids: &[CaptureId]) -> Vec<Event> {
    let mut open: HashSet<CaptureId> = ids.iter().cloned().collect();
    let mut out = Vec::new();
    while !open.is_empty() {
        let e = rx.recv().await.expect("no event lost");
        if let Event::State { id, state, .. } = &e
            && state.is_final()
        {
            open.remove(id);
        }
        out.push(e);
    }
    out
}

fn states_of(events: &[Event], id: &CaptureId) -> Vec<CaptureState> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::State { id: i, state, .. } if i == id => Some(*state),
            _ => None,
        })
        .collect()
}

#[tokio::test(start_paused = true)]
async fn captures_run_one_at_a_time_in_order_through_every_state() {
    let r = rig(
        FakeSequencer::new(),
        FakeReconstructor::new(),
        SchedulerOptions::default(),
    );
    let mut rx = r.sched.subscribe();
    let mut ids = Vec::new();
    for k in 0..3 {
        ids.push(
            r.sched
                .submit(tagged(&format!("o{k}")), Trigger::Http)
                .await
                .unwrap()
                .id()
                .clone(),
        );
    }
    let events = until_final(&mut rx, &ids).await;
    use CaptureState::*;
    for id in &ids {
        assert_eq!(
            states_of(&events, id),
            [Queued, Capturing, Captured, Reconstructing, Done]
        );
        let frames: Vec<_> = events
            .iter()
            .filter_map(|e| match e {
                Event::Frame {
                    id: i,
                    index,
                    total,
                    led,
                } if i == id => Some((*index, *total, *led)),
                _ => None,
            })
            .collect();
        assert_eq!(frames.len(), 9);
        assert_eq!(frames[0], (0, 9, None));
        assert_eq!(frames[8], (8, 9, Some(rig_proto::Led::new(7))));
    }
    // FIFO, and each capture's frames come between its capturing and captured events.
    let starts: Vec<&CaptureId> = events
        .iter()
        .filter_map(|e| match e {
            Event::State {
                id,
                state: Capturing,
                ..
            } => Some(id),
            _ => None,
        })
        .collect();
    assert_eq!(starts, ids.iter().collect::<Vec<_>>());
    for id in &ids {
        let pos = |want: CaptureState| {
            events
                .iter()
                .position(
                    |e| matches!(e, Event::State { id: i, state, .. } if i == id && *state == want),
                )
                .unwrap()
        };
        let first_frame = events
            .iter()
            .position(|e| matches!(e, Event::Frame { id: i, .. } if i == id))
            .unwrap();
        let last_frame = events
            .iter()
            .rposition(|e| matches!(e, Event::Frame { id: i, .. } if i == id))
            .unwrap();
        assert!(pos(Capturing) < first_frame && last_frame < pos(Captured));
    }
    assert_eq!(r.seq.max_concurrent(), 1);
    assert!(!r.seq.leds_on());
    // What was announced is what was stored, with the figures of each step.
    for id in &ids {
        let m = r.sched.store().get(id).unwrap();
        assert_eq!(m.state, Done);
        assert!(m.timings.frames_in.is_some() && m.timings.finished.is_some());
        assert!(
            m.timings.capture_ms.unwrap() >= 90,
            "9 frames of 10 ms (virtual)"
        );
        let gt = m.quality.ground_truth.unwrap();
        assert!(
            gt.mean_deg < 0.5,
            "least squares on a shadow-free sphere: {gt:?}"
        );
        assert_eq!(gt.pixels, m.quality.object_pixels.unwrap());
        assert_eq!(m.quality.saturated_fraction, Some(0.0));
        assert!((m.quality.dark_mean.unwrap() - 0.01).abs() < 1e-4);
        assert!(m.quality.solver.contains_key("residual_rms"));
        assert_eq!(m.versions["camera"], "fake");
        assert_eq!(m.versions["solver"], "fake-ls");
        let n = rig_diligent::npy::read_normals(&r.sched.store().file(id, "normal.npy").unwrap())
            .unwrap();
        assert_eq!(n.dim(), (24, 24, 3));
    }
    assert_eq!(r.sched.status().state, RigState::Idle);
}

#[tokio::test(start_paused = true)]
async fn the_ground_truth_figure_tells_a_wrong_solver_from_a_right_one() {
    let r = rig(
        FakeSequencer::new(),
        FakeReconstructor::new(),
        SchedulerOptions::default(),
    );
    let req = CaptureRequest {
        solver: Some(SolverKind::Robust),
        ..Default::default()
    };
    let mut t = r.sched.submit(req, Trigger::Http).await.unwrap();
    assert_eq!(t.finished().await.state, CaptureState::Done);
    let m = r.sched.store().get(t.id()).unwrap();
    let gt = m.quality.ground_truth.unwrap();
    // The object spans normals up to 50 degrees off the axis: a flat answer is far off.
    assert!(gt.mean_deg > 15.0, "{gt:?}");
}

#[tokio::test(start_paused = true)]
async fn a_capture_past_its_timeout_fails_with_leds_off_and_the_next_one_runs() {
    let opts = SchedulerOptions {
        capture_timeout: Duration::from_secs(5),
        ..Default::default()
    };
    let r = rig(
        FakeSequencer::new().hang_on(0),
        FakeReconstructor::new(),
        opts,
    );
    let mut a = r.sched.submit(tagged("hang"), Trigger::Http).await.unwrap();
    let mut b = r.sched.submit(tagged("next"), Trigger::Http).await.unwrap();
    let pa = a.finished().await;
    assert_eq!(pa.state, CaptureState::Failed);
    let err = pa.error.unwrap();
    assert_eq!(err.kind, FailureKind::Timeout);
    assert!(err.message.contains("5s"), "{}", err.message);
    assert!(
        !r.seq.leds_on(),
        "the LED that was lit went off with the dropped capture"
    );
    assert_eq!(b.finished().await.state, CaptureState::Done);
    assert_eq!(r.seq.max_concurrent(), 1);
    let m = r.sched.store().get(a.id()).unwrap();
    assert_eq!(m.error.unwrap().kind, FailureKind::Timeout);
    assert!(
        m.files.is_empty(),
        "nothing of a timed-out capture is served"
    );
}

#[tokio::test(start_paused = true)]
async fn captures_wait_for_a_rig_that_is_down_up_to_the_capture_timeout() {
    let opts = SchedulerOptions {
        capture_timeout: Duration::from_secs(5),
        ..Default::default()
    };
    let r = rig(FakeSequencer::new(), FakeReconstructor::new(), opts);
    let down = r.seq.down_switch();
    *down.lock().unwrap() = Some("unplugged".into());
    let mut a = r.sched.submit(tagged("a"), Trigger::Http).await.unwrap();
    let mut b = r.sched.submit(tagged("b"), Trigger::Http).await.unwrap();
    // Down for 3 s: nothing starts and nothing fails.
    assert!(
        tokio::time::timeout(Duration::from_secs(3), a.finished())
            .await
            .is_err()
    );
    assert_eq!(r.seq.calls(), 0);
    *down.lock().unwrap() = None;
    assert_eq!(a.finished().await.state, CaptureState::Done);
    assert_eq!(b.finished().await.state, CaptureState::Done);
    // Down past the timeout: failed, with the reason, the rig never asked.
    *down.lock().unwrap() = Some("unplugged".into());
    let mut c = r.sched.submit(tagged("c"), Trigger::Http).await.unwrap();
    let pc = c.finished().await;
    let e = pc.error.unwrap();
    assert_eq!(e.kind, FailureKind::Sequencer);
    assert!(
        e.message.contains("stayed down") && e.message.contains("unplugged"),
        "{}",
        e.message
    );
    assert_eq!(r.seq.calls(), 2);
}

#[tokio::test(start_paused = true)]
async fn a_failing_sequencer_fails_its_capture_and_the_scheduler_keeps_going() {
    let r = rig(
        FakeSequencer::new().fail_on(1),
        FakeReconstructor::new(),
        SchedulerOptions::default(),
    );
    let mut ts = Vec::new();
    for k in 0..3 {
        ts.push(
            r.sched
                .submit(tagged(&format!("f{k}")), Trigger::Http)
                .await
                .unwrap(),
        );
    }
    let mut out = Vec::new();
    for t in &mut ts {
        out.push(t.finished().await);
    }
    assert_eq!(out[0].state, CaptureState::Done);
    assert_eq!(out[1].state, CaptureState::Failed);
    let e = out[1].error.clone().unwrap();
    assert_eq!(e.kind, FailureKind::Sequencer);
    assert!(e.message.contains("camera"), "{}", e.message);
    assert_eq!(out[2].state, CaptureState::Done);
    assert!(!r.seq.leds_on());
    assert_eq!(r.seq.calls(), 3);
}

#[tokio::test(start_paused = true)]
async fn a_failing_solver_keeps_the_frames_and_serves_no_result() {
    let r = rig(
        FakeSequencer::new(),
        FakeReconstructor::new().failing("out of memory"),
        SchedulerOptions::default(),
    );
    let mut t = r
        .sched
        .submit(CaptureRequest::default(), Trigger::Http)
        .await
        .unwrap();
    let p = t.finished().await;
    assert_eq!(p.state, CaptureState::Failed);
    assert_eq!(p.error.as_ref().unwrap().kind, FailureKind::Reconstruction);
    assert_eq!(p.error.unwrap().message, "out of memory");
    let store = r.sched.store();
    assert!(store.file(t.id(), "001.png").unwrap().is_file());
    assert!(store.file(t.id(), "normal.npy").is_err());
}

#[tokio::test(start_paused = true)]
async fn frames_only_requests_skip_the_solver() {
    let r = rig(
        FakeSequencer::new(),
        FakeReconstructor::new(),
        SchedulerOptions::default(),
    );
    let req = CaptureRequest {
        reconstruct: false,
        lights: Some(vec![4, 0, 2]),
        ..Default::default()
    };
    let mut t = r.sched.submit(req, Trigger::Http).await.unwrap();
    assert_eq!(t.finished().await.state, CaptureState::Done);
    assert_eq!(r.rec.calls(), 0);
    let m = r.sched.store().get(t.id()).unwrap();
    assert_eq!(m.stack.unwrap().frames, 3);
    assert!(m.quality.ground_truth.is_none());
    // The lights are stored in the order asked for.
    let s = rig_diligent::read_folder(&r.sched.store().folder(t.id()).unwrap().unwrap()).unwrap();
    let want = fake::ring_light(4, 8);
    assert!((s.lights[0][0] - want[0]).abs() < 1e-5 && (s.lights[0][1] - want[1]).abs() < 1e-5);
}

#[tokio::test]
async fn a_full_queue_is_busy_and_frees_up() {
    let (seq, gate) = FakeSequencer::new()
        .with_frame_time(Duration::from_millis(1))
        .gated();
    let opts = SchedulerOptions {
        queue_size: 2,
        ..Default::default()
    };
    let r = rig(seq, FakeReconstructor::new(), opts);
    let mut first = r.sched.submit(tagged("q0"), Trigger::Http).await.unwrap();
    let mut rx = first.subscribe();
    rx.wait_for(|p| p.state == CaptureState::Capturing)
        .await
        .unwrap();
    let mut queued = vec![
        r.sched.submit(tagged("q1"), Trigger::Http).await.unwrap(),
        r.sched.submit(tagged("q2"), Trigger::Http).await.unwrap(),
    ];
    assert_eq!(r.sched.status().state, RigState::Busy);
    let e = r
        .sched
        .submit(tagged("q3"), Trigger::Http)
        .await
        .unwrap_err();
    match &e {
        SubmitError::Busy {
            queued,
            retry_after,
        } => {
            assert_eq!(*queued, 2);
            assert!(*retry_after >= Duration::from_secs(1));
        }
        other => panic!("{other}"),
    }
    assert!(e.to_string().contains("busy"), "{e}");
    gate.add_permits(3);
    assert_eq!(first.finished().await.state, CaptureState::Done);
    for t in &mut queued {
        assert_eq!(t.finished().await.state, CaptureState::Done);
    }
    gate.add_permits(1);
    let mut again = r.sched.submit(tagged("q4"), Trigger::Http).await.unwrap();
    assert_eq!(again.finished().await.state, CaptureState::Done);
}

#[tokio::test]
async fn a_capture_queued_while_the_disk_filled_fails_as_storage_before_the_rig_fires() {
    let (seq, gate) = FakeSequencer::new()
        .with_frame_time(Duration::from_millis(1))
        .gated();
    // The reserve sits 256 MiB under the free space; a 1 GiB ballast then fills past it.
    let free = Store::open(tempfile::tempdir().unwrap().path())
        .unwrap()
        .0
        .free_bytes()
        .unwrap();
    let opts = SchedulerOptions {
        min_free_bytes: free.saturating_sub(256 << 20),
        ..Default::default()
    };
    let r = rig(seq, FakeReconstructor::new(), opts);
    let mut first = r.sched.submit(tagged("a"), Trigger::Http).await.unwrap();
    let mut rx = first.subscribe();
    rx.wait_for(|p| p.state == CaptureState::Capturing)
        .await
        .unwrap();
    let mut queued = r.sched.submit(tagged("b"), Trigger::Http).await.unwrap();
    let ballast = std::fs::File::create(r._dir.path().join("ballast")).unwrap();
    nix::fcntl::fallocate(
        std::os::fd::AsRawFd::as_raw_fd(&ballast),
        nix::fcntl::FallocateFlags::empty(),
        0,
        1 << 30,
    )
    .unwrap();
    assert!(!r.sched.storage().ok);
    gate.add_permits(2);
    assert_eq!(first.finished().await.state, CaptureState::Done);
    let p = queued.finished().await;
    let e = p.error.unwrap();
    assert_eq!(e.kind, FailureKind::Storage);
    assert!(e.message.contains("min_free_bytes"), "{}", e.message);
    assert_eq!(r.seq.calls(), 1, "the rig never fired for it");
}

#[tokio::test]
async fn cancelling_queued_and_running_captures() {
    let seq = FakeSequencer::new()
        .with_frame_time(Duration::from_millis(1))
        .hang_on(0);
    let r = rig(seq, FakeReconstructor::new(), SchedulerOptions::default());
    let mut running = r.sched.submit(tagged("run"), Trigger::Http).await.unwrap();
    let mut queued = r.sched.submit(tagged("wait"), Trigger::Http).await.unwrap();
    let mut last = r.sched.submit(tagged("last"), Trigger::Http).await.unwrap();
    running
        .subscribe()
        .wait_for(|p| p.state == CaptureState::Capturing)
        .await
        .unwrap();
    while !r.seq.leds_on() {
        tokio::task::yield_now().await;
    }

    r.sched.cancel(queued.id()).await.unwrap();
    let p = queued.finished().await;
    assert_eq!(p.error.unwrap().kind, FailureKind::Cancelled);
    r.sched.cancel(running.id()).await.unwrap();
    let p = running.finished().await;
    assert_eq!(p.state, CaptureState::Failed);
    assert_eq!(p.error.unwrap().kind, FailureKind::Cancelled);
    assert!(!r.seq.leds_on());

    assert_eq!(last.finished().await.state, CaptureState::Done);
    // The cancelled queued capture never reached the rig.
    assert_eq!(r.seq.calls(), 2);
    assert!(matches!(
        r.sched.cancel(last.id()).await,
        Err(CancelError::Finished(_, CaptureState::Done))
    ));
    let ghost = CaptureId::parse("nope").unwrap();
    assert!(matches!(
        r.sched.cancel(&ghost).await,
        Err(CancelError::NotFound(_))
    ));
}

#[tokio::test]
async fn the_robot_hears_frames_in_before_reconstruction_ends_and_the_next_capture_proceeds() {
    let (rec, gate) = FakeReconstructor::new().gated();
    let seq = FakeSequencer::new().with_frame_time(Duration::from_millis(1));
    let r = rig(seq, rec, SchedulerOptions::default());
    let mut a = r.sched.submit(tagged("a"), Trigger::Http).await.unwrap();
    let mut b = r.sched.submit(tagged("b"), Trigger::Http).await.unwrap();
    a.frames_in().await.unwrap();
    assert!(!a.progress().state.is_final());
    // With one worker busy on a, b still takes its frames.
    b.frames_in().await.unwrap();
    assert!(!a.progress().state.is_final());
    assert_eq!(r.sched.status().reconstructing, 2);
    gate.open(2);
    assert_eq!(a.finished().await.state, CaptureState::Done);
    assert_eq!(b.finished().await.state, CaptureState::Done);
}

#[tokio::test]
async fn cancelling_during_reconstruction_keeps_the_frames_and_drops_the_result() {
    let (rec, gate) = FakeReconstructor::new().gated();
    let r = rig(
        FakeSequencer::new().with_frame_time(Duration::from_millis(1)),
        rec,
        SchedulerOptions::default(),
    );
    let mut a = r
        .sched
        .submit(CaptureRequest::default(), Trigger::Http)
        .await
        .unwrap();
    a.subscribe()
        .wait_for(|p| p.state == CaptureState::Reconstructing)
        .await
        .unwrap();
    r.sched.cancel(a.id()).await.unwrap();
    gate.open(1);
    let p = a.finished().await;
    assert_eq!(p.error.unwrap().kind, FailureKind::Cancelled);
    assert!(r.sched.store().file(a.id(), "001.png").is_ok());
    assert!(r.sched.store().file(a.id(), "normal.npy").is_err());
}

#[tokio::test(start_paused = true)]
async fn invalid_requests_are_refused_before_queueing() {
    let r = rig(
        FakeSequencer::new(),
        FakeReconstructor::new(),
        SchedulerOptions::default(),
    );
    let cases = [
        (
            CaptureRequest {
                solver: Some(SolverKind::Cnn),
                ..Default::default()
            },
            "cnn is not offered here (offered: ls, robust)",
        ),
        (
            CaptureRequest {
                lights: Some(vec![0, 9]),
                ..Default::default()
            },
            "not 9",
        ),
        (tagged("no spaces"), "tag"),
    ];
    for (req, needle) in cases {
        match r.sched.submit(req, Trigger::Http).await {
            Err(SubmitError::Invalid(e)) => assert!(e.message.contains(needle), "{e:?}"),
            other => panic!("{other:?}"),
        }
    }
    assert!(
        r.sched
            .store()
            .list(&Default::default())
            .unwrap()
            .items
            .is_empty()
    );
}

#[tokio::test]
async fn shutdown_fails_the_queue_and_refuses_more() {
    let (seq, _gate) = FakeSequencer::new().gated();
    let r = rig(seq, FakeReconstructor::new(), SchedulerOptions::default());
    let mut a = r.sched.submit(tagged("a"), Trigger::Http).await.unwrap();
    let mut b = r.sched.submit(tagged("b"), Trigger::Http).await.unwrap();
    a.subscribe()
        .wait_for(|p| p.state == CaptureState::Capturing)
        .await
        .unwrap();
    r.sched.shutdown().await;
    for t in [&mut a, &mut b] {
        let p = t.finished().await;
        assert_eq!(p.error.unwrap().kind, FailureKind::Interrupted);
    }
    assert!(matches!(
        r.sched.submit(tagged("c"), Trigger::Http).await,
        Err(SubmitError::ShuttingDown)
    ));
    assert_eq!(r.sched.status().state, RigState::Stopping);
}

#[tokio::test]
async fn delete_cancels_an_active_capture_and_announces_it() {
    let seq = FakeSequencer::new().hang_on(0);
    let r = rig(seq, FakeReconstructor::new(), SchedulerOptions::default());
    let mut rx = r.sched.subscribe();
    let t = r
        .sched
        .submit(CaptureRequest::default(), Trigger::Http)
        .await
        .unwrap();
    let id = t.id().clone();
    r.sched.delete(&id).await.unwrap();
    assert!(r.sched.store().get(&id).is_err());
    let events = until_final(&mut rx, std::slice::from_ref(&id)).await;
    assert!(matches!(
        events.last(),
        Some(Event::State {
            state: CaptureState::Failed,
            ..
        })
    ));
    assert_eq!(rx.recv().await.unwrap(), Event::Deleted { id });
}

struct PanickingSequencer;

#[async_trait::async_trait]
impl Sequencer for PanickingSequencer {
    async fn capture(&self, _: &CaptureRequest, _: FrameSink) -> Result<Captured, BoxError> {
        panic!("driver bug")
    }
}

#[tokio::test(start_paused = true)]
async fn a_panicking_sequencer_is_a_failed_capture() {
    let dir = tempfile::tempdir().unwrap();
    let (store, _) = Store::open(dir.path()).unwrap();
    let sched = Scheduler::start(
        Arc::new(store),
        Arc::new(PanickingSequencer),
        Arc::new(FakeReconstructor::new()),
        SchedulerOptions::default(),
    );
    for _ in 0..2 {
        let mut t = sched
            .submit(CaptureRequest::default(), Trigger::Http)
            .await
            .unwrap();
        let e = t.finished().await.error.unwrap();
        assert_eq!(e.kind, FailureKind::Sequencer);
        assert!(e.message.contains("driver bug"), "{}", e.message);
    }
}

#[tokio::test(start_paused = true)]
async fn uploads_are_reconstructed_on_the_worker_pool() {
    let r = rig(
        FakeSequencer::new(),
        FakeReconstructor::new(),
        SchedulerOptions::default(),
    );
    let (gt, mask) = fake::sphere(20, 20);
    let mut stack = rig_diligent::Stack {
        names: Vec::new(),
        frames: Vec::new(),
        lights: Vec::new(),
        intensities: Vec::new(),
        mask: mask.clone(),
        dark: None,
        rig: None,
    };
    for k in 0..6u16 {
        let l = fake::ring_light(k, 6);
        stack.names.push(format!("{:03}.png", k + 1));
        stack
            .frames
            .push(ndarray::Array3::from_shape_fn((20, 20, 3), |(y, x, _)| {
                (gt[[y, x, 0]] * l[0] + gt[[y, x, 1]] * l[1] + gt[[y, x, 2]] * l[2]).max(0.0)
            }));
        stack.lights.push(l);
        stack.intensities.push([1.0; 3]);
    }
    let out = r.sched.reconstruct(stack.clone(), None).await.unwrap();
    let e = rig_diligent::ErrorStats::compare(&out.normals, &gt, &mask).unwrap();
    assert!(e.mean_deg < 0.1, "{e:?}");
    let err = r
        .sched
        .reconstruct(stack.clone(), Some(SolverKind::Cnn))
        .await
        .unwrap_err();
    assert!(matches!(err, ReconstructError::Invalid(_)), "{err}");
    stack.lights.pop();
    let err = r.sched.reconstruct(stack, None).await.unwrap_err();
    assert!(err.to_string().contains("light directions"), "{err}");
    assert_eq!(r.seq.calls(), 0, "no capture was involved");
}
