//! The messages. Field order and enum variant order are the wire format (postcard encodes
//! structs as their fields in order and enums as a varint variant index): append, never
//! reorder. `proto/README.md` lists every byte; `tests/bytes.rs` pins them.

use core::fmt;

use serde::{Deserialize, Serialize};

use crate::{Led, MAX_LEDS, Version};

/// Host -> controller: one command and the host's sequence number for it.
///
/// The controller answers every command with exactly one [`Event::Ack`], [`Event::Nack`]
/// or (for [`Command::Hello`]) [`Event::Hello`], naming `seq`. A frame repeating the last
/// `seq` is a retry: the controller sends the same answer again without acting twice.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct HostMsg {
    /// Increases by one per new command (wrapping); retries repeat it.
    pub seq: u16,
    /// The command.
    pub cmd: Command,
}

/// What the host asks of the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Command {
    /// Opens a session: the host's protocol version. Answered by [`Event::Hello`]. Must stay
    /// variant 0 with `version` first (see [`crate::version`]).
    Hello {
        /// The host's protocol version.
        version: Version,
    },
    /// Sets one LED's PWM level now (0 = off, 65535 = full).
    SetLed {
        /// LED index, `0..leds`.
        led: Led,
        /// PWM level.
        level: u16,
    },
    /// Turns every LED and the trigger output off and ends any running sequence.
    AllOff,
    /// Starts loading a sequence of `steps` steps (1..=64), replacing any loaded one.
    LoadBegin {
        /// The number of steps that follow.
        steps: u8,
    },
    /// One step of the sequence being loaded; `index` must be the next one expected.
    LoadStep {
        /// Step index, `0..steps`, in order.
        index: u8,
        /// The step.
        step: Step,
    },
    /// Runs the loaded sequence, timed by the controller.
    Start,
    /// Stops a running sequence; every LED off.
    Abort,
    /// Does nothing but feed the watchdog.
    Ping,
    /// Sets the host watchdog: with no valid frame for this long while a LED is lit or a
    /// sequence runs, the controller turns everything off and reports [`Fault::Watchdog`].
    SetWatchdog {
        /// Milliseconds, within the controller's range (50..=60000 on our firmware).
        timeout_ms: u32,
    },
}

/// One step of a sequence: LEDs at their levels, a settle time, then the exposure, with an
/// optional camera-trigger pulse at the start of the exposure.
///
/// Timeline from the step's start `t`: LEDs take `levels` at `t`; the exposure begins at
/// `t + settle_us` (the trigger line rises then if `trigger_us > 0` and falls `trigger_us`
/// later); the step ends at `t + settle_us + exposure_us`, when the next step begins or,
/// after the last, every LED goes off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Step {
    /// PWM level of each LED during this step (0 = off).
    pub levels: [u16; MAX_LEDS],
    /// Microseconds from setting the LEDs to the start of the exposure.
    pub settle_us: u32,
    /// Microseconds of exposure (at least 1).
    pub exposure_us: u32,
    /// Width of the camera-trigger pulse in microseconds; 0 = no pulse; at most `exposure_us`.
    pub trigger_us: u32,
}

impl Step {
    /// A step with every LED off (a dark frame when it pulses the trigger).
    pub const fn dark(settle_us: u32, exposure_us: u32, trigger_us: u32) -> Step {
        Step {
            levels: [0; MAX_LEDS],
            settle_us,
            exposure_us,
            trigger_us,
        }
    }

    /// A step lighting one LED at `level`.
    pub const fn single(
        led: Led,
        level: u16,
        settle_us: u32,
        exposure_us: u32,
        trigger_us: u32,
    ) -> Step {
        let mut step = Step::dark(settle_us, exposure_us, trigger_us);
        step.levels[led.index()] = level;
        step
    }

    /// Microseconds the step lasts.
    pub const fn duration_us(&self) -> u64 {
        self.settle_us as u64 + self.exposure_us as u64
    }
}

/// Controller -> host: one event and the controller's own sequence number, which
/// increases by one per frame sent (wrapping), so the host can tell that frames were lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct DeviceMsg {
    /// The controller's frame counter.
    pub seq: u16,
    /// The event.
    pub event: Event,
}

/// What the controller tells the host. Timestamps are the controller's monotonic clock in
/// microseconds since it booted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Event {
    /// Answer to [`Command::Hello`]. Must stay variant 0 with `of` then the version first.
    Hello {
        /// The host sequence number answered.
        of: u16,
        /// The controller's description.
        info: ControllerInfo,
    },
    /// The command `of` was carried out.
    Ack {
        /// The host sequence number answered.
        of: u16,
    },
    /// The command `of` was refused; nothing changed.
    Nack {
        /// The host sequence number answered.
        of: u16,
        /// Why.
        reason: Nack,
    },
    /// A sequence step began: its LEDs took their levels.
    StepStarted {
        /// Step index.
        index: u8,
        /// When.
        at_us: u64,
    },
    /// A sequence step ended.
    StepFinished {
        /// Step index.
        index: u8,
        /// When its exposure began (and the trigger rose, if it pulses).
        exposure_at_us: u64,
        /// When it ended.
        at_us: u64,
    },
    /// The sequence ended; every LED is off.
    SequenceDone {
        /// Steps that finished.
        steps: u8,
        /// When.
        at_us: u64,
        /// Why it ended.
        outcome: Outcome,
    },
    /// The robot's trigger input changed level.
    TriggerInput {
        /// The new level.
        high: bool,
        /// When it was seen.
        at_us: u64,
    },
    /// Something went wrong on the controller's side.
    Fault {
        /// What.
        fault: Fault,
        /// When.
        at_us: u64,
    },
}

