//! The thread that owns one aravis camera: settings, the stream and its buffer pool, frame
//! checks and reconnection. See the parent module for the rules it keeps.

use std::sync::mpsc;
use std::time::{Duration, Instant};

use aravis::prelude::*;
use aravis::{BufferStatus, GvStreamOption, GvStreamSocketBuffer};
use glib::prelude::Cast;
use glib::translate::ToGlibPtr;
use ndarray::Array3;
use tracing::{debug, info, warn};

use super::{AravisOptions, Op, StreamStats};
use crate::hw::camera::convert::{self, PixelFormat, RawLayout, Transfer};
use crate::hw::camera::frame_ids::{FrameIds, Seen};
use crate::hw::camera::{CameraError, CameraInfo, CameraSettings, Frame, TriggerMode};

/// Formats in the order the backend prefers them: most bits first, colour before mono of
/// the same depth only where the mono one has fewer bits.
const PREFERENCE: &[&str] = &[
    "Mono16",
    "Mono12",
    "Mono10",
    "BayerRG16",
    "BayerGR16",
    "BayerGB16",
    "BayerBG16",
    "BayerRG12",
    "BayerGR12",
    "BayerGB12",
    "BayerBG12",
    "BayerRG10",
    "BayerGR10",
    "BayerGB10",
    "BayerBG10",
    "RGB8",
    "BGR8",
    "BayerRG8",
    "BayerGR8",
    "BayerGB8",
    "BayerBG8",
    "Mono8",
];

fn gerr(what: &str, e: glib::Error) -> CameraError {
    CameraError::Other(format!("{what}: {e}"))
}

fn config(what: &str, e: glib::Error) -> CameraError {
    CameraError::Config(format!("{what}: {e}"))
}

struct Stream {
    stream: aravis::Stream,
    payload: usize,
}

pub(super) struct Worker {
    id: String,
    options: AravisOptions,
    loopback: bool,
    cam: Option<aravis::Camera>,
    format: PixelFormat,
    sensor: (u32, u32),
    settings: Option<CameraSettings>,
    stream: Option<Stream>,
    running: bool,
    ids: FrameIds,
    stash: Option<Frame>,
    stats: StreamStats,
    lost: String,
}

impl Worker {
    /// Connects to `id` and prepares the camera (pixel format, automatic features off).
    pub(super) fn open(
        id: String,
        address: String,
        options: AravisOptions,
    ) -> Result<(CameraInfo, Worker), CameraError> {
        let cam = aravis::Camera::new(Some(&id))
            .map_err(|e| CameraError::Disconnected(format!("cannot open camera {id}: {e}")))?;
        let loopback = options
            .loopback
            .unwrap_or_else(|| address.starts_with("127.") || id.starts_with("127."));
        let format = choose_format(&cam, options.pixel_format)?;
        let (sw, sh) = cam.sensor_size().map_err(|e| gerr("sensor size", e))?;
        let sources: Vec<String> = cam
            .dup_available_trigger_sources()
            .map(|v| v.iter().map(|s| s.to_string()).collect())
            .unwrap_or_default();
        let name =
            |r: Result<glib::GString, glib::Error>| r.map(|s| s.to_string()).unwrap_or_default();
        let info = CameraInfo {
            driver: "aravis".into(),
            model: format!("{} {}", name(cam.vendor_name()), name(cam.model_name()))
                .trim()
                .to_owned(),
            serial: {
                let s = name(cam.device_serial_number());
                if s.is_empty() { id.clone() } else { s }
            },
            width: sw as u32,
            height: sh as u32,
            pixel_format: format.name().into(),
            hardware_trigger: sources.contains(&options.trigger_source),
        };
        let mut worker = Worker {
            id,
            options,
            loopback,
            cam: Some(cam),
            format,
            sensor: (sw as u32, sh as u32),
            settings: None,
            stream: None,
            running: false,
            ids: FrameIds::gige(),
            stash: None,
            stats: StreamStats::default(),
            lost: String::new(),
        };
        worker.prepare()?;
        info!(camera = %worker.id, model = %info.model, format = format.name(), loopback, "camera open");
        Ok((info, worker))
    }

    pub(super) fn run(mut self, ops: mpsc::Receiver<Op>) {
        while let Ok(op) = ops.recv() {
            match op {
                Op::Configure(s, tx) => {
                    let _ = tx.send(self.configure(s));
                }
                Op::Start(tx) => {
                    let _ = tx.send(self.start());
                }
                Op::Trigger(tx) => {
                    let _ = tx.send(self.trigger());
                }
                Op::Next(timeout, tx) => {
                    let _ = tx.send(self.next(timeout));
                }
                Op::Stop(tx) => {
                    let _ = tx.send(self.stop());
                }
                Op::Stats(tx) => {
                    let _ = tx.send(Ok(self.stats));
                }
            }
        }
        let _ = self.stop();
        self.stream = None;
        self.cam = None;
        debug!(camera = %self.id, "camera closed");
    }

