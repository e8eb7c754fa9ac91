//! Sequences against a fake clock: timing, trigger pulses, abort, refusals.

mod harness;

use harness::{Change, Rig, T0};
use rig_firmware::rig_proto::{Command, Event, LedLimits, Nack, Outcome, Step};

const SETTLE: u32 = 1_000;
const EXPOSURE: u32 = 5_000;
const TRIGGER: u32 = 200;
const LEVEL: u16 = 40_000;

fn one_by_one() -> Vec<Step> {
    (0..16)
        .map(|i| Step::single(i.into(), LEVEL, SETTLE, EXPOSURE, TRIGGER))
        .collect()
}

#[test]
fn sixteen_steps_are_timed_by_the_controller() {
    let mut rig = Rig::new();
    rig.load(&one_by_one());
    let start = rig.send(Command::Start);
    assert_eq!(start[0], Event::Ack { of: rig.seq });
    assert_eq!(
        start[1],
        Event::StepStarted {
            index: 0,
            at_us: T0
        }
    );
    let mut events = start[2..].to_vec();
    events.extend(rig.run_until(T0 + 1_000_000));

    let period = (SETTLE + EXPOSURE) as u64;
    let mut expected = Vec::new();
    for i in 0..16u8 {
        let t = T0 + i as u64 * period;
        if i > 0 {
            expected.push(Event::StepStarted { index: i, at_us: t });
        }
        // StepFinished(i) comes right before StepStarted(i + 1), both at the same instant.
        expected.push(Event::StepFinished {
            index: i,
            exposure_at_us: t + SETTLE as u64,
            at_us: t + period,
        });
    }
    expected.push(Event::SequenceDone {
        steps: 16,
        at_us: T0 + 16 * period,
        outcome: Outcome::Completed,
    });
    assert_eq!(events, expected);

    // The board: LED i on at its step's start, off at the next; the trigger pulses
    // TRIGGER us from each exposure's start.
    let mut want = Vec::new();
    for i in 0..16usize {
        let t = T0 + i as u64 * period;
        if i > 0 {
            want.push(Change::Led {
                at: t,
                led: i - 1,
                level: 0,
            });
        }
        want.push(Change::Led {
            at: t,
            led: i,
            level: LEVEL,
        });
        want.push(Change::Trigger {
            at: t + SETTLE as u64,
            high: true,
        });
        want.push(Change::Trigger {
            at: t + (SETTLE + TRIGGER) as u64,
            high: false,
        });
    }
    want.push(Change::Led {
        at: T0 + 16 * period,
        led: 15,
        level: 0,
    });
    assert_eq!(rig.log(), want.as_slice());

    // Each pulse carries its step, time and exactly one lit LED.
    let pulses = &rig.ctl.board().pulses;
    assert_eq!(pulses.len(), 16);
    for (i, p) in pulses.iter().enumerate() {
        assert_eq!(p.step as usize, i);
        assert_eq!(p.at_us, T0 + i as u64 * period + SETTLE as u64);
        assert_eq!((p.width_us, p.exposure_us), (TRIGGER, EXPOSURE));
        let lit: Vec<usize> = (0..16).filter(|&l| p.levels[l] > 0).collect();
        assert_eq!(lit, vec![i]);
    }
    assert!(rig.lit().is_empty() && !rig.ctl.trigger_high());
}

#[test]
fn a_late_poll_lengthens_a_phase_but_never_shortens_it() {
    let mut rig = Rig::new();
    rig.load(&[Step::single(
        rig_proto::Led::new(0),
        LEVEL,
        SETTLE,
        EXPOSURE,
        0,
    )]);
    rig.send(Command::Start);
    // The board wakes 300 us late for the exposure start.
    rig.at(T0 + SETTLE as u64 + 300);
    let events = rig.run_until(T0 + 100_000);
    let Event::StepFinished {
        exposure_at_us,
        at_us,
        ..
    } = events[0]
    else {
        panic!("{events:?}")
    };
    assert_eq!(exposure_at_us, T0 + SETTLE as u64 + 300);
    assert_eq!(at_us - exposure_at_us, EXPOSURE as u64);
}

#[test]
fn abort_mid_sequence_turns_everything_off() {
    let mut rig = Rig::new();
    rig.load(&one_by_one());
    rig.send(Command::Start);
    let period = (SETTLE + EXPOSURE) as u64;
    // Inside step 5's exposure, with the trigger high.
    rig.run_until(T0 + 5 * period + SETTLE as u64 + 50);
    assert_eq!(rig.lit(), vec![5]);
    assert!(rig.ctl.trigger_high());
    let events = rig.send(Command::Abort);
    assert_eq!(
        events,
        vec![
            Event::SequenceDone {
                steps: 5,
                at_us: rig.now,
                outcome: Outcome::Aborted
            },
            Event::Ack { of: rig.seq },
        ]
    );
    assert!(rig.lit().is_empty() && !rig.ctl.trigger_high());
    assert!(rig.ctl.running().is_none());
    assert_eq!(rig.run_until(T0 + 1_000_000), vec![]);
    // The sequence is still loaded and runs again.
    assert_eq!(rig.send(Command::Start)[0], Event::Ack { of: rig.seq });
}

