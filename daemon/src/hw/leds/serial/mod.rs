//! [`SerialLeds`]: a `rig-firmware` LED controller over USB serial (or the simulator's pty).
//!
//! One task owns the port. Commands are sent one at a time, stop-and-wait: a command is
//! written, its answer awaited for `ack_timeout` and the same frame (same sequence number)
//! re-sent up to `retries` times, which the controller answers without acting twice. While
//! waiting the task keeps reading: step events go to the running [`SequenceRun`], trigger
//! edges and faults to [`LedController::events`]. Idle, it pings every `keepalive` so the
//! controller's watchdog stays quiet while this process lives.
//!
//! Failures: a read or write error, end of file or an unanswered command takes the link
//! down: the running sequence gets [`LedError::Disconnected`], commands fail at once, and
//! the task reopens the port every `reconnect_interval` (by path, or by re-scanning for the
//! USB ID), greets the controller, checks its version and turns every LED off before the
//! link counts as up again. A lost or corrupted frame during a sequence aborts it
//! ([`LedError::LostFrames`]) and turns every LED off. When the last handle is dropped or
//! [`LedController::shutdown`] is called, every LED goes off before the port closes.
//!
//! # Layout
//! - this file: [`SerialLeds`], [`SerialOptions`], the requests handles send the task.
//! - `link`: one open port: framing, stop-and-wait transactions, the handshake, where
//!   events that are not answers go.
//! - `actor`: the task that owns the link: requests, keep-alive, stalls, reconnection.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use async_trait::async_trait;
use rig_proto::{Command, Led, Step};
use tokio::sync::{broadcast, mpsc, oneshot, watch};
use tracing::{info, warn};

use self::actor::Actor;
use self::link::{Dispatch, Link};
use super::port::PortSpec;
use super::{
    ControllerInfo, Health, LedController, LedError, LightEvent, Sequence, SequenceRun, StepEvent,
};

mod actor;
mod link;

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

pub(super) enum Request {
    Hello(oneshot::Sender<Result<ControllerInfo, LedError>>),
    Command(Command, oneshot::Sender<Result<(), LedError>>),
    Load(Vec<Step>, oneshot::Sender<Result<(), LedError>>),
    Start(oneshot::Sender<Result<RunEvents, LedError>>),
    Shutdown(oneshot::Sender<Result<(), LedError>>),
}

/// A started run's events, before the handle arms its drop guard.
pub(super) struct RunEvents {
    pub(super) rx: mpsc::Receiver<Result<StepEvent, LedError>>,
    pub(super) steps: u8,
}

impl RunEvents {
    fn into_run(self, on_drop: Box<dyn FnOnce() + Send>) -> SequenceRun {
        SequenceRun::new(self.rx, self.steps, Some(on_drop))
    }
}

/// A serial LED controller. Cheap to share as `Arc<dyn LedController>`.
pub struct SerialLeds {
    requests: mpsc::Sender<Request>,
    info: Arc<Mutex<Option<ControllerInfo>>>,
    events: broadcast::Sender<LightEvent>,
    health: watch::Receiver<Health>,
    port: String,
}

impl SerialLeds {
    /// Opens the port, greets the controller and checks its version, sets the watchdog and
    /// turns every LED off; then keeps the link (reconnecting as needed) until shut down.
    /// Errors name what is wrong: no such port, no controller with that USB ID, something
    /// else on the port, an incompatible protocol version.
    pub async fn open(spec: PortSpec, options: SerialOptions) -> Result<Arc<SerialLeds>, LedError> {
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
        let actor = Actor::new(
            spec,
            options,
            link,
            shared_info.clone(),
            events.clone(),
            health_tx,
        );
        tokio::spawn(actor.run(rx));
        Ok(Arc::new(SerialLeds {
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
        make: impl FnOnce(oneshot::Sender<Result<T, LedError>>) -> Request,
    ) -> Result<T, LedError> {
        let (tx, rx) = oneshot::channel();
        self.requests
            .send(make(tx))
            .await
            .map_err(|_| LedError::Closed)?;
        rx.await.map_err(|_| LedError::Closed)?
    }
}

#[async_trait]
impl LedController for SerialLeds {
    fn info(&self) -> Option<ControllerInfo> {
        *self.info.lock().expect("info")
    }

    async fn hello(&self) -> Result<ControllerInfo, LedError> {
        self.ask(Request::Hello).await
    }

    async fn set_led(&self, led: Led, level: u16) -> Result<(), LedError> {
        self.ask(|tx| Request::Command(Command::SetLed { led, level }, tx))
            .await
    }

    async fn all_off(&self) -> Result<(), LedError> {
        self.ask(|tx| Request::Command(Command::AllOff, tx)).await
    }

    async fn load(&self, sequence: &Sequence) -> Result<(), LedError> {
        let steps = sequence.steps().to_vec();
        self.ask(|tx| Request::Load(steps, tx)).await
    }

    async fn start(&self) -> Result<SequenceRun, LedError> {
        let rx = self.ask(Request::Start).await?;
        let requests = self.requests.clone();
        Ok(rx.into_run(Box::new(move || {
            warn!("sequence dropped before its end: every LED off");
            let (tx, _) = oneshot::channel();
            let _ = requests.try_send(Request::Command(Command::AllOff, tx));
        })))
    }

    async fn abort(&self) -> Result<(), LedError> {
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

    async fn shutdown(&self) -> Result<(), LedError> {
        match self.ask(Request::Shutdown).await {
            Err(LedError::Closed) => Ok(()),
            other => other,
        }
    }
}

pub(super) fn command_name(cmd: &Command) -> &'static str {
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
