//! LEDs on a Raspberry Pi's GPIO pins, timed by the host: [`GpioLeds`].
//!
//! The LED controller's own logic, `rig_firmware::Controller`, runs here in a thread of
//! this process, with the pins behind its hardware traits ([`GpioBoard`]); the daemon talks
//! to it through the serial backend over an in-process pseudo-terminal. So sequencing,
//! trigger pulses, the watchdog and the thermal limits are the same code as on the
//! controller board, and [`GpioLeds`] is a [`LedController`] like any other.
//!
//! # Layout
//! - this file: [`GpioConfig`] (pin map and limits), [`GpioBoard`], [`GpioLeds`], the core
//!   thread, the panic hook and the signal watch.
//! - `pi` (feature `gpio`): `pi::RppalBoard`, the pins through rppal (on/off, or
//!   rppal's software PWM for levels between).
//!
//! # Safety
//! Every LED goes off: on [`LedController::shutdown`]; when the last handle is dropped
//! (the core thread stops and forces every pin low); when any thread panics (a process-wide
//! panic hook forces every registered board dark before the previous hook runs); on SIGINT,
//! SIGTERM and SIGHUP (the pins are forced dark and held dark; the daemon's own handler
//! then shuts down); and by the core's watchdog when the daemon's async side stops
//! pinging. A board forced dark stays dark: later level changes are ignored.
//!
//! # Timing
//! Host-timed: steps start within about a millisecond of their deadline on an idle Pi
//! (the thread sleeps at most 1 ms); the trigger pulse shares that jitter. A late wake-up
//! lengthens a phase, never shortens it (the core's rule). Where exposure timing matters
//! to better than a millisecond, use the USB controller board.

#[cfg(feature = "gpio")]
pub mod pi;

use std::io::{self, Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, Weak};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use async_trait::async_trait;
use rig_firmware::{Board, Config, Controller, DEFAULT_LIMITS, Outbox};
use rig_proto::{Led, LedLimits, MAX_LEDS};
use serialport::{SerialPort, TTYPort};
use tokio::sync::{broadcast, watch};
use tracing::{error, warn};

use super::port::PortSpec;
use super::serial::{SerialLeds, SerialOptions};
use super::{ControllerInfo, Health, LedController, LedError, LightEvent, Sequence, SequenceRun};

/// Board id reported in the hello (see `rig_proto::board`).
pub const BOARD_ID: u8 = 3;

/// The pin map and limits of a GPIO rig, as the configuration gives them.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct GpioConfig {
    /// BCM GPIO number of each LED, in LED order (1 to 16 LEDs).
    pub leds: Vec<u8>,
    /// The camera's trigger output (BCM), if the camera is triggered by wire.
    #[serde(default)]
    pub trigger: Option<u8>,
    /// The robot's trigger input (BCM), if any.
    #[serde(default)]
    pub input: Option<u8>,
    /// LEDs light when their pin is low (a P-channel or inverting driver).
    #[serde(default)]
    pub active_low: bool,
    /// Software PWM frequency for levels between off and full, Hz; 0 lights any level
    /// above 0 fully (on/off drivers).
    #[serde(default = "default_pwm_hz")]
    pub pwm_hz: f64,
    /// Longest an LED may stay on, milliseconds.
    #[serde(default = "default_max_on_ms")]
    pub max_on_ms: u32,
    /// Largest duty cycle over the thermal window, per mille.
    #[serde(default = "default_duty")]
    pub max_duty_permille: u16,
}

fn default_pwm_hz() -> f64 {
    2_000.0
}
fn default_max_on_ms() -> u32 {
    DEFAULT_LIMITS.max_on_us / 1000
}
fn default_duty() -> u16 {
    DEFAULT_LIMITS.max_duty_permille
}

impl Default for GpioConfig {
    /// Sixteen LEDs on BCM 4, 5, 6, 12, 13, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27;
    /// the trigger on BCM 16, the robot's input on BCM 7.
    fn default() -> Self {
        GpioConfig {
            leds: vec![4, 5, 6, 12, 13, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27],
            trigger: Some(16),
            input: Some(7),
            active_low: false,
            pwm_hz: default_pwm_hz(),
            max_on_ms: default_max_on_ms(),
            max_duty_permille: default_duty(),
        }
    }
}

