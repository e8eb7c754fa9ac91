//! One open port to the controller: COBS framing, the controller's frame counter,
//! stop-and-wait transactions with re-sends, the handshake, and [`Dispatch`], where events
//! that are not answers go while a link reads.

use std::time::Duration;

use rig_proto::frame::{self, MAX_FRAME};
use rig_proto::{Command, Decoder, DeviceMsg, Event, HostMsg, PROTOCOL, version};
use tokio::sync::{broadcast, mpsc};
use tokio::time::{Instant, sleep_until};
use tracing::{debug, warn};

use super::super::port::{self, AsyncPort, PortSpec};
use super::super::{ControllerInfo, LedError, LightEvent, StepEvent};
use super::{SerialOptions, command_name};

/// The running sequence, as the task follows it.
pub(super) struct ActiveRun {
    pub(super) tx: mpsc::Sender<Result<StepEvent, LedError>>,
    /// No event by then: the sequence stalled.
    pub(super) deadline: Instant,
    /// The allowance between events.
    pub(super) patience: Duration,
}

/// Where events that are not answers go while a link reads.
pub(super) struct Dispatch<'a> {
    pub(super) events: &'a broadcast::Sender<LightEvent>,
    pub(super) run: Option<&'a mut Option<ActiveRun>>,
    pub(super) all_off_due: Option<&'a mut bool>,
}

impl<'a> Dispatch<'a> {
    pub(super) fn quiet(events: &'a broadcast::Sender<LightEvent>) -> Dispatch<'a> {
        Dispatch {
            events,
            run: None,
            all_off_due: None,
        }
    }

    pub(super) fn event(&mut self, event: Event) {
        let step = match event {
            Event::StepStarted { index, at_us } => StepEvent::Started { index, at_us },
            Event::StepFinished {
                index,
                exposure_at_us,
                at_us,
            } => StepEvent::Finished {
                index,
                exposure_at_us,
                at_us,
            },
            Event::SequenceDone {
                steps,
                at_us,
                outcome,
            } => StepEvent::Done {
                steps,
                at_us,
                outcome,
            },
            Event::TriggerInput { high, at_us } => {
                let _ = self.events.send(LightEvent::TriggerInput { high, at_us });
                return;
            }
            Event::Fault { fault, at_us } => {
                warn!(%fault, at_us, "controller fault");
                let _ = self.events.send(LightEvent::Fault { fault, at_us });
                return;
            }
            Event::Hello { .. } | Event::Ack { .. } | Event::Nack { .. } => return,
        };
        let Some(slot) = self.run.as_deref_mut() else {
            return;
        };
        if let Some(run) = slot {
            let done = matches!(step, StepEvent::Done { .. });
            let _ = run.tx.try_send(Ok(step));
            run.deadline = Instant::now() + run.patience;
            if done {
                *slot = None;
            }
        }
    }

    /// A frame from the controller went missing: a running sequence cannot be trusted.
    pub(super) fn lost(&mut self, what: String) {
        warn!("{what}");
        if let Some(slot) = self.run.as_deref_mut()
            && let Some(run) = slot.take()
        {
            let _ = run.tx.try_send(Err(LedError::LostFrames(what)));
            if let Some(due) = self.all_off_due.as_deref_mut() {
                *due = true;
            }
        }
    }
}

/// What one frame from the controller turned out to be.
pub(super) enum Incoming {
    Msg(DeviceMsg),
    ForeignHello(u16, rig_proto::Version),
    Bad(rig_proto::FrameError),
}

/// One open port and its framing state.
pub(super) struct Link {
    pub(super) port: AsyncPort,
    decoder: Decoder,
    next_seq: u16,
    last_device_seq: Option<u16>,
    bytes_seen: usize,
    frames_seen: usize,
}

impl Link {
    pub(super) fn open(spec: &PortSpec) -> Result<Link, LedError> {
        let path = port::resolve(spec)?;
        let port = AsyncPort::open(&path)?;
        Ok(Link {
            port,
            decoder: Decoder::new(),
            next_seq: 1,
            last_device_seq: None,
            bytes_seen: 0,
            frames_seen: 0,
        })
    }

    /// Reads once and decodes what came.
    pub(super) async fn read(&mut self) -> Result<Vec<Incoming>, String> {
        let mut buf = [0u8; 512];
        let n = match self.port.read(&mut buf).await {
            Ok(0) => return Err("the port closed (device gone)".into()),
            Ok(n) => n,
            Err(e) => return Err(format!("read failed: {e}")),
        };
        self.bytes_seen += n;
        let mut out = Vec::new();
        for &b in &buf[..n] {
            let Some(result) = self.decoder.push(b) else {
                continue;
            };
            out.push(match result {
                Ok(body) => match frame::parse::<DeviceMsg>(body) {
                    Ok(msg) => Incoming::Msg(msg),
                    Err(e) => match version::peek_controller_hello(body) {
                        Some((of, v)) => Incoming::ForeignHello(of, v),
                        None => Incoming::Bad(e),
                    },
                },
                Err(e) => Incoming::Bad(e),
            });
        }
        Ok(out)
    }

