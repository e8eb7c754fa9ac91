//! [`SerialLights`]: a `rig-firmware` LED controller over USB serial (or the simulator's pty).
//!
//! One task owns the port. Commands are sent one at a time, stop-and-wait: a command is
//! written, its answer awaited for `ack_timeout` and the same frame (same sequence number)
//! re-sent up to `retries` times, which the controller answers without acting twice. While
//! waiting the task keeps reading: step events go to the running [`SequenceRun`], trigger
//! edges and faults to [`LightController::events`]. Idle, it pings every `keepalive` so the
//! controller's watchdog stays quiet while this process lives.
//!
//! Failures: a read or write error, end of file or an unanswered command takes the link
//! down: the running sequence gets [`LightError::Disconnected`], commands fail at once, and
//! the task reopens the port every `reconnect_interval` (by path, or by re-scanning for the
//! USB ID), greets the controller, checks its version and turns every LED off before the
//! link counts as up again. A lost or corrupted frame during a sequence aborts it
//! ([`LightError::LostFrames`]) and turns every LED off. When the last handle is dropped or
//! [`LightController::shutdown`] is called, every LED goes off before the port closes.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use async_trait::async_trait;
use rig_proto::frame::{self, MAX_FRAME};
use rig_proto::{Command, Decoder, DeviceMsg, Event, HostMsg, PROTOCOL, Step, version};
use tokio::sync::{broadcast, mpsc, oneshot, watch};
use tokio::time::{Instant, sleep_until};
use tracing::{debug, info, warn};

use super::port::{self, AsyncPort, PortSpec};
use super::{
    ControllerInfo, Health, LightController, LightError, LightEvent, Sequence, SequenceRun,
    StepEvent,
};

/// Timing of the serial backend.
#[derive(Debug, Clone)]
pub struct SerialOptions {
    /// How long to wait for each answer.
    pub ack_timeout: Duration,
    /// Re-sends of an unanswered command.
    pub retries: u32,
    /// How long the handshake waits for a hello (per try).
    pub hello_timeout: Duration,
    /// Ping interval while idle; `None` never pings (tests of the controller's watchdog).
    /// Keep it well under the watchdog.
    pub keepalive: Option<Duration>,
    /// Watchdog set at each handshake; `None` keeps the controller's.
    pub watchdog: Option<Duration>,
    /// Pause between reconnection attempts.
    pub reconnect_interval: Duration,
    /// How much longer than its longest step a sequence may go without an event.
    pub step_grace: Duration,
}

impl Default for SerialOptions {
    fn default() -> Self {
        SerialOptions {
            ack_timeout: Duration::from_millis(250),
            retries: 3,
            hello_timeout: Duration::from_millis(500),
            keepalive: Some(Duration::from_millis(250)),
            watchdog: Some(Duration::from_millis(1000)),
            reconnect_interval: Duration::from_millis(500),
            step_grace: Duration::from_millis(1000),
        }
    }
}

enum Request {
    Hello(oneshot::Sender<Result<ControllerInfo, LightError>>),
    Command(Command, oneshot::Sender<Result<(), LightError>>),
    Load(Vec<Step>, oneshot::Sender<Result<(), LightError>>),
    Start(oneshot::Sender<Result<RunEvents, LightError>>),
    Shutdown(oneshot::Sender<Result<(), LightError>>),
}

/// A started run's events, before the handle arms its drop guard.
struct RunEvents {
    rx: mpsc::Receiver<Result<StepEvent, LightError>>,
    steps: u8,
}

impl RunEvents {
    fn into_run(self, on_drop: Box<dyn FnOnce() + Send>) -> SequenceRun {
        SequenceRun::new(self.rx, self.steps, Some(on_drop))
    }
}

/// A serial LED controller. Cheap to share as `Arc<dyn LightController>`.
pub struct SerialLights {
    requests: mpsc::Sender<Request>,
    info: Arc<Mutex<Option<ControllerInfo>>>,
    events: broadcast::Sender<LightEvent>,
    health: watch::Receiver<Health>,
    port: String,
}

