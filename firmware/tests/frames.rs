//! Malformed, corrupted, repeated and out-of-order frames; version negotiation.

mod harness;

use harness::{Rig, T0};
use rig_firmware::rig_proto::{
    Command, Event, Fault, HostMsg, Nack, PROTOCOL, Version, board, frame,
};

fn encoded(seq: u16, cmd: Command) -> Vec<u8> {
    let mut buf = [0u8; frame::MAX_FRAME];
    frame::encode(&HostMsg { seq, cmd }, &mut buf)
        .unwrap()
        .to_vec()
}

#[test]
fn hello_reports_the_controller() {
    let mut rig = Rig::new();
    let events = rig.send(Command::Hello { version: PROTOCOL });
    let [Event::Hello { of, info }] = events.as_slice() else {
        panic!("{events:?}")
    };
    assert_eq!(*of, rig.seq);
    assert_eq!(
        (info.version, info.leds, info.max_steps, info.watchdog_ms),
        (PROTOCOL, 16, 64, 1000)
    );
    assert_eq!(info.board, board::UNKNOWN);
    assert_eq!(info.firmware, rig_firmware::FIRMWARE_VERSION);
}

#[test]
fn an_incompatible_host_is_answered_then_refused() {
    let mut rig = Rig::new();
    let newer = Version {
        major: PROTOCOL.major + 1,
        minor: 0,
    };
    // A future hello may carry more fields: only its head is read.
    let body = [0x07, 0x00, newer.major, newer.minor, 0xaa, 0xbb];
    let mut payload = body.to_vec();
    payload.extend(frame::CRC.checksum(&body).to_le_bytes());
    let mut bytes = vec![0u8; 64];
    let n = rig_firmware_cobs(&payload, &mut bytes);
    rig.raw(&bytes[..n]);
    let Some(Event::Hello { of: 7, info }) = rig.received.last().map(|m| m.event) else {
        panic!("{:?}", rig.received)
    };
    assert_eq!(info.version, PROTOCOL);
    rig.seq = 7;
    assert_eq!(
        rig.send(Command::SetLed {
            led: rig_proto::Led::new(0),
            level: 1
        }),
        vec![Event::Nack {
            of: 8,
            reason: Nack::Incompatible
        }]
    );
    assert!(rig.lit().is_empty());
    // A compatible hello opens a usable session.
    rig.send(Command::Hello { version: PROTOCOL });
    rig.ok(Command::SetLed {
        led: rig_proto::Led::new(0),
        level: 1,
    });
}

/// COBS-encodes with delimiters by hand (the tests must not trust the encoder under test).
fn rig_firmware_cobs(data: &[u8], out: &mut [u8]) -> usize {
    out[0] = 0;
    let mut code_at = 1;
    let mut o = 2;
    let mut code = 1u8;
    for &b in data {
        if b == 0 {
            out[code_at] = code;
            code_at = o;
            o += 1;
            code = 1;
        } else {
            out[o] = b;
            o += 1;
            code += 1;
            assert!(code < 0xff, "short test frames only");
        }
    }
    out[code_at] = code;
    out[o] = 0;
    o + 1
}

#[test]
fn garbage_and_corrupted_frames_are_reported_and_change_nothing() {
    let mut rig = Rig::new();
    let mut bad = encoded(
        1,
        Command::SetLed {
            led: rig_proto::Led::new(2),
            level: 500,
        },
    );
    let mid = bad.len() / 2;
    bad[mid] ^= 0x10;
    rig.raw(&bad);
    rig.raw(&[0x00, 0xff, 0xfe, 0x01, 0x00]);
    let faults: Vec<_> = rig.received.iter().map(|m| m.event).collect();
    assert_eq!(
        faults,
        vec![
            Event::Fault {
                fault: Fault::BadFrame,
                at_us: T0
            },
            Event::Fault {
                fault: Fault::BadFrame,
                at_us: T0
            },
        ]
    );
    assert!(rig.lit().is_empty() && rig.log().is_empty());
    // The link recovers at once.
    rig.ok(Command::SetLed {
        led: rig_proto::Led::new(2),
        level: 500,
    });
    assert_eq!(rig.lit(), vec![2]);
}

