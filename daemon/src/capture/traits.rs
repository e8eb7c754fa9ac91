//! The two seams of the capture pipeline: [`Sequencer`] (the rig takes a stack) and
//! [`Reconstructor`] (a stack becomes a normal map), and what passes through them.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use async_trait::async_trait;
use rig_diligent::{NormalMap, Stack};
use rig_solve::SolverKind;
use tokio::sync::broadcast;

use super::Event;
use crate::hw::leds::Led;
use crate::record::{CaptureRequest, InvalidRequest};
use crate::store::CaptureId;

/// Any error, with its causes; the scheduler records its full chain as the failure message.
pub type BoxError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// The rig: takes the frames of one capture.
///
/// Implemented over the LED controller and camera backends (and by fakes in tests). The
/// scheduler calls [`Sequencer::capture`] for one capture at a time.
#[async_trait]
pub trait Sequencer: Send + Sync + 'static {
    /// Checks a request against this rig before it is queued (LED numbers in range, exposure
    /// supported); the message tells the client what is wrong. Accepts everything by default.
    fn check(&self, request: &CaptureRequest) -> Result<(), InvalidRequest> {
        let _ = request;
        Ok(())
    }

    /// Why the rig cannot start a capture now (its LED controller disconnected and
    /// reconnecting), or `None` when it can. A capture waits while the rig is down, up to
    /// the capture timeout, rather than failing at once: an unplugged controller that comes
    /// back costs only the capture it cut off. Never down by default.
    fn down(&self) -> Option<String> {
        None
    }

    /// Takes the stack for `request`: a dark frame (every LED off), then one frame per LED,
    /// in `request.lights` order (every LED of the rig when none), calling
    /// [`FrameSink::frame`] as each frame arrives (dark frame first).
    ///
    /// Return as soon as the last frame is in and every LED is off: the robot is told it may
    /// move then, and storing and reconstruction happen afterwards.
    ///
    /// Cancellation and timeout drop the future. Dropping it at any await point must leave
    /// every LED off (hold a guard whose `Drop` turns them off); the scheduler waits for the
    /// drop before it starts the next capture.
    async fn capture(
        &self,
        request: &CaptureRequest,
        frames: FrameSink,
    ) -> Result<Captured, BoxError>;
}

/// What a [`Sequencer`] took.
#[derive(Clone, Debug)]
pub struct Captured {
    /// The frames, lights, intensities, mask and dark frame.
    pub stack: Stack,
    /// The true normals, where the rig knows them (the simulated rig).
    pub ground_truth: Option<NormalMap>,
    /// The true depth along the camera axis (millimetres, zero off the mask), where the rig
    /// knows it.
    pub ground_truth_depth: Option<ndarray::Array2<f32>>,
    /// Versions to record with the capture (`camera`, `controller-firmware`, ...).
    pub versions: BTreeMap<String, String>,
}

/// A solver behind the scheduler: stack in, normal map out.
///
/// Called on a blocking worker thread (at most `workers` at a time), so it may run for
/// seconds. A capture's solve is not cancelled once started (a cancelled capture's result is
/// dropped); an upload's stops early when its client goes away
/// ([`Reconstructor::reconstruct_cancellable`]).
pub trait Reconstructor: Send + Sync + 'static {
    /// The solvers [`Reconstructor::reconstruct`] accepts; the first is the default.
    /// Requests naming another are refused before they are queued.
    fn solvers(&self) -> Vec<SolverKind>;

    /// Refuses a `solver` this reconstructor does not offer, naming the ones it does.
    fn check_solver(&self, solver: Option<SolverKind>) -> Result<(), InvalidRequest> {
        let offered = self.solvers();
        match solver {
            Some(s) if !offered.contains(&s) => Err(InvalidRequest::new(
                "solver",
                format!(
                    "solver: {s} is not offered here (offered: {})",
                    offered
                        .iter()
                        .map(|k| k.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )),
            _ => Ok(()),
        }
    }

    /// Computes the normal map of `stack` (H x W x 3, unit vectors, zero off the mask) with
    /// `solver` (none: the default), giving up early (an error) once `cancelled` says so.
    fn reconstruct_cancellable(
        &self,
        stack: &Stack,
        solver: Option<SolverKind>,
        cancelled: &dyn Fn() -> bool,
    ) -> Result<Reconstruction, BoxError>;

    /// [`reconstruct_cancellable`](Self::reconstruct_cancellable), run to the end.
    fn reconstruct(
        &self,
        stack: &Stack,
        solver: Option<SolverKind>,
    ) -> Result<Reconstruction, BoxError> {
        self.reconstruct_cancellable(stack, solver, &|| false)
    }
}

/// What a [`Reconstructor`] made.
#[derive(Clone, Debug)]
pub struct Reconstruction {
    /// H x W x 3 unit normals, zero off the mask.
    pub normals: NormalMap,
    /// Quality figures of the solver (name -> value), stored under `quality.solver`.
    pub figures: BTreeMap<String, f64>,
    /// Versions to record (`solver`, `model`, ...).
    pub versions: BTreeMap<String, String>,
    /// Depth along the camera axis (H x W, zero off the mask), when integrated.
    pub depth: Option<ndarray::Array2<f32>>,
    /// The mesh of the depth as binary PLY, when there is depth.
    pub mesh: Option<Vec<u8>>,
    /// The lighting model used and the near-field rounds, stored under `quality.lighting`.
    pub lighting: Option<rig_solve::nearfield::Report>,
}

/// One frame of a capture, as a [`Sequencer`] reports it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameInfo {
    /// Position in the capture, from 0 (the dark frame, where one is taken).
    pub index: usize,
    /// Frames in the whole capture, the dark frame included.
    pub total: usize,
    /// The LED that was lit; none for the dark frame.
    pub led: Option<Led>,
}

/// Where a [`Sequencer`] reports frames: each call becomes an [`Event::Frame`] on the
/// scheduler's event stream. Cheap to clone; callable from any thread.
#[derive(Clone, Debug)]
pub struct FrameSink {
    id: CaptureId,
    events: Option<broadcast::Sender<Event>>,
    count: Arc<AtomicUsize>,
}

impl FrameSink {
    pub(crate) fn new(id: CaptureId, events: broadcast::Sender<Event>) -> FrameSink {
        FrameSink {
            id,
            events: Some(events),
            count: Arc::new(AtomicUsize::new(0)),
        }
    }

    /// A sink that reports nowhere (bench tools, tests of a sequencer).
    pub fn discard(id: CaptureId) -> FrameSink {
        FrameSink {
            id,
            events: None,
            count: Arc::new(AtomicUsize::new(0)),
        }
    }

    /// The capture the frames belong to.
    pub fn id(&self) -> &CaptureId {
        &self.id
    }

    /// Reports a frame.
    pub fn frame(&self, info: FrameInfo) {
        self.count.fetch_add(1, Ordering::Relaxed);
        if let Some(tx) = &self.events {
            // No subscriber is not an error.
            let _ = tx.send(Event::Frame {
                id: self.id.clone(),
                index: info.index,
                total: info.total,
                led: info.led,
            });
        }
    }

    /// How many frames were reported so far.
    pub fn reported(&self) -> usize {
        self.count.load(Ordering::Relaxed)
    }
}