impl GpioConfig {
    /// Checks the map: 1 to 16 LEDs, BCM 0 to 27, no pin used twice.
    pub fn check(&self) -> Result<(), LedError> {
        let bad = |m: String| Err(LedError::InvalidSequence(format!("GPIO pin map: {m}")));
        if self.leds.is_empty() || self.leds.len() > MAX_LEDS {
            return bad(format!(
                "{} LEDs; 1 to {MAX_LEDS} are supported",
                self.leds.len()
            ));
        }
        let mut all: Vec<u8> = self.leds.clone();
        all.extend(self.trigger);
        all.extend(self.input);
        if let Some(p) = all.iter().find(|p| **p > 27) {
            return bad(format!(
                "BCM {p} is not a Raspberry Pi header GPIO (0 to 27)"
            ));
        }
        let mut sorted = all.clone();
        sorted.sort_unstable();
        if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
            return bad(format!("BCM {} is used twice", w[0]));
        }
        if !(self.pwm_hz == 0.0 || (1.0..=20_000.0).contains(&self.pwm_hz)) {
            return bad(format!(
                "pwm_hz {} is outside 1..=20000 (or 0 for on/off)",
                self.pwm_hz
            ));
        }
        if self.max_on_ms == 0 || self.max_duty_permille == 0 || self.max_duty_permille > 1000 {
            return bad("max_on_ms must be above 0 and max_duty_permille in 1..=1000".into());
        }
        Ok(())
    }

    /// The core's configuration for this map.
    pub fn core_config(&self) -> Config {
        let mut c = Config::new(BOARD_ID, self.leds.len() as u8);
        c.limits = [LedLimits {
            max_on_us: self.max_on_ms.saturating_mul(1000),
            max_duty_permille: self.max_duty_permille,
        }; MAX_LEDS];
        c
    }
}

/// Pins the core drives, plus a way to force them dark from anywhere.
pub trait GpioBoard: Board + Send + 'static {
    /// A handle that drives every output low (LEDs dark, trigger low) now and keeps them
    /// so, callable from any thread (panic hook, signal task) while the core thread owns
    /// the board.
    fn kill_switch(&self) -> Arc<dyn KillSwitch>;
}

/// Forces a board dark; see [`GpioBoard::kill_switch`].
pub trait KillSwitch: Send + Sync {
    /// Every output low, and held low from now on.
    fn all_dark(&self);
}

/// Kill switches of every live board, for the panic hook.
static BOARDS: Mutex<Vec<Weak<dyn KillSwitch>>> = Mutex::new(Vec::new());

fn register(kill: &Arc<dyn KillSwitch>) {
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            // First the light, then the message.
            kill_all();
            previous(info);
        }));
    });
    let mut boards = BOARDS.lock().unwrap_or_else(|e| e.into_inner());
    boards.retain(|w| w.strong_count() > 0);
    boards.push(Arc::downgrade(kill));
}

/// Forces every GPIO board in this process dark (the panic hook calls it).
pub fn kill_all() {
    let boards = match BOARDS.try_lock() {
        Ok(b) => b,
        // Poisoned or held by the panicking thread: read it anyway.
        Err(std::sync::TryLockError::Poisoned(p)) => p.into_inner(),
        Err(std::sync::TryLockError::WouldBlock) => return,
    };
    for kill in boards.iter().filter_map(Weak::upgrade) {
        kill.all_dark();
    }
}

/// The core thread's end of the in-process link.
struct Core {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    kill: Arc<dyn KillSwitch>,
    _slave: TTYPort,
}

impl Drop for Core {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.kill.all_dark();
    }
}

/// A GPIO LED rig: the firmware core on a thread, reached through the serial backend.
pub struct GpioLeds {
    // Field order: the serial side says goodbye (every LED off) before the core stops.
    serial: Arc<SerialLeds>,
    core: Core,
}

impl GpioLeds {
    /// Starts the core over `board` with the limits of `config` (checked) and connects the
    /// serial backend to it. Watches SIGINT, SIGTERM and SIGHUP: on any of them every LED is
    /// forced dark (the daemon's own handlers then shut down).
    pub async fn open_with<B: GpioBoard>(
        board: B,
        config: &GpioConfig,
        options: SerialOptions,
    ) -> Result<Arc<GpioLeds>, LedError> {
        config.check()?;
        let kill = board.kill_switch();
        register(&kill);
        let (master, slave) = TTYPort::pair().map_err(|e| LedError::NoPort {
            path: "(pseudo-terminal)".into(),
            reason: e.to_string(),
        })?;
        let path = slave.name().ok_or_else(|| LedError::NoPort {
            path: "(pseudo-terminal)".into(),
            reason: "no name".into(),
        })?;
        let stop = Arc::new(AtomicBool::new(false));
        let core_config = config.core_config();
        let thread = std::thread::Builder::new()
            .name("rigd-gpio-core".into())
            .spawn({
                let stop = stop.clone();
                let kill = kill.clone();
                move || run_core(board, core_config, master, stop, kill)
            })
            .map_err(|e| LedError::Disconnected(format!("cannot start the GPIO core: {e}")))?;
        let core = Core {
            stop,
            thread: Some(thread),
            kill: kill.clone(),
            _slave: slave,
        };
        let serial = SerialLeds::open(PortSpec::Path(path.into()), options).await?;
        watch_signals(Arc::downgrade(&kill));
        Ok(Arc::new(GpioLeds { serial, core }))
    }

    /// Forces every LED dark now and keeps it so (what a signal or panic does).
    pub fn kill(&self) {
        self.core.kill.all_dark();
    }

