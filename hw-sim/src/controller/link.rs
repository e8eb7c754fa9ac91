//! The controller thread: moves bytes between the pty and the firmware core, calls the core
//! at its deadlines on the real monotonic clock, and injects the faults asked for.

use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

use rig_firmware::{Config, Controller, LedOutputs, Outbox, Pulse, TriggerInput, TriggerOutput};
use serialport::{SerialPort, TTYPort};

use super::{LinkRequest, Shared};

/// The longest the thread sleeps between looks at the trigger input and requests.
const MAX_WAIT_US: u64 = 1_000;

/// Outbound bytes kept while the host does not read (a stalled or absent reader).
const MAX_PENDING: usize = 64 * 1024;

/// One pty pair: the controller's end, and a slave descriptor held open so that the host may
/// close and reopen the path without the pty going away.
pub(super) struct Pty {
    master: TTYPort,
    _slave: TTYPort,
    pub(super) tty: PathBuf,
}

impl Pty {
    /// A new pty, with `link` pointing at it.
    pub(super) fn open(link: &Path) -> io::Result<Pty> {
        let (master, slave) = TTYPort::pair().map_err(io::Error::from)?;
        let tty = PathBuf::from(
            slave
                .name()
                .ok_or_else(|| io::Error::other("pty without a name"))?,
        );
        // Replace the symlink atomically, as udev does.
        let tmp = link.with_extension("new");
        let _ = std::fs::remove_file(&tmp);
        std::os::unix::fs::symlink(&tty, &tmp)?;
        std::fs::rename(&tmp, link)?;
        Ok(Pty {
            master,
            _slave: slave,
            tty,
        })
    }
}

/// The core's hardware, as seen by the rest of the simulation.
struct SimBoard {
    shared: Arc<Shared>,
}

impl LedOutputs for SimBoard {
    fn set_level(&mut self, led: usize, level: u16) {
        if let Some(l) = self.shared.levels.lock().expect("levels").get_mut(led) {
            *l = level;
        }
        let now = Instant::now();
        self.shared
            .on_time
            .lock()
            .expect("on time")
            .set(led, level, now);
    }
}

impl TriggerOutput for SimBoard {
    fn set_trigger(&mut self, high: bool) {
        self.shared.trigger_high.store(high, Ordering::SeqCst);
    }

    fn pulse_started(&mut self, pulse: &Pulse) {
        self.shared.pulse(pulse);
    }
}

impl TriggerInput for SimBoard {
    fn trigger_input(&mut self) -> bool {
        self.shared.input_high.load(Ordering::SeqCst)
    }
}

/// Frames from the core, with outbound faults applied, queued for the pty.
struct FrameSink<'a> {
    pending: &'a mut Vec<u8>,
    shared: &'a Shared,
}

impl Outbox for FrameSink<'_> {
    fn send(&mut self, frame: &[u8]) {
        self.shared.frames_out.fetch_add(1, Ordering::SeqCst);
        let mut frame = frame.to_vec();
        {
            let mut faults = self.shared.faults.lock().expect("faults");
            if faults.drop_out > 0 {
                let n = faults.drop_out.min(frame.len());
                faults.drop_out -= n;
                frame.drain(..n);
            }
            if faults.corrupt_out > 0 && frame.len() >= 3 {
                faults.corrupt_out -= 1;
                // The last byte before the delimiter is CRC (COBS leaves non-zero bytes
                // alone); flip a bit without making it zero.
                let i = frame.len() - 2;
                frame[i] ^= if frame[i] == 1 { 2 } else { 1 };
            }
        }
        if self.pending.len() + frame.len() <= MAX_PENDING {
            self.pending.extend(frame);
        }
    }
}

/// Applies inbound faults to bytes just read from the host.
fn inbound_faults(shared: &Shared, bytes: &mut Vec<u8>) {
    let mut faults = shared.faults.lock().expect("faults");
    if faults.drop_in > 0 {
        let n = faults.drop_in.min(bytes.len());
        faults.drop_in -= n;
        bytes.drain(..n);
    }
    if faults.corrupt_in > 0
        && let Some(b) = bytes.iter_mut().find(|b| **b != 0)
    {
        faults.corrupt_in -= 1;
        *b ^= if *b == 1 { 2 } else { 1 };
    }
}

