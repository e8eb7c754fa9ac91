//! The handshake against things that are not our controller: silence, garbage, and a
//! controller from an incompatible protocol version.

use std::io::{Read, Write};
use std::time::Duration;

use rig_proto::{DeviceMsg, HostMsg, frame};
use rigd::hw::leds::LedError;
use rigd::hw::leds::port::PortSpec;
use rigd::hw::leds::serial::{SerialLeds, SerialOptions};
use serialport::{SerialPort, TTYPort};

/// A pty whose far end runs `answer` on every chunk the host sends; returns the path and
/// the thread's stop flag.
fn fake_device(
    answer: impl Fn(&[u8]) -> Vec<u8> + Send + 'static,
) -> (String, std::sync::Arc<std::sync::atomic::AtomicBool>) {
    let (mut master, slave) = TTYPort::pair().unwrap();
    let path = slave.name().unwrap();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = stop.clone();
    std::thread::spawn(move || {
        let _slave = slave;
        master.set_timeout(Duration::from_millis(10)).unwrap();
        let mut buf = [0u8; 256];
        while !flag.load(std::sync::atomic::Ordering::SeqCst) {
            if let Ok(n) = master.read(&mut buf)
                && n > 0
            {
                let reply = answer(&buf[..n]);
                let _ = master.write_all(&reply);
            }
        }
    });
    (path, stop)
}

fn quick() -> SerialOptions {
    SerialOptions {
        hello_timeout: Duration::from_millis(100),
        retries: 1,
        ..SerialOptions::default()
    }
}

#[tokio::test]
async fn a_silent_or_babbling_device_is_the_wrong_device() {
    let (path, stop) = fake_device(|_| b"AT\r\nOK\r\n".to_vec());
    let err = match SerialLeds::open(PortSpec::Path(path.clone().into()), quick()).await {
        Err(e) => e,
        Ok(_) => panic!("opened a modem as a controller"),
    };
    assert!(
        matches!(err, LedError::WrongDevice { bytes, .. } if bytes > 0),
        "{err}"
    );
    assert!(
        err.to_string().contains("is not a rig LED controller"),
        "{err}"
    );
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
}

#[tokio::test]
async fn an_incompatible_controller_is_refused_naming_both_versions() {
    // Answers any hello as a protocol 2.7 controller whose info this build cannot parse.
    let (path, stop) = fake_device(|bytes| {
        let mut dec: rig_proto::Decoder = rig_proto::Decoder::new();
        let mut reply = Vec::new();
        for &b in bytes {
            if let Some(Ok(msg)) = dec.push_msg::<HostMsg>(b) {
                let mut body = postcard_head(msg.seq);
                body.extend([0xde, 0xad, 0xbe, 0xef]);
                reply.extend(raw_frame(&body));
            }
        }
        reply
    });
    let err = match SerialLeds::open(PortSpec::Path(path.into()), quick()).await {
        Err(e) => e,
        Ok(_) => panic!("accepted an incompatible controller"),
    };
    let text = err.to_string();
    assert!(matches!(err, LedError::Version(_)), "{text}");
    assert!(
        text.contains("controller speaks 2.7") && text.contains("host speaks 1.0"),
        "{text}"
    );
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
}

/// `seq 0, Hello, of, 2, 7` as postcard bytes (varints below 128 are one byte).
fn postcard_head(of: u16) -> Vec<u8> {
    assert!(of < 128);
    vec![0x00, 0x00, of as u8, 0x02, 0x07]
}

/// Frames a raw body by hand (CRC-32C + COBS + delimiters), as a future controller would.
fn raw_frame(body: &[u8]) -> Vec<u8> {
    let mut payload = body.to_vec();
    payload.extend(frame::CRC.checksum(body).to_le_bytes());
    let mut out = vec![0u8];
    let mut block = Vec::new();
    for &b in &payload {
        if b == 0 {
            out.push(block.len() as u8 + 1);
            out.append(&mut block);
        } else {
            block.push(b);
        }
    }
    out.push(block.len() as u8 + 1);
    out.append(&mut block);
    out.push(0);
    // Sanity: our own decoder reads it back as a controller hello head.
    let mut dec: rig_proto::Decoder = rig_proto::Decoder::new();
    let mut ok = false;
    for &b in &out {
        if let Some(Ok(body)) = dec.push(b) {
            ok = rig_proto::version::peek_controller_hello(body).is_some();
            assert!(frame::parse::<DeviceMsg>(body).is_err());
        }
    }
    assert!(ok);
    out
}

/// Acknowledges every command, a hello too: out of protocol.
fn ack_everything(bytes: &[u8]) -> Vec<u8> {
    let mut dec: rig_proto::Decoder = rig_proto::Decoder::new();
    let mut reply = Vec::new();
    for &b in bytes {
        if let Some(Ok(msg)) = dec.push_msg::<HostMsg>(b) {
            let mut buf = [0u8; rig_proto::frame::MAX_FRAME];
            let ack = DeviceMsg {
                seq: msg.seq,
                event: rig_proto::Event::Ack { of: msg.seq },
            };
            reply.extend_from_slice(frame::encode(&ack, &mut buf).unwrap());
        }
    }
    reply
}

#[tokio::test]
async fn a_device_that_acks_a_hello_is_a_protocol_error_not_a_panic() {
    let (path, stop) = fake_device(ack_everything);
    let err = match SerialLeds::open(PortSpec::Path(path.into()), quick()).await {
        Err(e) => e,
        Ok(_) => panic!("accepted an ack as a hello"),
    };
    assert!(matches!(err, LedError::Protocol(_)), "{err}");
    assert!(err.to_string().contains("hello answered by Ack"), "{err}");
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
}
