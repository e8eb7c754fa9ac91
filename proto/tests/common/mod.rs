//! Sample messages and proptest strategies shared by the tests.
#![allow(dead_code)]

use proptest::prelude::*;
use rig_proto::*;

pub fn step() -> impl Strategy<Value = Step> {
    (
        prop::array::uniform16(any::<u16>()),
        any::<u32>(),
        any::<u32>(),
        any::<u32>(),
    )
        .prop_map(|(levels, settle_us, exposure_us, trigger_us)| Step {
            levels,
            settle_us,
            exposure_us,
            trigger_us,
        })
}

pub fn version() -> impl Strategy<Value = Version> {
    (any::<u8>(), any::<u8>()).prop_map(|(major, minor)| Version { major, minor })
}

pub fn command() -> impl Strategy<Value = Command> {
    prop_oneof![
        version().prop_map(|version| Command::Hello { version }),
        (any::<u8>(), any::<u16>()).prop_map(|(led, level)| Command::SetLed {
            led: led.into(),
            level
        }),
        Just(Command::AllOff),
        any::<u8>().prop_map(|steps| Command::LoadBegin { steps }),
        (any::<u8>(), step()).prop_map(|(index, step)| Command::LoadStep { index, step }),
        Just(Command::Start),
        Just(Command::Abort),
        Just(Command::Ping),
        any::<u32>().prop_map(|timeout_ms| Command::SetWatchdog { timeout_ms }),
    ]
}

pub fn host_msg() -> impl Strategy<Value = HostMsg> {
    (any::<u16>(), command()).prop_map(|(seq, cmd)| HostMsg { seq, cmd })
}

pub fn fault() -> impl Strategy<Value = Fault> {
    prop_oneof![
        Just(Fault::Watchdog),
        any::<u8>().prop_map(|led| Fault::OnTime { led: led.into() }),
        any::<u8>().prop_map(|led| Fault::Duty { led: led.into() }),
        Just(Fault::BadFrame),
        Just(Fault::Overcurrent),
    ]
}

pub fn nack() -> impl Strategy<Value = Nack> {
    prop_oneof![
        Just(Nack::StaleSeq),
        Just(Nack::Incompatible),
        any::<u8>().prop_map(|led| Nack::BadLed { led: led.into() }),
        Just(Nack::Busy),
        Just(Nack::BadLength),
        any::<u8>().prop_map(|expected| Nack::OutOfOrder { expected }),
        Just(Nack::BadStep),
        Just(Nack::NotLoaded),
        any::<u8>().prop_map(|led| Nack::Thermal { led: led.into() }),
        Just(Nack::BadWatchdog),
    ]
}

pub fn info() -> impl Strategy<Value = ControllerInfo> {
    (
        version(),
        any::<(u8, u8, u8)>(),
        any::<(u8, u8, u8)>(),
        any::<u32>(),
        prop::array::uniform16((any::<u32>(), any::<u16>())),
    )
        .prop_map(
            |(version, (major, minor, patch), (board, leds, max_steps), watchdog_ms, l)| {
                ControllerInfo {
                    version,
                    firmware: FirmwareVersion {
                        major,
                        minor,
                        patch,
                    },
                    board,
                    leds,
                    max_steps,
                    watchdog_ms,
                    limits: l.map(|(max_on_us, max_duty_permille)| LedLimits {
                        max_on_us,
                        max_duty_permille,
                    }),
                }
            },
        )
}

pub fn event() -> impl Strategy<Value = Event> {
    prop_oneof![
        (any::<u16>(), info()).prop_map(|(of, info)| Event::Hello { of, info }),
        any::<u16>().prop_map(|of| Event::Ack { of }),
        (any::<u16>(), nack()).prop_map(|(of, reason)| Event::Nack { of, reason }),
        (any::<u8>(), any::<u64>()).prop_map(|(index, at_us)| Event::StepStarted { index, at_us }),
        (any::<u8>(), any::<u64>(), any::<u64>()).prop_map(|(index, exposure_at_us, at_us)| {
            Event::StepFinished {
                index,
                exposure_at_us,
                at_us,
            }
        }),
        (
            any::<u8>(),
            any::<u64>(),
            prop_oneof![
                Just(Outcome::Completed),
                Just(Outcome::Aborted),
                fault().prop_map(Outcome::Fault)
            ]
        )
            .prop_map(|(steps, at_us, outcome)| Event::SequenceDone {
                steps,
                at_us,
                outcome
            }),
        (any::<bool>(), any::<u64>()).prop_map(|(high, at_us)| Event::TriggerInput { high, at_us }),
        (fault(), any::<u64>()).prop_map(|(fault, at_us)| Event::Fault { fault, at_us }),
    ]
}

pub fn device_msg() -> impl Strategy<Value = DeviceMsg> {
    (any::<u16>(), event()).prop_map(|(seq, event)| DeviceMsg { seq, event })
}

/// Encodes a message as one frame.
pub fn framed<T: serde::Serialize>(msg: &T) -> Vec<u8> {
    let mut out = [0u8; frame::MAX_FRAME];
    frame::encode(msg, &mut out).expect("encodes").to_vec()
}

/// Runs `bytes` through a fresh decoder and collects what comes out.
pub fn decode_all<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Vec<Result<T, FrameError>> {
    let mut dec: Decoder = Decoder::new();
    bytes.iter().filter_map(|&b| dec.push_msg::<T>(b)).collect()
}