    /// Opens the Raspberry Pi's GPIO pins as `config` maps them.
    #[cfg(feature = "gpio")]
    pub async fn open(config: &GpioConfig) -> Result<Arc<GpioLeds>, LedError> {
        config.check()?;
        let board = pi::RppalBoard::open(config)?;
        GpioLeds::open_with(board, config, SerialOptions::default()).await
    }
}

/// Forces the board dark on SIGINT, SIGTERM or SIGHUP, for as long as it lives.
fn watch_signals(kill: Weak<dyn KillSwitch>) {
    use tokio::signal::unix::{SignalKind, signal};
    for kind in [
        SignalKind::interrupt(),
        SignalKind::terminate(),
        SignalKind::hangup(),
    ] {
        let mut stream = match signal(kind) {
            Ok(s) => s,
            Err(e) => {
                warn!("cannot watch signal {kind:?}: {e}");
                continue;
            }
        };
        let kill = kill.clone();
        tokio::spawn(async move {
            while stream.recv().await.is_some() {
                let Some(kill) = kill.upgrade() else { return };
                warn!("signal: every GPIO LED forced dark");
                kill.all_dark();
            }
        });
    }
}

/// The longest the core thread sleeps between looks at the input pin and the link.
const MAX_WAIT_US: u64 = 1_000;

/// The core thread: bytes between the pty and the core, the core's deadlines on the
/// monotonic clock. On exit every pin goes low.
fn run_core<B: Board>(
    board: B,
    config: Config,
    mut master: TTYPort,
    stop: Arc<AtomicBool>,
    kill: Arc<dyn KillSwitch>,
) {
    let start = Instant::now();
    let now_us = || start.elapsed().as_micros() as u64;
    let mut ctl = Controller::new(board, config, now_us());
    let mut pending: Vec<u8> = Vec::new();
    let mut buf = [0u8; 1024];
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        while !stop.load(Ordering::SeqCst) {
            let now = now_us();
            let deadline = ctl.poll(now, &mut Sink(&mut pending));
            flush(&mut master, &mut pending);
            let wait_us = deadline
                .map_or(MAX_WAIT_US, |d| d.saturating_sub(now))
                .min(MAX_WAIT_US);
            // The pty's timeouts are whole milliseconds: sleep out shorter waits first.
            let timeout = if wait_us >= MAX_WAIT_US {
                Duration::from_micros(MAX_WAIT_US)
            } else {
                std::thread::sleep(Duration::from_micros(wait_us));
                Duration::ZERO
            };
            let _ = master.set_timeout(timeout);
            match master.read(&mut buf) {
                Ok(n) if n > 0 => {
                    ctl.receive(&buf[..n], now_us(), &mut Sink(&mut pending));
                    flush(&mut master, &mut pending);
                }
                Ok(_) => {}
                Err(e) if e.kind() == io::ErrorKind::TimedOut => {}
                Err(_) => std::thread::sleep(Duration::from_micros(MAX_WAIT_US)),
            }
        }
    }));
    for led in 0..MAX_LEDS {
        ctl.board_mut().set_level(led, 0);
    }
    ctl.board_mut().set_trigger(false);
    kill.all_dark();
    if result.is_err() {
        error!("the GPIO core thread panicked; every LED forced dark");
    }
}

struct Sink<'a>(&'a mut Vec<u8>);

impl Outbox for Sink<'_> {
    fn send(&mut self, frame: &[u8]) {
        if self.0.len() + frame.len() <= 64 * 1024 {
            self.0.extend_from_slice(frame);
        }
    }
}

fn flush(master: &mut TTYPort, pending: &mut Vec<u8>) {
    let _ = master.set_timeout(Duration::ZERO);
    while !pending.is_empty() {
        match master.write(pending) {
            Ok(0) | Err(_) => break,
            Ok(n) => {
                pending.drain(..n);
            }
        }
    }
}

#[async_trait]
impl LedController for GpioLeds {
    fn info(&self) -> Option<ControllerInfo> {
        self.serial.info()
    }
    async fn hello(&self) -> Result<ControllerInfo, LedError> {
        self.serial.hello().await
    }
    async fn set_led(&self, led: Led, level: u16) -> Result<(), LedError> {
        self.serial.set_led(led, level).await
    }
    async fn all_off(&self) -> Result<(), LedError> {
        self.serial.all_off().await
    }
    async fn load(&self, sequence: &Sequence) -> Result<(), LedError> {
        self.serial.load(sequence).await
    }
    async fn start(&self) -> Result<SequenceRun, LedError> {
        self.serial.start().await
    }
    async fn abort(&self) -> Result<(), LedError> {
        self.serial.abort().await
    }
    fn all_off_now(&self) {
        self.serial.all_off_now()
    }
    fn events(&self) -> broadcast::Receiver<LightEvent> {
        self.serial.events()
    }
    fn health(&self) -> watch::Receiver<Health> {
        self.serial.health()
    }
    async fn shutdown(&self) -> Result<(), LedError> {
        let result = self.serial.shutdown().await;
        self.core.kill.all_dark();
        result
    }
}
