//! [`Shared`]: the scheduler's state, one owner for what the [`super::Scheduler`], the rig's
//! task and the post-capture tasks share (as mini-redis's `Db`). Its fields are private:
//! the queue, the book of unfinished captures and the stop flag change only through its
//! methods, each under one lock, so no caller can see half of a change.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use tokio::sync::{Notify, OwnedSemaphorePermit, Semaphore, broadcast, watch};
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

use super::event::Event;
use super::options::SchedulerOptions;
use super::status::{RigState, RigStatus, StorageStatus};
use super::ticket::{Progress, SubmitError};
use super::traits::{Reconstructor, Sequencer};
use crate::record::{CaptureState, Failure, FailureKind};
use crate::store::{CaptureId, CaptureMeta, Store, Timestamp};

/// A queued capture.
pub(super) struct Job {
    pub(super) meta: CaptureMeta,
    pub(super) enqueued: Instant,
}

/// An unfinished capture: its last state, its cancel token, its watchers.
struct Active {
    state: CaptureState,
    cancel: CancellationToken,
    progress: watch::Sender<Progress>,
}

#[derive(Default)]
struct Book {
    queue: VecDeque<Job>,
    // Submissions that passed the size check and are being written to the catalogue.
    reserved: usize,
    active: HashMap<CaptureId, Active>,
    capturing: Option<CaptureId>,
    stopping: bool,
    last_capture: Option<Duration>,
}

/// What [`Shared::cancel`] found.
pub(super) enum Cancelled {
    /// It was queued: taken out of the queue, to be failed by the caller.
    Queued(Box<Job>),
    /// It was running or past frames-in: its token is cancelled.
    Signalled,
    /// It is not unfinished here.
    Unknown,
}

/// The scheduler's state, shared by its tasks.
pub(super) struct Shared {
    store: Arc<Store>,
    sequencer: Arc<dyn Sequencer>,
    reconstructor: Arc<dyn Reconstructor>,
    options: SchedulerOptions,
    workers: Arc<Semaphore>,
    uploads: Arc<Semaphore>,
    slots: Arc<Semaphore>,
    events: broadcast::Sender<Event>,
    book: Mutex<Book>,
    wake: Notify,
    tasks: TaskTracker,
    stop: CancellationToken,
}

impl Shared {
    /// The state of a scheduler that has not started anything.
    pub(super) fn new(
        store: Arc<Store>,
        sequencer: Arc<dyn Sequencer>,
        reconstructor: Arc<dyn Reconstructor>,
        options: SchedulerOptions,
    ) -> Shared {
        let (events, _) = broadcast::channel(options.event_capacity.max(16));
        Shared {
            store,
            sequencer,
            reconstructor,
            workers: Arc::new(Semaphore::new(options.workers)),
            slots: Arc::new(Semaphore::new(options.workers + 1)),
            uploads: Arc::new(Semaphore::new(options.upload_slots.max(1))),
            options,
            events,
            book: Mutex::new(Book::default()),
            wake: Notify::new(),
            tasks: TaskTracker::new(),
            stop: CancellationToken::new(),
        }
    }

