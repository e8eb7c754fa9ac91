//! Protocol versions and the compatibility rule.
//!
//! A version is `major.minor`. Peers are compatible when their majors are equal: a minor
//! release only adds enum variants at the end, which older peers never receive unless they
//! asked for them. The hello messages keep their version at a fixed place forever (see
//! [`peek_host_hello`], [`peek_controller_hello`]), so a peer of any version can name
//! the other's version in its error.

use core::fmt;

use serde::{Deserialize, Serialize};

/// A protocol version, `major.minor`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Version {
    /// Incompatible changes bump this.
    pub major: u8,
    /// Compatible additions bump this.
    pub minor: u8,
}

/// The protocol this build speaks.
pub const PROTOCOL: Version = Version { major: 1, minor: 0 };

impl Version {
    /// Whether a peer speaking `other` can talk to one speaking `self`.
    pub fn compatible_with(self, other: Version) -> bool {
        self.major == other.major
    }
}

impl fmt::Display for Version {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.major, self.minor)
    }
}

/// Two peers whose protocol versions are incompatible.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VersionMismatch {
    /// The version this side speaks.
    pub ours: Version,
    /// The version the other side announced.
    pub theirs: Version,
}

impl fmt::Display for VersionMismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "protocol version mismatch: the controller speaks {}, this host speaks {} (major versions must match)",
            self.theirs, self.ours
        )
    }
}

impl core::error::Error for VersionMismatch {}

/// Checks that a controller announcing `theirs` can be used by a host speaking `ours`.
pub fn check(ours: Version, theirs: Version) -> Result<(), VersionMismatch> {
    if ours.compatible_with(theirs) {
        Ok(())
    } else {
        Err(VersionMismatch { ours, theirs })
    }
}

// The stable heads of the two hellos: the sequence number, variant 0, then (for the
// controller's reply) the sequence number it answers, then the version.
#[derive(Deserialize)]
struct HostHead {
    seq: u16,
    cmd: HostHeadCmd,
}
#[derive(Deserialize)]
enum HostHeadCmd {
    Hello { version: Version },
}
#[derive(Deserialize)]
struct DeviceHead {
    _seq: u16,
    event: DeviceHeadEvent,
}
#[derive(Deserialize)]
enum DeviceHeadEvent {
    Hello { of: u16, version: Version },
}

/// The sequence number and version of a host hello (a frame body), even if the rest of it
/// is from a protocol this build cannot parse. `None` if the body is not a hello.
pub fn peek_host_hello(body: &[u8]) -> Option<(u16, Version)> {
    let (head, _) = postcard::take_from_bytes::<HostHead>(body).ok()?;
    let HostHeadCmd::Hello { version } = head.cmd;
    Some((head.seq, version))
}

/// The answered host sequence number (`of`) and the version of a controller's hello reply
/// (a frame body), even if the rest of it is from a protocol this build cannot parse.
/// `None` if the body is not a hello reply.
pub fn peek_controller_hello(body: &[u8]) -> Option<(u16, Version)> {
    let (head, _) = postcard::take_from_bytes::<DeviceHead>(body).ok()?;
    let DeviceHeadEvent::Hello { of, version } = head.event;
    Some((of, version))
}
