//! UVC cameras through V4L2 (the `v4l` crate): [`V4l2Camera`].
//!
//! The decisions (format, control values, stale frames) are in [`super::uvc`], tested
//! without a device; this file carries them out on one. A thread owns the device and its
//! memory-mapped stream. UVC cameras have no trigger input: [`TriggerMode::Hardware`] is
//! refused, and [`Camera::software_trigger`] means "the lighting changed now": the next
//! frame delivered is the first exposed after it (see [`super::uvc::StaleFilter`] and the
//! limits of software-timed capture written there). A region of interest is cut from the
//! full frame (UVC has no sensor windowing). MJPEG is decoded with zune-jpeg.
//!
//! Run against the kernel's virtual camera: `sudo modprobe vivid n_devs=1
//! node_types=0x1`, then `RIGD_V4L2_DEVICE=/dev/video0 cargo test -p rigd --features v4l2
//! --test hw_v4l2 -- --ignored` (vivid has manual exposure controls only in some of its
//! inputs; the test lists what it finds).

use std::io;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use async_trait::async_trait;
use ndarray::{Array3, s};
use tokio::sync::oneshot;
use tracing::{debug, info, warn};
use v4l::buffer::{Flags, Type};
use v4l::io::mmap::Stream as MmapStream;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::{Device, FourCC};

use super::convert::{self, PixelFormat, RawLayout, Transfer};
use super::frame_ids::{FrameIds, Seen};
use super::uvc::{self, ControlInfo, Offer, StaleFilter, StampSource, UvcFormat, UvcOptions};
use super::{Camera, CameraError, CameraInfo, CameraSettings, Frame, TriggerMode};

type Reply<T> = oneshot::Sender<Result<T, CameraError>>;

enum Op {
    Configure(CameraSettings, Reply<()>),
    Start(Reply<()>),
    Trigger(Reply<()>),
    Next(Duration, Reply<Frame>),
    Stop(Reply<()>),
}

/// A UVC camera.
pub struct V4l2Camera {
    ops: Mutex<mpsc::Sender<Op>>,
    info: CameraInfo,
    thread: Option<std::thread::JoinHandle<()>>,
}

fn io_err(what: &str, e: io::Error) -> CameraError {
    match e.raw_os_error() {
        Some(libc::ENODEV) | Some(libc::ENXIO) => CameraError::Disconnected(format!("{what}: {e}")),
        _ => CameraError::Other(format!("{what}: {e}")),
    }
}

/// CLOCK_MONOTONIC in microseconds, the clock of V4L2 buffer timestamps.
fn monotonic_us() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid pointer to a timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000 + ts.tv_nsec as u64 / 1000
}