#[test]
fn a_frame_split_across_reads_and_glued_to_garbage_still_arrives() {
    let mut rig = Rig::new();
    let good = encoded(
        1,
        Command::SetLed {
            led: rig_proto::Led::new(1),
            level: 9,
        },
    );
    let mut stream = vec![0x42, 0x42, 0x42]; // tail of something lost
    stream.extend(&good);
    for chunk in stream.chunks(3) {
        rig.raw(chunk);
    }
    let events: Vec<_> = rig.received.iter().map(|m| m.event).collect();
    assert_eq!(
        events,
        vec![
            Event::Fault {
                fault: Fault::BadFrame,
                at_us: T0
            },
            Event::Ack { of: 1 }
        ]
    );
    assert_eq!(rig.lit(), vec![1]);
}

#[test]
fn a_retry_is_answered_again_but_not_executed_again() {
    let mut rig = Rig::new();
    rig.ok(Command::LoadBegin { steps: 2 });
    let step = rig_firmware::rig_proto::Step::single(rig_proto::Led::new(0), 1, 0, 10, 0);
    rig.ok(Command::LoadStep { index: 0, step });
    // The host missed the Ack and sends the same frame again: same answer, and the step
    // is not loaded twice (a second execution would be out of order).
    let seq = rig.seq;
    rig.send_seq(seq, Command::LoadStep { index: 0, step });
    assert_eq!(rig.received.last().unwrap().event, Event::Ack { of: seq });
    rig.ok(Command::LoadStep { index: 1, step });
    rig.ok(Command::Start);
}

#[test]
fn a_stale_frame_is_refused() {
    let mut rig = Rig::new();
    rig.seq = 100;
    rig.ok(Command::Ping);
    rig.send_seq(
        99,
        Command::SetLed {
            led: rig_proto::Led::new(0),
            level: 1,
        },
    );
    assert_eq!(
        rig.received.last().unwrap().event,
        Event::Nack {
            of: 99,
            reason: Nack::StaleSeq
        }
    );
    assert!(rig.lit().is_empty());
    // A hello starts a session at any number; 65535 -> 0 -> 1 is in order.
    rig.seq = 65533;
    rig.send(Command::Hello { version: PROTOCOL });
    rig.ok(Command::Ping);
    rig.ok(Command::Ping);
    assert_eq!(rig.seq, 0);
    rig.ok(Command::SetLed {
        led: rig_proto::Led::new(0),
        level: 1,
    });
}

#[test]
fn an_led_beyond_the_board_is_refused() {
    let mut config = rig_firmware::Config::new(board::UNKNOWN, 8);
    config.watchdog_ms = 1000;
    let mut rig = Rig::with_config(config);
    assert_eq!(
        rig.send(Command::SetLed {
            led: rig_proto::Led::new(8),
            level: 1
        }),
        vec![Event::Nack {
            of: rig.seq,
            reason: Nack::BadLed {
                led: rig_proto::Led::new(8)
            }
        }]
    );
    rig.ok(Command::LoadBegin { steps: 1 });
    let step = rig_firmware::rig_proto::Step::single(rig_proto::Led::new(12), 1, 0, 10, 0);
    assert_eq!(
        rig.send(Command::LoadStep { index: 0, step }),
        vec![Event::Nack {
            of: rig.seq,
            reason: Nack::BadStep
        }]
    );
}

#[test]
fn controller_frames_are_numbered_without_gaps() {
    let mut rig = Rig::new();
    rig.ok(Command::Ping);
    rig.raw(&[0x01, 0x00]);
    rig.ok(Command::Ping);
    let seqs: Vec<u16> = rig.received.iter().map(|m| m.seq).collect();
    assert_eq!(seqs, vec![0, 1, 2]);
}
