//! Faults the simulated rig injects by itself (`[sim_faults]`), for soak tests of the whole
//! daemon: serial bytes dropped or corrupted in either direction and a stalled link, the LED
//! controller unplugged and plugged back, camera frames lost and a camera that stops
//! answering. Each family's faults come at random times (exponential gaps of the configured
//! mean, from a seeded generator), so they land anywhere in a capture.
//!
//! [`FaultInjector`] runs them on a thread of its own; [`SimRigMetrics`] shows them on
//! `/metrics` with the longest spell any simulated LED stayed lit, which a soak checks against
//! the firmware's limits. Every fault is also logged (`sim fault`, with its `kind`), so a
//! soak that kills the daemon can still count them.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use rig_sim::controller::{OnTimeWatch, SimController};
use serde::Deserialize;

use crate::hw::camera::sim::SimCam;
use crate::prometheus::MetricsSource;

/// The `[sim_faults]` table: mean times between faults of each family; a family without
/// one never fires. Only for `lights = sim`.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimFaults {
    /// The generator's seed (the same seed, the same schedule).
    #[serde(default)]
    pub seed: u64,
    /// Mean time between serial faults: 1-8 bytes dropped or one frame's CRC broken, from
    /// the host or from the controller, or the link stalled for 50-300 ms.
    #[serde(default, deserialize_with = "crate::durations::duration")]
    pub serial_every: Option<Duration>,
    /// Mean time between unplugs of the LED controller.
    #[serde(default, deserialize_with = "crate::durations::duration")]
    pub unplug_every: Option<Duration>,
    /// How long an unplugged controller stays out (default 500 ms).
    #[serde(default, deserialize_with = "crate::durations::duration")]
    pub unplug_for: Option<Duration>,
    /// Mean time between camera faults: one frame lost, or the camera hung.
    #[serde(default, deserialize_with = "crate::durations::duration")]
    pub camera_every: Option<Duration>,
    /// How long a hung camera stays silent (default 3 s, past a capture's frame timeout).
    #[serde(default, deserialize_with = "crate::durations::duration")]
    pub camera_hang: Option<Duration>,
}

/// The shortest mean time between faults: below it the rig would do nothing else.
const MIN_EVERY: Duration = Duration::from_millis(100);

impl SimFaults {
    /// Checks ranges.
    pub fn check(&self) -> Result<(), String> {
        for (key, v) in [
            ("serial_every", self.serial_every),
            ("unplug_every", self.unplug_every),
            ("camera_every", self.camera_every),
        ] {
            if let Some(d) = v
                && d < MIN_EVERY
            {
                return Err(format!("{key} {d:?} is below {MIN_EVERY:?}"));
            }
        }
        for (key, v) in [
            ("unplug_for", self.unplug_for),
            ("camera_hang", self.camera_hang),
        ] {
            if let Some(d) = v
                && !(Duration::from_millis(10)..=Duration::from_secs(60)).contains(&d)
            {
                return Err(format!("{key} {d:?} is outside 10ms..=60s"));
            }
        }
        Ok(())
    }

    /// Whether any family fires.
    pub fn any(&self) -> bool {
        self.serial_every.is_some() || self.unplug_every.is_some() || self.camera_every.is_some()
    }
}

/// One kind of injected fault.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultKind {
    /// Bytes from the host dropped.
    SerialDropIn,
    /// Bytes from the controller dropped.
    SerialDropOut,
    /// A frame from the host with a broken CRC.
    SerialCorruptIn,
    /// A frame from the controller with a broken CRC.
    SerialCorruptOut,
    /// The link moved nothing for a while.
    SerialStall,
    /// The controller unplugged (and plugged back).
    Unplug,
    /// One camera frame lost.
    CameraLost,
    /// The camera stopped answering for a while.
    CameraHang,
}

impl FaultKind {
    /// Every kind, in the order of [`FaultKind::index`].
    pub const ALL: [FaultKind; 8] = [
        FaultKind::SerialDropIn,
        FaultKind::SerialDropOut,
        FaultKind::SerialCorruptIn,
        FaultKind::SerialCorruptOut,
        FaultKind::SerialStall,
        FaultKind::Unplug,
        FaultKind::CameraLost,
        FaultKind::CameraHang,
    ];

