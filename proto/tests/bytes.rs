//! The wire format pinned byte for byte (postcard's `tests/loopback.rs` style): a change
//! of encoding shows up here as a diff, and must be matched by `proto/README.md` and a
//! protocol version bump. Each test also decodes the bytes back.

mod common;

use common::*;
use rig_proto::*;

#[track_caller]
fn host(msg: HostMsg, body: &[u8]) {
    assert_eq!(postcard::to_allocvec(&msg).unwrap(), body, "{msg:?}");
    assert_eq!(frame::parse::<HostMsg>(body), Ok(msg));
    assert_eq!(decode_all::<HostMsg>(&framed(&msg)), vec![Ok(msg)]);
}

#[track_caller]
fn device(msg: DeviceMsg, body: &[u8]) {
    assert_eq!(postcard::to_allocvec(&msg).unwrap(), body, "{msg:?}");
    assert_eq!(frame::parse::<DeviceMsg>(body), Ok(msg));
    assert_eq!(decode_all::<DeviceMsg>(&framed(&msg)), vec![Ok(msg)]);
}

fn cmd(seq: u16, cmd: Command) -> HostMsg {
    HostMsg { seq, cmd }
}

fn ev(seq: u16, event: Event) -> DeviceMsg {
    DeviceMsg { seq, event }
}

#[test]
fn crc_is_crc32c() {
    // The catalogue's check value of CRC-32C (iSCSI).
    assert_eq!(frame::CRC.checksum(b"123456789"), 0xE306_9283);
}

#[test]
fn whole_frames() {
    // body 08 07, CRC-32C b8bfd081 little-endian, COBS code 07, delimiters.
    assert_eq!(
        framed(&cmd(8, Command::Ping)),
        [0x00, 0x07, 0x08, 0x07, 0x81, 0xd0, 0xbf, 0xb8, 0x00]
    );
    assert_eq!(
        framed(&ev(2, Event::Ack { of: 2 })),
        [0x00, 0x08, 0x02, 0x01, 0x02, 0xf7, 0x19, 0x92, 0xdd, 0x00]
    );
    // A zero in the body: AllOff with seq 0 is 00 02; COBS turns the zero into a code.
    let f = framed(&cmd(0, Command::AllOff));
    assert_eq!(&f[..4], [0x00, 0x01, 0x06, 0x02]);
    assert_eq!(f.len(), 9);
    assert_eq!(f.iter().filter(|&&b| b == 0).count(), 2);
}

#[test]
fn host_commands() {
    host(
        cmd(1, Command::Hello { version: PROTOCOL }),
        &[0x01, 0x00, 0x01, 0x00],
    );
    host(
        cmd(
            2,
            Command::SetLed {
                led: rig_proto::Led::new(5),
                level: 65535,
            },
        ),
        &[0x02, 0x01, 0x05, 0xff, 0xff, 0x03],
    );
    host(cmd(300, Command::AllOff), &[0xac, 0x02, 0x02]);
    host(
        cmd(4, Command::LoadBegin { steps: 16 }),
        &[0x04, 0x03, 0x10],
    );
    host(
        cmd(
            5,
            Command::LoadStep {
                index: 3,
                step: Step::single(rig_proto::Led::new(3), 40000, 2000, 10000, 500),
            },
        ),
        &[
            0x05, 0x04, 0x03, // seq, LoadStep, index
            0x00, 0x00, 0x00, 0xc0, 0xb8, 0x02, // levels[0..4]: 0, 0, 0, 40000
            0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
            0x00, // levels[4..16]
            0xd0, 0x0f, // settle 2000
            0x90, 0x4e, // exposure 10000
            0xf4, 0x03, // trigger 500
        ],
    );
    host(cmd(6, Command::Start), &[0x06, 0x05]);
    host(cmd(7, Command::Abort), &[0x07, 0x06]);
    host(cmd(8, Command::Ping), &[0x08, 0x07]);
    host(
        cmd(9, Command::SetWatchdog { timeout_ms: 500 }),
        &[0x09, 0x08, 0xf4, 0x03],
    );
}