impl SerialLights {
    /// Opens the port, greets the controller and checks its version, sets the watchdog and
    /// turns every LED off; then keeps the link (reconnecting as needed) until shut down.
    /// Errors name what is wrong: no such port, no controller with that USB ID, something
    /// else on the port, an incompatible protocol version.
    pub async fn open(
        spec: PortSpec,
        options: SerialOptions,
    ) -> Result<Arc<SerialLights>, LightError> {
        let (events, _) = broadcast::channel(256);
        let mut link = Link::open(&spec)?;
        let info = link
            .handshake(&options, &mut Dispatch::quiet(&events))
            .await?;
        let port = link.port.name().to_string();
        info!(port, firmware = %info.firmware, protocol = %info.version, "LED controller connected");
        let (health_tx, health) = watch::channel(Health::Connected(info));
        let shared_info = Arc::new(Mutex::new(Some(info)));
        let (requests, rx) = mpsc::channel(32);
        let actor = Actor {
            spec,
            options,
            link: Some(link),
            info: shared_info.clone(),
            events: events.clone(),
            health: health_tx,
            run: None,
            loaded: Vec::new(),
            all_off_due: false,
            last_error: String::new(),
        };
        tokio::spawn(actor.run(rx));
        Ok(Arc::new(SerialLights {
            requests,
            info: shared_info,
            events,
            health,
            port,
        }))
    }

    /// The device path in use.
    pub fn port(&self) -> &str {
        &self.port
    }

    async fn ask<T>(
        &self,
        make: impl FnOnce(oneshot::Sender<Result<T, LightError>>) -> Request,
    ) -> Result<T, LightError> {
        let (tx, rx) = oneshot::channel();
        self.requests
            .send(make(tx))
            .await
            .map_err(|_| LightError::Closed)?;
        rx.await.map_err(|_| LightError::Closed)?
    }
}

#[async_trait]
impl LightController for SerialLights {
    fn info(&self) -> Option<ControllerInfo> {
        *self.info.lock().expect("info")
    }

    async fn hello(&self) -> Result<ControllerInfo, LightError> {
        self.ask(Request::Hello).await
    }

    async fn set_led(&self, led: u8, level: u16) -> Result<(), LightError> {
        self.ask(|tx| Request::Command(Command::SetLed { led, level }, tx))
            .await
    }

    async fn all_off(&self) -> Result<(), LightError> {
        self.ask(|tx| Request::Command(Command::AllOff, tx)).await
    }

    async fn load(&self, sequence: &Sequence) -> Result<(), LightError> {
        let steps = sequence.steps().to_vec();
        self.ask(|tx| Request::Load(steps, tx)).await
    }

    async fn start(&self) -> Result<SequenceRun, LightError> {
        let rx = self.ask(Request::Start).await?;
        let requests = self.requests.clone();
        Ok(rx.into_run(Box::new(move || {
            warn!("sequence dropped before its end: every LED off");
            let (tx, _) = oneshot::channel();
            let _ = requests.try_send(Request::Command(Command::AllOff, tx));
        })))
    }

    async fn abort(&self) -> Result<(), LightError> {
        self.ask(|tx| Request::Command(Command::Abort, tx)).await
    }

    fn all_off_now(&self) {
        let (tx, _) = oneshot::channel();
        if let Err(e) = self
            .requests
            .try_send(Request::Command(Command::AllOff, tx))
        {
            warn!("could not queue all-off: {e}");
        }
    }

    fn events(&self) -> broadcast::Receiver<LightEvent> {
        self.events.subscribe()
    }

    fn health(&self) -> watch::Receiver<Health> {
        self.health.clone()
    }

    async fn shutdown(&self) -> Result<(), LightError> {
        match self.ask(Request::Shutdown).await {
            Err(LightError::Closed) => Ok(()),
            other => other,
        }
    }
}

fn command_name(cmd: &Command) -> &'static str {
    match cmd {
        Command::Hello { .. } => "hello",
        Command::SetLed { .. } => "set-led",
        Command::AllOff => "all-off",
        Command::LoadBegin { .. } => "load-begin",
        Command::LoadStep { .. } => "load-step",
        Command::Start => "start",
        Command::Abort => "abort",
        Command::Ping => "ping",
        Command::SetWatchdog { .. } => "set-watchdog",
    }
}

/// The running sequence, as the task follows it.
struct ActiveRun {
    tx: mpsc::Sender<Result<StepEvent, LightError>>,
    /// No event by then: the sequence stalled.
    deadline: Instant,
    /// The allowance between events.
    patience: Duration,
}

/// Where events that are not answers go while a link reads.
struct Dispatch<'a> {
    events: &'a broadcast::Sender<LightEvent>,
    run: Option<&'a mut Option<ActiveRun>>,
    all_off_due: Option<&'a mut bool>,
}