    /// The label on `/metrics` and in the log.
    pub fn as_str(self) -> &'static str {
        match self {
            FaultKind::SerialDropIn => "serial_drop_in",
            FaultKind::SerialDropOut => "serial_drop_out",
            FaultKind::SerialCorruptIn => "serial_corrupt_in",
            FaultKind::SerialCorruptOut => "serial_corrupt_out",
            FaultKind::SerialStall => "serial_stall",
            FaultKind::Unplug => "unplug",
            FaultKind::CameraLost => "camera_lost",
            FaultKind::CameraHang => "camera_hang",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// Faults injected so far, by kind.
#[derive(Debug, Default)]
pub struct FaultCounts([AtomicU64; FaultKind::ALL.len()]);

impl FaultCounts {
    fn add(&self, kind: FaultKind) {
        self.0[kind.index()].fetch_add(1, Ordering::Relaxed);
        tracing::info!(kind = kind.as_str(), "sim fault");
    }

    /// How many of `kind` so far.
    pub fn get(&self, kind: FaultKind) -> u64 {
        self.0[kind.index()].load(Ordering::Relaxed)
    }
}

/// Runs [`SimFaults`] against the simulated controller and camera until dropped; dropping
/// it plugs an unplugged controller back in.
pub struct FaultInjector {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    counts: Arc<FaultCounts>,
}

impl std::fmt::Debug for FaultInjector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FaultInjector")
            .field("counts", &self.counts)
            .finish()
    }
}

/// A time `mean` away on average (exponential), from now.
fn after(rng: &mut fastrand::Rng, mean: Duration) -> Instant {
    // 1 - f64() is in (0, 1]: its logarithm is finite.
    Instant::now() + mean.mul_f64(-(1.0 - rng.f64()).ln()).min(mean * 20)
}

impl FaultInjector {
    /// Starts injecting `faults`; camera faults need `camera`.
    pub fn start(
        faults: &SimFaults,
        controller: Arc<SimController>,
        camera: Option<Arc<SimCam>>,
    ) -> anyhow::Result<FaultInjector> {
        faults
            .check()
            .map_err(|m| anyhow::anyhow!("sim_faults: {m}"))?;
        if faults.camera_every.is_some() && camera.is_none() {
            anyhow::bail!("sim_faults: camera faults need camera = sim");
        }
        let stop = Arc::new(AtomicBool::new(false));
        let counts = Arc::new(FaultCounts::default());
        let run = Run {
            faults: faults.clone(),
            controller,
            camera,
            stop: stop.clone(),
            counts: counts.clone(),
        };
        let thread = std::thread::Builder::new()
            .name("rig-sim-faults".into())
            .spawn(move || run.run())?;
        tracing::warn!(?faults, "the simulated rig injects faults ([sim_faults])");
        Ok(FaultInjector {
            stop,
            thread: Some(thread),
            counts,
        })
    }

    /// The faults injected so far.
    pub fn counts(&self) -> Arc<FaultCounts> {
        self.counts.clone()
    }
}

impl Drop for FaultInjector {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The injector's thread.
struct Run {
    faults: SimFaults,
    controller: Arc<SimController>,
    camera: Option<Arc<SimCam>>,
    stop: Arc<AtomicBool>,
    counts: Arc<FaultCounts>,
}

/// How often the thread looks at its schedule and the stop flag.
const TICK: Duration = Duration::from_millis(10);

impl Run {
    fn run(self) {
        let f = &self.faults;
        let mut rng = fastrand::Rng::with_seed(f.seed);
        let mut serial = f.serial_every.map(|m| after(&mut rng, m));
        let mut unplug = f.unplug_every.map(|m| after(&mut rng, m));
        let mut camera = f.camera_every.map(|m| after(&mut rng, m));
        // While unplugged: when to plug back in.
        let mut replug: Option<Instant> = None;
        while !self.stop.load(Ordering::SeqCst) {
            std::thread::sleep(TICK);
            let now = Instant::now();
            if let (Some(at), Some(mean)) = (serial, f.serial_every)
                && now >= at
            {
                self.serial(&mut rng);
                serial = Some(after(&mut rng, mean));
            }
            if let Some(at) = replug
                && now >= at
            {
                self.plug_in();
                replug = None;
            }
            if let (Some(at), Some(mean)) = (unplug, f.unplug_every)
                && now >= at
            {
                if replug.is_none() {
                    self.counts.add(FaultKind::Unplug);
                    self.controller.disconnect();
                    replug = Some(now + f.unplug_for.unwrap_or(Duration::from_millis(500)));
                }
                unplug = Some(after(&mut rng, mean));
            }
            if let (Some(at), Some(mean), Some(cam)) = (camera, f.camera_every, &self.camera)
                && now >= at
            {
                if rng.bool() {
                    self.counts.add(FaultKind::CameraLost);
                    cam.lose_frames(1);
                } else {
                    self.counts.add(FaultKind::CameraHang);
                    cam.hang(f.camera_hang.unwrap_or(Duration::from_secs(3)));
                }
                camera = Some(after(&mut rng, mean));
            }
        }
        if replug.is_some() {
            self.plug_in();
        }
    }

