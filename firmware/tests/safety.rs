//! The safety paths against a fake clock: the host watchdog and the thermal limits.

mod harness;

use harness::{Rig, T0};
use rig_firmware::rig_proto::{Command, Event, Fault, LedLimits, Nack, Outcome, Step};

const MS: u64 = 1000;

#[test]
fn the_watchdog_turns_everything_off_when_the_host_goes_quiet() {
    let mut rig = Rig::new(); // 1 s watchdog at power-up
    rig.ok(Command::SetLed {
        led: rig_proto::Led::new(4),
        level: 1000,
    });
    assert_eq!(rig.ctl.next_deadline(), Some(T0 + 1000 * MS));
    assert_eq!(rig.at(T0 + 999 * MS), vec![]);
    assert_eq!(rig.lit(), vec![4]);
    let events = rig.at(T0 + 1000 * MS);
    assert_eq!(
        events,
        vec![Event::Fault {
            fault: Fault::Watchdog,
            at_us: T0 + 1000 * MS
        }]
    );
    assert!(rig.lit().is_empty());
    // Nothing lit: it does not fire again.
    assert_eq!(rig.run_until(T0 + 10_000 * MS), vec![]);
}

#[test]
fn pings_keep_the_watchdog_fed() {
    let mut rig = Rig::new();
    rig.ok(Command::SetWatchdog { timeout_ms: 200 });
    rig.ok(Command::SetLed {
        led: rig_proto::Led::new(0),
        level: 1,
    });
    for k in 1..=20 {
        assert_eq!(rig.at(T0 + k * 150 * MS), vec![]);
        rig.ok(Command::Ping);
    }
    assert_eq!(rig.lit(), vec![0]);
    let quiet = rig.run_until(T0 + 3_500 * MS);
    assert_eq!(
        quiet,
        vec![Event::Fault {
            fault: Fault::Watchdog,
            at_us: T0 + 3_200 * MS
        }]
    );
}

#[test]
fn the_watchdog_ends_a_running_sequence_and_garbage_does_not_feed_it() {
    let mut rig = Rig::new();
    rig.ok(Command::SetWatchdog { timeout_ms: 100 });
    rig.load(&[Step::single(rig_proto::Led::new(1), 5, 0, 1_000_000, 0)]);
    let t = rig.now;
    rig.send(Command::Start);
    rig.at(t + 50 * MS);
    rig.raw(&[0x00, 0x13, 0x37, 0x00]); // not a frame
    let events = rig.run_until(t + 500 * MS);
    assert_eq!(
        events,
        vec![
            Event::SequenceDone {
                steps: 0,
                at_us: t + 100 * MS,
                outcome: Outcome::Fault(Fault::Watchdog)
            },
            Event::Fault {
                fault: Fault::Watchdog,
                at_us: t + 100 * MS
            },
        ]
    );
    assert!(rig.lit().is_empty());
}

#[test]
fn watchdog_timeouts_out_of_range_are_refused() {
    let mut rig = Rig::new();
    for ms in [0, 49, 60_001] {
        let got = rig.send(Command::SetWatchdog { timeout_ms: ms });
        assert_eq!(
            got,
            vec![Event::Nack {
                of: rig.seq,
                reason: Nack::BadWatchdog
            }]
        );
    }
    assert_eq!(rig.ctl.info().watchdog_ms, 1000);
}

#[test]
fn a_led_is_cut_at_its_continuous_on_time() {
    let limits = LedLimits {
        max_on_us: 300_000,
        max_duty_permille: 1000,
    };
    let mut rig = Rig::with_limits(limits, 10_000_000);
    rig.ok(Command::SetLed {
        led: rig_proto::Led::new(7),
        level: 65535,
    });
    rig.ok(Command::SetLed {
        led: rig_proto::Led::new(8),
        level: 1,
    });
    assert_eq!(rig.at(T0 + 200 * MS), vec![]);
    rig.ok(Command::SetLed {
        led: rig_proto::Led::new(8),
        level: 0,
    }); // LED 8 goes dark in time
    rig.ok(Command::Ping);
    let events = rig.run_until(T0 + 400 * MS);
    assert_eq!(
        events,
        vec![Event::Fault {
            fault: Fault::OnTime {
                led: rig_proto::Led::new(7)
            },
            at_us: T0 + 300 * MS
        }]
    );
    assert!(rig.lit().is_empty());
}

