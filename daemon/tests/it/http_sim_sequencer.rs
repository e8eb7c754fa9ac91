//! The sequencer behind `rigd serve` on the simulated rig (simulated controller behind its
//! pty, real serial backend, simulated camera): each frame is the frame of its LED, with
//! hardware and with software triggers; a lost or an extra frame fails the capture instead
//! of mislabelling it; every LED ends off, on success, error and cancellation.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use async_trait::async_trait;
use ndarray::Array3;
use rigd::capture::sequencer::{RigSequencer, SequencerOptions};
use rigd::capture::{FrameSink, Sequencer};
use rigd::hw::camera::sim::SimCam;
use rigd::hw::camera::{Camera, CameraError, CameraInfo, CameraSettings, Frame};
use rigd::hw::leds::port::PortSpec;
use rigd::hw::leds::serial::{SerialLeds, SerialOptions};
use rigd::hw::leds::{LedController, MAX_LEDS};
use rigd::record::CaptureRequest;
use rigd::serve::sim::SimRig;
use rigd::store::CaptureId;

async fn lights_of(rig: &SimRig) -> Arc<dyn LedController> {
    SerialLeds::open(
        PortSpec::Path(rig.controller.path().to_path_buf()),
        SerialOptions::default(),
    )
    .await
    .unwrap()
}

fn mean_abs(a: &Array3<f32>, b: &Array3<f32>) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f32>() / a.len() as f32
}

/// Each frame is nearer to a fresh frame of its own LED than to any other LED's.
fn assert_frames_match(rig: &SimRig, leds: &[u16], stack: &rig_diligent::Stack) {
    let sim = rig.camera.sim();
    let reference = |led: Option<u16>| {
        let mut levels = [0u16; MAX_LEDS];
        if let Some(l) = led {
            levels[usize::from(l)] = u16::MAX;
        }
        sim.capture_with_levels(&levels).image
    };
    let dark = stack.dark.as_ref().unwrap();
    let d0 = mean_abs(dark, &reference(None));
    assert!(
        d0 < mean_abs(dark, &reference(Some(leds[0]))),
        "the dark frame is lit"
    );
    for (k, &led) in leds.iter().enumerate() {
        let own = mean_abs(&stack.frames[k], &reference(Some(led)));
        for other in (0..16u16).filter(|&o| o != led) {
            let d = mean_abs(&stack.frames[k], &reference(Some(other)));
            assert!(
                own < d,
                "frame {k} (LED {led}) is nearer LED {other}: {own} vs {d}"
            );
        }
        assert_eq!(
            stack.lights[k],
            rig.calibration.lights.directions[usize::from(led)]
        );
    }
}

