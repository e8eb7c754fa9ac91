//! [`Ticket`], the submitter's handle on a queued capture, and the errors of submitting
//! and cancelling.

use std::time::Duration;

use tokio::sync::watch;

use crate::record::{CaptureState, Failure, FailureKind, InvalidRequest};
use crate::store::{self, CaptureId, CaptureMeta};

/// A capture's state as its [`Ticket`] sees it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Progress {
    /// The state.
    pub state: CaptureState,
    /// Why it failed, when it did.
    pub error: Option<Failure>,
}

/// A queued capture: its id and a watch on its state.
#[derive(Debug)]
pub struct Ticket {
    meta: CaptureMeta,
    progress: watch::Receiver<Progress>,
}

impl Ticket {
    /// The capture's id.
    pub fn id(&self) -> &CaptureId {
        &self.meta.id
    }

    /// The capture as it was queued.
    pub fn meta(&self) -> &CaptureMeta {
        &self.meta
    }

    /// Its state now.
    pub fn progress(&self) -> Progress {
        self.progress.borrow().clone()
    }

    /// Another watch on the capture's state (it holds the last state once finished).
    pub fn subscribe(&self) -> watch::Receiver<Progress> {
        self.progress.clone()
    }

    /// Waits until every frame is in (the robot may move), or the capture failed first.
    pub async fn frames_in(&mut self) -> Result<(), Failure> {
        let p = self
            .wait(|p| p.state.frames_in() || p.state.is_final())
            .await;
        match p.error {
            Some(f) => Err(f),
            None => Ok(()),
        }
    }

    /// Waits for the capture to be done or failed.
    pub async fn finished(&mut self) -> Progress {
        self.wait(|p| p.state.is_final()).await
    }

    async fn wait(&mut self, f: impl FnMut(&Progress) -> bool) -> Progress {
        match self.progress.wait_for(f).await {
            Ok(p) => p.clone(),
            // The scheduler went away without finishing the capture.
            Err(_) => Progress {
                state: CaptureState::Failed,
                error: Some(Failure::new(
                    FailureKind::Interrupted,
                    "the scheduler stopped",
                )),
            },
        }
    }
}

/// Why a capture was not queued.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SubmitError {
    /// The queue is full; HTTP answers 429 with `Retry-After`, the robot line `BUSY`.
    #[error("the rig is busy: {queued} captures are queued, the most allowed; retry in {} s", retry_after.as_secs())]
    Busy {
        /// Captures waiting.
        queued: usize,
        /// About how long until there is room (whole seconds, at least 1).
        retry_after: Duration,
    },
    /// The request is invalid for this rig.
    #[error("invalid capture request: {0}")]
    Invalid(#[from] InvalidRequest),
    /// The daemon is stopping.
    #[error("rigd is shutting down")]
    ShuttingDown,
    /// The data directory has less free space than `min_free_bytes`.
    #[error(
        "the data directory has {} free, less than the {} min_free_bytes reserve: free some \
         space (delete captures) or lower the reserve",
        free.map_or("an unknown amount".to_string(), mib),
        mib(*reserve)
    )]
    NoSpace {
        /// Bytes free (none: unreadable).
        free: Option<u64>,
        /// Bytes that must stay free.
        reserve: u64,
    },
    /// The catalogue could not record it.
    #[error(transparent)]
    Store(#[from] store::Error),
}

/// Why a cancellation did nothing.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CancelError {
    /// No capture has this id.
    #[error("no capture {0}")]
    NotFound(CaptureId),
    /// The capture had already finished.
    #[error("capture {0} is already {1}")]
    Finished(CaptureId, CaptureState),
    /// The catalogue could not be read.
    #[error(transparent)]
    Store(store::Error),
}

impl Ticket {
    pub(super) fn new(meta: CaptureMeta, progress: watch::Receiver<Progress>) -> Ticket {
        Ticket { meta, progress }
    }
}

/// Why [`crate::capture::Scheduler::reconstruct`] gave no normal map.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReconstructError {
    /// The stack or the solver name is unusable.
    #[error("invalid reconstruction request: {0}")]
    Invalid(String),
    /// The solver failed.
    #[error("reconstruction failed: {0}")]
    Failed(String),
    /// The daemon is stopping.
    #[error("rigd is shutting down")]
    ShuttingDown,
    /// [`SchedulerOptions::upload_slots`](super::SchedulerOptions::upload_slots) uploads are
    /// in flight; HTTP answers 429 with `Retry-After`.
    #[error("rigd is busy: {in_flight} uploads are in flight, the most allowed; retry in {} s", retry_after.as_secs())]
    Busy {
        /// Uploads in flight.
        in_flight: usize,
        /// When to try again.
        retry_after: Duration,
    },
}

/// Bytes as MiB, for messages.
fn mib(b: u64) -> String {
    format!("{:.1} MiB", b as f64 / f64::from(1u32 << 20))
}
