//! The wire protocol between the host (`rigd`) and the LED controller (`rig-firmware`):
//! message types, framing, version negotiation. `no_std`, no allocation.
//!
//! # Layout
//! - [`msg`]: the messages. Host -> controller: [`HostMsg`] (a sequence number and a
//!   [`Command`]); controller -> host: [`DeviceMsg`] (the controller's own sequence number and
//!   an [`Event`]).
//! - [`led`]: [`Led`], an LED's index, the one LED index type of the workspace.
//! - [`frame`]: postcard body + CRC-32 + COBS, zero-delimited; [`frame::encode`] and the
//!   resynchronising [`frame::Decoder`].
//! - [`version`]: [`Version`], the compatibility rule, and reading the version out of a hello
//!   whose other fields this build cannot parse.
//!
//! The byte-level format is specified in `proto/README.md` and pinned by `tests/bytes.rs`.

#![no_std]
#![forbid(unsafe_code)]

pub mod frame;
pub mod led;
pub mod msg;
pub mod version;

pub use frame::{Decoder, FrameError};
pub use led::{Led, NotAnLed};
pub use msg::{
    Command, ControllerInfo, DeviceMsg, Event, Fault, FirmwareVersion, HostMsg, LedLimits, Nack,
    Outcome, Step,
};
pub use version::{PROTOCOL, Version, VersionMismatch};

/// LEDs a controller can drive (the RP2040 has 16 PWM channels).
pub const MAX_LEDS: usize = 16;

/// Steps a sequence may have.
pub const MAX_STEPS: usize = 64;

/// The full PWM level (LED fully on).
pub const FULL: u16 = u16::MAX;

/// Board identifiers carried in [`ControllerInfo::board`].
pub mod board {
    /// A board that does not say.
    pub const UNKNOWN: u8 = 0;
    /// Raspberry Pi Pico (RP2040), `firmware/rp2040`.
    pub const RP2040_PICO: u8 = 1;
    /// The simulated controller in `rig-sim`.
    pub const SIMULATOR: u8 = 2;

    /// A short name for a board identifier.
    pub fn name(board: u8) -> &'static str {
        match board {
            RP2040_PICO => "rp2040-pico",
            SIMULATOR => "simulator",
            _ => "unknown",
        }
    }
}