    fn book(&self) -> MutexGuard<'_, Book> {
        self.book.lock().expect("scheduler lock")
    }

    /// The store captures are written to.
    pub(super) fn store(&self) -> &Arc<Store> {
        &self.store
    }

    /// The rig.
    pub(super) fn sequencer(&self) -> &Arc<dyn Sequencer> {
        &self.sequencer
    }

    /// The solvers.
    pub(super) fn reconstructor(&self) -> &Arc<dyn Reconstructor> {
        &self.reconstructor
    }

    /// The options the scheduler was started with.
    pub(super) fn options(&self) -> &SchedulerOptions {
        &self.options
    }

    /// The data directory's room against the reserve.
    pub(super) fn storage(&self) -> StorageStatus {
        let reserve = self.options.min_free_bytes;
        let free = self.store().free_bytes().ok();
        StorageStatus {
            free_bytes: free,
            reserve_bytes: reserve,
            ok: reserve == 0 || free.is_some_and(|f| f >= reserve),
        }
    }

    /// The event broadcast, for a capture's frames.
    pub(super) fn events(&self) -> &broadcast::Sender<Event> {
        &self.events
    }

    /// Runs `task` as part of the scheduler: [`Shared::wait`] waits for it.
    pub(super) fn spawn<F>(&self, task: F)
    where
        F: Future<Output = ()> + Send + 'static,
    {
        self.tasks.spawn(task);
    }

    /// Returns when the scheduler stops.
    pub(super) async fn stopped(&self) {
        self.stop.cancelled().await
    }

    /// A reconstruction worker, once one is free.
    pub(super) async fn worker(&self) -> OwnedSemaphorePermit {
        let p = self.workers.clone().acquire_owned().await;
        p.expect("workers never close")
    }

    /// Room for one more captured stack in memory, once there is.
    pub(super) async fn slot(&self) -> OwnedSemaphorePermit {
        let p = self.slots.clone().acquire_owned().await;
        p.expect("slots never close")
    }

    /// A place for one more upload, if one is free now.
    pub(super) fn upload(&self) -> Option<OwnedSemaphorePermit> {
        self.uploads.clone().try_acquire_owned().ok()
    }

    /// The next queued job, marked as the one capturing; waits for one. None once the
    /// scheduler stops.
    pub(super) async fn next_job(&self) -> Option<Job> {
        loop {
            {
                let mut book = self.book();
                if let Some(job) = book.queue.pop_front() {
                    book.capturing = Some(job.meta.id.clone());
                    return Some(job);
                }
            }
            // A permit stored by `notify_one` before this wait is not lost.
            tokio::select! {
                _ = self.wake.notified() => {}
                _ = self.stop.cancelled() => return None,
            }
        }
    }

    /// The rig is free again.
    pub(super) fn capture_ended(&self) {
        self.book().capturing = None;
    }

    /// The last capture took `took` on the rig: a full queue's `Retry-After`.
    pub(super) fn capture_took(&self, took: Duration) {
        self.book().last_capture = Some(took);
    }

    /// An unfinished capture's cancel token.
    pub(super) fn cancel_token(&self, id: &CaptureId) -> Option<CancellationToken> {
        self.book().active.get(id).map(|a| a.cancel.clone())
    }

    /// Keeps a place in the queue for a submission about to be written to the catalogue;
    /// refused when the queue is full or the scheduler stops. The place is given back when
    /// the [`Reservation`] is dropped unused.
    pub(super) fn reserve(self: &Arc<Self>) -> Result<Reservation, SubmitError> {
        let mut book = self.book();
        if book.stopping {
            return Err(SubmitError::ShuttingDown);
        }
        let queued = book.queue.len() + book.reserved;
        if queued >= self.options.queue_size {
            let s = book
                .last_capture
                .map_or(1, |d| d.as_secs_f64().ceil() as u64);
            return Err(SubmitError::Busy {
                queued,
                retry_after: Duration::from_secs(s.max(1)),
            });
        }
        book.reserved += 1;
        Ok(Reservation {
            shared: self.clone(),
            held: true,
        })
    }

    /// A watch on an unfinished capture's state.
    pub(super) fn watch(&self, id: &CaptureId) -> Option<watch::Receiver<Progress>> {
        self.book().active.get(id).map(|a| a.progress.subscribe())
    }

    /// Takes a queued capture out of the queue, or cancels a running one's token.
    pub(super) fn cancel(&self, id: &CaptureId) -> Cancelled {
        let mut book = self.book();
        if let Some(pos) = book.queue.iter().position(|j| j.meta.id == *id) {
            let job = book.queue.remove(pos).expect("a position in the queue");
            Cancelled::Queued(Box::new(job))
        } else if let Some(a) = book.active.get(id) {
            a.cancel.cancel();
            Cancelled::Signalled
        } else {
            Cancelled::Unknown
        }
    }

    /// Stops: no new captures, the running one's token cancelled; returns the queued jobs,
    /// for the caller to fail.
    pub(super) fn begin_stop(&self) -> Vec<Job> {
        let mut book = self.book();
        book.stopping = true;
        // Before the capture's own token: whoever sees that token cancelled must also see
        // the stop, or a capture cut off by the stop is recorded as a user's cancel.
        self.stop.cancel();
        if let Some(id) = &book.capturing
            && let Some(a) = book.active.get(id)
        {
            a.cancel.cancel();
        }
        book.queue.drain(..).collect()
    }

    /// Returns once every task of [`Shared::spawn`] has ended; call after [`Shared::begin_stop`].
    pub(super) async fn wait(&self) {
        self.tasks.close();
        self.tasks.wait().await;
    }

    /// What the rig is doing.
    pub(super) fn status(&self) -> RigStatus {
        let book = self.book();
        let queued = book.queue.len() + book.reserved;
        let reconstructing = book
            .active
            .values()
            .filter(|a| {
                matches!(
                    a.state,
                    CaptureState::Captured | CaptureState::Reconstructing
                )
            })
            .count();
        let state = if book.stopping {
            RigState::Stopping
        } else if queued >= self.options.queue_size {
            RigState::Busy
        } else if book.capturing.is_some() || queued > 0 {
            RigState::Capturing
        } else {
            RigState::Idle
        };
        RigStatus {
            state,
            capturing: book.capturing.clone(),
            queued,
            queue_size: self.options.queue_size,
            reconstructing,
        }
    }

    /// Tells watchers and subscribers about `meta`'s (saved) state.
    fn publish(&self, meta: &CaptureMeta) {
        let mut book = self.book();
        if let Some(a) = book.active.get_mut(&meta.id) {
            a.state = meta.state;
            a.progress.send_replace(Progress {
                state: meta.state,
                error: meta.error.clone(),
            });
        }
        if meta.state.is_final() {
            book.active.remove(&meta.id);
        }
        let _ = self.events.send(Event::State {
            id: meta.id.clone(),
            state: meta.state,
            error: meta.error.clone(),
            at: Timestamp::now(),
        });
    }

    async fn save(&self, meta: &CaptureMeta) -> Result<(), Failure> {
        let store = self.store.clone();
        let m = meta.clone();
        match tokio::task::spawn_blocking(move || store.save(&m)).await {
            Ok(Ok(())) => Ok(()),
            Ok(Err(e)) => Err(Failure::new(FailureKind::Storage, e.to_string())),
            Err(_) => Err(Failure::new(FailureKind::Storage, "the store panicked")),
        }
    }

    /// Moves `meta` to `state`, saved and published; if saving fails the capture fails.
    pub(super) async fn advance(&self, meta: &mut CaptureMeta, state: CaptureState) -> bool {
        meta.state = state;
        if state.is_final() {
            meta.timings.finished = Some(Timestamp::now());
        }
        match self.save(meta).await {
            Ok(()) => {
                self.publish(meta);
                true
            }
            Err(f) => {
                self.fail(meta, f).await;
                false
            }
        }
    }

    /// Marks `meta` failed, saved (as far as the store lets) and published.
    pub(super) async fn fail(&self, meta: &mut CaptureMeta, failure: Failure) {
        tracing::warn!(id = %meta.id, error = %failure, "capture failed");
        meta.fail(failure);
        if let Err(e) = self.save(meta).await {
            // The next start marks it failed from the catalogue anyway.
            tracing::error!(id = %meta.id, error = %e, "could not record the failure");
        }
        self.publish(meta);
    }

    /// The failure of a capture cut off `what` ("while capturing"): `interrupted` when the
    /// scheduler stops, `cancelled` when a user asked.
    pub(super) fn stop_failure(&self, what: &str) -> Failure {
        if self.stop.is_cancelled() {
            Failure::new(FailureKind::Interrupted, format!("rigd stopped {what}"))
        } else {
            Failure::new(FailureKind::Cancelled, format!("cancelled {what}"))
        }
    }
}

