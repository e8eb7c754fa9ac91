//! The simulated controller through its pty, with a small blocking host.

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use rig_proto::{Command, Decoder, DeviceMsg, Event, Fault, HostMsg, PROTOCOL, Step, frame};
use rig_sim::controller::SimController;

struct Host {
    port: Box<dyn serialport::SerialPort>,
    dec: Decoder,
    seq: u16,
    seen: Vec<Event>,
}

impl Host {
    fn open(sim: &SimController) -> Host {
        let port = serialport::new(sim.path().to_string_lossy(), 115_200)
            .timeout(Duration::from_millis(20))
            .open()
            .expect("open the pty");
        Host {
            port,
            dec: Decoder::new(),
            seq: 0,
            seen: Vec::new(),
        }
    }

    fn send(&mut self, cmd: Command) -> u16 {
        self.seq += 1;
        let mut buf = [0u8; frame::MAX_FRAME];
        let bytes = frame::encode(&HostMsg { seq: self.seq, cmd }, &mut buf).unwrap();
        self.port.write_all(bytes).unwrap();
        self.seq
    }

    /// Reads until `want` matches an event or `timeout` passes.
    fn until(&mut self, timeout: Duration, want: impl Fn(&Event) -> bool) -> Option<Event> {
        let end = Instant::now() + timeout;
        let mut buf = [0u8; 256];
        while Instant::now() < end {
            let n = match self.port.read(&mut buf) {
                Ok(n) => n,
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => continue,
                Err(e) => panic!("read: {e}"),
            };
            for &b in &buf[..n] {
                if let Some(Ok(msg)) = self.dec.push_msg::<DeviceMsg>(b) {
                    self.seen.push(msg.event);
                    if want(&msg.event) {
                        return Some(msg.event);
                    }
                }
            }
        }
        None
    }

    fn ok(&mut self, cmd: Command) {
        let seq = self.send(cmd);
        let got = self.until(
            Duration::from_secs(2),
            |e| matches!(e, Event::Ack { of } | Event::Nack { of, .. } if *of == seq),
        );
        assert_eq!(got, Some(Event::Ack { of: seq }), "{cmd:?}");
    }
}

const S: Duration = Duration::from_secs(2);

#[test]
fn hello_set_and_panel() {
    let sim = SimController::spawn().unwrap();
    let mut host = Host::open(&sim);
    let seq = host.send(Command::Hello { version: PROTOCOL });
    let Some(Event::Hello { of, info }) = host.until(S, |e| matches!(e, Event::Hello { .. }))
    else {
        panic!("no hello: {:?}", host.seen)
    };
    assert_eq!(
        (of, info.board, info.leds),
        (seq, rig_proto::board::SIMULATOR, 16)
    );
    host.ok(Command::SetLed {
        led: rig_proto::Led::new(9),
        level: 1234,
    });
    assert_eq!(sim.lit(), vec![9]);
    let panel = sim.panel();
    assert_eq!(panel.levels()[9], 1234);
    host.ok(Command::AllOff);
    assert!(panel.levels().iter().all(|&l| l == 0));
}

#[test]
fn pulses_carry_step_time_and_levels() {
    let sim = SimController::spawn().unwrap();
    let pulses = sim.pulses();
    let mut host = Host::open(&sim);
    host.ok(Command::LoadBegin { steps: 4 });
    for i in 0..4u8 {
        let step = Step::single(
            rig_proto::Led::new(i * 3),
            1000 + i as u16,
            1_000,
            3_000,
            500,
        );
        host.ok(Command::LoadStep { index: i, step });
    }
    host.ok(Command::Start);
    host.until(S, |e| matches!(e, Event::SequenceDone { .. }))
        .expect("sequence done");
    let got: Vec<_> = pulses.try_iter().collect();
    assert_eq!(got.len(), 4);
    let mut last = 0;
    for (i, p) in got.iter().enumerate() {
        assert_eq!(p.step as usize, i);
        assert!(p.at_us > last);
        last = p.at_us;
        let lit: Vec<usize> = (0..16).filter(|&l| p.levels[l] > 0).collect();
        assert_eq!(lit, vec![i * 3]);
        assert_eq!(p.levels[i * 3], 1000 + i as u16);
    }
    assert!(sim.lit().is_empty() && !sim.trigger_high());
}

#[test]
fn trigger_input_edges_reach_the_host() {
    let sim = SimController::spawn().unwrap();
    let mut host = Host::open(&sim);
    host.ok(Command::Ping);
    sim.set_trigger_input(true);
    assert!(
        host.until(S, |e| matches!(e, Event::TriggerInput { high: true, .. }))
            .is_some()
    );
    sim.set_trigger_input(false);
    assert!(
        host.until(S, |e| matches!(e, Event::TriggerInput { high: false, .. }))
            .is_some()
    );
}

