//! The LED-controller seam: what the capture sequencer and the HTTP layer ask of any light
//! controller, held as `Arc<dyn LedController>`, and its serial backend.
//!
//! # Layout
//! - this file: [`LedController`], [`Sequence`], [`SequenceRun`] and [`StepEvent`],
//!   [`LightEvent`], [`Health`], [`LedError`].
//! - [`port`]: serial ports: opening one by path or USB VID:PID, async reads and writes,
//!   listing.
//! - [`serial`]: [`serial::SerialLeds`], the tokio driver for a `rig-firmware`
//!   controller over USB serial (or the simulated one over a pty).
//! - [`gpio`]: [`gpio::GpioLeds`], LEDs on Raspberry Pi GPIO pins, the firmware core run
//!   on the host (pins through rppal with feature `gpio`; any [`gpio::GpioBoard`] in tests).
//!
//! Safety: every backend turns every LED off on shutdown, on errors during a sequence and
//! when its last handle is dropped; the serial backend also pings so that the controller's
//! own watchdog turns the LEDs off if this process dies.

pub mod gpio;
pub mod port;
pub mod serial;

use std::time::Duration;

use async_trait::async_trait;
pub use rig_proto::{ControllerInfo, Fault, Led, MAX_LEDS, MAX_STEPS, Nack, Outcome, Step};
use tokio::sync::{broadcast, mpsc, watch};

/// A light controller as the rest of the daemon sees it. Calls may come from several
/// tasks; the backend serialises them.
#[async_trait]
pub trait LedController: Send + Sync {
    /// What the controller said in the last handshake (`None` before the first).
    fn info(&self) -> Option<ControllerInfo>;

    /// Greets the controller again (version checked) and returns what it says.
    async fn hello(&self) -> Result<ControllerInfo, LedError>;

    /// Sets one LED's PWM level (0 = off, 65535 = full) now.
    async fn set_led(&self, led: Led, level: u16) -> Result<(), LedError>;

    /// Turns every LED off and ends any running sequence.
    async fn all_off(&self) -> Result<(), LedError>;

    /// Loads a sequence, replacing the loaded one.
    async fn load(&self, sequence: &Sequence) -> Result<(), LedError>;

    /// Runs the loaded sequence; its step events arrive on the returned [`SequenceRun`].
    async fn start(&self) -> Result<SequenceRun, LedError>;

    /// Loads and runs `sequence`.
    async fn run(&self, sequence: &Sequence) -> Result<SequenceRun, LedError> {
        self.load(sequence).await?;
        self.start().await
    }

    /// Stops a running sequence; every LED off.
    async fn abort(&self) -> Result<(), LedError>;

    /// Queues "every LED off" without waiting, for `Drop` guards that cannot await.
    /// Failures are logged (the controller's watchdog remains the backstop).
    fn all_off_now(&self);

    /// Events outside sequences: trigger-input edges, faults, link changes.
    fn events(&self) -> broadcast::Receiver<LightEvent>;

    /// The link's state, now and as it changes.
    fn health(&self) -> watch::Receiver<Health>;

    /// Every LED off, then closes the link; later calls fail with [`LedError::Closed`].
    async fn shutdown(&self) -> Result<(), LedError>;
}

/// A sequence of 1 to 64 steps, checked.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Sequence {
    steps: Vec<Step>,
}

impl Sequence {
    /// Checks and wraps `steps`.
    pub fn new(steps: Vec<Step>) -> Result<Sequence, LedError> {
        if steps.is_empty() || steps.len() > MAX_STEPS {
            return Err(LedError::InvalidSequence(format!(
                "{} steps; a sequence has 1 to {MAX_STEPS}",
                steps.len()
            )));
        }
        for (i, s) in steps.iter().enumerate() {
            if s.exposure_us == 0 {
                return Err(LedError::InvalidSequence(format!(
                    "step {i} has no exposure"
                )));
            }
            if s.trigger_us > s.exposure_us {
                return Err(LedError::InvalidSequence(format!(
                    "step {i}: trigger pulse ({} us) longer than the exposure ({} us)",
                    s.trigger_us, s.exposure_us
                )));
            }
        }
        Ok(Sequence { steps })
    }

