//! [`Led`]: an LED's index on its controller, the one LED index type of the workspace: the
//! messages, the firmware, the daemon's LED backends and its sequencer all carry it. On the
//! wire it is one byte, as a bare `u8` was (`tests/bytes.rs` pins it).
//!
//! Any byte decodes, so that a controller can name an index it refuses ([`crate::Nack::BadLed`]);
//! whether an LED exists is the controller's count to say, not the type's.

use core::fmt;

use serde::{Deserialize, Serialize};

/// An LED index, `0..` the controller's LED count (at most [`crate::MAX_LEDS`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Led(u8);

impl Led {
    /// LED `index`.
    pub const fn new(index: u8) -> Led {
        Led(index)
    }

    /// Its index, for arrays of per-LED values.
    pub const fn index(self) -> usize {
        self.0 as usize
    }

    /// Its byte.
    pub const fn get(self) -> u8 {
        self.0
    }

    /// LEDs `0..count`, in order (`count` capped at 256).
    pub fn first(count: usize) -> impl Iterator<Item = Led> {
        (0..count.min(256)).map(|i| Led(i as u8))
    }
}

impl From<u8> for Led {
    fn from(index: u8) -> Led {
        Led(index)
    }
}

/// An index that is no LED of any controller (above 255).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NotAnLed(pub usize);

impl fmt::Display for NotAnLed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} is no LED index (0 to 255)", self.0)
    }
}

impl TryFrom<usize> for Led {
    type Error = NotAnLed;

    fn try_from(index: usize) -> Result<Led, NotAnLed> {
        u8::try_from(index).map(Led).map_err(|_| NotAnLed(index))
    }
}

impl TryFrom<u16> for Led {
    type Error = NotAnLed;

    fn try_from(index: u16) -> Result<Led, NotAnLed> {
        Led::try_from(usize::from(index))
    }
}

impl fmt::Display for Led {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

impl core::str::FromStr for Led {
    type Err = core::num::ParseIntError;

    fn from_str(s: &str) -> Result<Led, Self::Err> {
        s.parse::<u8>().map(Led)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_led_is_its_byte_on_the_wire_and_converts_with_a_check() {
        let mut buf = [0u8; 4];
        let used = postcard::to_slice(&Led::new(7), &mut buf).unwrap();
        assert_eq!(used, &[7]);
        assert_eq!(postcard::from_bytes::<Led>(&[200]).unwrap().index(), 200);
        assert_eq!(Led::try_from(15usize), Ok(Led::new(15)));
        assert_eq!(Led::try_from(300u16), Err(NotAnLed(300)));
        assert_eq!("9".parse::<Led>().unwrap().get(), 9);
        assert_eq!(Led::first(3).map(Led::index).sum::<usize>(), 3);
    }
}