#[test]
fn injected_faults() {
    let sim = SimController::spawn().unwrap();
    let mut host = Host::open(&sim);
    host.ok(Command::Ping);
    // A corrupted frame from the host is reported and not executed.
    sim.corrupt_inbound();
    host.send(Command::SetLed {
        led: rig_proto::Led::new(1),
        level: 1,
    });
    assert!(
        host.until(S, |e| matches!(
            e,
            Event::Fault {
                fault: Fault::BadFrame,
                ..
            }
        ))
        .is_some()
    );
    assert!(sim.lit().is_empty());
    // A corrupted answer never decodes: the host sees nothing for it.
    sim.corrupt_outbound();
    let seq = host.send(Command::Ping);
    assert_eq!(
        host.until(Duration::from_millis(300), |e| *e == Event::Ack { of: seq }),
        None
    );
    // Dropped bytes: the answer is lost too.
    sim.drop_outbound(3);
    let seq = host.send(Command::Ping);
    assert_eq!(
        host.until(Duration::from_millis(300), |e| *e == Event::Ack { of: seq }),
        None
    );
    host.ok(Command::Ping);
    // Dropped bytes from the host: the command is lost (or reported bad), never executed.
    sim.drop_inbound(4);
    let seq = host.send(Command::SetLed {
        led: rig_proto::Led::new(2),
        level: 1,
    });
    assert_eq!(
        host.until(Duration::from_millis(300), |e| *e == Event::Ack { of: seq }),
        None
    );
    assert!(sim.lit().is_empty());
}

#[test]
fn on_time_is_the_longest_unbroken_lit_spell() {
    let mut config = rig_sim::controller::Config::new(rig_proto::board::SIMULATOR, 16);
    config.watchdog_ms = 300;
    let sim = SimController::spawn_with(config).unwrap();
    let watch = sim.on_time();
    assert_eq!(watch.longest(), Duration::ZERO);
    let mut host = Host::open(&sim);
    let on = |host: &mut Host, led: u8| {
        host.ok(Command::SetLed {
            led: rig_proto::Led::new(led),
            level: 5,
        })
    };
    on(&mut host, 3);
    std::thread::sleep(Duration::from_millis(60));
    // An LED lit now counts up to now.
    assert!(watch.longest() >= Duration::from_millis(55));
    host.ok(Command::AllOff);
    let short = watch.longest();
    assert!(
        (Duration::from_millis(55)..Duration::from_millis(330)).contains(&short),
        "{short:?}"
    );
    // A host that goes quiet: the LED stays lit until the watchdog, and no longer.
    on(&mut host, 4);
    std::thread::sleep(Duration::from_millis(1000));
    assert!(sim.lit().is_empty(), "the watchdog turned LED 4 off");
    let long = watch.longest();
    assert!(
        (Duration::from_millis(290)..Duration::from_millis(800)).contains(&long),
        "{long:?}"
    );
    // Powering down ends every lit spell.
    on(&mut host, 5);
    drop(sim);
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(watch.longest(), long);
}

#[test]
fn a_stall_lets_the_watchdog_fire() {
    let mut config = rig_sim::controller::Config::new(rig_proto::board::SIMULATOR, 16);
    config.watchdog_ms = 100;
    let sim = SimController::spawn_with(config).unwrap();
    let mut host = Host::open(&sim);
    host.ok(Command::SetLed {
        led: rig_proto::Led::new(0),
        level: 5,
    });
    sim.stall(Duration::from_millis(400));
    let t = Instant::now();
    while t.elapsed() < Duration::from_millis(300) {
        host.send(Command::Ping); // held up in the stalled link
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(sim.lit().is_empty(), "the watchdog turned the LED off");
    // After the stall the queued frames and the fault come through.
    assert!(
        host.until(S, |e| matches!(
            e,
            Event::Fault {
                fault: Fault::Watchdog,
                ..
            }
        ))
        .is_some()
    );
}

#[test]
fn disconnect_and_reconnect() {
    let sim = SimController::spawn().unwrap();
    let mut host = Host::open(&sim);
    host.ok(Command::Ping);
    assert!(sim.tty_path().is_some());
    sim.disconnect();
    assert!(!sim.is_connected() && !sim.path().exists());
    // The host's port is dead.
    let mut buf = [0u8; 8];
    let dead = (0..50).any(|_| match host.port.read(&mut buf) {
        Ok(0) => true,
        Ok(_) => false,
        Err(e) => e.kind() != std::io::ErrorKind::TimedOut,
    });
    assert!(dead, "reads fail after a disconnect");
    sim.reconnect().unwrap();
    assert!(sim.is_connected() && sim.path().exists());
    let mut host = Host::open(&sim);
    host.send(Command::Hello { version: PROTOCOL });
    assert!(
        host.until(S, |e| matches!(e, Event::Hello { .. }))
            .is_some()
    );
}