    /// One step per LED in `leds`, in order, each LED alone at `level`, with the camera
    /// triggered at the start of each exposure.
    pub fn one_per_led(
        leds: impl IntoIterator<Item = Led>,
        level: u16,
        settle: Duration,
        exposure: Duration,
        trigger: Duration,
    ) -> Result<Sequence, LedError> {
        let us = |d: Duration| u32::try_from(d.as_micros()).unwrap_or(u32::MAX);
        let mut steps = Vec::new();
        for led in leds {
            if led.index() >= MAX_LEDS {
                return Err(LedError::InvalidSequence(format!("no LED {led}")));
            }
            steps.push(Step::single(
                led,
                level,
                us(settle),
                us(exposure),
                us(trigger),
            ));
        }
        Sequence::new(steps)
    }

    /// The steps.
    pub fn steps(&self) -> &[Step] {
        &self.steps
    }

    /// The planned duration.
    pub fn duration(&self) -> Duration {
        Duration::from_micros(self.steps.iter().map(Step::duration_us).sum())
    }
}

/// One event of a running sequence, with the controller's timestamps (microseconds).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepEvent {
    /// Step `index` began: its LEDs took their levels.
    Started {
        /// Step index.
        index: u8,
        /// When.
        at_us: u64,
    },
    /// Step `index` ended.
    Finished {
        /// Step index.
        index: u8,
        /// When its exposure (and trigger pulse) began.
        exposure_at_us: u64,
        /// When it ended.
        at_us: u64,
    },
    /// The sequence ended (always the last event); every LED is off.
    Done {
        /// Steps that finished.
        steps: u8,
        /// When.
        at_us: u64,
        /// Why.
        outcome: Outcome,
    },
}

/// The events of one running sequence, in order. Ends after [`StepEvent::Done`] or an error
/// (a lost link, lost frames, a silent controller), after which the backend has turned every
/// LED off. Dropped before its end (a cancelled capture), it turns every LED off.
pub struct SequenceRun {
    rx: mpsc::Receiver<Result<StepEvent, LedError>>,
    steps: u8,
    on_drop: Option<Box<dyn FnOnce() + Send>>,
}

impl std::fmt::Debug for SequenceRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SequenceRun")
            .field("steps", &self.steps)
            .field("armed", &self.on_drop.is_some())
            .finish()
    }
}

impl Drop for SequenceRun {
    fn drop(&mut self) {
        if let Some(f) = self.on_drop.take() {
            f();
        }
    }
}

impl SequenceRun {
    /// A run fed by `rx`; `on_drop` runs if it is dropped before its last event (for
    /// backends: queue an all-off).
    pub fn new(
        rx: mpsc::Receiver<Result<StepEvent, LedError>>,
        steps: u8,
        on_drop: Option<Box<dyn FnOnce() + Send>>,
    ) -> SequenceRun {
        SequenceRun { rx, steps, on_drop }
    }

    /// Steps in the sequence.
    pub fn steps(&self) -> u8 {
        self.steps
    }

    /// The next event; `None` after the last.
    pub async fn next(&mut self) -> Option<Result<StepEvent, LedError>> {
        let event = self.rx.recv().await;
        if matches!(
            event,
            None | Some(Err(_)) | Some(Ok(StepEvent::Done { .. }))
        ) {
            // Over: the backend has turned the LEDs off already.
            self.on_drop = None;
        }
        event
    }

