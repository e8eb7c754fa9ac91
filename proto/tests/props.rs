//! Properties of the framing: round trips, garbage, corruption, resynchronisation.

mod common;

use common::*;
use proptest::prelude::*;
use rig_proto::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn host_messages_round_trip(msg in host_msg()) {
        let bytes = framed(&msg);
        prop_assert!(bytes.len() <= frame::MAX_FRAME);
        prop_assert_eq!(decode_all::<HostMsg>(&bytes), vec![Ok(msg)]);
    }

    #[test]
    fn device_messages_round_trip(msg in device_msg()) {
        let bytes = framed(&msg);
        prop_assert!(bytes.len() <= frame::MAX_FRAME);
        prop_assert_eq!(decode_all::<DeviceMsg>(&bytes), vec![Ok(msg)]);
    }

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..2048)) {
        // Both message types and the raw body path must survive anything.
        let _ = decode_all::<HostMsg>(&bytes);
        let _ = decode_all::<DeviceMsg>(&bytes);
        let mut small: Decoder<16> = Decoder::new();
        for &b in &bytes {
            let _ = small.push(b);
        }
    }

    #[test]
    fn every_flipped_bit_is_caught(msg in host_msg(), reply in device_msg(), pick in any::<prop::sample::Index>()) {
        let bytes = framed(&msg);
        let bit = pick.index(bytes.len() * 8);
        let mut bad = bytes.clone();
        bad[bit / 8] ^= 1 << (bit % 8);
        prop_assert!(decode_all::<HostMsg>(&bad).iter().all(|r| r.is_err()), "bit {} of {:02x?}", bit, bytes);
        let bytes = framed(&reply);
        let bit = pick.index(bytes.len() * 8);
        let mut bad = bytes.clone();
        bad[bit / 8] ^= 1 << (bit % 8);
        prop_assert!(decode_all::<DeviceMsg>(&bad).iter().all(|r| r.is_err()), "bit {} of {:02x?}", bit, bytes);
    }

    #[test]
    fn resynchronises_after_garbage(
        garbage in prop::collection::vec(any::<u8>(), 0..600),
        msgs in prop::collection::vec(host_msg(), 1..6),
    ) {
        // Garbage before a stream of frames costs nothing: the leading delimiter of the
        // first frame closes whatever the garbage left open.
        let mut bytes = garbage;
        for m in &msgs {
            bytes.extend(framed(m));
        }
        let good: Vec<HostMsg> = decode_all::<HostMsg>(&bytes).into_iter().filter_map(Result::ok).collect();
        prop_assert!(good.ends_with(&msgs), "{:?} does not end with {:?}", good, msgs);
    }

    #[test]
    fn a_cut_frame_costs_only_itself(a in host_msg(), b in host_msg(), c in host_msg(), cut in any::<prop::sample::Index>()) {
        let fb = framed(&b);
        let cut = 1 + cut.index(fb.len() - 2); // keep b's leading zero, lose its tail
        let mut bytes = framed(&a);
        bytes.extend(&fb[..cut]);
        bytes.extend(framed(&c));
        let out = decode_all::<HostMsg>(&bytes);
        prop_assert_eq!(out.first(), Some(&Ok(a)));
        prop_assert_eq!(out.last(), Some(&Ok(c)));
        prop_assert!(!out.contains(&Ok(b)) || b == a || b == c);
    }
}

/// Exhaustive over every bit of a few fixed frames (the proptest above samples one bit).
#[test]
fn every_bit_of_sample_frames_is_checked() {
    let msgs = [
        HostMsg {
            seq: 0,
            cmd: Command::Ping,
        },
        HostMsg {
            seq: 65535,
            cmd: Command::SetLed {
                led: rig_proto::Led::new(15),
                level: 65535,
            },
        },
        HostMsg {
            seq: 0x1234,
            cmd: Command::LoadStep {
                index: 63,
                step: Step::single(rig_proto::Led::new(0), 1, 0, 1, 0),
            },
        },
    ];
    for msg in msgs {
        let bytes = framed(&msg);
        for bit in 0..bytes.len() * 8 {
            let mut bad = bytes.clone();
            bad[bit / 8] ^= 1 << (bit % 8);
            let out = decode_all::<HostMsg>(&bad);
            assert!(
                out.iter().all(|r| r.is_err()),
                "bit {bit} of {msg:?}: {out:?}"
            );
        }
    }
}

#[test]
fn overlong_frame_is_reported_and_the_next_one_decodes() {
    let mut dec: Decoder<32> = Decoder::new();
    let long = [0x55u8; 100];
    let out: Vec<_> = long
        .iter()
        .filter_map(|&b| dec.push(b).map(|r| r.map(<[u8]>::to_vec)))
        .collect();
    assert!(out.is_empty());
    assert_eq!(
        dec.push(0).map(|r| r.map(<[u8]>::to_vec)),
        Some(Err(FrameError::TooLong))
    );
    let ping = HostMsg {
        seq: 3,
        cmd: Command::Ping,
    };
    let got: Vec<_> = framed(&ping)
        .iter()
        .filter_map(|&b| dec.push_msg::<HostMsg>(b))
        .collect();
    assert_eq!(got, vec![Ok(ping)]);
}

#[test]
fn a_message_of_the_other_direction_is_refused() {
    // A valid frame whose body is a DeviceMsg with trailing bytes for HostMsg parsing.
    let reply = DeviceMsg {
        seq: 1,
        event: Event::StepFinished {
            index: 1,
            exposure_at_us: 2,
            at_us: 3,
        },
    };
    let out = decode_all::<HostMsg>(&framed(&reply));
    assert_eq!(out, vec![Err(FrameError::Message)]);
}

#[test]
fn the_largest_messages_fit() {
    let lim = LedLimits {
        max_on_us: u32::MAX,
        max_duty_permille: u16::MAX,
    };
    let info = ControllerInfo {
        version: Version {
            major: 255,
            minor: 255,
        },
        firmware: FirmwareVersion {
            major: 255,
            minor: 255,
            patch: 255,
        },
        board: 255,
        leds: 255,
        max_steps: 255,
        watchdog_ms: u32::MAX,
        limits: [lim; MAX_LEDS],
    };
    let hello = DeviceMsg {
        seq: u16::MAX,
        event: Event::Hello { of: u16::MAX, info },
    };
    let step = Step {
        levels: [u16::MAX; MAX_LEDS],
        settle_us: u32::MAX,
        exposure_us: u32::MAX,
        trigger_us: u32::MAX,
    };
    let load = HostMsg {
        seq: u16::MAX,
        cmd: Command::LoadStep { index: 255, step },
    };
    assert_eq!(decode_all::<DeviceMsg>(&framed(&hello)), vec![Ok(hello)]);
    assert_eq!(decode_all::<HostMsg>(&framed(&load)), vec![Ok(load)]);
}