    fn cam(&self) -> Result<&aravis::Camera, CameraError> {
        self.cam
            .as_ref()
            .ok_or_else(|| CameraError::Disconnected(self.lost.clone()))
    }

    /// Settings that hold for the whole session: pixel format, linear response, the
    /// packet size, continuous acquisition.
    fn prepare(&mut self) -> Result<(), CameraError> {
        let cam = self.cam()?;
        let code = self.format.pfnc().expect("GenICam formats have PFNC codes");
        cam.set_pixel_format(aravis::PixelFormat::from_raw(code))
            .map_err(|e| config("pixel format", e))?;
        if cam.is_exposure_auto_available().unwrap_or(false) {
            cam.set_exposure_time_auto(aravis::Auto::Off)
                .map_err(|e| config("exposure auto off", e))?;
        }
        if cam.is_gain_auto_available().unwrap_or(false) {
            cam.set_gain_auto(aravis::Auto::Off)
                .map_err(|e| config("gain auto off", e))?;
        }
        // A linear response: no gamma, no look-up table (where the camera has them).
        for (feature, value) in [("GammaEnable", false), ("LUTEnable", false)] {
            if cam.is_feature_available(feature).unwrap_or(false)
                && let Err(e) = cam.set_boolean(feature, value)
            {
                warn!(feature, "cannot turn off: {e}");
            }
        }
        let _ = cam.set_acquisition_mode(aravis::AcquisitionMode::Continuous);
        if cam.is_gv_device() {
            match self.options.packet_size {
                Some(p) => cam
                    .gv_set_packet_size(p as i32)
                    .map_err(|e| config("packet size", e))?,
                None if self.loopback => {
                    // Loopback has no MTU to find; large packets keep the fake's thread light.
                    cam.gv_set_packet_size_adjustment(aravis::GvPacketSizeAdjustment::Never);
                    let _ = cam.gv_set_packet_size(32768);
                }
                None => {
                    if let Err(e) = cam.gv_auto_packet_size() {
                        warn!("packet size negotiation failed, keeping the camera's: {e}");
                    }
                }
            }
        }
        Ok(())
    }

    fn configure(&mut self, s: CameraSettings) -> Result<(), CameraError> {
        if self.running {
            return Err(CameraError::Config(
                "stop acquisition before changing settings".into(),
            ));
        }
        self.ensure()?;
        self.apply(&s)?;
        self.settings = Some(s);
        Ok(())
    }

    fn apply(&mut self, s: &CameraSettings) -> Result<(), CameraError> {
        let cam = self.cam()?;
        let (lo, hi) = cam
            .exposure_time_bounds()
            .map_err(|e| gerr("exposure bounds", e))?;
        let exposure = s.exposure_us as f64;
        if exposure < lo || exposure > hi {
            return Err(CameraError::Config(format!(
                "exposure {exposure} us is outside the camera's {lo}..={hi} us"
            )));
        }
        cam.set_exposure_time(exposure)
            .map_err(|e| config("exposure", e))?;
        if cam.is_gain_available().unwrap_or(false) {
            let (lo, hi) = cam.gain_bounds().map_err(|e| gerr("gain bounds", e))?;
            let g = s.gain_db as f64;
            if g < lo || g > hi {
                return Err(CameraError::Config(format!(
                    "gain {g} dB is outside the camera's {lo}..={hi}"
                )));
            }
            cam.set_gain(g).map_err(|e| config("gain", e))?;
        } else if s.gain_db != 0.0 {
            return Err(CameraError::Config(
                "this camera has no gain control".into(),
            ));
        }
        let (x, y, w, h) = match s.roi {
            Some(r) => (r.x, r.y, r.width, r.height),
            None => (0, 0, self.sensor.0, self.sensor.1),
        };
        if w == 0 || h == 0 || x + w > self.sensor.0 || y + h > self.sensor.1 {
            return Err(CameraError::Config(format!(
                "region {w}x{h} at ({x}, {y}) does not fit the {}x{} sensor",
                self.sensor.0, self.sensor.1
            )));
        }
        cam.set_region(x as i32, y as i32, w as i32, h as i32)
            .map_err(|e| config("region of interest", e))?;
        let got = cam.region().map_err(|e| gerr("region", e))?;
        if got != (x as i32, y as i32, w as i32, h as i32) {
            return Err(CameraError::Config(format!(
                "the camera made region {w}x{h}+{x}+{y} into {}x{}+{}+{} (offsets and sizes must be multiples of its increments)",
                got.2, got.3, got.0, got.1
            )));
        }
        match s.trigger {
            TriggerMode::Software => cam.set_trigger("Software"),
            TriggerMode::Hardware => cam.set_trigger(&self.options.trigger_source),
        }
        .map_err(|e| config("trigger", e))?;
        // The payload may have changed: the next start makes a stream to fit.
        self.stream = None;
        Ok(())
    }

