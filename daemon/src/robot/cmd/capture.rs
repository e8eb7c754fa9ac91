//! `CAPTURE` applied: submit the capture, answer `ACK`, `BUSY` or `ERR`, then follow it with
//! `FRAMES` and `DONE` or `ERR`. The line's syntax is [`rig_robot_proto::Capture`]'s:
//! ```text
//! CAPTURE <seq> <x> <y> <z> <qx> <qy> <qz> <qw> [tag]
//! ACK <seq> <id>          queued as capture <id>           (or BUSY <seq>, or ERR: the end)
//! FRAMES <seq>            every frame is in: move on        (not sent if it fails before)
//! DONE <seq> <id>         the normal map is stored          (or ERR <seq> <code> <message>)
//! ```
//! Replies to pipelined requests interleave; match them by `<seq>`. A capture whose robot
//! disconnects still finishes and is stored.

use std::sync::Arc;

use tokio::sync::mpsc;

use super::Capture;
use crate::capture::{Scheduler, SubmitError, Ticket};
use crate::record::{CaptureRequest, CaptureState, Trigger};
use crate::robot::Reply;

/// Submits the capture and returns the first reply (`ACK`, `BUSY` or `ERR`); after an
/// `ACK`, the ticket to follow with [`follow`].
pub async fn apply(c: &Capture, scheduler: &Scheduler, peer: &str) -> (Reply, Option<Ticket>) {
    let request = CaptureRequest {
        pose: Some(c.pose),
        tag: c.tag.clone(),
        ..Default::default()
    };
    let trigger = Trigger::Robot {
        seq: c.seq,
        peer: peer.to_owned(),
    };
    let seq = Some(c.seq);
    match scheduler.submit(request, trigger).await {
        Ok(t) => (
            Reply::Ack {
                seq: c.seq,
                id: t.id().clone(),
            },
            Some(t),
        ),
        Err(SubmitError::Busy { .. }) => (Reply::Busy { seq: c.seq }, None),
        Err(SubmitError::Invalid(m)) => (Reply::err(seq, "invalid", m), None),
        Err(SubmitError::ShuttingDown) => {
            (Reply::err(seq, "shutting-down", "rigd is stopping"), None)
        }
        Err(e @ SubmitError::NoSpace { .. }) => (Reply::err(seq, "no-space", e), None),
        Err(e) => (Reply::err(seq, "storage", e), None),
    }
}

/// Sends `FRAMES` when every frame is in, then `DONE` or `ERR`. `finished` runs just
/// before the last reply (so the seq is free again when the robot reads it).
pub async fn follow(
    seq: u32,
    mut ticket: Ticket,
    out: mpsc::Sender<Reply>,
    finished: Arc<dyn Fn() + Send + Sync>,
) {
    if let Err(f) = ticket.frames_in().await {
        finished();
        let _ = out
            .send(Reply::err(Some(seq), f.kind.as_str(), f.message))
            .await;
        return;
    }
    if out.send(Reply::Frames { seq }).await.is_err() {
        return;
    }
    let p = ticket.finished().await;
    finished();
    let reply = match (p.state, p.error) {
        (CaptureState::Done, _) => Reply::Done {
            seq,
            id: ticket.id().clone(),
        },
        (_, Some(f)) => Reply::err(Some(seq), f.kind.as_str(), f.message),
        (s, None) => Reply::err(Some(seq), "interrupted", format!("capture ended {s}")),
    };
    let _ = out.send(reply).await;
}