#[test]
fn all_off_also_stops_a_sequence() {
    let mut rig = Rig::new();
    rig.load(&one_by_one());
    rig.send(Command::Start);
    rig.run_until(T0 + 2_500);
    let events = rig.send(Command::AllOff);
    assert!(matches!(
        events[0],
        Event::SequenceDone {
            steps: 0,
            outcome: Outcome::Aborted,
            ..
        }
    ));
    assert!(rig.lit().is_empty());
}

#[test]
fn commands_that_conflict_with_a_running_sequence_are_refused() {
    let mut rig = Rig::new();
    rig.load(&one_by_one());
    rig.send(Command::Start);
    for cmd in [
        Command::SetLed {
            led: rig_proto::Led::new(3),
            level: 1,
        },
        Command::LoadBegin { steps: 2 },
        Command::Start,
    ] {
        assert_eq!(
            rig.send(cmd),
            vec![Event::Nack {
                of: rig.seq,
                reason: Nack::Busy
            }]
        );
    }
    assert_eq!(rig.lit(), vec![0]);
}

#[test]
fn bad_sequences_are_refused() {
    let mut rig = Rig::new();
    assert_eq!(
        rig.send(Command::Start),
        vec![Event::Nack {
            of: rig.seq,
            reason: Nack::NotLoaded
        }]
    );
    for steps in [0, 65] {
        let got = rig.send(Command::LoadBegin { steps });
        assert_eq!(
            got,
            vec![Event::Nack {
                of: rig.seq,
                reason: Nack::BadLength
            }]
        );
    }
    rig.ok(Command::LoadBegin { steps: 3 });
    let bad = [
        Step::single(rig_proto::Led::new(0), 1, 0, 0, 0), // no exposure
        Step::single(rig_proto::Led::new(0), 1, 0, 100, 101), // pulse longer than the exposure
    ];
    for step in bad {
        let got = rig.send(Command::LoadStep { index: 0, step });
        assert_eq!(
            got,
            vec![Event::Nack {
                of: rig.seq,
                reason: Nack::BadStep
            }]
        );
    }
    rig.ok(Command::LoadStep {
        index: 0,
        step: Step::single(rig_proto::Led::new(0), 1, 0, 100, 100),
    });
    // Out of order: 2 before 1.
    let got = rig.send(Command::LoadStep {
        index: 2,
        step: Step::dark(0, 1, 0),
    });
    assert_eq!(
        got,
        vec![Event::Nack {
            of: rig.seq,
            reason: Nack::OutOfOrder { expected: 1 }
        }]
    );
    // Incomplete.
    assert_eq!(
        rig.send(Command::Start),
        vec![Event::Nack {
            of: rig.seq,
            reason: Nack::NotLoaded
        }]
    );
    assert!(rig.lit().is_empty());
}

#[test]
fn a_sequence_past_a_thermal_limit_is_refused_before_it_starts() {
    let limits = LedLimits {
        max_on_us: 100_000,
        max_duty_permille: 1000,
    };
    let mut rig = Rig::with_limits(limits, 10_000_000);
    // LED 2 stays on through three 40 ms steps: 120 ms continuous > 100 ms.
    let steps = [
        Step::single(rig_proto::Led::new(2), 9, 0, 40_000, 0),
        Step::single(rig_proto::Led::new(2), 9, 0, 40_000, 0),
        Step::single(rig_proto::Led::new(2), 9, 0, 40_000, 0),
    ];
    rig.load(&steps);
    assert_eq!(
        rig.send(Command::Start),
        vec![Event::Nack {
            of: rig.seq,
            reason: Nack::Thermal {
                led: rig_proto::Led::new(2)
            }
        }]
    );
    assert!(rig.lit().is_empty() && rig.log().is_empty());
    // With a dark step between, each stretch is 80 ms or less: accepted.
    rig.load(&[steps[0], steps[1], Step::dark(0, 10_000, 0), steps[2]]);
    assert_eq!(rig.send(Command::Start)[0], Event::Ack { of: rig.seq });
}

#[test]
fn trigger_input_edges_are_reported_with_their_time() {
    let mut rig = Rig::new();
    assert_eq!(rig.at(T0 + 10), vec![]);
    rig.ctl.board_mut().input = true;
    assert_eq!(
        rig.at(T0 + 20),
        vec![Event::TriggerInput {
            high: true,
            at_us: T0 + 20
        }]
    );
    assert_eq!(rig.at(T0 + 30), vec![]);
    rig.ctl.board_mut().input = false;
    assert_eq!(
        rig.at(T0 + 40),
        vec![Event::TriggerInput {
            high: false,
            at_us: T0 + 40
        }]
    );
}
