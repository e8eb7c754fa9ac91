//! A fake board, a fake clock and a host that speaks frames, for the firmware tests.
#![allow(dead_code)]

use rig_firmware::rig_proto::{
    self, Command, DeviceMsg, Event, HostMsg, LedLimits, MAX_LEDS, Step, frame,
};
use rig_firmware::{Config, Controller, LedOutputs, Pulse, TriggerInput, TriggerOutput};

/// What the board saw, with the fake clock's time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Change {
    Led { at: u64, led: usize, level: u16 },
    Trigger { at: u64, high: bool },
}

#[derive(Default)]
pub struct FakeBoard {
    pub now: u64,
    pub log: Vec<Change>,
    pub pulses: Vec<Pulse>,
    pub input: bool,
}

impl LedOutputs for FakeBoard {
    fn set_level(&mut self, led: usize, level: u16) {
        self.log.push(Change::Led {
            at: self.now,
            led,
            level,
        });
    }
}
impl TriggerOutput for FakeBoard {
    fn set_trigger(&mut self, high: bool) {
        self.log.push(Change::Trigger { at: self.now, high });
    }
    fn pulse_started(&mut self, pulse: &Pulse) {
        self.pulses.push(*pulse);
    }
}
impl TriggerInput for FakeBoard {
    fn trigger_input(&mut self) -> bool {
        self.input
    }
}

/// A controller on a fake board with a fake clock, driven like a host would.
pub struct Rig {
    pub ctl: Controller<FakeBoard>,
    pub now: u64,
    pub seq: u16,
    pub received: Vec<DeviceMsg>,
    decoder: rig_proto::Decoder,
}

pub const T0: u64 = 1_000_000;

impl Rig {
    pub fn new() -> Rig {
        Rig::with_config(Config::new(rig_proto::board::UNKNOWN, 16))
    }

    pub fn with_limits(limits: LedLimits, window_us: u64) -> Rig {
        let mut config = Config::new(rig_proto::board::UNKNOWN, 16);
        config.limits = [limits; MAX_LEDS];
        config.duty_window_us = window_us;
        Rig::with_config(config)
    }

    pub fn with_config(config: Config) -> Rig {
        let board = FakeBoard {
            now: T0,
            ..FakeBoard::default()
        };
        let mut rig = Rig {
            ctl: Controller::new(board, config, T0),
            now: T0,
            seq: 0,
            received: Vec::new(),
            decoder: rig_proto::Decoder::new(),
        };
        rig.ctl.board_mut().log.clear();
        rig
    }

    fn sink(decoder: &mut rig_proto::Decoder, received: &mut Vec<DeviceMsg>) -> impl FnMut(&[u8]) {
        move |bytes: &[u8]| {
            for &b in bytes {
                if let Some(r) = decoder.push_msg::<DeviceMsg>(b) {
                    received.push(r.expect("the controller sends valid frames"));
                }
            }
        }
    }

    /// Sends raw bytes at the current time.
    pub fn raw(&mut self, bytes: &[u8]) {
        self.ctl.board_mut().now = self.now;
        let mut sink = Rig::sink(&mut self.decoder, &mut self.received);
        self.ctl.receive(bytes, self.now, &mut sink);
    }

    /// Sends a command with an explicit sequence number.
    pub fn send_seq(&mut self, seq: u16, cmd: Command) {
        let mut buf = [0u8; frame::MAX_FRAME];
        let bytes = frame::encode(&HostMsg { seq, cmd }, &mut buf)
            .unwrap()
            .to_vec();
        self.raw(&bytes);
    }

    /// Sends a command with the next sequence number and returns the events it caused
    /// (its answer first, unless it is a `Start`).
    pub fn send(&mut self, cmd: Command) -> Vec<Event> {
        self.seq = self.seq.wrapping_add(1);
        let from = self.received.len();
        self.send_seq(self.seq, cmd);
        self.received[from..].iter().map(|m| m.event).collect()
    }

    /// Sends a command and expects an Ack for it.
    #[track_caller]
    pub fn ok(&mut self, cmd: Command) {
        let events = self.send(cmd);
        assert_eq!(
            events.first(),
            Some(&Event::Ack { of: self.seq }),
            "{cmd:?}: {events:?}"
        );
    }

    /// Sets the clock to `t` and polls (the board calls poll at least this often).
    pub fn at(&mut self, t: u64) -> Vec<Event> {
        assert!(t >= self.now, "the clock is monotonic");
        self.now = t;
        self.ctl.board_mut().now = t;
        let from = self.received.len();
        {
            let mut sink = Rig::sink(&mut self.decoder, &mut self.received);
            self.ctl.poll(t, &mut sink);
        }
        self.received[from..].iter().map(|m| m.event).collect()
    }

    /// Follows the controller's deadlines until it has none before `until`.
    pub fn run_until(&mut self, until: u64) -> Vec<Event> {
        let mut events = Vec::new();
        while let Some(d) = self.ctl.next_deadline().filter(|&d| d <= until) {
            events.extend(self.at(d.max(self.now)));
        }
        events.extend(self.at(until));
        events
    }

    pub fn load(&mut self, steps: &[Step]) {
        self.ok(Command::LoadBegin {
            steps: steps.len() as u8,
        });
        for (i, &step) in steps.iter().enumerate() {
            self.ok(Command::LoadStep {
                index: i as u8,
                step,
            });
        }
    }

    pub fn lit(&self) -> Vec<usize> {
        (0..MAX_LEDS)
            .filter(|&i| self.ctl.levels()[i] > 0)
            .collect()
    }

    pub fn log(&self) -> &[Change] {
        &self.ctl.board().log
    }
}