    fn serial(&self, rng: &mut fastrand::Rng) {
        let c = &self.controller;
        let kind = FaultKind::ALL[rng.usize(0..5)];
        self.counts.add(kind);
        match kind {
            FaultKind::SerialDropIn => c.drop_inbound(rng.usize(1..=8)),
            FaultKind::SerialDropOut => c.drop_outbound(rng.usize(1..=8)),
            FaultKind::SerialCorruptIn => c.corrupt_inbound(),
            FaultKind::SerialCorruptOut => c.corrupt_outbound(),
            _ => c.stall(Duration::from_millis(rng.u64(50..=300))),
        }
    }

    fn plug_in(&self) {
        if let Err(e) = self.controller.reconnect() {
            tracing::error!(error = %e, "the simulated controller did not plug back in");
        }
    }
}

/// The simulated rig's own samples on `/metrics`: faults injected (with `[sim_faults]`) and
/// the longest spell any LED stayed lit.
#[derive(Debug)]
pub struct SimRigMetrics {
    /// The longest lit spell.
    pub on_time: OnTimeWatch,
    /// The injected faults, when `[sim_faults]` is on.
    pub faults: Option<Arc<FaultCounts>>,
}

impl MetricsSource for SimRigMetrics {
    fn render(&self, out: &mut String) {
        use std::fmt::Write as _;
        out.push_str(
            "# HELP rigd_sim_led_longest_on_seconds The longest any simulated LED stayed lit without a break.\n\
             # TYPE rigd_sim_led_longest_on_seconds gauge\n",
        );
        let _ = writeln!(
            out,
            "rigd_sim_led_longest_on_seconds {:.6}",
            self.on_time.longest().as_secs_f64()
        );
        if let Some(counts) = &self.faults {
            out.push_str(
                "# HELP rigd_sim_faults_total Faults the simulated rig injected ([sim_faults]), by kind.\n\
                 # TYPE rigd_sim_faults_total counter\n",
            );
            for k in FaultKind::ALL {
                let _ = writeln!(
                    out,
                    "rigd_sim_faults_total{{kind=\"{}\"}} {}",
                    k.as_str(),
                    counts.get(k)
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_index_their_own_slot() {
        for (i, k) in FaultKind::ALL.iter().enumerate() {
            assert_eq!(k.index(), i, "{k:?}");
        }
    }

    #[test]
    fn nonsense_is_refused_and_nothing_set_fires_nothing() {
        assert!(!SimFaults::default().any());
        let too_often = SimFaults {
            serial_every: Some(Duration::from_millis(5)),
            ..SimFaults::default()
        };
        assert!(too_often.check().unwrap_err().contains("serial_every"));
        let forever = SimFaults {
            unplug_every: Some(Duration::from_secs(1)),
            unplug_for: Some(Duration::from_secs(600)),
            ..SimFaults::default()
        };
        assert!(forever.check().unwrap_err().contains("unplug_for"));
    }

    #[test]
    fn faults_come_at_the_mean_rate_and_an_unplugged_controller_comes_back() {
        let controller = Arc::new(SimController::spawn().unwrap());
        let faults = SimFaults {
            seed: 7,
            serial_every: Some(Duration::from_millis(100)),
            unplug_every: Some(Duration::from_millis(300)),
            unplug_for: Some(Duration::from_millis(100)),
            ..SimFaults::default()
        };
        let injector = FaultInjector::start(&faults, controller.clone(), None).unwrap();
        std::thread::sleep(Duration::from_millis(1500));
        let counts = injector.counts();
        drop(injector);
        let serial: u64 = FaultKind::ALL[..5].iter().map(|&k| counts.get(k)).sum();
        // About 15 in 1.5 s; a Poisson count this far off is one in a million.
        assert!((3..=40).contains(&serial), "{serial} serial faults");
        assert!(counts.get(FaultKind::Unplug) >= 1);
        assert_eq!(counts.get(FaultKind::CameraLost), 0);
        assert!(controller.is_connected(), "plugged back in when stopped");
        let e = FaultInjector::start(
            &SimFaults {
                camera_every: Some(Duration::from_secs(1)),
                ..SimFaults::default()
            },
            controller,
            None,
        )
        .unwrap_err();
        assert!(e.to_string().contains("camera = sim"), "{e}");
    }
}