async fn leds_off(rig: &SimRig) {
    for _ in 0..100 {
        if rig.controller.lit().is_empty() {
            return;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    panic!("LEDs {:?} still lit", rig.controller.lit());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frames_are_matched_to_their_leds_with_either_trigger() {
    for hardware in [true, false] {
        let rig = SimRig::start(hardware).await.unwrap();
        let lights = lights_of(&rig).await;
        let seq = RigSequencer::new(
            lights.clone(),
            rig.camera.clone(),
            rig.calibration.clone(),
            Some(rig.ground_truth.clone()),
            SequencerOptions::default(),
        );
        let leds = vec![5u16, 0, 11, 3];
        let request = CaptureRequest {
            lights: Some(leds.clone()),
            ..Default::default()
        };
        assert!(seq.check(&request).is_ok());
        let sink = FrameSink::discard(CaptureId::parse("t1").unwrap());
        let c = seq.capture(&request, sink.clone()).await.unwrap();
        assert_eq!(sink.reported(), leds.len() + 1);
        assert_eq!(c.stack.len(), 4);
        assert!(c.ground_truth.is_some());
        assert_frames_match(&rig, &leds, &c.stack);
        leds_off(&rig).await;
        let bad = CaptureRequest {
            lights: Some(vec![16]),
            ..Default::default()
        };
        let e = seq.check(&bad).unwrap_err();
        assert!(
            e.field == "lights" && e.message.contains("0 to 15"),
            "{e:?}"
        );
        lights.shutdown().await.unwrap();
    }
}

/// A camera that loses one frame, or adds one nobody asked for.
struct Faulty {
    inner: Arc<SimCam>,
    lose: Option<usize>,
    extra: bool,
    seen: AtomicUsize,
}

#[async_trait]
impl Camera for Faulty {
    fn info(&self) -> CameraInfo {
        self.inner.info()
    }
    async fn configure(&self, s: &CameraSettings) -> Result<(), CameraError> {
        self.inner.configure(s).await
    }
    async fn start(&self) -> Result<(), CameraError> {
        self.inner.start().await
    }
    async fn software_trigger(&self) -> Result<(), CameraError> {
        self.inner.software_trigger().await
    }
    async fn next_frame(&self, timeout: Duration) -> Result<Frame, CameraError> {
        let k = self.seen.fetch_add(1, Ordering::SeqCst);
        if Some(k) == self.lose {
            // The frame is dropped on the floor; the next one is handed out in its place.
            let _ = self.inner.next_frame(timeout).await?;
        }
        let f = self.inner.next_frame(timeout).await;
        if self.extra && f.is_err() {
            // After the last frame: one more, as a camera that double-triggered.
            self.inner.pulse(&[0; MAX_LEDS]);
            return self.inner.next_frame(Duration::from_secs(2)).await;
        }
        f
    }
    async fn stop(&self) -> Result<(), CameraError> {
        self.inner.stop().await
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lost_or_extra_frame_fails_the_capture() {
    for (lose, extra, needle) in [(Some(2), false, "lost"), (None, true, "no step triggered")] {
        let rig = SimRig::start(true).await.unwrap();
        let lights = lights_of(&rig).await;
        let camera = Arc::new(Faulty {
            inner: rig.camera.clone(),
            lose,
            extra,
            seen: AtomicUsize::new(0),
        });
        let seq = RigSequencer::new(
            lights.clone(),
            camera,
            rig.calibration.clone(),
            None,
            SequencerOptions {
                frame_timeout: Duration::from_millis(500),
                ..Default::default()
            },
        );
        let request = CaptureRequest {
            lights: Some(vec![1, 2, 3, 4]),
            ..Default::default()
        };
        let sink = FrameSink::discard(CaptureId::parse("t2").unwrap());
        let e = seq.capture(&request, sink).await.unwrap_err().to_string();
        assert!(e.contains(needle), "{needle:?} not in {e:?}");
        leds_off(&rig).await;
        lights.shutdown().await.unwrap();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cancelled_capture_leaves_every_led_off() {
    let rig = SimRig::start(true).await.unwrap();
    let lights = lights_of(&rig).await;
    let seq = RigSequencer::new(
        lights.clone(),
        rig.camera.clone(),
        rig.calibration.clone(),
        None,
        SequencerOptions {
            exposure_us: 200_000,
            ..Default::default()
        },
    );
    let request = CaptureRequest::default();
    let sink = FrameSink::discard(CaptureId::parse("t3").unwrap());
    let cut = tokio::time::timeout(
        Duration::from_millis(700),
        seq.capture(&request, sink.clone()),
    )
    .await;
    assert!(cut.is_err(), "16 LEDs at 200 ms cannot be done in 700 ms");
    assert!(sink.reported() >= 1);
    leds_off(&rig).await;
    lights.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_trigger_input_starts_a_capture() {
    let rig = SimRig::start(true).await.unwrap();
    let lights = lights_of(&rig).await;
    let dir = tempfile::tempdir().unwrap();
    let (store, _) = rigd::store::Store::open(dir.path()).unwrap();
    let seq = RigSequencer::new(
        lights.clone(),
        rig.camera.clone(),
        rig.calibration.clone(),
        Some(rig.ground_truth.clone()),
        SequencerOptions::default(),
    );
    let sched = rigd::capture::Scheduler::start(
        Arc::new(store),
        Arc::new(seq),
        Arc::new(rigd::capture::fake::FakeReconstructor::new()),
        Default::default(),
    );
    let stop = tokio_util::sync::CancellationToken::new();
    let mut events = sched.subscribe();
    // The follower subscribes when made, so an edge before its task first runs still
    // counts: here the task starts only after the edge has reached the daemon.
    let follower = rigd::serve::inputs::follow(lights.clone(), sched.clone(), stop.clone());
    rig.controller.set_trigger_input(true);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let follower = tokio::spawn(follower);
    let id = loop {
        // Generous: the other tests of this binary share the cores.
        let e = tokio::time::timeout(Duration::from_secs(60), events.recv())
            .await
            .expect("a capture within 60 s")
            .unwrap();
        if let rigd::capture::Event::State {
            id,
            state: rigd::record::CaptureState::Done,
            ..
        } = e
        {
            break id;
        }
    };
    let m = sched.store().get(&id).unwrap();
    assert_eq!(m.trigger, rigd::record::Trigger::Input);
    assert!(m.quality.ground_truth.is_some());
    // A falling edge starts nothing; only one capture exists.
    rig.controller.set_trigger_input(false);
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert_eq!(
        sched.store().list(&Default::default()).unwrap().items.len(),
        1
    );
    stop.cancel();
    follower.await.unwrap();
    sched.shutdown().await;
    leds_off(&rig).await;
    lights.shutdown().await.unwrap();
}