/// What a controller says about itself in its hello.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ControllerInfo {
    /// The protocol it speaks. Must stay the first field.
    pub version: Version,
    /// Its firmware version.
    pub firmware: FirmwareVersion,
    /// Which board ([`crate::board`]).
    pub board: u8,
    /// LEDs attached (at most [`MAX_LEDS`]).
    pub leds: u8,
    /// Longest sequence it accepts.
    pub max_steps: u8,
    /// The watchdog timeout now in force, milliseconds.
    pub watchdog_ms: u32,
    /// Thermal limits of each LED (entries past `leds` are unused).
    pub limits: [LedLimits; MAX_LEDS],
}

/// A firmware's semantic version.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct FirmwareVersion {
    /// Major.
    pub major: u8,
    /// Minor.
    pub minor: u8,
    /// Patch.
    pub patch: u8,
}

impl fmt::Display for FirmwareVersion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}.{}", self.major, self.minor, self.patch)
    }
}

/// Thermal limits of one LED, enforced by the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LedLimits {
    /// Longest continuous on-time, microseconds.
    pub max_on_us: u32,
    /// Highest duty cycle in permille (1000 = no duty limit), measured by a leaky bucket
    /// over the controller's duty window (see `firmware/README.md`).
    pub max_duty_permille: u16,
}

/// Why a command was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Nack {
    /// The frame's sequence number is older than the last one seen (out of order).
    StaleSeq,
    /// The host's protocol version is incompatible (only after a hello that said so).
    Incompatible,
    /// No such LED.
    BadLed {
        /// The index given.
        led: Led,
    },
    /// A sequence is running; abort it first.
    Busy,
    /// `LoadBegin` with 0 or more than the maximum steps.
    BadLength,
    /// `LoadStep` out of order (or without `LoadBegin`).
    OutOfOrder {
        /// The index expected next.
        expected: u8,
    },
    /// A step is invalid: no exposure, a trigger pulse longer than the exposure, or a level
    /// on a LED that is not attached.
    BadStep,
    /// `Start` without a completely loaded sequence.
    NotLoaded,
    /// The command would break a LED's thermal limit (on-time or duty cycle).
    Thermal {
        /// The LED.
        led: Led,
    },
    /// The watchdog timeout is outside the controller's range.
    BadWatchdog,
}

/// How a sequence ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Outcome {
    /// Every step ran.
    Completed,
    /// The host aborted it (`Abort` or `AllOff`).
    Aborted,
    /// The controller stopped it.
    Fault(Fault),
}

/// A fault the controller reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Fault {
    /// No valid frame from the host within the watchdog timeout while lit: all off.
    Watchdog,
    /// A LED reached its continuous on-time limit: it was cut.
    OnTime {
        /// The LED.
        led: Led,
    },
    /// A LED reached its duty-cycle limit: it was cut.
    Duty {
        /// The LED.
        led: Led,
    },
    /// A frame from the host failed to decode (CRC, COBS, length or contents).
    BadFrame,
    /// The board measured overcurrent: all off.
    Overcurrent,
}

impl fmt::Display for Nack {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Nack::StaleSeq => f.write_str("stale sequence number (out-of-order frame)"),
            Nack::Incompatible => f.write_str("incompatible protocol version"),
            Nack::BadLed { led } => write!(f, "no LED {led} on this controller"),
            Nack::Busy => f.write_str("a sequence is running"),
            Nack::BadLength => f.write_str("sequence length out of range"),
            Nack::OutOfOrder { expected } => write!(f, "step out of order (expected {expected})"),
            Nack::BadStep => f.write_str("invalid step"),
            Nack::NotLoaded => f.write_str("no complete sequence loaded"),
            Nack::Thermal { led } => write!(f, "LED {led} would exceed its thermal limit"),
            Nack::BadWatchdog => f.write_str("watchdog timeout out of range"),
        }
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Fault::Watchdog => f.write_str("host watchdog fired: all LEDs off"),
            Fault::OnTime { led } => write!(f, "LED {led} cut: continuous on-time limit"),
            Fault::Duty { led } => write!(f, "LED {led} cut: duty-cycle limit"),
            Fault::BadFrame => f.write_str("controller received a bad frame"),
            Fault::Overcurrent => f.write_str("overcurrent: all LEDs off"),
        }
    }
}

impl fmt::Display for Outcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Outcome::Completed => f.write_str("completed"),
            Outcome::Aborted => f.write_str("aborted"),
            Outcome::Fault(fault) => write!(f, "stopped by fault: {fault}"),
        }
    }
}