impl V4l2Camera {
    /// Opens `path` (`/dev/video0` when `None`), lists its formats and picks one.
    pub fn open(path: Option<&Path>, options: UvcOptions) -> Result<V4l2Camera, CameraError> {
        let path: PathBuf = path.map_or_else(|| PathBuf::from("/dev/video0"), Path::to_path_buf);
        let dev = Device::with_path(&path).map_err(|e| {
            CameraError::Disconnected(format!("cannot open {}: {e}", path.display()))
        })?;
        let caps = dev.query_caps().map_err(|e| io_err("capabilities", e))?;
        let mut offers = Vec::new();
        for d in dev.enum_formats().map_err(|e| io_err("formats", e))? {
            let Some(format) = UvcFormat::from_fourcc(d.fourcc.repr) else {
                continue;
            };
            for size in dev.enum_framesizes(d.fourcc).unwrap_or_default() {
                for discrete in size.size.to_discrete() {
                    offers.push(Offer {
                        format,
                        width: discrete.width,
                        height: discrete.height,
                    });
                }
            }
        }
        let offer = uvc::choose_format(&offers, options.color, options.size)?;
        let mut fmt = dev.format().map_err(|e| io_err("format", e))?;
        fmt.width = offer.width;
        fmt.height = offer.height;
        fmt.fourcc = FourCC::new(&offer.format.fourcc());
        let got = dev.set_format(&fmt).map_err(|e| io_err("set format", e))?;
        if got.fourcc.repr != offer.format.fourcc()
            || (got.width, got.height) != (offer.width, offer.height)
        {
            return Err(CameraError::Config(format!(
                "asked for {:?} {}x{}, the driver gave {} {}x{}",
                offer.format, offer.width, offer.height, got.fourcc, got.width, got.height
            )));
        }
        let interval = dev
            .params()
            .map(|p| {
                let f = p.interval;
                Duration::from_secs_f64(f.numerator as f64 / f.denominator.max(1) as f64)
            })
            .unwrap_or(Duration::from_millis(33));
        let info = CameraInfo {
            driver: "v4l2".into(),
            model: format!("{} ({})", caps.card, caps.driver),
            serial: path.display().to_string(),
            width: got.width,
            height: got.height,
            pixel_format: String::from_utf8_lossy(&offer.format.fourcc())
                .trim()
                .to_owned(),
            hardware_trigger: false,
        };
        info!(device = %path.display(), format = %info.pixel_format, width = got.width, height = got.height, ?interval, "UVC camera open");
        let worker = Worker {
            dev,
            path,
            options,
            format: offer.format,
            stride: got.stride as usize,
            size: (got.width as usize, got.height as usize),
            interval,
            exposure: Duration::from_millis(20),
            roi: None,
            stream: None,
            filter: StaleFilter::new(1),
            ids: FrameIds::counter(32),
            configured: false,
        };
        let (tx, rx) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("rigd-v4l2".into())
            .spawn(move || worker.run(rx))
            .map_err(|e| CameraError::Other(format!("cannot start the camera thread: {e}")))?;
        Ok(V4l2Camera {
            ops: Mutex::new(tx),
            info,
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
}

impl Drop for V4l2Camera {
    fn drop(&mut self) {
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

struct Worker {
    dev: Device,
    path: PathBuf,
    options: UvcOptions,
    format: UvcFormat,
    stride: usize,
    size: (usize, usize),
    interval: Duration,
    exposure: Duration,
    roi: Option<super::Roi>,
    stream: Option<MmapStream<'static>>,
    filter: StaleFilter,
    ids: FrameIds,
    configured: bool,
}

impl Worker {
    fn run(mut self, ops: mpsc::Receiver<Op>) {
        while let Ok(op) = ops.recv() {
            match op {
                Op::Configure(s, tx) => {
                    let _ = tx.send(self.configure(&s));
                }
                Op::Start(tx) => {
                    let _ = tx.send(self.start());
                }
                Op::Trigger(tx) => {
                    let _ = tx.send(self.trigger());
                }
                Op::Next(t, tx) => {
                    let _ = tx.send(self.next(t));
                }
                Op::Stop(tx) => {
                    self.close();
                    let _ = tx.send(Ok(()));
                }
            }
        }
        self.close();
        debug!(device = %self.path.display(), "UVC camera closed");
    }

    /// Stops streaming. (`v4l`'s stream panics in `Drop` if the driver refuses to stop for
    /// any reason but a vanished device; that must not take the thread down.)
    fn close(&mut self) {
        if let Some(stream) = self.stream.take()
            && std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| drop(stream))).is_err()
        {
            warn!(device = %self.path.display(), "the driver refused to stop streaming");
        }
    }

    fn configure(&mut self, s: &CameraSettings) -> Result<(), CameraError> {
        if s.trigger == TriggerMode::Hardware {
            return Err(CameraError::Config(
                "UVC cameras have no trigger input; use software triggers".into(),
            ));
        }
        if self.stream.is_some() {
            return Err(CameraError::Config("stop before changing settings".into()));
        }
        if let Some(r) = s.roi
            && (r.width == 0
                || r.height == 0
                || (r.x + r.width) as usize > self.size.0
                || (r.y + r.height) as usize > self.size.1)
        {
            return Err(CameraError::Config(format!(
                "region {}x{} at ({}, {}) does not fit the {}x{} frame",
                r.width, r.height, r.x, r.y, self.size.0, self.size.1
            )));
        }
        let controls: Vec<ControlInfo> = self
            .dev
            .query_controls()
            .map_err(|e| io_err("controls", e))?
            .into_iter()
            .map(|d| ControlInfo {
                id: d.id,
                min: d.minimum,
                max: d.maximum,
                step: d.step,
                default: d.default,
            })
            .collect();
        let plan = uvc::plan_controls(&controls, s, &self.options)?;
        for (id, value) in plan.writes {
            self.dev
                .set_control(v4l::control::Control {
                    id,
                    value: v4l::control::Value::Integer(value),
                })
                .map_err(|e| CameraError::Config(format!("control 0x{id:08x} = {value}: {e}")))?;
        }
        self.exposure = plan.exposure;
        self.roi = s.roi;
        self.configured = true;
        Ok(())
    }

    fn start(&mut self) -> Result<(), CameraError> {
        if !self.configured {
            return Err(CameraError::Config(
                "configure the camera before start".into(),
            ));
        }
        let mut stream =
            MmapStream::with_buffers(&self.dev, Type::VideoCapture, self.options.buffers.max(2))
                .map_err(|e| io_err("stream", e))?;
        stream.set_timeout(Duration::from_secs(2));
        // The first dequeue queues every buffer and turns streaming on.
        stream.next().map_err(|e| io_err("stream start", e))?;
        self.stream = Some(stream);
        self.filter = StaleFilter::new(self.options.min_discard);
        self.ids.reset();
        Ok(())
    }

    fn trigger(&mut self) -> Result<(), CameraError> {
        if self.stream.is_none() {
            return Err(CameraError::Other("triggered before start".into()));
        }
        self.filter.arm(monotonic_us());
        Ok(())
    }

    fn next(&mut self, timeout: Duration) -> Result<Frame, CameraError> {
        if !self.filter.armed() {
            return Err(CameraError::Other("next_frame without a trigger".into()));
        }
        let deadline = Instant::now() + timeout;
        let stream = self
            .stream
            .as_mut()
            .ok_or_else(|| CameraError::Other("next_frame before start".into()))?;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(CameraError::Timeout(timeout));
            }
            stream.set_timeout(left);
            let (data, meta) = match stream.next() {
                Ok(x) => x,
                Err(e) if e.kind() == io::ErrorKind::TimedOut => {
                    return Err(CameraError::Timeout(timeout));
                }
                Err(e) => return Err(io_err("dequeue", e)),
            };
            if let Seen::Gap(n) = self.ids.observe(meta.sequence as u64) {
                debug!(lost = n, "frames skipped by the driver");
            }
            if meta.flags.contains(Flags::ERROR) {
                warn!(sequence = meta.sequence, "damaged frame dropped");
                continue;
            }
            let stamp = meta.timestamp.sec as u64 * 1_000_000 + meta.timestamp.usec as u64;
            let source = if meta.flags.contains(Flags::TSTAMP_SRC_SOE) {
                StampSource::StartOfExposure
            } else {
                StampSource::EndOfFrame
            };
            if !self
                .filter
                .accept(stamp, source, self.exposure, self.interval)
            {
                continue;
            }
            let used = (meta.bytesused as usize).min(data.len());
            let image = decode(
                &data[..used],
                self.format,
                self.size,
                self.stride,
                self.options
                    .transfer
                    .unwrap_or(uvc::default_transfer(self.format)),
                self.options.color,
            )?;
            let image = match self.roi {
                None => image,
                Some(r) => image
                    .slice(s![
                        r.y as usize..(r.y + r.height) as usize,
                        r.x as usize..(r.x + r.width) as usize,
                        ..
                    ])
                    .to_owned(),
            };
            return Ok(Frame {
                image,
                frame_id: meta.sequence as u64,
                timestamp_us: Some(stamp),
            });
        }
    }
}

/// One buffer of `format` to a linear frame.
pub fn decode(
    data: &[u8],
    format: UvcFormat,
    (w, h): (usize, usize),
    stride: usize,
    transfer: Transfer,
    color: convert::ColorMode,
) -> Result<Array3<f32>, CameraError> {
    let mut out = Array3::zeros((h, w, 3));
    let incomplete = |e: convert::ConvertError| CameraError::Incomplete(e.to_string());
    match format {
        UvcFormat::Mjpeg => {
            use zune_jpeg::zune_core::colorspace::ColorSpace;
            use zune_jpeg::zune_core::options::DecoderOptions;
            let options = DecoderOptions::default().jpeg_set_out_colorspace(ColorSpace::RGB);
            let mut d = zune_jpeg::JpegDecoder::new_with_options(io::Cursor::new(data), options);
            let rgb = d
                .decode()
                .map_err(|e| CameraError::Incomplete(format!("MJPEG frame: {e:?}")))?;
            let (dw, dh) = d.dimensions().unwrap_or((0, 0));
            if (dw, dh) != (w, h) {
                return Err(CameraError::Incomplete(format!(
                    "MJPEG frame is {dw}x{dh}, not {w}x{h}"
                )));
            }
            convert::to_linear(
                &rgb,
                RawLayout::packed(PixelFormat::Rgb8, w, h),
                transfer,
                color,
                &mut out,
            )
            .map_err(incomplete)?;
        }
        f => {
            let pf = match f {
                UvcFormat::Y16 => PixelFormat::Y16,
                UvcFormat::Grey => PixelFormat::Grey,
                _ => PixelFormat::Yuyv,
            };
            let layout = RawLayout {
                format: pf,
                width: w,
                height: h,
                stride: stride.max(pf.row_bytes(w)),
            };
            convert::to_linear(data, layout, transfer, color, &mut out).map_err(incomplete)?;
        }
    }
    Ok(out)
}

#[async_trait]
impl Camera for V4l2Camera {
    fn info(&self) -> CameraInfo {
        self.info.clone()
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mjpeg_frames_decode_to_linear_rgb() {
        // A flat sRGB mid-grey 16 x 8 JPEG.
        let (w, h) = (16usize, 8usize);
        let pixels = vec![128u8; w * h * 3];
        let mut jpeg = Vec::new();
        jpeg_encoder::Encoder::new(&mut jpeg, 95)
            .encode(&pixels, w as u16, h as u16, jpeg_encoder::ColorType::Rgb)
            .unwrap();
        let img = decode(
            &jpeg,
            UvcFormat::Mjpeg,
            (w, h),
            0,
            Transfer::Srgb,
            convert::ColorMode::Rgb,
        )
        .unwrap();
        let want = convert::srgb_to_linear(128.0 / 255.0);
        assert!(
            img.iter().all(|v| (v - want).abs() < 0.01),
            "{:?}",
            img[[0, 0, 0]]
        );
        // The wrong size or a truncated frame is refused.
        assert!(
            decode(
                &jpeg,
                UvcFormat::Mjpeg,
                (8, 8),
                0,
                Transfer::Srgb,
                convert::ColorMode::Rgb
            )
            .is_err()
        );
        assert!(matches!(
            decode(
                &jpeg[..jpeg.len() / 3],
                UvcFormat::Mjpeg,
                (w, h),
                0,
                Transfer::Srgb,
                convert::ColorMode::Rgb
            ),
            Err(CameraError::Incomplete(_))
        ));
    }

    #[test]
    fn packed_formats_decode_through_the_shared_conversions() {
        let raw: Vec<u8> = (0..4u16).flat_map(|v| (v * 20000).to_le_bytes()).collect();
        let img = decode(
            &raw,
            UvcFormat::Y16,
            (2, 2),
            4,
            Transfer::Linear,
            convert::ColorMode::Mono,
        )
        .unwrap();
        assert!((img[[1, 1, 0]] - 60000.0 / 65535.0).abs() < 1e-6);
        assert!(
            decode(
                &raw[..6],
                UvcFormat::Y16,
                (2, 2),
                4,
                Transfer::Linear,
                convert::ColorMode::Mono
            )
            .is_err()
        );
    }
}