    /// Waits for the end; all events on success, an error if it did not complete.
    pub async fn finish(mut self) -> Result<Vec<StepEvent>, LedError> {
        let mut events = Vec::new();
        while let Some(event) = self.next().await {
            let event = event?;
            events.push(event);
            if let StepEvent::Done { outcome, .. } = event {
                return match outcome {
                    Outcome::Completed => Ok(events),
                    other => Err(LedError::SequenceEnded(other)),
                };
            }
        }
        Err(LedError::Closed)
    }
}

/// Events outside sequences.
#[derive(Debug, Clone, PartialEq)]
pub enum LightEvent {
    /// The robot's trigger input changed (controller time, microseconds).
    TriggerInput {
        /// New level.
        high: bool,
        /// When.
        at_us: u64,
    },
    /// The controller reported a fault.
    Fault {
        /// What.
        fault: Fault,
        /// When (controller time).
        at_us: u64,
    },
    /// The link came up (or back): handshake done, every LED off.
    Connected(ControllerInfo),
    /// The link went down; the backend keeps trying to reconnect.
    Disconnected(String),
}

/// The state of the link.
#[derive(Debug, Clone, PartialEq)]
pub enum Health {
    /// Handshake done; commands go through.
    Connected(ControllerInfo),
    /// Down, reconnecting; the last error.
    Disconnected(String),
    /// Shut down for good.
    Closed,
}

impl Health {
    /// Whether commands can go through now.
    pub fn is_connected(&self) -> bool {
        matches!(self, Health::Connected(_))
    }
}

/// What can go wrong talking to a light controller.
#[derive(Debug, Clone, thiserror::Error)]
#[non_exhaustive]
pub enum LedError {
    /// The port cannot be opened.
    #[error("cannot open serial port {path}: {reason}")]
    NoPort {
        /// The port.
        path: String,
        /// Why.
        reason: String,
    },
    /// No port with the USB ID is attached.
    #[error("no LED controller with USB ID {vid:04x}:{pid:04x} is attached (serial ports: {seen})")]
    NotFound {
        /// USB vendor ID.
        vid: u16,
        /// USB product ID.
        pid: u16,
        /// The ports that are there.
        seen: String,
    },
    /// Something answers on the port, but not a rig LED controller.
    #[error(
        "{port} is not a rig LED controller: no valid hello within {timeout:?} ({bytes} bytes of something else)"
    )]
    WrongDevice {
        /// The port.
        port: String,
        /// How long we waited.
        timeout: Duration,
        /// Bytes that came back.
        bytes: usize,
    },
    /// The controller speaks an incompatible protocol (the message names both versions).
    #[error("{0}")]
    Version(#[from] rig_proto::VersionMismatch),
    /// The controller refused a command.
    #[error("the controller refused {command}: {reason}")]
    Refused {
        /// The command.
        command: &'static str,
        /// Its reason.
        reason: Nack,
    },
    /// The controller answered out of protocol (an ack to a hello, a hello to a command).
    #[error("the controller broke the protocol: {0}")]
    Protocol(String),
    /// No answer after every retry.
    #[error("no answer from the controller to {command} after {tries} tries")]
    Timeout {
        /// The command.
        command: &'static str,
        /// Attempts made.
        tries: u32,
    },
    /// A running sequence produced no event for too long.
    #[error("the sequence stalled: no event from the controller for {0:?}")]
    Stalled(Duration),
    /// The link is down (unplugged, controller reset); the backend reconnects.
    #[error("LED controller disconnected: {0}")]
    Disconnected(String),
    /// Frames from the controller were lost or corrupted during a sequence.
    #[error("lost controller frames during the sequence ({0}); it was aborted")]
    LostFrames(String),
    /// The sequence did not complete.
    #[error("the sequence ended early: {0}")]
    SequenceEnded(Outcome),
    /// A sequence that cannot be sent.
    #[error("invalid sequence: {0}")]
    InvalidSequence(String),
    /// The controller has been shut down.
    #[error("the LED controller has been shut down")]
    Closed,
}