    /// Checks the controller's frame counter; returns how many frames went missing.
    pub(super) fn gap(&mut self, seq: u16) -> u16 {
        self.frames_seen += 1;
        let gap = match self.last_device_seq {
            Some(last) => seq.wrapping_sub(last).wrapping_sub(1),
            None => 0,
        };
        self.last_device_seq = Some(seq);
        // A large "gap" is a reset counter (controller rebooted), not 60000 lost frames.
        if gap > 1000 { 0 } else { gap }
    }

    /// Sends `cmd` and waits for its answer (re-sending on silence), dispatching every other
    /// event meanwhile. `Ok(answer)` is `Ack` or `Hello`; `Nack` becomes `Refused`.
    pub(super) async fn transact(
        &mut self,
        cmd: Command,
        options: &SerialOptions,
        timeout: Duration,
        dispatch: &mut Dispatch<'_>,
    ) -> Result<Event, TransactError> {
        let seq = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1);
        let mut buf = [0u8; MAX_FRAME];
        let bytes = frame::encode(&HostMsg { seq, cmd }, &mut buf)
            .expect("every command fits a frame")
            .to_vec();
        let name = command_name(&cmd);
        let wants_hello = matches!(cmd, Command::Hello { .. });
        let tries = options.retries + 1;
        for attempt in 0..tries {
            if attempt > 0 {
                debug!(command = name, attempt, "no answer, re-sending");
            }
            self.port
                .write_all(&bytes)
                .await
                .map_err(|e| TransactError::Link(format!("write failed: {e}")))?;
            let deadline = Instant::now() + timeout;
            loop {
                let incoming = tokio::select! {
                    r = self.read() => r.map_err(TransactError::Link)?,
                    _ = sleep_until(deadline) => break,
                };
                // Take every frame of this read: events after the answer matter too.
                let mut answer = None;
                for item in incoming {
                    match item {
                        Incoming::Msg(msg) => {
                            let gap = self.gap(msg.seq);
                            if gap > 0 {
                                dispatch.lost(format!("{gap} controller frame(s) lost"));
                            }
                            match msg.event {
                                Event::Ack { of } | Event::Hello { of, .. } if of == seq => {
                                    // A hello is answered by a hello, anything else by an ack.
                                    let hello = matches!(msg.event, Event::Hello { .. });
                                    answer.get_or_insert(if hello == wants_hello {
                                        Ok(msg.event)
                                    } else {
                                        Err(TransactError::Refused(LedError::Protocol(format!(
                                            "{name} answered by {:?}",
                                            msg.event
                                        ))))
                                    });
                                }
                                Event::Nack { of, reason } if of == seq => {
                                    answer.get_or_insert(Err(TransactError::Refused(
                                        LedError::Refused {
                                            command: name,
                                            reason,
                                        },
                                    )));
                                }
                                other => dispatch.event(other),
                            }
                        }
                        Incoming::ForeignHello(of, theirs) if of == seq => {
                            let mismatch = rig_proto::VersionMismatch {
                                ours: PROTOCOL,
                                theirs,
                            };
                            answer.get_or_insert(Err(TransactError::Refused(LedError::Version(
                                mismatch,
                            ))));
                        }
                        Incoming::ForeignHello(..) => {}
                        Incoming::Bad(e) => {
                            dispatch.lost(format!("bad frame from the controller: {e}"))
                        }
                    }
                }
                if let Some(answer) = answer {
                    return answer;
                }
            }
        }
        Err(TransactError::Silent(LedError::Timeout {
            command: name,
            tries,
        }))
    }

    /// Hello with a version check, the watchdog, every LED off.
    pub(super) async fn handshake(
        &mut self,
        options: &SerialOptions,
        dispatch: &mut Dispatch<'_>,
    ) -> Result<ControllerInfo, LedError> {
        let hello = Command::Hello { version: PROTOCOL };
        let answer = self
            .transact(hello, options, options.hello_timeout, dispatch)
            .await;
        let info = match answer {
            Ok(Event::Hello { info, .. }) => info,
            Ok(other) => {
                return Err(LedError::Protocol(format!("hello answered by {other:?}")));
            }
            Err(TransactError::Silent(_)) => {
                return Err(LedError::WrongDevice {
                    port: self.port.name().into(),
                    timeout: options.hello_timeout * (options.retries + 1),
                    bytes: self.bytes_seen,
                });
            }
            Err(TransactError::Refused(e)) => return Err(e),
            Err(TransactError::Link(e)) => return Err(LedError::Disconnected(e)),
        };
        version::check(PROTOCOL, info.version)?;
        if let Some(w) = options.watchdog {
            let timeout_ms = u32::try_from(w.as_millis()).unwrap_or(u32::MAX);
            let cmd = Command::SetWatchdog { timeout_ms };
            self.transact(cmd, options, options.ack_timeout, dispatch)
                .await?;
        }
        self.transact(Command::AllOff, options, options.ack_timeout, dispatch)
            .await?;
        Ok(info)
    }
}

/// How a transaction failed.
pub(super) enum TransactError {
    /// Refused (or an incompatible hello): the link is fine.
    Refused(LedError),
    /// No answer after every try: the link is suspect.
    Silent(LedError),
    /// The port failed.
    Link(String),
}

impl From<TransactError> for LedError {
    fn from(e: TransactError) -> Self {
        match e {
            TransactError::Refused(e) | TransactError::Silent(e) => e,
            TransactError::Link(e) => LedError::Disconnected(e),
        }
    }
}
