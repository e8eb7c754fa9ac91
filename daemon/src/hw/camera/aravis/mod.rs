//! GenICam cameras (GigE Vision, USB3 Vision) through aravis 0.8, and aravis's simulated
//! GigE Vision camera serving rendered scenes over the real protocol on 127.0.0.1.
//!
//! # Layout
//! - this file: [`AravisCamera`] (the [`Camera`] trait), [`AravisOptions`], [`list`].
//! - `worker`: the thread that owns the aravis objects (they are not `Sync`): settings, the
//!   stream and its buffer pool, frame checks, reconnection.
//! - [`fake`]: [`fake::open_sim`], an in-process `GvFakeCamera` whose fill callback renders
//!   the simulated scene lit by the LEDs lit at that instant.
//!
//! # Acquisition
//! [`Camera::start`] creates an explicit stream with [`AravisOptions::buffers`] buffers of
//! the payload size, all queued; each frame's buffer is converted and queued again, so a
//! steady stream allocates nothing but the output array. A buffer whose status is not
//! success (missing packets, timeout, size mismatch) is never passed on
//! ([`CameraError::Incomplete`]); a jump in the frame counter is reported as
//! [`CameraError::Dropped`] before the frame after the gap. On a timeout the worker checks
//! that the camera still answers; if not, the camera is [`CameraError::Disconnected`] and
//! every later call first tries to open it again (same id, for up to
//! [`AravisOptions::reconnect_timeout`]), applies the last settings and, if acquisition was
//! running, starts it again.
//!
//! # Loopback
//! For a camera on 127.0.0.1 (the fake) the stream is told not to use a packet socket and
//! to size its socket buffer to the payload; aravis's single-frame convenience call is
//! not used (it timed out on loopback).

pub mod fake;
mod worker;

use std::sync::Mutex;
use std::sync::mpsc;
use std::time::Duration;

use async_trait::async_trait;
use tokio::sync::oneshot;

use super::convert::{ColorMode, PixelFormat};
use super::{Camera, CameraError, CameraInfo, CameraSettings, Frame};

/// How the aravis backend runs a camera.
#[derive(Clone, Debug)]
pub struct AravisOptions {
    /// Pixel format to ask for; `None` takes the best the camera offers, in this order:
    /// Mono16, Mono12, Mono10, a 16/12/10-bit Bayer, RGB8, an 8-bit Bayer, Mono8.
    pub pixel_format: Option<PixelFormat>,
    /// Colour or mono output (Bayer sensors are demosaiced either way).
    pub color: ColorMode,
    /// Buffers in the stream's pool.
    pub buffers: usize,
    /// The input line the LED controller pulses, for [`super::TriggerMode::Hardware`]
    /// (`Line1` on most cameras: the opto-isolated input).
    pub trigger_source: String,
    /// GigE packet size in bytes; `None` negotiates the largest that works.
    pub packet_size: Option<u32>,
    /// Socket options for a camera on 127.0.0.1: `None` decides from the camera's address.
    pub loopback: Option<bool>,
    /// How long a lost camera is looked for before a call gives up.
    pub reconnect_timeout: Duration,
}

impl Default for AravisOptions {
    fn default() -> Self {
        AravisOptions {
            pixel_format: None,
            color: ColorMode::Rgb,
            buffers: 8,
            trigger_source: "Line1".into(),
            packet_size: None,
            loopback: None,
            reconnect_timeout: Duration::from_secs(5),
        }
    }
}

/// One camera aravis can see.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DeviceListing {
    /// The id to open it by (`Vendor-Serial` or `Vendor-Model-Serial`).
    pub id: String,
    /// Physical id (MAC address for GigE, bus path for USB).
    pub physical_id: String,
    /// Vendor.
    pub vendor: String,
    /// Model.
    pub model: String,
    /// `GigEVision` or `USB3Vision`.
    pub protocol: String,
    /// Network address (GigE).
    pub address: String,
}

impl DeviceListing {
    /// Whether `selector` names this camera: its id, physical id, address, model or serial
    /// (the last `-` part of the id).
    pub fn matches(&self, selector: &str) -> bool {
        let serial = self.id.rsplit('-').next().unwrap_or("");
        [
            self.id.as_str(),
            &self.physical_id,
            &self.address,
            &self.model,
            serial,
        ]
        .iter()
        .any(|s| !s.is_empty() && *s == selector)
    }
}

/// Aravis keeps one global device list: one caller at a time.
static DEVICE_LIST: Mutex<()> = Mutex::new(());

/// The cameras aravis finds now (GigE discovery on every interface, USB3 Vision).
pub fn list() -> Vec<DeviceListing> {
    let _guard = DEVICE_LIST.lock().unwrap_or_else(|e| e.into_inner());
    // SAFETY: aravis's device list is global state; the lock above keeps other callers of
    // this function out, and nothing else in this process touches the list.
    let devices = unsafe { aravis::get_device_list() };
    devices
        .into_iter()
        .map(|d| DeviceListing {
            id: d.id.to_string_lossy().into_owned(),
            physical_id: d.physical_id.to_string_lossy().into_owned(),
            vendor: d.vendor.to_string_lossy().into_owned(),
            model: d.model.to_string_lossy().into_owned(),
            protocol: d.protocol.to_string_lossy().into_owned(),
            address: d.address.to_string_lossy().into_owned(),
        })
        .collect()
}

