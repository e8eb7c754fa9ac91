//! [`Controller`]: the controller's state machine over a [`Board`].
//!
//! Everything happens inside two calls, both given the time: [`Controller::receive`] with
//! bytes from the host, and [`Controller::poll`] at (or after) the deadline it last returned.
//! Both first bring the clock-driven state up to date (sequence phases, trigger pulse,
//! watchdog, thermal limits, the trigger input), so a board may call them late and only
//! lose precision, never safety: a late wake-up lengthens a phase, never shortens it.

use rig_proto::frame::{self, MAX_FRAME};
use rig_proto::{
    Command, ControllerInfo, Decoder, DeviceMsg, Event, Fault, HostMsg, Led, MAX_LEDS, MAX_STEPS,
    Nack, Outcome, PROTOCOL, Version, version,
};

use crate::sequence::{Loaded, Phase, Running};
use crate::thermal::Thermal;
use crate::{Board, Config, MAX_WATCHDOG_MS, MIN_WATCHDOG_MS, Outbox, Pulse};

#[derive(Debug, Clone, Copy)]
struct Session {
    last_seq: Option<u16>,
    last_answer: Option<Event>,
    compatible: bool,
}

/// The LED controller: commands in, timed outputs and events out.
pub struct Controller<B: Board> {
    board: B,
    config: Config,
    decoder: Decoder,
    levels: [u16; MAX_LEDS],
    trigger_high: bool,
    input: bool,
    thermal: Thermal,
    watchdog_us: u64,
    last_rx_us: u64,
    session: Session,
    seq_out: u16,
    loaded: Loaded,
    running: Option<Running>,
}

impl<B: Board> Controller<B> {
    /// A controller that starts with every output off at `now_us`.
    pub fn new(mut board: B, config: Config, now_us: u64) -> Self {
        for led in 0..MAX_LEDS {
            board.set_level(led, 0);
        }
        board.set_trigger(false);
        let input = board.trigger_input();
        let watchdog_ms = config.watchdog_ms.clamp(MIN_WATCHDOG_MS, MAX_WATCHDOG_MS);
        Controller {
            board,
            decoder: Decoder::new(),
            levels: [0; MAX_LEDS],
            trigger_high: false,
            input,
            thermal: Thermal::new(now_us, config.duty_window_us),
            watchdog_us: watchdog_ms as u64 * 1000,
            last_rx_us: now_us,
            session: Session {
                last_seq: None,
                last_answer: None,
                compatible: true,
            },
            seq_out: 0,
            loaded: Loaded::default(),
            running: None,
            config,
        }
    }

    /// Takes bytes from the host received at `now_us`; answers and events go to `out`.
    pub fn receive(&mut self, bytes: &[u8], now_us: u64, out: &mut impl Outbox) {
        self.advance(now_us, out);
        for &b in bytes {
            let Some(res) = self.decoder.push(b).map(|r| {
                r.map(|body| {
                    (
                        frame::parse::<HostMsg>(body).ok(),
                        version::peek_host_hello(body),
                    )
                })
            }) else {
                continue;
            };
            match res {
                Ok((Some(msg), _)) => self.handle(msg, now_us, out),
                // A hello from an incompatible host: answer it so it can name our version.
                Ok((None, Some((seq, version)))) => self.hello(seq, version, now_us, out),
                Ok((None, None)) | Err(_) => self.emit(
                    Event::Fault {
                        fault: Fault::BadFrame,
                        at_us: now_us,
                    },
                    out,
                ),
            }
        }
    }

    /// Runs whatever is due at `now_us` and returns when to call again (`None`: only when
    /// bytes arrive or the trigger input changes).
    pub fn poll(&mut self, now_us: u64, out: &mut impl Outbox) -> Option<u64> {
        self.advance(now_us, out);
        self.next_deadline()
    }

    /// The next instant something is due.
    pub fn next_deadline(&self) -> Option<u64> {
        let mut next = self.thermal.next_deadline(&self.config.limits);
        let mut consider = |t: u64| next = Some(next.map_or(t, |n: u64| n.min(t)));
        if let Some(run) = self.running {
            if let Some(off) = run.trigger_off_at {
                consider(off);
            }
            if let Some(step) = self.loaded.get(run.index) {
                consider(match run.phase {
                    Phase::Settle => run.started_at + step.settle_us as u64,
                    Phase::Exposure => run.exposure_at + step.exposure_us as u64,
                });
            }
        }
        if self.lit() {
            consider(self.last_rx_us + self.watchdog_us);
        }
        next
    }

    /// Every LED's level now.
    pub fn levels(&self) -> &[u16; MAX_LEDS] {
        &self.levels
    }

    /// Whether the camera trigger line is high.
    pub fn trigger_high(&self) -> bool {
        self.trigger_high
    }

