//! The camera seam: what the capture sequencer asks of any camera (simulated, GenICam through
//! aravis, V4L2), and the frame it gets back.
//!
//! # Layout
//! - this file: [`Camera`], [`CameraSettings`], [`Frame`], [`CameraError`].
//! - [`convert`]: raw pixels (PFNC mono, RGB and Bayer formats; YUYV, GREY, Y16) to linear
//!   frames, demosaicing, the sRGB curve.
//! - [`frame_ids`]: gaps in a camera's frame counter (lost frames).
//! - [`sim`]: [`sim::SimCam`], the trait over `rig-sim`'s simulated camera.
//! - `aravis` (feature `aravis`): GenICam cameras (GigE Vision, USB3 Vision) through aravis,
//!   and aravis's simulated GigE Vision camera serving rendered scenes on 127.0.0.1.
//! - [`uvc`]: what the V4L2 backend decides without a device (format choice, control values,
//!   stale-frame draining), tested on any machine.
//! - `v4l2` (feature `v4l2`): UVC cameras through V4L2.
//! - [`watch`]: [`watch::WatchedCamera`], any camera with a record of its last calls (down
//!   after repeated failures), for `/v1/rig` and `/readyz`.
//!
//! A camera delivers linear frames: every backend undoes whatever response curve its device
//! applies (sRGB, gamma) and converts Bayer, YUV or packed formats, so photometric stereo sees
//! values proportional to irradiance, full scale = 1.0.

pub mod convert;
pub mod frame_ids;
pub mod sim;
pub mod uvc;
pub mod watch;

#[cfg(feature = "aravis")]
pub mod aravis;
#[cfg(feature = "v4l2")]
pub mod v4l2;

use std::time::Duration;

use async_trait::async_trait;
use ndarray::Array3;

/// How frames are started.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TriggerMode {
    /// The host calls [`Camera::software_trigger`] for each frame.
    Software,
    /// Each pulse on the camera's trigger line (pulsed by the LED controller) starts a frame.
    Hardware,
}

/// A region of interest in sensor pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Roi {
    /// Left column.
    pub x: u32,
    /// Top row.
    pub y: u32,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

/// Acquisition settings, applied by [`Camera::configure`] before a capture.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CameraSettings {
    /// Exposure time in microseconds.
    pub exposure_us: u32,
    /// Analogue gain in dB (0 = unity).
    pub gain_db: f32,
    /// Region of interest; `None` is the full sensor.
    pub roi: Option<Roi>,
    /// How frames are started.
    pub trigger: TriggerMode,
}

impl Default for CameraSettings {
    fn default() -> Self {
        CameraSettings {
            exposure_us: 20_000,
            gain_db: 0.0,
            roi: None,
            trigger: TriggerMode::Software,
        }
    }
}

/// What a camera says of itself.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CameraInfo {
    /// Backend name (`sim`, `aravis`, `v4l2`).
    pub driver: String,
    /// Vendor and model.
    pub model: String,
    /// Serial number or device path.
    pub serial: String,
    /// Full sensor width in pixels.
    pub width: u32,
    /// Full sensor height in pixels.
    pub height: u32,
    /// The pixel format in use on the wire (`Mono16`, `BayerRG8`, `YUYV`, ...).
    pub pixel_format: String,
    /// Whether the camera has a trigger input the LED controller can pulse.
    pub hardware_trigger: bool,
}

/// One frame from a camera.
#[derive(Clone, Debug)]
pub struct Frame {
    /// H x W x 3, linear, full scale 1.0 (mono sensors replicate into the three channels).
    pub image: Array3<f32>,
    /// The camera's own frame counter; a gap means a frame was lost.
    pub frame_id: u64,
    /// The camera's timestamp in microseconds, if it gives one (its own clock).
    pub timestamp_us: Option<u64>,
}

/// What can go wrong with a camera.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CameraError {
    /// No frame arrived in time (camera stopped answering, trigger lost).
    #[error("no frame from the camera within {0:?}")]
    Timeout(Duration),
    /// The camera is gone (unplugged, network down); the backend may reconnect.
    #[error("camera disconnected: {0}")]
    Disconnected(String),
    /// A frame arrived damaged (missing packets, wrong size); it is never passed on.
    #[error("incomplete frame: {0}")]
    Incomplete(String),
    /// Frames between the last one delivered and the next were lost (the frame counter
    /// jumped). The next call returns the frame after the gap.
    #[error("{missing} frame(s) lost before frame {next_id}")]
    Dropped {
        /// How many.
        missing: u64,
        /// The id of the frame after the gap.
        next_id: u64,
    },
    /// The camera refused a setting.
    #[error("camera configuration: {0}")]
    Config(String),
    /// Anything else the backend reports.
    #[error("camera: {0}")]
    Other(String),
}

/// A camera, as the capture sequencer uses it. Implementations are shared as
/// `Arc<dyn Camera>`; calls for one capture come from one task at a time.
#[async_trait]
pub trait Camera: Send + Sync {
    /// Identity and capabilities.
    fn info(&self) -> CameraInfo;

    /// Applies exposure, gain, region of interest and trigger mode.
    async fn configure(&self, settings: &CameraSettings) -> Result<(), CameraError>;

    /// Starts acquisition: buffers are queued and the camera waits for triggers.
    async fn start(&self) -> Result<(), CameraError>;

    /// Starts one frame now (software trigger mode).
    async fn software_trigger(&self) -> Result<(), CameraError>;

    /// The next complete frame, or an error after `timeout`.
    async fn next_frame(&self, timeout: Duration) -> Result<Frame, CameraError>;

    /// A frame if one comes within `wait`, `None` if none does: for asking whether a frame
    /// is there (no frame is the expected answer, not a failure of the camera).
    async fn poll_frame(&self, wait: Duration) -> Result<Option<Frame>, CameraError> {
        match self.next_frame(wait).await {
            Ok(f) => Ok(Some(f)),
            Err(CameraError::Timeout(_)) => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// Stops acquisition and drops frames not yet taken.
    async fn stop(&self) -> Result<(), CameraError>;
}
