//! The task that owns the port: answers the handles' requests one at a time, follows the
//! running sequence (a stall aborts it), pings while idle, and after a lost link reopens
//! the port, greets the controller and turns every LED off before the link counts as up.

use std::sync::{Arc, Mutex};

use rig_proto::{Command, Event, PROTOCOL, Step, version};
use tokio::sync::{broadcast, mpsc, watch};
use tokio::time::{Duration, Instant, sleep_until};
use tracing::{debug, info, warn};

use super::super::port::PortSpec;
use super::super::{ControllerInfo, Health, LedError, LightEvent};
use super::link::{ActiveRun, Dispatch, Incoming, Link, TransactError};
use super::{Request, RunEvents, SerialOptions};

/// The task that owns the port.
pub(super) struct Actor {
    spec: PortSpec,
    options: SerialOptions,
    link: Option<Link>,
    info: Arc<Mutex<Option<ControllerInfo>>>,
    events: broadcast::Sender<LightEvent>,
    health: watch::Sender<Health>,
    run: Option<ActiveRun>,
    loaded: Vec<Step>,
    all_off_due: bool,
    last_error: String,
}

enum Wake {
    Request(Option<Request>),
    Read(Result<Vec<Incoming>, String>),
    Keepalive,
    Stalled,
    Reconnect,
}

impl Actor {
    /// The task's state over a link that has just been opened and greeted.
    pub(super) fn new(
        spec: PortSpec,
        options: SerialOptions,
        link: Link,
        info: Arc<Mutex<Option<ControllerInfo>>>,
        events: broadcast::Sender<LightEvent>,
        health: watch::Sender<Health>,
    ) -> Actor {
        Actor {
            spec,
            options,
            link: Some(link),
            info,
            events,
            health,
            run: None,
            loaded: Vec::new(),
            all_off_due: false,
            last_error: String::new(),
        }
    }

    /// Runs until shut down or every handle is gone; every LED goes off on the way out.
    pub(super) async fn run(mut self, mut requests: mpsc::Receiver<Request>) {
        let mut last_tx = Instant::now();
        loop {
            if self.link.is_some() && self.all_off_due {
                self.all_off_due = false;
                if let Err(e) = self.command(Command::AllOff).await {
                    warn!("turning the LEDs off after an error failed: {e}");
                }
                last_tx = Instant::now();
            }
            let keepalive_at = self.options.keepalive.map(|k| last_tx + k);
            let stall_at = self.run.as_ref().map(|r| r.deadline);
            let reconnect_at = Instant::now() + self.options.reconnect_interval;
            let wake = match self.link.as_mut() {
                Some(link) => tokio::select! {
                    r = requests.recv() => Wake::Request(r),
                    r = link.read() => Wake::Read(r),
                    _ = sleep_until(keepalive_at.unwrap_or(reconnect_at)), if keepalive_at.is_some() => Wake::Keepalive,
                    _ = sleep_until(stall_at.unwrap_or(reconnect_at)), if stall_at.is_some() => Wake::Stalled,
                },
                None => tokio::select! {
                    r = requests.recv() => Wake::Request(r),
                    _ = sleep_until(reconnect_at) => Wake::Reconnect,
                },
            };
            match wake {
                Wake::Request(None) => {
                    // Every handle is gone.
                    self.close().await;
                    return;
                }
                Wake::Request(Some(Request::Shutdown(reply))) => {
                    self.close().await;
                    let _ = reply.send(Ok(()));
                    return;
                }
                Wake::Request(Some(request)) => {
                    self.handle(request).await;
                    last_tx = Instant::now();
                }
                Wake::Read(Err(e)) => self.lose(e),
                Wake::Read(Ok(incoming)) => self.incoming(incoming),
                Wake::Keepalive => {
                    if let Err(e) = self.command(Command::Ping).await {
                        debug!("keep-alive failed: {e}");
                    }
                    last_tx = Instant::now();
                }
                Wake::Stalled => {
                    let patience = self.run.as_ref().map(|r| r.patience).unwrap_or_default();
                    if let Some(run) = self.run.take() {
                        warn!(?patience, "sequence stalled");
                        let _ = run.tx.try_send(Err(LedError::Stalled(patience)));
                    }
                    self.all_off_due = true;
                }
                Wake::Reconnect => self.reconnect().await,
            }
        }
    }

    fn dispatch(&mut self) -> (Option<&mut Link>, Dispatch<'_>) {
        (
            self.link.as_mut(),
            Dispatch {
                events: &self.events,
                run: Some(&mut self.run),
                all_off_due: Some(&mut self.all_off_due),
            },
        )
    }

    fn incoming(&mut self, incoming: Vec<Incoming>) {
        let (Some(link), mut dispatch) = self.dispatch() else {
            return;
        };
        for item in incoming {
            match item {
                Incoming::Msg(msg) => {
                    let gap = link.gap(msg.seq);
                    if gap > 0 {
                        dispatch.lost(format!("{gap} controller frame(s) lost"));
                    }
                    dispatch.event(msg.event);
                }
                Incoming::ForeignHello(..) => {}
                Incoming::Bad(e) => dispatch.lost(format!("bad frame from the controller: {e}")),
            }
        }
    }