#[test]
fn controller_events() {
    let lim = LedLimits {
        max_on_us: 2_000_000,
        max_duty_permille: 500,
    };
    let info = ControllerInfo {
        version: PROTOCOL,
        firmware: FirmwareVersion {
            major: 0,
            minor: 1,
            patch: 0,
        },
        board: board::RP2040_PICO,
        leds: 16,
        max_steps: 64,
        watchdog_ms: 1000,
        limits: [lim; MAX_LEDS],
    };
    let mut hello = vec![
        0x01, 0x00, 0x01, // seq, Hello, of
        0x01, 0x00, // protocol 1.0
        0x00, 0x01, 0x00, // firmware 0.1.0
        0x01, 0x10, 0x40, // board, leds, max_steps
        0xe8, 0x07, // watchdog 1000 ms
    ];
    for _ in 0..MAX_LEDS {
        hello.extend([0x80, 0x89, 0x7a, 0xf4, 0x03]); // 2_000_000 us, 500 permille
    }
    device(ev(1, Event::Hello { of: 1, info }), &hello);
    device(ev(2, Event::Ack { of: 2 }), &[0x02, 0x01, 0x02]);
    device(
        ev(
            3,
            Event::Nack {
                of: 4,
                reason: Nack::OutOfOrder { expected: 2 },
            },
        ),
        &[0x03, 0x02, 0x04, 0x05, 0x02],
    );
    device(
        ev(
            4,
            Event::StepStarted {
                index: 0,
                at_us: 1_000_000,
            },
        ),
        &[0x04, 0x03, 0x00, 0xc0, 0x84, 0x3d],
    );
    device(
        ev(
            5,
            Event::StepFinished {
                index: 0,
                exposure_at_us: 1_002_000,
                at_us: 1_012_000,
            },
        ),
        &[0x05, 0x04, 0x00, 0x90, 0x94, 0x3d, 0xa0, 0xe2, 0x3d],
    );
    device(
        ev(
            6,
            Event::SequenceDone {
                steps: 16,
                at_us: 1_192_000,
                outcome: Outcome::Completed,
            },
        ),
        &[0x06, 0x05, 0x10, 0xc0, 0xe0, 0x48, 0x00],
    );
    device(
        ev(
            7,
            Event::SequenceDone {
                steps: 2,
                at_us: 1,
                outcome: Outcome::Fault(Fault::Watchdog),
            },
        ),
        &[0x07, 0x05, 0x02, 0x01, 0x02, 0x00],
    );
    device(
        ev(
            8,
            Event::TriggerInput {
                high: true,
                at_us: 5,
            },
        ),
        &[0x08, 0x06, 0x01, 0x05],
    );
    device(
        ev(
            9,
            Event::Fault {
                fault: Fault::OnTime {
                    led: rig_proto::Led::new(3),
                },
                at_us: 7,
            },
        ),
        &[0x09, 0x07, 0x01, 0x03, 0x07],
    );
}

#[test]
fn nack_reasons_and_faults_by_index() {
    let reasons = [
        (Nack::StaleSeq, &[0x00][..]),
        (Nack::Incompatible, &[0x01]),
        (
            Nack::BadLed {
                led: rig_proto::Led::new(16),
            },
            &[0x02, 0x10],
        ),
        (Nack::Busy, &[0x03]),
        (Nack::BadLength, &[0x04]),
        (Nack::OutOfOrder { expected: 0 }, &[0x05, 0x00]),
        (Nack::BadStep, &[0x06]),
        (Nack::NotLoaded, &[0x07]),
        (
            Nack::Thermal {
                led: rig_proto::Led::new(1),
            },
            &[0x08, 0x01],
        ),
        (Nack::BadWatchdog, &[0x09]),
    ];
    for (reason, tail) in reasons {
        let mut body = vec![0x00, 0x02, 0x00];
        body.extend(tail);
        device(ev(0, Event::Nack { of: 0, reason }), &body);
    }
    let faults = [
        (Fault::Watchdog, &[0x00][..]),
        (
            Fault::OnTime {
                led: rig_proto::Led::new(2),
            },
            &[0x01, 0x02],
        ),
        (
            Fault::Duty {
                led: rig_proto::Led::new(2),
            },
            &[0x02, 0x02],
        ),
        (Fault::BadFrame, &[0x03]),
        (Fault::Overcurrent, &[0x04]),
    ];
    for (fault, tail) in faults {
        let mut body = vec![0x00, 0x07];
        body.extend(tail);
        body.push(0x00);
        device(ev(0, Event::Fault { fault, at_us: 0 }), &body);
    }
}

#[test]
fn versions_can_be_read_from_any_hello() {
    // A hello from a future protocol 7.3 with fields this build does not know.
    let body = [0x05, 0x00, 0x07, 0x03, 0xde, 0xad];
    assert_eq!(
        version::peek_host_hello(&body),
        Some((5, Version { major: 7, minor: 3 }))
    );
    assert_eq!(frame::parse::<HostMsg>(&body), Err(FrameError::Message));
    let body = [0x05, 0x00, 0x04, 0x07, 0x03, 0xff, 0xff, 0xff];
    assert_eq!(
        version::peek_controller_hello(&body),
        Some((4, Version { major: 7, minor: 3 }))
    );
    // Not hellos.
    assert_eq!(version::peek_host_hello(&[0x05, 0x07]), None);
    assert_eq!(version::peek_controller_hello(&[0x05, 0x01, 0x02]), None);
}

#[test]
fn version_check_names_both_versions() {
    let theirs = Version { major: 2, minor: 1 };
    let err = version::check(PROTOCOL, theirs).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("controller speaks 2.1") && text.contains("host speaks 1.0"),
        "{text}"
    );
    assert_eq!(
        version::check(PROTOCOL, Version { major: 1, minor: 9 }),
        Ok(())
    );
}
