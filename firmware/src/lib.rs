//! The LED controller's logic, independent of any board: command handling, sequences timed
//! by the controller, camera-trigger pulses, the host watchdog, per-LED thermal limits.
//! `no_std`, no allocation; the same code runs on the RP2040 (`firmware/rp2040`), in the
//! simulator (`rig-sim`) and in host tests with a fake clock.
//!
//! # Layout
//! - this file: the hardware traits ([`LedOutputs`], [`TriggerOutput`], [`TriggerInput`],
//!   together [`Board`]), [`Outbox`] (frames to the host), [`Config`], [`Pulse`].
//! - [`controller`]: [`Controller`], the state machine. Feed it bytes with
//!   [`Controller::receive`], and call [`Controller::poll`] at the deadline it returns.
//! - [`thermal`]: on-time and duty-cycle accounting per LED.
//! - [`sequence`]: the loaded sequence and the running one.
//!
//! Time is a monotonic microsecond count passed into every call; the core never reads a
//! clock itself.

#![no_std]
#![forbid(unsafe_code)]

pub mod controller;
pub mod sequence;
pub mod thermal;

pub use controller::Controller;
pub use rig_proto;

use rig_proto::{FirmwareVersion, LedLimits, MAX_LEDS};

/// The LEDs' PWM outputs.
pub trait LedOutputs {
    /// Sets LED `led` (`0..Config::leds`) to `level` (0 = off, 65535 = full).
    fn set_level(&mut self, led: usize, level: u16);
}

/// The camera's trigger line.
pub trait TriggerOutput {
    /// Drives the line high or low.
    fn set_trigger(&mut self, high: bool);
    /// Called right after the line rises, with what the controller knows about the pulse.
    /// Boards ignore it; the simulator hands it to the simulated camera.
    fn pulse_started(&mut self, _pulse: &Pulse) {}
}

/// The robot's digital trigger input.
pub trait TriggerInput {
    /// The input's level now.
    fn trigger_input(&mut self) -> bool;
}

/// All the hardware the controller touches.
pub trait Board: LedOutputs + TriggerOutput + TriggerInput {}
impl<T: LedOutputs + TriggerOutput + TriggerInput> Board for T {}

/// Where the controller's encoded frames go (USB, a pty, a test's buffer).
pub trait Outbox {
    /// Sends one complete frame. A full link may drop it: the host sees the gap in the
    /// frame counter.
    fn send(&mut self, frame: &[u8]);
}

impl<F: FnMut(&[u8])> Outbox for F {
    fn send(&mut self, frame: &[u8]) {
        self(frame)
    }
}

/// One camera-trigger pulse, as the controller fired it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pulse {
    /// The sequence step it belongs to.
    pub step: u8,
    /// When the line rose (controller clock, microseconds).
    pub at_us: u64,
    /// How long it stays high, microseconds.
    pub width_us: u32,
    /// The exposure that starts with it, microseconds.
    pub exposure_us: u32,
    /// Every LED's level while the line is high.
    pub levels: [u16; MAX_LEDS],
}

/// Shortest watchdog timeout a host may set, milliseconds.
pub const MIN_WATCHDOG_MS: u32 = 50;
/// Longest watchdog timeout a host may set, milliseconds.
pub const MAX_WATCHDOG_MS: u32 = 60_000;

/// What a board tells the core about itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Config {
    /// Board identifier ([`rig_proto::board`]).
    pub board: u8,
    /// Firmware version reported in the hello.
    pub firmware: FirmwareVersion,
    /// LEDs attached, at most [`MAX_LEDS`].
    pub leds: u8,
    /// Thermal limits of each LED.
    pub limits: [LedLimits; MAX_LEDS],
    /// Watchdog timeout at power-up, milliseconds.
    pub watchdog_ms: u32,
    /// The window of the duty-cycle limit, microseconds (see [`thermal`]).
    pub duty_window_us: u64,
}

/// This crate's version, for [`Config::firmware`].
pub const FIRMWARE_VERSION: FirmwareVersion = FirmwareVersion {
    major: parse_u8(env!("CARGO_PKG_VERSION_MAJOR")),
    minor: parse_u8(env!("CARGO_PKG_VERSION_MINOR")),
    patch: parse_u8(env!("CARGO_PKG_VERSION_PATCH")),
};

const fn parse_u8(s: &str) -> u8 {
    let b = s.as_bytes();
    let mut i = 0;
    let mut v = 0u8;
    while i < b.len() {
        v = v * 10 + (b[i] - b'0');
        i += 1;
    }
    v
}

/// Limits for a typical 1-3 W LED on a small heat sink: 5 s continuous, 50 % duty.
pub const DEFAULT_LIMITS: LedLimits = LedLimits {
    max_on_us: 5_000_000,
    max_duty_permille: 500,
};

impl Config {
    /// `leds` LEDs with [`DEFAULT_LIMITS`], a 1 s watchdog and a 10 s duty window.
    pub const fn new(board: u8, leds: u8) -> Config {
        Config {
            board,
            firmware: FIRMWARE_VERSION,
            leds: if leds as usize > MAX_LEDS {
                MAX_LEDS as u8
            } else {
                leds
            },
            limits: [DEFAULT_LIMITS; MAX_LEDS],
            watchdog_ms: 1000,
            duty_window_us: 10_000_000,
        }
    }
}
