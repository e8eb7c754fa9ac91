//! [`Timestamp`]: wall-clock instants as the store records them.

use std::fmt;
use std::str::FromStr;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

/// A wall-clock instant, milliseconds since the Unix epoch; written as RFC 3339 in UTC
/// (`2026-12-14T10:15:30.123Z`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Timestamp(i64);

impl Timestamp {
    /// Now.
    pub fn now() -> Timestamp {
        Timestamp::from(SystemTime::now())
    }

    /// From milliseconds since the epoch.
    pub fn from_unix_ms(ms: i64) -> Timestamp {
        Timestamp(ms)
    }

    /// Milliseconds since the epoch.
    pub fn unix_ms(self) -> i64 {
        self.0
    }

    /// RFC 3339 in UTC with milliseconds.
    pub fn to_rfc3339(self) -> String {
        let t = UNIX_EPOCH + Duration::from_millis(self.0.max(0) as u64);
        humantime::format_rfc3339_millis(t).to_string()
    }
}

impl From<SystemTime> for Timestamp {
    fn from(t: SystemTime) -> Timestamp {
        Timestamp(
            t.duration_since(UNIX_EPOCH)
                .map(|d| d.as_millis() as i64)
                .unwrap_or(0),
        )
    }
}

impl fmt::Display for Timestamp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.to_rfc3339())
    }
}

impl FromStr for Timestamp {
    type Err = String;
    /// RFC 3339 in UTC (`2026-12-14T10:15:30Z`, with or without fraction and `Z`).
    fn from_str(s: &str) -> Result<Timestamp, String> {
        humantime::parse_rfc3339_weak(s)
            .map(Timestamp::from)
            .map_err(|e| format!("{s:?} is not an RFC 3339 UTC time ({e})"))
    }
}

impl Serialize for Timestamp {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_rfc3339())
    }
}

impl<'de> Deserialize<'de> for Timestamp {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Timestamp, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_round_trip() {
        let t: Timestamp = "2026-12-14T10:15:30.123Z".parse().unwrap();
        assert_eq!(t.to_rfc3339(), "2026-12-14T10:15:30.123Z");
        assert_eq!(t.unix_ms() % 1000, 123);
        let u: Timestamp = "2026-12-14T10:15:30Z".parse().unwrap();
        assert_eq!(t.unix_ms() - u.unix_ms(), 123);
        assert!("yesterday".parse::<Timestamp>().is_err());
    }
}
