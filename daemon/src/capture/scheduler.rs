//! [`Scheduler`]: one physical rig, so one capture at a time, from a bounded queue; the
//! post-capture work (storing, reconstructing) on a worker pool while the next capture runs.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use rig_solve::SolverKind;
use tokio::sync::{broadcast, watch};

use super::event::Event;
use super::options::SchedulerOptions;
use super::panic::panic_message;
use super::rig_loop;
use super::shared::{Cancelled, Reservation, Shared};
use super::status::{RigStatus, StorageStatus};
use super::ticket::{CancelError, Progress, ReconstructError, SubmitError, Ticket};
use super::traits::{Reconstruction, Reconstructor, Sequencer};
use crate::errors::chain as error_chain;
use crate::record::{CaptureRequest, Failure, FailureKind, Trigger};
use crate::store::{self, CaptureId, Store};

/// An upload's place among [`SchedulerOptions::upload_slots`], held until its response is
/// made ([`Scheduler::admit_upload`]).
#[derive(Debug)]
pub struct UploadSlot {
    _permit: tokio::sync::OwnedSemaphorePermit,
}

/// The capture scheduler. Cheap to clone; every clone drives the same rig.
#[derive(Clone)]
pub struct Scheduler {
    shared: Arc<Shared>,
}

impl std::fmt::Debug for Scheduler {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scheduler")
            .field("status", &self.status())
            .finish()
    }
}

impl Scheduler {
    /// Starts the scheduler's task on the current Tokio runtime.
    ///
    /// # Panics
    /// Outside a Tokio runtime, or if `queue_size` or `workers` is 0.
    pub fn start(
        store: Arc<Store>,
        sequencer: Arc<dyn Sequencer>,
        reconstructor: Arc<dyn Reconstructor>,
        options: SchedulerOptions,
    ) -> Scheduler {
        assert!(options.queue_size > 0 && options.workers > 0);
        let shared = Arc::new(Shared::new(store, sequencer, reconstructor, options));
        // On the scheduler's tracker: shutdown waits for it and the tasks it spawns.
        shared.spawn(rig_loop::run(shared.clone()));
        Scheduler { shared }
    }

    /// The options it was started with.
    pub fn options(&self) -> &SchedulerOptions {
        self.shared.options()
    }

    /// The store the scheduler writes to.
    pub fn store(&self) -> &Arc<Store> {
        self.shared.store()
    }

    /// The solver behind the scheduler.
    pub fn reconstructor(&self) -> &Arc<dyn Reconstructor> {
        self.shared.reconstructor()
    }

    /// A place for one more upload, or [`ReconstructError::Busy`] when
    /// [`SchedulerOptions::upload_slots`] are in flight. Hold it until the response is made.
    pub fn admit_upload(&self) -> Result<UploadSlot, ReconstructError> {
        match self.shared.upload() {
            Some(p) => Ok(UploadSlot { _permit: p }),
            None => Err(ReconstructError::Busy {
                in_flight: self.shared.options().upload_slots,
                retry_after: Duration::from_secs(2),
            }),
        }
    }

    /// Reconstructs a stack that did not come from the rig (an upload), on the same worker
    /// pool as the captures, so that uploads and captures share the CPU budget.
    ///
    /// When the caller stops waiting (this future is dropped: the client went away or the
    /// request timed out), the solve is not started if it has not been, and otherwise stops
    /// at its next round ([`Reconstructor::reconstruct_cancellable`]); its worker stays
    /// taken until the solve has returned, so abandoned solves never outnumber the workers.
    pub async fn reconstruct(
        &self,
        mut stack: rig_diligent::Stack,
        solver: Option<SolverKind>,
    ) -> Result<Reconstruction, ReconstructError> {
        let sh = &self.shared;
        sh.reconstructor()
            .check_solver(solver)
            .map_err(|e| ReconstructError::Invalid(e.message))?;
        stack
            .validate()
            .map_err(|e| ReconstructError::Invalid(e.to_string()))?;
        let abandoned = Arc::new(AtomicBool::new(false));
        let _on_drop = SetOnDrop(abandoned.clone());
        let worker = tokio::select! {
            p = sh.worker() => p,
            _ = sh.stopped() => return Err(ReconstructError::ShuttingDown),
        };
        let rec = sh.reconstructor().clone();
        let want = (stack.height(), stack.width(), 3);
        let r = tokio::task::spawn_blocking(move || {
            let _worker = worker;
            let gone = || abandoned.load(Ordering::Relaxed);
            if gone() {
                return Err("cancelled before it started: nobody waits for it".into());
            }
            rec.reconstruct_cancellable(&stack, solver, &gone)
        })
        .await
        .map_err(|e| {
            ReconstructError::Failed(format!("the solver panicked: {}", panic_message(e)))
        })?
        .map_err(|e| ReconstructError::Failed(error_chain(e.as_ref())))?;
        if r.normals.dim() != want {
            return Err(ReconstructError::Failed(format!(
                "the solver returned a {:?} map for a {}x{} stack",
                r.normals.shape(),
                want.0,
                want.1
            )));
        }
        Ok(r)
    }