/// A place in the queue ([`Shared::reserve`]), given back when dropped unused.
pub(super) struct Reservation {
    shared: Arc<Shared>,
    held: bool,
}

impl Reservation {
    /// Queues the reserved submission, now in the catalogue, and announces it `queued`.
    /// None when the scheduler began to stop meanwhile.
    pub(super) fn enqueue(mut self, meta: &CaptureMeta) -> Option<watch::Receiver<Progress>> {
        let sh = &self.shared;
        let mut book = sh.book();
        // Given back under the same lock as the push: the queue never counts it twice.
        book.reserved -= 1;
        self.held = false;
        // `stopping` is only ever set under this lock before the queue is drained, so a job
        // pushed now is either drained by shutdown or run.
        if book.stopping {
            return None;
        }
        let (tx, rx) = watch::channel(Progress {
            state: CaptureState::Queued,
            error: None,
        });
        let active = Active {
            state: CaptureState::Queued,
            cancel: CancellationToken::new(),
            progress: tx,
        };
        book.active.insert(meta.id.clone(), active);
        book.queue.push_back(Job {
            meta: meta.clone(),
            enqueued: Instant::now(),
        });
        // Sent under the lock so that `queued` always comes before `capturing`.
        let _ = sh.events.send(Event::State {
            id: meta.id.clone(),
            state: CaptureState::Queued,
            error: None,
            at: meta.timings.created,
        });
        drop(book);
        sh.wake.notify_one();
        Some(rx)
    }
}

impl Drop for Reservation {
    fn drop(&mut self) {
        if self.held {
            self.shared.book().reserved -= 1;
        }
    }
}