    fn start(&mut self) -> Result<(), CameraError> {
        if self.settings.is_none() {
            return Err(CameraError::Config(
                "configure the camera before start".into(),
            ));
        }
        self.ensure()?;
        self.begin()
    }

    /// Makes the stream if there is none, requeues every buffer, starts acquisition.
    fn begin(&mut self) -> Result<(), CameraError> {
        if self.stream.is_none() {
            self.stream = Some(self.make_stream()?);
        }
        let st = self.stream.as_ref().expect("just made");
        // Frames left from an earlier run are stale.
        while let Some(b) = st.stream.try_pop_buffer() {
            st.stream.push_buffer(b);
        }
        self.cam()?
            .start_acquisition()
            .map_err(|e| gerr("acquisition start", e))?;
        self.running = true;
        self.ids.reset();
        self.stash = None;
        Ok(())
    }

    fn make_stream(&self) -> Result<Stream, CameraError> {
        let cam = self.cam()?;
        if cam.is_gv_device() && self.loopback {
            cam.gv_set_stream_options(GvStreamOption::PACKET_SOCKET_DISABLED);
        }
        let stream = cam.create_stream().map_err(|e| gerr("stream", e))?;
        let payload = cam.payload().map_err(|e| gerr("payload size", e))? as usize;
        if self.loopback
            && let Ok(gv) = stream.clone().downcast::<aravis::GvStream>()
        {
            // Loopback drops what the socket cannot hold: room for several frames (the
            // kernel caps it at net.core.rmem_max), and patience for a busy machine. The
            // stream thread reads the socket options when it starts, and it started with
            // the stream: restart it, or the first frame meets the default buffer.
            gv.set_socket_buffer(GvStreamSocketBuffer::Fixed);
            gv.set_socket_buffer_size((4 * payload).max(1 << 20).min(i32::MAX as usize) as i32);
            gv.set_packet_timeout(200_000);
            gv.set_frame_retention(1_000_000);
            stream.stop_thread(false);
            stream.start_thread();
        }
        for _ in 0..self.options.buffers.max(2) {
            stream.push_buffer(aravis::Buffer::new_allocate(payload));
        }
        debug!(payload, buffers = self.options.buffers, "stream ready");
        Ok(Stream { stream, payload })
    }

    fn trigger(&mut self) -> Result<(), CameraError> {
        self.ensure()?;
        if !self.running {
            return Err(CameraError::Other("triggered before start".into()));
        }
        let result = self.cam()?.software_trigger();
        result.map_err(|e| self.check(format!("software trigger: {e}")))
    }

    fn next(&mut self, timeout: Duration) -> Result<Frame, CameraError> {
        if let Some(f) = self.stash.take() {
            return Ok(f);
        }
        self.ensure()?;
        if !self.running {
            return Err(CameraError::Other("next_frame before start".into()));
        }
        let st = self.stream.as_ref().expect("running has a stream");
        let us = u64::try_from(timeout.as_micros()).unwrap_or(u64::MAX);
        let Some(buf) = st.stream.timeout_pop_buffer(us) else {
            return Err(match self.alive() {
                Ok(()) => CameraError::Timeout(timeout),
                Err(e) => self.lose(e),
            });
        };
        let result = self.frame(&buf, st.payload);
        self.stream
            .as_ref()
            .expect("running has a stream")
            .stream
            .push_buffer(buf);
        let frame = result?;
        match self.ids.observe(frame.frame_id) {
            Seen::Gap(missing) => {
                self.stats.lost += missing;
                let next_id = frame.frame_id;
                warn!(missing, next_id, "frames lost");
                self.stash = Some(frame);
                Err(CameraError::Dropped { missing, next_id })
            }
            _ => {
                self.stats.delivered += 1;
                Ok(frame)
            }
        }
    }