    /// The running sequence, if any.
    pub fn running(&self) -> Option<Running> {
        self.running
    }

    /// The board.
    pub fn board(&self) -> &B {
        &self.board
    }

    /// The board, mutably (a test raising the trigger input).
    pub fn board_mut(&mut self) -> &mut B {
        &mut self.board
    }

    /// What the hello reports.
    pub fn info(&self) -> ControllerInfo {
        ControllerInfo {
            version: PROTOCOL,
            firmware: self.config.firmware,
            board: self.config.board,
            leds: self.config.leds,
            max_steps: MAX_STEPS as u8,
            watchdog_ms: (self.watchdog_us / 1000) as u32,
            limits: self.config.limits,
        }
    }

    fn leds(&self) -> usize {
        self.config.leds as usize
    }

    fn lit(&self) -> bool {
        self.running.is_some() || self.trigger_high || self.levels.iter().any(|&l| l > 0)
    }

    fn handle(&mut self, msg: HostMsg, now: u64, out: &mut impl Outbox) {
        self.last_rx_us = now;
        let of = msg.seq;
        if let Command::Hello { version } = msg.cmd {
            return self.hello(of, version, now, out);
        }
        if let Some(last) = self.session.last_seq {
            let ahead = of.wrapping_sub(last) as i16;
            if ahead == 0 {
                // A retry: the host missed our answer. Say it again, do not act again.
                if let Some(answer) = self.session.last_answer {
                    self.emit(answer, out);
                }
                return;
            }
            if ahead < 0 {
                let reason = Nack::StaleSeq;
                return self.emit(Event::Nack { of, reason }, out);
            }
        }
        let result = if self.session.compatible {
            self.execute(msg.cmd, now, out)
        } else {
            Err(Nack::Incompatible)
        };
        let answer = match result {
            Ok(()) => Event::Ack { of },
            Err(reason) => Event::Nack { of, reason },
        };
        self.session.last_seq = Some(of);
        self.session.last_answer = Some(answer);
        self.emit(answer, out);
        if result.is_ok() && msg.cmd == Command::Start {
            self.start_sequence(now, out);
        }
    }

    fn hello(&mut self, of: u16, version: Version, now: u64, out: &mut impl Outbox) {
        self.last_rx_us = now;
        let answer = Event::Hello {
            of,
            info: self.info(),
        };
        self.session = Session {
            last_seq: Some(of),
            last_answer: Some(answer),
            compatible: PROTOCOL.compatible_with(version),
        };
        self.emit(answer, out);
    }

    fn execute(&mut self, cmd: Command, now: u64, out: &mut impl Outbox) -> Result<(), Nack> {
        let busy = if self.running.is_some() {
            Err(Nack::Busy)
        } else {
            Ok(())
        };
        match cmd {
            Command::Hello { .. } | Command::Ping => Ok(()),
            Command::SetLed { led, level } => {
                let i = led.index();
                if i >= self.leds() {
                    return Err(Nack::BadLed { led });
                }
                busy?;
                let limits = &self.config.limits[i];
                if level > 0 && !self.thermal.is_on(i) && !self.thermal.may_light(i, limits) {
                    return Err(Nack::Thermal { led });
                }
                self.set_led(i, level, now);
                Ok(())
            }
            Command::AllOff | Command::Abort => {
                self.all_off(now, Outcome::Aborted, out);
                Ok(())
            }
            Command::LoadBegin { steps } => {
                busy?;
                self.loaded.begin(steps)
            }
            Command::LoadStep { index, step } => {
                busy?;
                let leds = self.leds();
                self.loaded.push(index, step, leds)
            }
            Command::Start => {
                busy?;
                let steps = self.loaded.complete().ok_or(Nack::NotLoaded)?;
                for led in Led::first(self.leds()) {
                    let limits = &self.config.limits[led.index()];
                    if !self.thermal.admits(led.index(), limits, steps, now) {
                        return Err(Nack::Thermal { led });
                    }
                }
                Ok(())
            }
            Command::SetWatchdog { timeout_ms } => {
                if !(MIN_WATCHDOG_MS..=MAX_WATCHDOG_MS).contains(&timeout_ms) {
                    return Err(Nack::BadWatchdog);
                }
                self.watchdog_us = timeout_ms as u64 * 1000;
                Ok(())
            }
        }
    }

