//! [`Scheduler`]: one physical rig, so one capture at a time, from a bounded queue; the
//! post-capture work (storing, reconstructing) on a worker pool while the next capture runs.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde::Serialize;
use tokio::sync::{Notify, OwnedSemaphorePermit, Semaphore, broadcast, watch};
use tokio::task::JoinHandle;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

use super::pipeline;
use super::{Captured, Event, FrameSink, Reconstructor, Sequencer};
use crate::store::{
    self, CaptureId, CaptureMeta, CaptureRequest, CaptureState, Failure, FailureKind, Store,
    Timestamp, Trigger,
};

/// How the scheduler behaves.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SchedulerOptions {
    /// Captures that may wait for the rig; one more is refused with [`SubmitError::Busy`].
    pub queue_size: usize,
    /// Longest a capture may take the rig for (dark frame and every LED frame).
    pub capture_timeout: Duration,
    /// Reconstructions that may run at once. At most `workers + 1` captured stacks are held
    /// in memory; the next capture waits for room.
    pub workers: usize,
    /// Events a slow subscriber may fall behind by before it misses some.
    pub event_capacity: usize,
}

impl Default for SchedulerOptions {
    fn default() -> Self {
        SchedulerOptions {
            queue_size: 8,
            capture_timeout: Duration::from_secs(60),
            workers: 1,
            event_capacity: 1024,
        }
    }
}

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
    Invalid(String),
    /// The daemon is stopping.
    #[error("rigd is shutting down")]
    ShuttingDown,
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

/// What the rig is doing, for `STATUS` and `/v1/rig`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct RigStatus {
    /// `idle`, `capturing` (a capture is running or queued), `busy` (the queue is full),
    /// `stopping`.
    pub state: &'static str,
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

struct Job {
    meta: CaptureMeta,
    enqueued: Instant,
}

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

