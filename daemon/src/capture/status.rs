//! What the rig is doing and whether the disk has room: [`RigStatus`], [`RigState`],
//! [`StorageStatus`], as `STATUS`, `/v1/rig`, `/readyz` and `/metrics` report them.

use serde::Serialize;

use crate::store::CaptureId;

/// The data directory's room, for `/readyz`, `/v1/rig` and `/metrics`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct StorageStatus {
    /// Bytes free on its file system (none: it could not be read).
    pub free_bytes: Option<u64>,
    /// Bytes that must stay free for a capture to start.
    pub reserve_bytes: u64,
    /// Whether a capture may start.
    pub ok: bool,
}

/// What the rig is doing, as `STATUS` and `/v1/rig` name it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum RigState {
    /// Nothing queued or running.
    Idle,
    /// A capture is running or queued.
    Capturing,
    /// The queue is full.
    Busy,
    /// The daemon is shutting down: no new captures.
    Stopping,
}

impl RigState {
    /// The name on the wire (`idle`, `capturing`, `busy`, `stopping`).
    pub fn as_str(self) -> &'static str {
        match self {
            RigState::Idle => "idle",
            RigState::Capturing => "capturing",
            RigState::Busy => "busy",
            RigState::Stopping => "stopping",
        }
    }
}

impl std::fmt::Display for RigState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What the rig is doing, for `STATUS` and `/v1/rig`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct RigStatus {
    /// Idle, capturing, busy or stopping.
    pub state: RigState,
    /// The capture taking frames now.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub capturing: Option<CaptureId>,
    /// Captures waiting.
    pub queued: usize,
    /// Room in the queue.
    pub queue_size: usize,
    /// Captures past frames-in that are not finished (storing, reconstructing).
    pub reconstructing: usize,
}