impl<'a> Dispatch<'a> {
    fn quiet(events: &'a broadcast::Sender<LightEvent>) -> Dispatch<'a> {
        Dispatch {
            events,
            run: None,
            all_off_due: None,
        }
    }

    fn event(&mut self, event: Event) {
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
    fn lost(&mut self, what: String) {
        warn!("{what}");
        if let Some(slot) = self.run.as_deref_mut()
            && let Some(run) = slot.take()
        {
            let _ = run.tx.try_send(Err(LightError::LostFrames(what)));
            if let Some(due) = self.all_off_due.as_deref_mut() {
                *due = true;
            }
        }
    }
}

/// What one frame from the controller turned out to be.
enum Incoming {
    Msg(DeviceMsg),
    ForeignHello(u16, rig_proto::Version),
    Bad(rig_proto::FrameError),
}

/// One open port and its framing state.
struct Link {
    port: AsyncPort,
    decoder: Decoder,
    next_seq: u16,
    last_device_seq: Option<u16>,
    bytes_seen: usize,
    frames_seen: usize,
}

impl Link {
    fn open(spec: &PortSpec) -> Result<Link, LightError> {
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
    async fn read(&mut self) -> Result<Vec<Incoming>, String> {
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
    fn gap(&mut self, seq: u16) -> u16 {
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
    async fn transact(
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
                                    answer.get_or_insert(Ok(msg.event));
                                }
                                Event::Nack { of, reason } if of == seq => {
                                    answer.get_or_insert(Err(TransactError::Refused(
                                        LightError::Refused {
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
                            answer.get_or_insert(Err(TransactError::Refused(LightError::Version(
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
        Err(TransactError::Silent(LightError::Timeout {
            command: name,
            tries,
        }))
    }

    /// Hello with a version check, the watchdog, every LED off.
    async fn handshake(
        &mut self,
        options: &SerialOptions,
        dispatch: &mut Dispatch<'_>,
    ) -> Result<ControllerInfo, LightError> {
        let hello = Command::Hello { version: PROTOCOL };
        let answer = self
            .transact(hello, options, options.hello_timeout, dispatch)
            .await;
        let info = match answer {
            Ok(Event::Hello { info, .. }) => info,
            Ok(_) => unreachable!("a hello is answered by a hello"),
            Err(TransactError::Silent(_)) => {
                return Err(LightError::WrongDevice {
                    port: self.port.name().into(),
                    timeout: options.hello_timeout * (options.retries + 1),
                    bytes: self.bytes_seen,
                });
            }
            Err(TransactError::Refused(e)) => return Err(e),
            Err(TransactError::Link(e)) => return Err(LightError::Disconnected(e)),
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
enum TransactError {
    /// Refused (or an incompatible hello): the link is fine.
    Refused(LightError),
    /// No answer after every try: the link is suspect.
    Silent(LightError),
    /// The port failed.
    Link(String),
}

impl From<TransactError> for LightError {
    fn from(e: TransactError) -> Self {
        match e {
            TransactError::Refused(e) | TransactError::Silent(e) => e,
            TransactError::Link(e) => LightError::Disconnected(e),
        }
    }
}

/// The task that owns the port.
struct Actor {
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
    async fn run(mut self, mut requests: mpsc::Receiver<Request>) {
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
                        let _ = run.tx.try_send(Err(LightError::Stalled(patience)));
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
    async fn command(&mut self, cmd: Command) -> Result<Event, LightError> {
        let options = self.options.clone();
        let (link, mut dispatch) = self.dispatch();
        let Some(link) = link else {
            return Err(LightError::Disconnected(self.last_error.clone()));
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
                Err(LightError::Disconnected(e))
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
                        .map_err(LightError::from),
                    Ok(_) => unreachable!("a hello is answered by a hello"),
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

    async fn load(&mut self, steps: &[Step]) -> Result<(), LightError> {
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

    async fn start(&mut self) -> Result<RunEvents, LightError> {
        if self.loaded.is_empty() {
            return Err(LightError::Refused {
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
            let _ = run
                .tx
                .try_send(Err(LightError::Disconnected(reason.clone())));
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
            let _ = run.tx.try_send(Err(LightError::Closed));
        }
        self.link = None;
        self.health.send_replace(Health::Closed);
    }
}