pub(super) struct Shared {
    pub(super) store: Arc<Store>,
    pub(super) sequencer: Arc<dyn Sequencer>,
    pub(super) reconstructor: Arc<dyn Reconstructor>,
    pub(super) options: SchedulerOptions,
    pub(super) workers: Arc<Semaphore>,
    events: broadcast::Sender<Event>,
    book: Mutex<Book>,
    wake: Notify,
    slots: Arc<Semaphore>,
    tasks: TaskTracker,
    stop: CancellationToken,
    main: Mutex<Option<JoinHandle<()>>>,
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
        let (events, _) = broadcast::channel(options.event_capacity.max(16));
        let shared = Arc::new(Shared {
            store,
            sequencer,
            reconstructor,
            workers: Arc::new(Semaphore::new(options.workers)),
            slots: Arc::new(Semaphore::new(options.workers + 1)),
            options,
            events,
            book: Mutex::new(Book::default()),
            wake: Notify::new(),
            tasks: TaskTracker::new(),
            stop: CancellationToken::new(),
            main: Mutex::new(None),
        });
        let handle = tokio::spawn(run(shared.clone()));
        *shared.main.lock().expect("scheduler lock") = Some(handle);
        Scheduler { shared }
    }

    /// The store the scheduler writes to.
    pub fn store(&self) -> &Arc<Store> {
        &self.shared.store
    }

    /// Events from now on: every state change and every frame.
    pub fn subscribe(&self) -> broadcast::Receiver<Event> {
        self.shared.events.subscribe()
    }

    /// Checks `request`, records it as queued and queues it.
    pub async fn submit(
        &self,
        request: CaptureRequest,
        trigger: Trigger,
    ) -> Result<Ticket, SubmitError> {
        let sh = &self.shared;
        request.validate().map_err(SubmitError::Invalid)?;
        sh.sequencer.check(&request).map_err(SubmitError::Invalid)?;
        if let Some(s) = &request.solver {
            let known = sh.reconstructor.solvers();
            if !known.contains(s) {
                return Err(SubmitError::Invalid(format!(
                    "solver: unknown solver {s:?} (known: {})",
                    known.join(", ")
                )));
            }
        }
        {
            let mut book = sh.book();
            if book.stopping {
                return Err(SubmitError::ShuttingDown);
            }
            let queued = book.queue.len() + book.reserved;
            if queued >= sh.options.queue_size {
                return Err(SubmitError::Busy {
                    queued,
                    retry_after: retry_after(book.last_capture),
                });
            }
            book.reserved += 1;
        }
        // In a task of its own, so that a caller that gives up (a dropped HTTP request)
        // cannot leave the reservation or a half-queued capture behind.
        let sh = self.shared.clone();
        match tokio::spawn(enqueue(sh, request, trigger)).await {
            Ok(r) => r,
            Err(e) => std::panic::resume_unwind(e.into_panic()),
        }
    }

    /// A watch on an unfinished capture's state; none once it has finished.
    pub fn watch(&self, id: &CaptureId) -> Option<watch::Receiver<Progress>> {
        self.shared
            .book()
            .active
            .get(id)
            .map(|a| a.progress.subscribe())
    }

    /// Cancels a capture. A queued one fails at once; a running one is stopped (the rig's
    /// future is dropped, so every LED goes off) and fails shortly after; one past
    /// frames-in keeps its frames, and its normal map is not made or is dropped.
    pub async fn cancel(&self, id: &CaptureId) -> Result<(), CancelError> {
        let sh = &self.shared;
        let queued = {
            let mut book = sh.book();
            if let Some(pos) = book.queue.iter().position(|j| j.meta.id == *id) {
                book.queue.remove(pos)
            } else if let Some(a) = book.active.get(id) {
                a.cancel.cancel();
                return Ok(());
            } else {
                None
            }
        };
        if let Some(mut job) = queued {
            sh.fail(
                &mut job.meta,
                Failure::new(FailureKind::Cancelled, "cancelled while queued"),
            )
            .await;
            return Ok(());
        }
        let store = sh.store.clone();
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
        let store = self.shared.store.clone();
        let key = id.clone();
        match tokio::task::spawn_blocking(move || store.delete(&key)).await {
            Ok(r) => r?,
            Err(e) => std::panic::resume_unwind(e.into_panic()),
        }
        let _ = self.shared.events.send(Event::Deleted { id: id.clone() });
        Ok(())
    }

    /// What the rig is doing.
    pub fn status(&self) -> RigStatus {
        let book = self.shared.book();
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
            "stopping"
        } else if queued >= self.shared.options.queue_size {
            "busy"
        } else if book.capturing.is_some() || queued > 0 {
            "capturing"
        } else {
            "idle"
        };
        RigStatus {
            state,
            capturing: book.capturing.clone(),
            queued,
            queue_size: self.shared.options.queue_size,
            reconstructing,
        }
    }

    /// Stops: refuses new captures, fails the queued ones and the running one
    /// (`interrupted`), lets reconstructions under way finish, and returns when all work
    /// has ended. Bound it with a timeout if reconstructions may be long.
    pub async fn shutdown(&self) {
        let sh = &self.shared;
        let drained: Vec<Job> = {
            let mut book = sh.book();
            book.stopping = true;
            if let Some(id) = &book.capturing
                && let Some(a) = book.active.get(id)
            {
                a.cancel.cancel();
            }
            book.queue.drain(..).collect()
        };
        sh.stop.cancel();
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
        let main = sh.main.lock().expect("scheduler lock").take();
        if let Some(h) = main {
            let _ = h.await;
        }
        sh.tasks.close();
        sh.tasks.wait().await;
    }
}

async fn enqueue(
    sh: Arc<Shared>,
    request: CaptureRequest,
    trigger: Trigger,
) -> Result<Ticket, SubmitError> {
    let store = sh.store.clone();
    let created = tokio::task::spawn_blocking(move || store.create(request, trigger)).await;
    let stopping = {
        let mut book = sh.book();
        book.reserved -= 1;
        book.stopping
    };
    let mut meta = match created {
        Ok(Ok(m)) => m,
        Ok(Err(e)) => return Err(SubmitError::Store(e)),
        Err(e) => std::panic::resume_unwind(e.into_panic()),
    };
    if stopping {
        meta.fail(Failure::new(
            FailureKind::Interrupted,
            "rigd is shutting down",
        ));
        let store = sh.store.clone();
        let _ = tokio::task::spawn_blocking(move || store.save(&meta)).await;
        return Err(SubmitError::ShuttingDown);
    }
    // `stopping` is only ever set under the lock before the queue is drained, so a job
    // pushed now is either drained by shutdown or run.
    let mut book = sh.book();
    let (tx, rx) = watch::channel(Progress {
        state: CaptureState::Queued,
        error: None,
    });
    book.active.insert(
        meta.id.clone(),
        Active {
            state: CaptureState::Queued,
            cancel: CancellationToken::new(),
            progress: tx,
        },
    );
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
    Ok(Ticket { meta, progress: rx })
}

fn retry_after(last_capture: Option<Duration>) -> Duration {
    let s = last_capture.map_or(1, |d| d.as_secs_f64().ceil() as u64);
    Duration::from_secs(s.max(1))
}

impl Shared {
    fn book(&self) -> std::sync::MutexGuard<'_, Book> {
        self.book.lock().expect("scheduler lock")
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