    /// Checks and converts one buffer; damaged ones are refused.
    fn frame(&mut self, buf: &aravis::Buffer, payload: usize) -> Result<Frame, CameraError> {
        let status = buf.status();
        if status != BufferStatus::Success {
            self.stats.incomplete += 1;
            return Err(CameraError::Incomplete(format!(
                "frame {}: {status:?}",
                buf.frame_id()
            )));
        }
        let raw_format = buf.image_pixel_format().raw();
        let format = PixelFormat::from_pfnc(raw_format).ok_or_else(|| {
            CameraError::Incomplete(format!("unknown pixel format 0x{raw_format:08x}"))
        })?;
        let (w, h) = (buf.image_width() as usize, buf.image_height() as usize);
        let (pad_x, _) = buf.image_padding();
        let layout = RawLayout {
            format,
            width: w,
            height: h,
            stride: format.row_bytes(w) + pad_x.max(0) as usize,
        };
        let mut size = 0usize;
        // SAFETY: the buffer is ours until it is pushed back to the stream (after this
        // function); aravis returns its image part's start and size, which stay valid
        // while the buffer is alive and not queued.
        let data = unsafe {
            let p = aravis_sys::arv_buffer_get_image_data(buf.to_glib_none().0, &mut size);
            if p.is_null() {
                return Err(CameraError::Incomplete(
                    "a buffer without image data".into(),
                ));
            }
            std::slice::from_raw_parts(p as *const u8, size.min(payload))
        };
        let mut image = Array3::zeros((h, w, 3));
        convert::to_linear(
            data,
            layout,
            Transfer::Linear,
            self.options.color,
            &mut image,
        )
        .map_err(|e| {
            self.stats.incomplete += 1;
            CameraError::Incomplete(e.to_string())
        })?;
        Ok(Frame {
            image,
            frame_id: buf.frame_id(),
            timestamp_us: Some(buf.timestamp() / 1000),
        })
    }

    fn stop(&mut self) -> Result<(), CameraError> {
        self.stash = None;
        if !self.running {
            return Ok(());
        }
        self.running = false;
        let Some(cam) = self.cam.as_ref() else {
            return Ok(());
        };
        let result = cam.stop_acquisition();
        if let Some(st) = &self.stream {
            while let Some(b) = st.stream.try_pop_buffer() {
                st.stream.push_buffer(b);
            }
        }
        result.map_err(|e| self.check(format!("acquisition stop: {e}")))
    }

    /// Whether the camera still answers (a register read over the control channel).
    fn alive(&self) -> Result<(), String> {
        let cam = self.cam.as_ref().ok_or_else(|| self.lost.clone())?;
        cam.payload().map(|_| ()).map_err(|e| e.to_string())
    }

    /// After a failed call: a camera that no longer answers is lost; otherwise `what` is
    /// the error.
    fn check(&mut self, what: String) -> CameraError {
        match self.alive() {
            Ok(()) => CameraError::Other(what),
            Err(e) => self.lose(format!("{what} ({e})")),
        }
    }

    /// The camera is gone: drop it; the next call reconnects.
    fn lose(&mut self, reason: String) -> CameraError {
        warn!(camera = %self.id, %reason, "camera lost");
        self.stream = None;
        self.cam = None;
        self.stash = None;
        self.lost = reason.clone();
        CameraError::Disconnected(reason)
    }

    /// Reconnects a lost camera: opens it again, applies the settings, restarts acquisition
    /// if it was running.
    fn ensure(&mut self) -> Result<(), CameraError> {
        if self.cam.is_some() {
            return Ok(());
        }
        let deadline = Instant::now() + self.options.reconnect_timeout;
        loop {
            match aravis::Camera::new(Some(&self.id)) {
                Ok(cam) => {
                    self.cam = Some(cam);
                    let restored = self.prepare().and_then(|()| match self.settings.clone() {
                        Some(s) => self.apply(&s),
                        None => Ok(()),
                    });
                    let restored =
                        restored.and_then(|()| if self.running { self.begin() } else { Ok(()) });
                    match restored {
                        Ok(()) => {
                            self.stats.reconnects += 1;
                            info!(camera = %self.id, "camera reconnected");
                            return Ok(());
                        }
                        Err(e) => {
                            self.cam = None;
                            self.lost = format!("reconnected but could not restore settings: {e}");
                        }
                    }
                }
                Err(e) => self.lost = format!("cannot reopen camera {}: {e}", self.id),
            }
            if Instant::now() >= deadline {
                return Err(CameraError::Disconnected(self.lost.clone()));
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }
}

/// The pixel format to use: the one asked for, if the camera has it, else the best it has.
fn choose_format(
    cam: &aravis::Camera,
    wanted: Option<PixelFormat>,
) -> Result<PixelFormat, CameraError> {
    let offered: Vec<String> = cam
        .dup_available_pixel_formats_as_strings()
        .map_err(|e| gerr("pixel formats", e))?
        .iter()
        .map(|s| s.to_string())
        .collect();
    if let Some(f) = wanted {
        return if offered.iter().any(|o| PixelFormat::from_name(o) == Some(f)) {
            Ok(f)
        } else {
            Err(CameraError::Config(format!(
                "the camera has no {} (it offers {})",
                f.name(),
                offered.join(", ")
            )))
        };
    }
    PREFERENCE
        .iter()
        .find(|p| offered.iter().any(|o| o == *p))
        .and_then(|p| PixelFormat::from_name(p))
        .ok_or_else(|| {
            CameraError::Config(format!(
                "none of the camera's pixel formats can be read ({})",
                offered.join(", ")
            ))
        })
}