/// Writes what the pty takes now; keeps the rest.
fn flush(master: &mut TTYPort, pending: &mut Vec<u8>) {
    let _ = master.set_timeout(Duration::ZERO);
    while !pending.is_empty() {
        match master.write(pending) {
            Ok(0) | Err(_) => break,
            Ok(n) => {
                pending.drain(..n);
            }
        }
    }
}

/// The thread's body.
pub(super) fn run(
    shared: Arc<Shared>,
    config: Config,
    pty: Pty,
    link: PathBuf,
    requests: Receiver<LinkRequest>,
) {
    let start = Instant::now();
    let now_us = || start.elapsed().as_micros() as u64;
    let board = SimBoard {
        shared: shared.clone(),
    };
    let mut ctl = Controller::new(board, config, now_us());
    let mut pty = Some(pty);
    let mut pending = Vec::new();
    let mut stalled_until: Option<Instant> = None;
    let mut buf = [0u8; 1024];
    while !shared.stop.load(Ordering::SeqCst) {
        while let Ok(request) = requests.try_recv() {
            match request {
                LinkRequest::Disconnect(done) => {
                    pty = None;
                    pending.clear();
                    let _ = std::fs::remove_file(&link);
                    *shared.tty.lock().expect("tty") = None;
                    shared.connected.store(false, Ordering::SeqCst);
                    let _ = done.send(());
                }
                LinkRequest::Reconnect(done) => {
                    let result = match pty {
                        Some(_) => Ok(()),
                        None => Pty::open(&link).map(|p| {
                            *shared.tty.lock().expect("tty") = Some(p.tty.clone());
                            shared.connected.store(true, Ordering::SeqCst);
                            pty = Some(p);
                        }),
                    };
                    let _ = done.send(result);
                }
            }
        }
        if let Some(d) = shared.faults.lock().expect("faults").stall_for.take() {
            stalled_until = Some(Instant::now() + d);
        }
        let stalled = stalled_until.is_some_and(|t| Instant::now() < t);

        let now = now_us();
        let deadline = {
            let mut out = FrameSink {
                pending: &mut pending,
                shared: &shared,
            };
            ctl.poll(now, &mut out)
        };
        let wait_us = deadline
            .map_or(MAX_WAIT_US, |d| d.saturating_sub(now))
            .min(MAX_WAIT_US);
        let Some(p) = pty.as_mut().filter(|_| !stalled) else {
            std::thread::sleep(Duration::from_micros(wait_us));
            continue;
        };
        flush(&mut p.master, &mut pending);
        // The pty's timeouts are whole milliseconds: sleep out shorter waits first.
        let timeout = if wait_us >= MAX_WAIT_US {
            Duration::from_micros(MAX_WAIT_US)
        } else {
            std::thread::sleep(Duration::from_micros(wait_us));
            Duration::ZERO
        };
        let _ = p.master.set_timeout(timeout);
        match p.master.read(&mut buf) {
            Ok(n) if n > 0 => {
                let mut bytes = buf[..n].to_vec();
                inbound_faults(&shared, &mut bytes);
                let mut out = FrameSink {
                    pending: &mut pending,
                    shared: &shared,
                };
                ctl.receive(&bytes, now_us(), &mut out);
                flush(&mut p.master, &mut pending);
            }
            Ok(_) => {}
            Err(e) if e.kind() == io::ErrorKind::TimedOut => {}
            Err(_) => std::thread::sleep(Duration::from_micros(MAX_WAIT_US)),
        }
    }
    // Powered off: dark.
    *shared.levels.lock().expect("levels") = [0; rig_proto::MAX_LEDS];
    let now = Instant::now();
    let mut on_time = shared.on_time.lock().expect("on time");
    for led in 0..rig_proto::MAX_LEDS {
        on_time.set(led, 0, now);
    }
    drop(on_time);
    shared.trigger_high.store(false, Ordering::SeqCst);
}