    /// Events from now on: every state change and every frame.
    pub fn subscribe(&self) -> broadcast::Receiver<Event> {
        self.shared.events().subscribe()
    }

    /// Checks `request`, records it as queued and queues it.
    pub async fn submit(
        &self,
        request: CaptureRequest,
        trigger: Trigger,
    ) -> Result<Ticket, SubmitError> {
        let sh = &self.shared;
        request.validate()?;
        sh.sequencer().check(&request)?;
        // Before any LED fires or the robot moves on: a full disk fails here, not later.
        let storage = self.storage();
        if !storage.ok {
            return Err(SubmitError::NoSpace {
                free: storage.free_bytes,
                reserve: storage.reserve_bytes,
            });
        }
        sh.reconstructor().check_solver(request.solver)?;
        let reservation = sh.reserve()?;
        // In a task of its own, so that a caller that gives up (a dropped HTTP request)
        // cannot leave the reservation or a half-queued capture behind.
        let sh = self.shared.clone();
        match tokio::spawn(enqueue(sh, reservation, request, trigger)).await {
            Ok(r) => r,
            Err(e) => std::panic::resume_unwind(e.into_panic()),
        }
    }

    /// A watch on an unfinished capture's state; none once it has finished.
    pub fn watch(&self, id: &CaptureId) -> Option<watch::Receiver<Progress>> {
        self.shared.watch(id)
    }

    /// Cancels a capture. A queued one fails at once; a running one is stopped (the rig's
    /// future is dropped, so every LED goes off) and fails shortly after; one past
    /// frames-in keeps its frames, and its normal map is not made or is dropped.
    pub async fn cancel(&self, id: &CaptureId) -> Result<(), CancelError> {
        let sh = &self.shared;
        match sh.cancel(id) {
            Cancelled::Queued(mut job) => {
                let f = Failure::new(FailureKind::Cancelled, "cancelled while queued");
                sh.fail(&mut job.meta, f).await;
                return Ok(());
            }
            Cancelled::Signalled => return Ok(()),
            Cancelled::Unknown => {}
        }
        let store = sh.store().clone();
        let key = id.clone();
        match tokio::task::spawn_blocking(move || store.get(&key)).await {
            Ok(Ok(m)) => Err(CancelError::Finished(m.id, m.state)),
            Ok(Err(store::Error::NotFound(id))) => Err(CancelError::NotFound(id)),
            Ok(Err(e)) => Err(CancelError::Store(e)),
            Err(e) => std::panic::resume_unwind(e.into_panic()),
        }
    }

    /// Deletes a capture, cancelling it first (and waiting for it to finish) if it is not
    /// finished. Sends [`Event::Deleted`].
    pub async fn delete(&self, id: &CaptureId) -> Result<(), store::Error> {
        if let Some(mut rx) = self.watch(id) {
            let _ = self.cancel(id).await;
            let _ = rx.wait_for(|p| p.state.is_final()).await;
        }
        let store = self.shared.store().clone();
        let key = id.clone();
        match tokio::task::spawn_blocking(move || store.delete(&key)).await {
            Ok(r) => r?,
            Err(e) => std::panic::resume_unwind(e.into_panic()),
        }
        let _ = self.shared.events().send(Event::Deleted { id: id.clone() });
        Ok(())
    }

    /// Whether the data directory has room for a capture (`min_free_bytes`).
    pub fn storage(&self) -> StorageStatus {
        self.shared.storage()
    }

    /// What the rig is doing.
    pub fn status(&self) -> RigStatus {
        self.shared.status()
    }

    /// Stops: refuses new captures, fails the queued ones and the running one
    /// (`interrupted`), lets reconstructions under way finish, and returns when all work
    /// has ended. Bound it with a timeout if reconstructions may be long.
    pub async fn shutdown(&self) {
        let sh = &self.shared;
        let drained = sh.begin_stop();
        for mut job in drained {
            sh.fail(
                &mut job.meta,
                Failure::new(
                    FailureKind::Interrupted,
                    "rigd stopped before the capture started",
                ),
            )
            .await;
        }
        sh.wait().await;
    }
}

async fn enqueue(
    sh: Arc<Shared>,
    reservation: Reservation,
    request: CaptureRequest,
    trigger: Trigger,
) -> Result<Ticket, SubmitError> {
    let store = sh.store().clone();
    let created = tokio::task::spawn_blocking(move || store.create(request, trigger)).await;
    let mut meta = match created {
        Ok(Ok(m)) => m,
        Ok(Err(e)) => return Err(SubmitError::Store(e)),
        Err(e) => std::panic::resume_unwind(e.into_panic()),
    };
    match reservation.enqueue(&meta) {
        Some(rx) => Ok(Ticket::new(meta, rx)),
        None => {
            meta.fail(Failure::new(
                FailureKind::Interrupted,
                "rigd is shutting down",
            ));
            let store = sh.store().clone();
            let _ = tokio::task::spawn_blocking(move || store.save(&meta)).await;
            Err(SubmitError::ShuttingDown)
        }
    }
}

/// Sets its flag when dropped: an upload's future dropped mid-way says its solve is abandoned.
struct SetOnDrop(Arc<AtomicBool>);

impl Drop for SetOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}
