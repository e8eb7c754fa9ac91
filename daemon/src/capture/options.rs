//! [`SchedulerOptions`]: how the scheduler behaves (queue, timeout, workers, uploads).

use std::time::Duration;

/// How the scheduler behaves.
#[derive(Clone, Debug, PartialEq)]
pub struct SchedulerOptions {
    /// Captures that may wait for the rig; one more is refused with [`super::SubmitError::Busy`].
    pub queue_size: usize,
    /// Longest a capture may take the rig for (dark frame and every LED frame).
    pub capture_timeout: Duration,
    /// Reconstructions that may run at once. At most `workers + 1` captured stacks are held
    /// in memory; the next capture waits for room.
    pub workers: usize,
    /// Events a slow subscriber may fall behind by before it misses some.
    pub event_capacity: usize,
    /// Whether captures are inspected unless their request says, and how.
    pub inspection: super::inspection::InspectionConfig,
    /// Free bytes the data directory must keep: a capture that would start with less is
    /// refused before any LED fires ([`super::SubmitError::NoSpace`]), and one queued while
    /// the disk filled fails as `storage` when its turn comes. 0: no check.
    pub min_free_bytes: u64,
    /// Uploads in flight at once (read, decoded, waiting for a worker or solving); one more
    /// is refused with [`super::ReconstructError::Busy`] before its body is read. Each holds at
    /// most the upload limits' decoded bytes, so this bounds their memory.
    pub upload_slots: usize,
}

impl Default for SchedulerOptions {
    fn default() -> Self {
        SchedulerOptions {
            queue_size: 8,
            capture_timeout: Duration::from_secs(60),
            workers: 1,
            event_capacity: 1024,
            inspection: super::inspection::InspectionConfig::default(),
            min_free_bytes: 0,
            upload_slots: 8,
        }
    }
}
