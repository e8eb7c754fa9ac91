//! Where a capture is in its life, [`CaptureState`], and why it failed, [`Failure`].

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// Where a capture is in its life. `Done` and `Failed` are final.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CaptureState {
    /// Waiting for the rig.
    Queued,
    /// The rig is taking the frames.
    Capturing,
    /// Every frame is in (the robot may move); the stack is being stored.
    Captured,
    /// A solver is computing the normal map.
    Reconstructing,
    /// Finished: frames stored and, if asked, the normal map.
    Done,
    /// Finished without a result; [`CaptureMeta::error`] says why.
    Failed,
}

impl CaptureState {
    /// All states, in life order.
    pub const ALL: [CaptureState; 6] = [
        CaptureState::Queued,
        CaptureState::Capturing,
        CaptureState::Captured,
        CaptureState::Reconstructing,
        CaptureState::Done,
        CaptureState::Failed,
    ];

    /// The state's name (`queued`, ...), as in JSON and the catalogue.
    pub fn as_str(self) -> &'static str {
        match self {
            CaptureState::Queued => "queued",
            CaptureState::Capturing => "capturing",
            CaptureState::Captured => "captured",
            CaptureState::Reconstructing => "reconstructing",
            CaptureState::Done => "done",
            CaptureState::Failed => "failed",
        }
    }

    /// `Done` or `Failed`.
    pub fn is_final(self) -> bool {
        matches!(self, CaptureState::Done | CaptureState::Failed)
    }

    /// Whether every frame had been taken when the capture got to this state (`Failed`
    /// says nothing, so it is false).
    pub fn frames_in(self) -> bool {
        matches!(
            self,
            CaptureState::Captured | CaptureState::Reconstructing | CaptureState::Done
        )
    }
}

impl fmt::Display for CaptureState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for CaptureState {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        CaptureState::ALL
            .into_iter()
            .find(|c| c.as_str() == s)
            .ok_or_else(|| {
                format!("unknown state {s:?} (queued, capturing, captured, reconstructing, done, failed)")
            })
    }
}

/// Why a capture failed; the kebab-case names are stable codes (JSON, robot `ERR`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FailureKind {
    /// Cancelled on request.
    Cancelled,
    /// The capture took longer than the configured limit.
    Timeout,
    /// The rig (LED controller, camera) failed.
    Sequencer,
    /// The solver failed.
    Reconstruction,
    /// Writing to the data directory failed.
    Storage,
    /// The daemon stopped (or crashed) before the capture finished.
    Interrupted,
}

impl FailureKind {
    /// The stable code (`cancelled`, `timeout`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            FailureKind::Cancelled => "cancelled",
            FailureKind::Timeout => "timeout",
            FailureKind::Sequencer => "sequencer",
            FailureKind::Reconstruction => "reconstruction",
            FailureKind::Storage => "storage",
            FailureKind::Interrupted => "interrupted",
        }
    }
}

impl fmt::Display for FailureKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Why a capture failed.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Failure {
    /// The stable code.
    pub kind: FailureKind,
    /// What happened, for people.
    pub message: String,
}

impl Failure {
    /// A failure of `kind`.
    pub fn new(kind: FailureKind, message: impl Into<String>) -> Failure {
        Failure {
            kind,
            message: message.into(),
        }
    }
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.kind, self.message)
    }
}