#[test]
fn a_thermal_cut_ends_a_sequence() {
    let limits = LedLimits {
        max_on_us: 100_000,
        max_duty_permille: 1000,
    };
    let mut rig = Rig::with_limits(limits, 10_000_000);
    // 95 ms of light as planned: admitted.
    rig.load(&[
        Step::single(rig_proto::Led::new(3), 10, 50_000, 45_000, 0),
        Step::dark(0, 10_000, 0),
    ]);
    assert_eq!(rig.send(Command::Start)[0], Event::Ack { of: rig.seq });
    // The board wakes 10 ms late for the exposure, which is timed from its real start and
    // would end at 105 ms: the on-time limit cuts at 100 ms and ends the sequence.
    rig.at(T0 + 60 * MS);
    let events = rig.run_until(T0 + 200 * MS);
    let cut = Fault::OnTime {
        led: rig_proto::Led::new(3),
    };
    assert_eq!(
        events,
        vec![
            Event::SequenceDone {
                steps: 0,
                at_us: T0 + 100 * MS,
                outcome: Outcome::Fault(cut)
            },
            Event::Fault {
                fault: cut,
                at_us: T0 + 100 * MS
            },
        ]
    );
    assert!(rig.lit().is_empty() && rig.ctl.running().is_none());
}

#[test]
fn a_led_lit_by_hand_counts_its_on_time_when_a_sequence_starts() {
    let limits = LedLimits {
        max_on_us: 300_000,
        max_duty_permille: 1000,
    };
    let mut rig = Rig::with_limits(limits, 10_000_000);
    rig.load(&[Step::single(rig_proto::Led::new(3), 10, 0, 200_000, 0)]);
    rig.ok(Command::SetLed {
        led: rig_proto::Led::new(3),
        level: 10,
    });
    rig.at(T0 + 150 * MS);
    // 150 ms so far + 200 ms planned > 300 ms.
    assert_eq!(
        rig.send(Command::Start),
        vec![Event::Nack {
            of: rig.seq,
            reason: Nack::Thermal {
                led: rig_proto::Led::new(3)
            }
        }]
    );
    assert_eq!(rig.lit(), vec![3]);
    // Dark first, and the same sequence runs through.
    rig.ok(Command::AllOff);
    assert_eq!(rig.send(Command::Start)[0], Event::Ack { of: rig.seq });
    let t = rig.now;
    let events = rig.run_until(t + 300 * MS);
    assert!(
        matches!(
            events.last(),
            Some(Event::SequenceDone {
                outcome: Outcome::Completed,
                ..
            })
        ),
        "{events:?}"
    );
}

#[test]
fn the_duty_limit_cuts_refuses_and_recovers() {
    // 50 % over a 1 s window: from cold a LED may burn 0.5 s; each microsecond dark buys
    // back one microsecond of light.
    let limits = LedLimits {
        max_on_us: 10_000_000,
        max_duty_permille: 500,
    };
    let mut rig = Rig::with_limits(limits, 1_000_000);
    rig.ok(Command::SetWatchdog { timeout_ms: 60_000 });
    rig.ok(Command::SetLed {
        led: rig_proto::Led::new(0),
        level: 100,
    });
    let events = rig.run_until(T0 + 500 * MS);
    assert_eq!(
        events,
        vec![Event::Fault {
            fault: Fault::Duty {
                led: rig_proto::Led::new(0)
            },
            at_us: T0 + 500 * MS
        }]
    );
    assert!(rig.lit().is_empty());
    // Hot: refused.
    assert_eq!(
        rig.send(Command::SetLed {
            led: rig_proto::Led::new(0),
            level: 100
        }),
        vec![Event::Nack {
            of: rig.seq,
            reason: Nack::Thermal {
                led: rig_proto::Led::new(0)
            }
        }]
    );
    // Other LEDs are unaffected.
    rig.ok(Command::SetLed {
        led: rig_proto::Led::new(1),
        level: 100,
    });
    rig.ok(Command::SetLed {
        led: rig_proto::Led::new(1),
        level: 0,
    });
    // 300 ms dark since the cut buy 300 ms of light.
    rig.at(T0 + 800 * MS);
    rig.ok(Command::SetLed {
        led: rig_proto::Led::new(0),
        level: 100,
    });
    let t = rig.now;
    let events = rig.run_until(t + 1_000 * MS);
    assert_eq!(
        events,
        vec![Event::Fault {
            fault: Fault::Duty {
                led: rig_proto::Led::new(0)
            },
            at_us: t + 300 * MS
        }]
    );
}

#[test]
fn a_steady_pattern_at_the_duty_limit_runs_indefinitely() {
    let limits = LedLimits {
        max_on_us: 10_000_000,
        max_duty_permille: 500,
    };
    let mut rig = Rig::with_limits(limits, 1_000_000);
    for k in 0..100u64 {
        rig.ok(Command::SetLed {
            led: rig_proto::Led::new(0),
            level: 1,
        });
        assert_eq!(rig.at(T0 + (2 * k + 1) * 100 * MS), vec![]);
        rig.ok(Command::SetLed {
            led: rig_proto::Led::new(0),
            level: 0,
        });
        assert_eq!(rig.at(T0 + (2 * k + 2) * 100 * MS), vec![]);
    }
}
