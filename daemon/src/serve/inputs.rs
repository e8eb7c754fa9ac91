//! The robot's digital input on the LED controller: each rising edge starts a capture
//! (trigger `input`), as a robot with only a digital handshake asks for one. Edges within
//! [`TRIGGER_DEBOUNCE`] of the last accepted one are contact bounce and ignored.

use std::sync::Arc;

use tokio::sync::broadcast::error::RecvError;
use tokio_util::sync::CancellationToken;

use crate::capture::{Scheduler, SubmitError};
use crate::hw::leds::{LedController, LightEvent};
use crate::record::{CaptureRequest, Trigger};

/// Rising edges this soon after an accepted one (by the controller's clock) are ignored: a
/// relay output bounces for a few milliseconds, and one capture's LED cycle takes far
/// longer than this, so no real request is lost.
pub const TRIGGER_DEBOUNCE_US: u64 = 50_000;
/// [`TRIGGER_DEBOUNCE_US`] as a duration.
pub const TRIGGER_DEBOUNCE: std::time::Duration =
    std::time::Duration::from_micros(TRIGGER_DEBOUNCE_US);

/// Follows `lights`' events until `stop`; a rising edge of the trigger input submits a
/// capture with the default request. A full queue drops the edge (logged): the robot's
/// handshake has to wait for the rig, as `BUSY` tells a robot on the line protocol.
///
/// It subscribes when called, not when the future first runs, so that an edge between
/// `tokio::spawn(follow(..))` and the task's first poll is not lost.
pub fn follow(
    lights: Arc<dyn LedController>,
    scheduler: Scheduler,
    stop: CancellationToken,
) -> impl std::future::Future<Output = ()> + Send + 'static {
    let events = lights.events();
    follow_events(events, scheduler, stop)
}

async fn follow_events(
    mut events: tokio::sync::broadcast::Receiver<LightEvent>,
    scheduler: Scheduler,
    stop: CancellationToken,
) {
    let mut last: Option<u64> = None;
    loop {
        let ev = tokio::select! {
            e = events.recv() => e,
            _ = stop.cancelled() => return,
        };
        match ev {
            Ok(LightEvent::TriggerInput { high: true, at_us }) => {
                // wrapping_sub: a controller that restarted counts from 0 again.
                if let Some(t) = last
                    && at_us.wrapping_sub(t) < TRIGGER_DEBOUNCE_US
                {
                    tracing::debug!(at_us, "trigger input bounce; ignored");
                    continue;
                }
                last = Some(at_us);
                match scheduler
                    .submit(CaptureRequest::default(), Trigger::Input)
                    .await
                {
                    Ok(t) => {
                        tracing::info!(id = %t.id(), at_us, "capture started by the trigger input")
                    }
                    Err(SubmitError::Busy { queued, .. }) => {
                        tracing::warn!(
                            queued,
                            at_us,
                            "trigger input while the queue is full; ignored"
                        )
                    }
                    Err(SubmitError::ShuttingDown) => return,
                    Err(e) => tracing::warn!(error = %e, "trigger input: capture refused"),
                }
            }
            Ok(_) => {}
            Err(RecvError::Lagged(n)) => tracing::warn!(missed = n, "LED controller events missed"),
            Err(RecvError::Closed) => return,
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;
    use std::time::Duration;

    use super::*;
    use crate::capture::fake::{FakeReconstructor, FakeSequencer};
    use crate::store::Store;

    #[tokio::test]
    async fn a_bouncing_trigger_starts_one_capture() {
        let dir = tempfile::tempdir().unwrap();
        let (store, _) = Store::open(dir.path()).unwrap();
        let sched = Scheduler::start(
            Arc::new(store),
            Arc::new(FakeSequencer::new().with_frame_time(Duration::from_millis(1))),
            Arc::new(FakeReconstructor::new()),
            Default::default(),
        );
        let (tx, rx) = tokio::sync::broadcast::channel(64);
        let stop = CancellationToken::new();
        let task = tokio::spawn(follow_events(rx, sched.clone(), stop.clone()));
        // One press that bounces for 6 ms, then a second press 200 ms later.
        for (high, at_us) in [
            (true, 1_000),
            (false, 2_000),
            (true, 3_000),
            (false, 4_500),
            (true, 7_000),
            (false, 90_000),
            (true, 201_000),
            (true, 203_000),
        ] {
            tx.send(LightEvent::TriggerInput { high, at_us }).unwrap();
        }
        let mut n = 0;
        for _ in 0..200 {
            n = sched.store().list(&Default::default()).unwrap().items.len();
            if n >= 2 {
                break;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
        let all = sched.store().list(&Default::default()).unwrap().items;
        assert_eq!((n, all.len()), (2, 2), "two presses, two captures");
        assert!(all.iter().all(|m| m.trigger == Trigger::Input));
        stop.cancel();
        task.await.unwrap();
        sched.shutdown().await;
    }
}
