//! [`CaptureId`]: the name of a capture, validated so that it is always one plain path
//! component inside the data directory.

use std::fmt;
use std::hash::{BuildHasher, Hasher};
use std::str::FromStr;
use std::sync::atomic::{AtomicU64, Ordering};

use serde::{Deserialize, Serialize};

use super::Timestamp;

/// Longest id accepted, in bytes.
pub const MAX_ID_LEN: usize = 64;

/// The id of a capture, e.g. `20261214-101530-3fa9c2d1` (UTC time of creation and 32 random
/// bits, so ids sort by time).
///
/// Any id this type holds is 1 to 64 ASCII letters, digits, `-` or `_`, starting with a
/// letter or digit: it can never name `.`, `..`, a hidden file, an absolute path or a path
/// with a separator, so `data/captures/<id>` cannot leave the data directory.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct CaptureId(String);

/// An id that [`CaptureId::parse`] refused, with the reason.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("invalid capture id {id:?}: {reason}")]
pub struct InvalidId {
    /// The refused text (cut to 80 characters).
    pub id: String,
    /// Why it was refused.
    pub reason: &'static str,
}

impl CaptureId {
    /// Checks `s` and wraps it.
    pub fn parse(s: &str) -> Result<CaptureId, InvalidId> {
        let refuse = |reason| InvalidId {
            id: s.chars().take(80).collect(),
            reason,
        };
        if s.is_empty() {
            return Err(refuse("it is empty"));
        }
        if s.len() > MAX_ID_LEN {
            return Err(refuse("it is longer than 64 bytes"));
        }
        if !s
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
        {
            return Err(refuse(
                "only ASCII letters, digits, '-' and '_' are allowed",
            ));
        }
        if !s.as_bytes()[0].is_ascii_alphanumeric() {
            return Err(refuse("it must start with a letter or digit"));
        }
        Ok(CaptureId(s.to_owned()))
    }

    /// A fresh id for a capture created at `at`: `YYYYMMDD-HHMMSS-` and 8 random hex digits.
    pub fn generate(at: Timestamp) -> CaptureId {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        // RandomState is seeded from the OS; mixing in a counter and the clock keeps ids of
        // one process distinct even within one nanosecond.
        let mut h = std::collections::hash_map::RandomState::new().build_hasher();
        h.write_u64(COUNTER.fetch_add(1, Ordering::Relaxed));
        h.write_i64(at.unix_ms());
        h.write_u128(
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos())
                .unwrap_or(0),
        );
        let random = h.finish() as u32;
        let stamp = at.to_rfc3339(); // 2026-12-14T10:15:30.123Z
        let digits: String = stamp
            .chars()
            .take(19)
            .filter(|c| c.is_ascii_digit())
            .collect();
        CaptureId(format!("{}-{}-{random:08x}", &digits[..8], &digits[8..]))
    }

    /// The id as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for CaptureId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl FromStr for CaptureId {
    type Err = InvalidId;
    fn from_str(s: &str) -> Result<Self, InvalidId> {
        CaptureId::parse(s)
    }
}

impl TryFrom<String> for CaptureId {
    type Error = InvalidId;
    fn try_from(s: String) -> Result<Self, InvalidId> {
        CaptureId::parse(&s)
    }
}

impl From<CaptureId> for String {
    fn from(id: CaptureId) -> String {
        id.0
    }
}

impl AsRef<str> for CaptureId {
    fn as_ref(&self) -> &str {
        &self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn path_escapes_are_refused() {
        for bad in [
            "",
            ".",
            "..",
            "../etc",
            "a/b",
            "a\\b",
            "/abs",
            ".hidden",
            "-flag",
            "_x",
            "a b",
            "a\0b",
            "caf\u{e9}",
            "%2e%2e",
            "a.b",
        ] {
            assert!(CaptureId::parse(bad).is_err(), "{bad:?} was accepted");
        }
        assert!(CaptureId::parse(&"a".repeat(65)).is_err());
        assert!(CaptureId::parse(&"a".repeat(64)).is_ok());
        let e = CaptureId::parse("../x").unwrap_err().to_string();
        assert!(
            e.contains("\"../x\"") && e.contains("letters, digits"),
            "{e}"
        );
    }

    #[test]
    fn generated_ids_are_valid_distinct_and_dated() {
        let at: Timestamp = "2026-12-14T10:15:30.250Z".parse().unwrap();
        let a = CaptureId::generate(at);
        let b = CaptureId::generate(at);
        assert_ne!(a, b);
        assert!(a.as_str().starts_with("20261214-101530-"), "{a}");
        assert_eq!(a.as_str().len(), 24);
        assert_eq!(CaptureId::parse(a.as_str()).unwrap(), a);
    }

    #[test]
    fn serde_validates() {
        let ok: CaptureId = serde_json::from_str("\"abc-1\"").unwrap();
        assert_eq!(ok.as_str(), "abc-1");
        assert!(serde_json::from_str::<CaptureId>("\"../../x\"").is_err());
    }
}