    fn stop_failure(&self, what: &str) -> Failure {
        if self.stop.is_cancelled() {
            Failure::new(FailureKind::Interrupted, format!("rigd stopped {what}"))
        } else {
            Failure::new(FailureKind::Cancelled, format!("cancelled {what}"))
        }
    }
}

/// The scheduler's task: takes one job at a time to the rig.
async fn run(sh: Arc<Shared>) {
    loop {
        // Room for one more stack in memory first, so that waiting jobs stay in the queue
        // (cancellable, counted) until the rig can really start them.
        let slot = tokio::select! {
            p = sh.slots.clone().acquire_owned() => p.expect("slots never close"),
            _ = sh.stop.cancelled() => return,
        };
        let job = loop {
            if let Some(job) = {
                let mut book = sh.book();
                let job = book.queue.pop_front();
                if let Some(j) = &job {
                    book.capturing = Some(j.meta.id.clone());
                }
                job
            } {
                break job;
            }
            tokio::select! {
                _ = sh.wake.notified() => {}
                _ = sh.stop.cancelled() => return,
            }
        };
        capture_one(&sh, job, slot).await;
        sh.book().capturing = None;
    }
}

enum End {
    Finished(Result<Result<Captured, super::BoxError>, tokio::task::JoinError>),
    TimedOut,
    Cancelled,
}

async fn capture_one(sh: &Arc<Shared>, job: Job, slot: OwnedSemaphorePermit) {
    let Job { mut meta, enqueued } = job;
    let cancel = match sh.book().active.get(&meta.id) {
        Some(a) => a.cancel.clone(),
        None => return,
    };
    meta.timings.started = Some(Timestamp::now());
    meta.timings.queue_ms = Some(enqueued.elapsed().as_millis() as u64);
    if !sh.advance(&mut meta, CaptureState::Capturing).await {
        return;
    }
    if cancel.is_cancelled() {
        let f = sh.stop_failure("before the rig started");
        sh.fail(&mut meta, f).await;
        return;
    }
    let started = Instant::now();
    let sink = FrameSink::new(meta.id.clone(), sh.events.clone());
    let sequencer = sh.sequencer.clone();
    let request = meta.request.clone();
    let mut handle = tokio::spawn(async move { sequencer.capture(&request, sink).await });
    let timeout = sh.options.capture_timeout;
    let end = tokio::select! {
        biased;
        r = &mut handle => End::Finished(r),
        _ = cancel.cancelled() => End::Cancelled,
        _ = tokio::time::sleep(timeout) => End::TimedOut,
    };
    if !matches!(end, End::Finished(_)) {
        // Wait for the drop: the rig's LEDs are off before anything else uses it.
        handle.abort();
        let _ = handle.await;
    }
    let took = started.elapsed();
    meta.timings.capture_ms = Some(took.as_millis() as u64);
    sh.book().last_capture = Some(took);
    let mut captured = match end {
        End::Finished(Ok(Ok(c))) => c,
        End::Finished(Ok(Err(e))) => {
            let f = Failure::new(FailureKind::Sequencer, error_chain(e.as_ref()));
            sh.fail(&mut meta, f).await;
            return;
        }
        End::Finished(Err(e)) => {
            let f = Failure::new(
                FailureKind::Sequencer,
                format!("the sequencer panicked: {}", panic_message(e)),
            );
            sh.fail(&mut meta, f).await;
            return;
        }
        End::TimedOut => {
            let f = Failure::new(
                FailureKind::Timeout,
                format!(
                    "the rig took longer than the capture timeout ({})",
                    humantime::format_duration(timeout)
                ),
            );
            sh.fail(&mut meta, f).await;
            return;
        }
        End::Cancelled => {
            let f = sh.stop_failure("while capturing");
            sh.fail(&mut meta, f).await;
            return;
        }
    };
    meta.timings.frames_in = Some(Timestamp::now());
    if let Err(e) = pipeline::check_stack(&mut captured) {
        sh.fail(&mut meta, Failure::new(FailureKind::Sequencer, e))
            .await;
        return;
    }
    pipeline::stack_quality(&captured.stack, &mut meta.quality);
    meta.versions.extend(captured.versions.clone());
    if !sh.advance(&mut meta, CaptureState::Captured).await {
        return;
    }
    let task = pipeline::after_capture(sh.clone(), meta, captured, cancel, slot);
    sh.tasks.spawn(task);
}

/// An error and its causes, `outer: inner: ...`.
pub(super) fn error_chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cur = c.source();
    }
    s
}

pub(super) fn panic_message(e: tokio::task::JoinError) -> String {
    match e.try_into_panic() {
        Ok(p) => p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "(no message)".into()),
        Err(e) => e.to_string(),
    }
}
