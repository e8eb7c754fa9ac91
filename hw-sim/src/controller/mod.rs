//! The simulated LED controller: the real `rig-firmware` core in a thread behind a
//! pseudo-terminal, on the real monotonic clock. The host opens [`SimController::path`] with
//! exactly the code it uses for a USB controller.
//!
//! # Layout
//! - this file: [`SimController`], its handle for tests and the simulated camera.
//! - [`link`]: the thread: pty I/O, the core's deadlines, fault injection.
//!
//! What the simulated camera uses: [`SimController::panel`] (which LEDs are lit now, as a
//! [`LedPanel`]) and [`SimController::pulses`] / [`SimController::on_pulse`] (each
//! camera-trigger pulse with its step, controller timestamp and the LED levels while the
//! line is high). Faults on demand: [`SimController::drop_inbound`],
//! [`SimController::drop_outbound`], [`SimController::corrupt_inbound`],
//! [`SimController::corrupt_outbound`], [`SimController::stall`],
//! [`SimController::disconnect`] and [`SimController::reconnect`].

mod link;

use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub use rig_firmware::{Config, Pulse};
use rig_proto::MAX_LEDS;

use crate::leds::LedPanel;

/// A callback for trigger pulses; runs on the controller's thread, so it must return fast.
pub type PulseHook = Box<dyn Fn(&Pulse) + Send>;

/// Faults waiting to be injected, consumed by the controller thread.
#[derive(Debug, Default)]
struct Faults {
    drop_in: usize,
    drop_out: usize,
    corrupt_in: usize,
    corrupt_out: usize,
    stall_for: Option<Duration>,
}

/// What the controller thread and the handle share.
struct Shared {
    levels: Mutex<[u16; MAX_LEDS]>,
    trigger_high: AtomicBool,
    input_high: AtomicBool,
    subscribers: Mutex<Vec<mpsc::Sender<Pulse>>>,
    hooks: Mutex<Vec<PulseHook>>,
    faults: Mutex<Faults>,
    connected: AtomicBool,
    tty: Mutex<Option<PathBuf>>,
    stop: AtomicBool,
    frames_out: AtomicU64,
    on_time: Mutex<OnTime>,
}

/// How long LEDs stay lit: when each lit one went on, and the longest any stayed on.
#[derive(Debug, Default)]
struct OnTime {
    since: [Option<Instant>; MAX_LEDS],
    longest: Duration,
}

impl OnTime {
    /// Follows `led` going to `level` at `now`.
    fn set(&mut self, led: usize, level: u16, now: Instant) {
        let Some(since) = self.since.get_mut(led) else {
            return;
        };
        match (level > 0, *since) {
            (true, None) => *since = Some(now),
            (false, Some(t)) => {
                self.longest = self.longest.max(now - t);
                *since = None;
            }
            _ => {}
        }
    }

    /// The longest any LED has been on, counting those lit now up to `now`.
    fn longest(&self, now: Instant) -> Duration {
        self.since
            .iter()
            .flatten()
            .map(|&t| now - t)
            .fold(self.longest, Duration::max)
    }
}

impl Shared {
    fn pulse(&self, pulse: &Pulse) {
        self.subscribers
            .lock()
            .expect("pulse subscribers")
            .retain(|tx| tx.send(*pulse).is_ok());
        for hook in self.hooks.lock().expect("pulse hooks").iter() {
            hook(pulse);
        }
    }
}

/// A panel reading the simulated controller's LEDs (what [`SimController::panel`] gives).
#[derive(Clone)]
pub struct SimPanel(Arc<Shared>);

impl LedPanel for SimPanel {
    fn levels(&self) -> Vec<u16> {
        self.0.levels.lock().expect("levels").to_vec()
    }
}

/// Reads how long the simulated controller's LEDs stay lit ([`SimController::on_time`]).
#[derive(Clone)]
pub struct OnTimeWatch(Arc<Shared>);

impl OnTimeWatch {
    /// The longest any LED has stayed lit without a break, counting those lit now.
    pub fn longest(&self) -> Duration {
        self.0
            .on_time
            .lock()
            .expect("on time")
            .longest(Instant::now())
    }
}

impl std::fmt::Debug for OnTimeWatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("OnTimeWatch").field(&self.longest()).finish()
    }
}

/// Requests to the controller thread about the link.
enum LinkRequest {
    Disconnect(mpsc::Sender<()>),
    Reconnect(mpsc::Sender<io::Result<()>>),
}

/// A simulated LED controller running in its own thread behind a pty. Dropping it stops
/// the thread and removes its files.
pub struct SimController {
    shared: Arc<Shared>,
    requests: mpsc::Sender<LinkRequest>,
    thread: Option<JoinHandle<()>>,
    dir: PathBuf,
    link: PathBuf,
}

impl SimController {
    /// A controller with 16 LEDs, the default limits and a 1 s watchdog.
    pub fn spawn() -> io::Result<SimController> {
        SimController::spawn_with(Config::new(rig_proto::board::SIMULATOR, MAX_LEDS as u8))
    }