    /// Sends one command on the live link; a link failure or silence takes the link down.
    async fn command(&mut self, cmd: Command) -> Result<Event, LedError> {
        let options = self.options.clone();
        let (link, mut dispatch) = self.dispatch();
        let Some(link) = link else {
            return Err(LedError::Disconnected(self.last_error.clone()));
        };
        let result = link
            .transact(cmd, &options, options.ack_timeout, &mut dispatch)
            .await;
        match result {
            Ok(event) => Ok(event),
            Err(TransactError::Refused(e)) => Err(e),
            Err(TransactError::Silent(e)) => {
                self.lose(format!("the controller stopped answering ({e})"));
                Err(e)
            }
            Err(TransactError::Link(e)) => {
                self.lose(e.clone());
                Err(LedError::Disconnected(e))
            }
        }
    }

    async fn handle(&mut self, request: Request) {
        match request {
            Request::Hello(reply) => {
                let result = match self.command(Command::Hello { version: PROTOCOL }).await {
                    Ok(Event::Hello { info, .. }) => version::check(PROTOCOL, info.version)
                        .map(|()| {
                            *self.info.lock().expect("info") = Some(info);
                            info
                        })
                        .map_err(LedError::from),
                    Ok(other) => Err(LedError::Protocol(format!("hello answered by {other:?}"))),
                    Err(e) => Err(e),
                };
                let _ = reply.send(result);
            }
            Request::Command(cmd, reply) => {
                let _ = reply.send(self.command(cmd).await.map(|_| ()));
            }
            Request::Load(steps, reply) => {
                let result = self.load(&steps).await;
                if result.is_ok() {
                    self.loaded = steps;
                }
                let _ = reply.send(result);
            }
            Request::Start(reply) => {
                let _ = reply.send(self.start().await);
            }
            Request::Shutdown(_) => unreachable!("handled by the loop"),
        }
    }

    async fn load(&mut self, steps: &[Step]) -> Result<(), LedError> {
        self.loaded.clear();
        self.command(Command::LoadBegin {
            steps: steps.len() as u8,
        })
        .await?;
        for (index, &step) in steps.iter().enumerate() {
            let index = index as u8;
            self.command(Command::LoadStep { index, step }).await?;
        }
        Ok(())
    }

    async fn start(&mut self) -> Result<RunEvents, LedError> {
        if self.loaded.is_empty() {
            return Err(LedError::Refused {
                command: "start",
                reason: rig_proto::Nack::NotLoaded,
            });
        }
        let longest = self.loaded.iter().map(Step::duration_us).max().unwrap_or(0);
        let patience = Duration::from_micros(longest) + self.options.step_grace;
        let (tx, rx) = mpsc::channel(2 * self.loaded.len() + 8);
        // Follow the run before the Start goes out: its first event may beat the Ack.
        self.run = Some(ActiveRun {
            tx,
            deadline: Instant::now()
                + patience
                + self.options.ack_timeout * (self.options.retries + 1),
            patience,
        });
        match self.command(Command::Start).await {
            Ok(_) => Ok(RunEvents {
                rx,
                steps: self.loaded.len() as u8,
            }),
            Err(e) => {
                self.run = None;
                Err(e)
            }
        }
    }

    /// The link is gone: tell everyone, fail the run, start reconnecting.
    fn lose(&mut self, reason: String) {
        if self.link.take().is_none() {
            return;
        }
        warn!(%reason, "LED controller link lost");
        if let Some(run) = self.run.take() {
            let _ = run.tx.try_send(Err(LedError::Disconnected(reason.clone())));
        }
        self.all_off_due = false;
        self.last_error = reason.clone();
        self.health
            .send_replace(Health::Disconnected(reason.clone()));
        let _ = self.events.send(LightEvent::Disconnected(reason));
    }

    async fn reconnect(&mut self) {
        let mut link = match Link::open(&self.spec) {
            Ok(link) => link,
            Err(e) => {
                debug!("reconnect: {e}");
                return;
            }
        };
        let mut dispatch = Dispatch::quiet(&self.events);
        match link.handshake(&self.options, &mut dispatch).await {
            Ok(info) => {
                info!(
                    port = link.port.name(),
                    "LED controller reconnected; every LED off"
                );
                *self.info.lock().expect("info") = Some(info);
                // A controller that lost power lost its sequence too: load again.
                self.loaded.clear();
                self.link = Some(link);
                self.health.send_replace(Health::Connected(info));
                let _ = self.events.send(LightEvent::Connected(info));
            }
            Err(e) => {
                warn!("reconnect: {e}");
                self.last_error = e.to_string();
                self.health
                    .send_replace(Health::Disconnected(e.to_string()));
            }
        }
    }

    /// Every LED off (best effort), then the port closes.
    async fn close(&mut self) {
        if self.link.is_some() {
            match self.command(Command::AllOff).await {
                Ok(_) => info!("every LED off; closing the LED controller"),
                Err(e) => warn!("could not turn the LEDs off before closing: {e}"),
            }
        }
        if let Some(run) = self.run.take() {
            let _ = run.tx.try_send(Err(LedError::Closed));
        }
        self.link = None;
        self.health.send_replace(Health::Closed);
    }
}
