//! The capture scheduler: one physical rig, so one capture at a time.
//!
//! ```text
//! submit ─> queue (bounded; Busy when full)
//!   ─> capturing      Sequencer::capture: dark frame, then one frame per LED
//!                     (Event::Frame for each; timeout and cancel drop the future)
//!   ─> captured       frames in: the robot may move; the next capture may start
//!   ─> [worker pool]  store the stack; Reconstructor::reconstruct on a blocking thread;
//!   ─> reconstructing store normal.npy / normal.png and the quality figures
//!   ─> done           (or failed at any step, with a stable FailureKind)
//! ```
//!
//! Every state change is saved to the [`crate::store::Store`] before it is announced, on
//! the [`Event`] broadcast and on the capture's [`Ticket`].
//!
//! # Layout
//! - [`traits`]: [`Sequencer`] and [`Reconstructor`], the seams to the hardware and the
//!   solvers, with [`Captured`], [`Reconstruction`], [`FrameSink`].
//! - [`event`]: [`Event`], what the scheduler broadcasts.
//! - [`scheduler`]: [`Scheduler`], the public face: submit, cancel, delete, uploads,
//!   shutdown.
//! - [`options`]: [`SchedulerOptions`]. [`status`]: [`RigStatus`] and [`StorageStatus`].
//! - `shared`: the state the scheduler's tasks share (queue, unfinished captures, stop), one
//!   owner with methods.
//! - [`ticket`]: [`Ticket`], a submitter's watch on one capture; submit and cancel errors.
//! - `rig_loop`: the task that takes one capture at a time to the rig (timeout, cancel).
//! - `pipeline`: the post-capture work (store, reconstruct, quality figures).
//! - `panic`: a task's panic message, as a failure's text.
//!
//! The arrows run one way: `scheduler` -> `rig_loop` -> `pipeline` -> `shared` ->
//! `ticket`, `event`, `traits`; `panic` is a leaf.
//! - [`sequencer`]: [`sequencer::RigSequencer`], the [`Sequencer`] over an LED controller and
//!   a camera (`crate::hw`), with its [`sequencer::Calibration`].
//! - [`inspection`]: whether a capture is inspected, and what `meta.json` records of it.
//! - `fake`: a fake rig and solver for tests (with `cfg(test)` or the `test-support`
//!   feature, which the daemon's integration tests turn on; not in the shipped build).
//! - [`retention`]: finished captures deleted by age or count (`[retention]`).

pub mod event;
#[cfg(any(test, feature = "test-support"))]
pub mod fake;
pub mod inspection;
pub mod options;
mod panic;
mod pipeline;
pub mod retention;
mod rig_loop;
pub mod scheduler;
pub mod sequencer;
mod shared;
pub mod status;
pub mod ticket;
pub mod traits;

pub use event::Event;
pub use inspection::InspectionConfig;
pub use options::SchedulerOptions;
pub use scheduler::{Scheduler, UploadSlot};
pub use status::{RigState, RigStatus, StorageStatus};
pub use ticket::{CancelError, Progress, ReconstructError, SubmitError, Ticket};
pub use traits::{
    BoxError, Captured, FrameInfo, FrameSink, Reconstruction, Reconstructor, Sequencer,
};

#[cfg(test)]
mod tests;