    /// Brings every clock-driven part of the state up to `now`.
    fn advance(&mut self, now: u64, out: &mut impl Outbox) {
        self.thermal.advance(now, &self.config.limits);
        let input = self.board.trigger_input();
        if input != self.input {
            self.input = input;
            self.emit(
                Event::TriggerInput {
                    high: input,
                    at_us: now,
                },
                out,
            );
        }
        if self.lit() && now.saturating_sub(self.last_rx_us) >= self.watchdog_us {
            self.all_off(now, Outcome::Fault(Fault::Watchdog), out);
            let fault = Fault::Watchdog;
            self.emit(Event::Fault { fault, at_us: now }, out);
        }
        self.step_sequence(now, out);
        while let Some(fault) = self
            .thermal
            .violation(now, &self.config.limits, self.leds())
        {
            if self.running.is_some() {
                self.all_off(now, Outcome::Fault(fault), out);
            } else if let Fault::OnTime { led } | Fault::Duty { led } = fault {
                self.set_led(led.index(), 0, now);
            }
            self.emit(Event::Fault { fault, at_us: now }, out);
        }
    }

    fn start_sequence(&mut self, now: u64, out: &mut impl Outbox) {
        let Some(first) = self.loaded.get(0).copied() else {
            return;
        };
        self.running = Some(Running {
            index: 0,
            phase: Phase::Settle,
            started_at: now,
            exposure_at: now,
            trigger_off_at: None,
        });
        self.apply(&first.levels, now);
        self.emit(
            Event::StepStarted {
                index: 0,
                at_us: now,
            },
            out,
        );
        self.step_sequence(now, out);
    }

    fn step_sequence(&mut self, now: u64, out: &mut impl Outbox) {
        while let Some(mut run) = self.running {
            let Some(step) = self.loaded.get(run.index).copied() else {
                self.running = None;
                return;
            };
            if let Some(off) = run.trigger_off_at
                && now >= off
            {
                self.set_trigger(false);
                run.trigger_off_at = None;
                self.running = Some(run);
                continue;
            }
            match run.phase {
                Phase::Settle => {
                    if now < run.started_at + step.settle_us as u64 {
                        return;
                    }
                    run.phase = Phase::Exposure;
                    run.exposure_at = now;
                    if step.trigger_us > 0 {
                        run.trigger_off_at = Some(now + step.trigger_us as u64);
                        self.set_trigger(true);
                        let pulse = Pulse {
                            step: run.index,
                            at_us: now,
                            width_us: step.trigger_us,
                            exposure_us: step.exposure_us,
                            levels: self.levels,
                        };
                        self.board.pulse_started(&pulse);
                    }
                    self.running = Some(run);
                }
                Phase::Exposure => {
                    if now < run.exposure_at + step.exposure_us as u64 {
                        return;
                    }
                    if run.trigger_off_at.take().is_some() {
                        self.set_trigger(false);
                    }
                    let finished = Event::StepFinished {
                        index: run.index,
                        exposure_at_us: run.exposure_at,
                        at_us: now,
                    };
                    let next = run.index + 1;
                    match self.loaded.get(next).copied() {
                        Some(step) => {
                            self.running = Some(Running {
                                index: next,
                                phase: Phase::Settle,
                                started_at: now,
                                exposure_at: now,
                                trigger_off_at: None,
                            });
                            self.apply(&step.levels, now);
                            self.emit(finished, out);
                            self.emit(
                                Event::StepStarted {
                                    index: next,
                                    at_us: now,
                                },
                                out,
                            );
                        }
                        None => {
                            self.running = None;
                            self.apply(&[0; MAX_LEDS], now);
                            self.emit(finished, out);
                            let outcome = Outcome::Completed;
                            self.emit(
                                Event::SequenceDone {
                                    steps: next,
                                    at_us: now,
                                    outcome,
                                },
                                out,
                            );
                        }
                    }
                }
            }
        }
    }

    /// Everything off; a running sequence ends with `outcome`.
    fn all_off(&mut self, now: u64, outcome: Outcome, out: &mut impl Outbox) {
        self.apply(&[0; MAX_LEDS], now);
        self.set_trigger(false);
        if let Some(run) = self.running.take() {
            let steps = run.index;
            self.emit(
                Event::SequenceDone {
                    steps,
                    at_us: now,
                    outcome,
                },
                out,
            );
        }
    }

    fn apply(&mut self, levels: &[u16; MAX_LEDS], now: u64) {
        for (led, &level) in levels.iter().enumerate().take(self.leds()) {
            if self.levels[led] != level {
                self.set_led(led, level, now);
            }
        }
    }

    fn set_led(&mut self, led: usize, level: u16, now: u64) {
        self.levels[led] = level;
        self.board.set_level(led, level);
        self.thermal.switched(led, level > 0, now);
    }

    fn set_trigger(&mut self, high: bool) {
        self.trigger_high = high;
        self.board.set_trigger(high);
    }

    fn emit(&mut self, event: Event, out: &mut impl Outbox) {
        let msg = DeviceMsg {
            seq: self.seq_out,
            event,
        };
        self.seq_out = self.seq_out.wrapping_add(1);
        let mut buf = [0u8; MAX_FRAME];
        if let Ok(bytes) = frame::encode(&msg, &mut buf) {
            out.send(bytes);
        }
    }
}
