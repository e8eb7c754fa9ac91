//! The robot's digital input on the LED controller: each rising edge starts a capture
//! (trigger `input`), as a robot with only a digital handshake asks for one.

use std::sync::Arc;

use tokio::sync::broadcast::error::RecvError;
use tokio_util::sync::CancellationToken;

use crate::capture::{Scheduler, SubmitError};
use crate::hw::lights::{LightController, LightEvent};
use crate::store::{CaptureRequest, Trigger};

/// Follows `lights`' events until `stop`; a rising edge of the trigger input submits a
/// capture with the default request. A full queue drops the edge (logged): the robot's
/// handshake has to wait for the rig, as `BUSY` tells a robot on the line protocol.
///
/// It subscribes when called, not when the future first runs, so that an edge between
/// `tokio::spawn(follow(..))` and the task's first poll is not lost.
pub fn follow(
    lights: Arc<dyn LightController>,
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
    loop {
        let ev = tokio::select! {
            e = events.recv() => e,
            _ = stop.cancelled() => return,
        };
        match ev {
            Ok(LightEvent::TriggerInput { high: true, at_us }) => {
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