/// Which camera to open: an aravis device id, a serial number, a model name or an IP address.
/// `None` opens the first camera found.
/// Returns its id and network address.
pub(crate) fn resolve(selector: Option<&str>) -> Result<(String, String), CameraError> {
    let found = list();
    let pick = match selector {
        None => found.first(),
        Some(s) => found.iter().find(|d| d.matches(s)),
    };
    match (pick, selector) {
        (Some(d), _) => Ok((d.id.clone(), d.address.clone())),
        // An address aravis did not discover (another subnet, discovery blocked): aravis
        // can still open a GigE camera by its IP.
        (None, Some(s)) if s.parse::<std::net::Ipv4Addr>().is_ok() => {
            Ok((s.to_owned(), s.to_owned()))
        }
        (None, _) => {
            let seen: Vec<String> = found.iter().map(|d| d.id.clone()).collect();
            Err(CameraError::Disconnected(format!(
                "no GenICam camera {} (cameras found: {})",
                selector.map_or("at all".into(), |s| format!("matching {s:?}")),
                if seen.is_empty() {
                    "none".into()
                } else {
                    seen.join(", ")
                }
            )))
        }
    }
}

pub(crate) type Reply<T> = oneshot::Sender<Result<T, CameraError>>;

/// Requests to the worker thread.
pub(crate) enum Op {
    Configure(CameraSettings, Reply<()>),
    Start(Reply<()>),
    Trigger(Reply<()>),
    Next(Duration, Reply<Frame>),
    Stop(Reply<()>),
    Stats(Reply<StreamStats>),
}

/// What the stream has seen since the camera was opened.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StreamStats {
    /// Frames delivered.
    pub delivered: u64,
    /// Frames that arrived damaged and were dropped.
    pub incomplete: u64,
    /// Frames that never arrived (gaps in the frame counter).
    pub lost: u64,
    /// Times the camera was opened again after it was lost.
    pub reconnects: u64,
}

/// A GenICam camera. The aravis objects live on a thread of their own; calls are passed to
/// it and their answers awaited, so a slow camera never blocks the async runtime.
pub struct AravisCamera {
    ops: Mutex<mpsc::Sender<Op>>,
    info: Mutex<CameraInfo>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl AravisCamera {
    /// Opens the camera `selector` names (see [`resolve`]; `None`: the first found), reads
    /// its identity and picks a pixel format. Blocks while aravis connects (well under a
    /// second on a LAN); call it from `spawn_blocking` in async code.
    pub fn open(
        selector: Option<&str>,
        options: AravisOptions,
    ) -> Result<AravisCamera, CameraError> {
        let (id, address) = resolve(selector)?;
        let (info, worker) = worker::Worker::open(id, address, options)?;
        let (tx, rx) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("rigd-aravis".into())
            .spawn(move || worker.run(rx))
            .map_err(|e| CameraError::Other(format!("cannot start the camera thread: {e}")))?;
        Ok(AravisCamera {
            ops: Mutex::new(tx),
            info: Mutex::new(info),
            thread: Some(thread),
        })
    }

    async fn ask<T>(&self, make: impl FnOnce(Reply<T>) -> Op) -> Result<T, CameraError> {
        let (tx, rx) = oneshot::channel();
        self.ops
            .lock()
            .expect("camera ops")
            .send(make(tx))
            .map_err(|_| CameraError::Other("the camera thread has stopped".into()))?;
        rx.await
            .map_err(|_| CameraError::Other("the camera thread has stopped".into()))?
    }

    /// Frame counts since the camera was opened.
    pub async fn stats(&self) -> Result<StreamStats, CameraError> {
        self.ask(Op::Stats).await
    }
}

impl Drop for AravisCamera {
    fn drop(&mut self) {
        // Closing the channel ends the worker, which stops acquisition and closes the camera.
        let (tx, _) = mpsc::channel();
        drop(std::mem::replace(
            self.ops.get_mut().expect("camera ops"),
            tx,
        ));
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[async_trait]
impl Camera for AravisCamera {
    fn info(&self) -> CameraInfo {
        self.info.lock().expect("camera info").clone()
    }

    async fn configure(&self, settings: &CameraSettings) -> Result<(), CameraError> {
        let s = settings.clone();
        self.ask(|tx| Op::Configure(s, tx)).await
    }

    async fn start(&self) -> Result<(), CameraError> {
        self.ask(Op::Start).await
    }

    async fn software_trigger(&self) -> Result<(), CameraError> {
        self.ask(Op::Trigger).await
    }

    async fn next_frame(&self, timeout: Duration) -> Result<Frame, CameraError> {
        self.ask(|tx| Op::Next(timeout, tx)).await
    }

    async fn stop(&self) -> Result<(), CameraError> {
        self.ask(Op::Stop).await
    }
}
