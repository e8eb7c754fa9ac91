//! The scheduler's task: takes one queued job at a time to the rig, with timeout and
//! cancellation, then hands the captured stack to the post-capture pipeline.

use std::sync::Arc;

use tokio::sync::OwnedSemaphorePermit;
use tokio::time::Instant;

use super::panic::panic_message;
use super::pipeline;
use super::shared::{Job, Shared};
use super::traits::{BoxError, Captured, FrameSink};
use crate::errors::chain as error_chain;
use crate::record::{CaptureState, Failure, FailureKind};
use crate::store::Timestamp;

/// The scheduler's task: takes one job at a time to the rig.
pub(super) async fn run(sh: Arc<Shared>) {
    loop {
        // Room for one more stack in memory first, so that waiting jobs stay in the queue
        // (cancellable, counted) until the rig can really start them.
        let slot = tokio::select! {
            p = sh.slot() => p,
            _ = sh.stopped() => return,
        };
        let Some(job) = sh.next_job().await else {
            return;
        };
        capture_one(&sh, job, slot).await;
        sh.capture_ended();
    }
}

/// How often a capture waiting for the rig looks again.
const RIG_POLL: std::time::Duration = std::time::Duration::from_millis(50);

/// Waits while the rig is down ([`super::Sequencer::down`]: an unplugged LED controller
/// coming back), up to `deadline`, so that the captures queued behind the one it cut off
/// wait for it rather than fail one after another.
async fn wait_for_rig(
    sh: &Arc<Shared>,
    meta: &crate::store::CaptureMeta,
    cancel: &tokio_util::sync::CancellationToken,
    deadline: Instant,
) -> Result<(), Failure> {
    let Some(mut why) = sh.sequencer().down() else {
        return Ok(());
    };
    tracing::info!(id = %meta.id, why, "waiting for the rig");
    loop {
        if Instant::now() >= deadline {
            return Err(Failure::new(
                FailureKind::Sequencer,
                format!(
                    "the rig stayed down for the capture timeout ({}): {why}",
                    humantime::format_duration(sh.options().capture_timeout)
                ),
            ));
        }
        tokio::select! {
            _ = cancel.cancelled() => return Err(sh.stop_failure("while waiting for the rig")),
            _ = tokio::time::sleep(RIG_POLL.min(deadline.saturating_duration_since(Instant::now()))) => {}
        }
        match sh.sequencer().down() {
            None => return Ok(()),
            Some(w) => why = w,
        }
    }
}

enum End {
    Finished(Box<Result<Result<Captured, BoxError>, tokio::task::JoinError>>),
    TimedOut,
    Cancelled,
}

async fn capture_one(sh: &Arc<Shared>, job: Job, slot: OwnedSemaphorePermit) {
    let Job { mut meta, enqueued } = job;
    let Some(cancel) = sh.cancel_token(&meta.id) else {
        return;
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
    // Checked again as it starts: the disk may have filled while it was queued.
    let storage = sh.storage();
    if !storage.ok {
        let e = super::SubmitError::NoSpace {
            free: storage.free_bytes,
            reserve: storage.reserve_bytes,
        };
        sh.fail(&mut meta, Failure::new(FailureKind::Storage, e.to_string()))
            .await;
        return;
    }
    let started = Instant::now();
    let timeout = sh.options().capture_timeout;
    if let Err(f) = wait_for_rig(sh, &meta, &cancel, started + timeout).await {
        meta.timings.capture_ms = Some(started.elapsed().as_millis() as u64);
        sh.fail(&mut meta, f).await;
        return;
    }
    let sink = FrameSink::new(meta.id.clone(), sh.events().clone());
    let sequencer = sh.sequencer().clone();
    let request = meta.request.clone();
    let mut handle = tokio::spawn(async move { sequencer.capture(&request, sink).await });
    let end = tokio::select! {
        biased;
        r = &mut handle => End::Finished(Box::new(r)),
        _ = cancel.cancelled() => End::Cancelled,
        _ = tokio::time::sleep_until(started + timeout) => End::TimedOut,
    };
    if !matches!(end, End::Finished(_)) {
        // Wait for the drop: the rig's LEDs are off before anything else uses it.
        handle.abort();
        let _ = handle.await;
    }
    let took = started.elapsed();
    meta.timings.capture_ms = Some(took.as_millis() as u64);
    sh.capture_took(took);
    let finished = match end {
        End::Finished(r) => *r,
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
    let mut captured = match finished {
        Ok(Ok(c)) => c,
        Ok(Err(e)) => {
            let f = Failure::new(FailureKind::Sequencer, error_chain(e.as_ref()));
            sh.fail(&mut meta, f).await;
            return;
        }
        Err(e) => {
            let f = Failure::new(
                FailureKind::Sequencer,
                format!("the sequencer panicked: {}", panic_message(e)),
            );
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
    meta.versions.extend(std::mem::take(&mut captured.versions));
    // On disk before `captured` (the robot's FRAMES): a crash after it loses no frames.
    let stored = match pipeline::store_stack(sh, &mut meta, captured).await {
        Ok(s) => s,
        Err(f) => {
            sh.fail(&mut meta, f).await;
            return;
        }
    };
    if !sh.advance(&mut meta, CaptureState::Captured).await {
        return;
    }
    let task = pipeline::after_capture(sh.clone(), meta, stored, cancel, slot);
    sh.spawn(task);
}