    /// A controller with the given configuration (LED count, limits, watchdog).
    pub fn spawn_with(config: Config) -> io::Result<SimController> {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let dir = std::env::temp_dir().join(format!(
            "rig-sim-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&dir)?;
        let link = dir.join("rig-leds");
        let shared = Arc::new(Shared {
            levels: Mutex::new([0; MAX_LEDS]),
            trigger_high: AtomicBool::new(false),
            input_high: AtomicBool::new(false),
            subscribers: Mutex::new(Vec::new()),
            hooks: Mutex::new(Vec::new()),
            faults: Mutex::new(Faults::default()),
            connected: AtomicBool::new(false),
            tty: Mutex::new(None),
            stop: AtomicBool::new(false),
            frames_out: AtomicU64::new(0),
            on_time: Mutex::new(OnTime::default()),
        });
        let pty = link::Pty::open(&link)?;
        *shared.tty.lock().expect("tty") = Some(pty.tty.clone());
        shared.connected.store(true, Ordering::SeqCst);
        let (requests, rx) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("rig-sim-controller".into())
            .spawn({
                let shared = shared.clone();
                let link = link.clone();
                move || link::run(shared, config, pty, link, rx)
            })?;
        Ok(SimController {
            shared,
            requests,
            thread: Some(thread),
            dir,
            link,
        })
    }

    /// The path the host opens: a symlink to the current pty, like a udev symlink; it is
    /// absent while disconnected and points at a new pty after [`SimController::reconnect`].
    pub fn path(&self) -> &Path {
        &self.link
    }

    /// The pty behind [`SimController::path`] now (`/dev/pts/N`), if connected.
    pub fn tty_path(&self) -> Option<PathBuf> {
        self.shared.tty.lock().expect("tty").clone()
    }

    /// Every LED's level now.
    pub fn levels(&self) -> [u16; MAX_LEDS] {
        *self.shared.levels.lock().expect("levels")
    }

    /// The LEDs lit now.
    pub fn lit(&self) -> Vec<usize> {
        let levels = self.levels();
        (0..MAX_LEDS).filter(|&i| levels[i] > 0).collect()
    }

    /// Whether the camera trigger line is high now.
    pub fn trigger_high(&self) -> bool {
        self.shared.trigger_high.load(Ordering::SeqCst)
    }

    /// The longest any LED has stayed lit without a break since the controller started,
    /// counting LEDs lit now; independent of this handle's lifetime.
    pub fn on_time(&self) -> OnTimeWatch {
        OnTimeWatch(self.shared.clone())
    }

    /// A [`LedPanel`] for the simulated camera, independent of this handle's lifetime.
    pub fn panel(&self) -> Arc<dyn LedPanel> {
        Arc::new(SimPanel(self.shared.clone()))
    }

    /// A channel receiving every camera-trigger pulse from now on.
    pub fn pulses(&self) -> mpsc::Receiver<Pulse> {
        let (tx, rx) = mpsc::channel();
        self.shared
            .subscribers
            .lock()
            .expect("pulse subscribers")
            .push(tx);
        rx
    }

    /// Calls `hook` at every camera-trigger pulse, on the controller's thread, at the instant
    /// the line rises (the LEDs are at `pulse.levels` until the step ends). Must return fast:
    /// the controller's timing waits for it.
    pub fn on_pulse(&self, hook: impl Fn(&Pulse) + Send + 'static) {
        self.shared
            .hooks
            .lock()
            .expect("pulse hooks")
            .push(Box::new(hook));
    }

    /// Drives the robot's trigger input.
    pub fn set_trigger_input(&self, high: bool) {
        self.shared.input_high.store(high, Ordering::SeqCst);
    }

    /// Drops the next `bytes` bytes the host sends.
    pub fn drop_inbound(&self, bytes: usize) {
        self.shared.faults.lock().expect("faults").drop_in += bytes;
    }

    /// Drops the next `bytes` bytes the controller sends.
    pub fn drop_outbound(&self, bytes: usize) {
        self.shared.faults.lock().expect("faults").drop_out += bytes;
    }

    /// Flips one bit of the next frame from the host, so its CRC fails.
    pub fn corrupt_inbound(&self) {
        self.shared.faults.lock().expect("faults").corrupt_in += 1;
    }

    /// Flips one bit in the CRC of the next frame the controller sends.
    pub fn corrupt_outbound(&self) {
        self.shared.faults.lock().expect("faults").corrupt_out += 1;
    }

    /// Stops moving bytes in either direction for `duration` (a hung USB link); the core
    /// keeps running, so its watchdog sees a quiet host. Bytes are delivered afterwards.
    pub fn stall(&self, duration: Duration) {
        self.shared.faults.lock().expect("faults").stall_for = Some(duration);
    }

    /// Unplugs: closes the pty (the host's reads fail) and removes [`SimController::path`].
    /// The core keeps running, so its watchdog turns lit LEDs off.
    pub fn disconnect(&self) {
        let (tx, rx) = mpsc::channel();
        if self.requests.send(LinkRequest::Disconnect(tx)).is_ok() {
            let _ = rx.recv_timeout(Duration::from_secs(5));
        }
    }

    /// Plugs back in: a new pty behind the same [`SimController::path`].
    pub fn reconnect(&self) -> io::Result<()> {
        let (tx, rx) = mpsc::channel();
        self.requests
            .send(LinkRequest::Reconnect(tx))
            .map_err(|_| io::Error::other("simulated controller thread has stopped"))?;
        rx.recv_timeout(Duration::from_secs(5))
            .map_err(|_| io::Error::other("simulated controller did not reconnect"))?
    }

    /// Whether the link is up.
    pub fn is_connected(&self) -> bool {
        self.shared.connected.load(Ordering::SeqCst)
    }

    /// Frames the controller has sent so far (injected drops included).
    pub fn frames_sent(&self) -> u64 {
        self.shared.frames_out.load(Ordering::SeqCst)
    }
}

impl LedPanel for SimController {
    fn levels(&self) -> Vec<u16> {
        SimController::levels(self).to_vec()
    }
}

impl Drop for SimController {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
