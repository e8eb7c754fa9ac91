//! Aravis's simulated GigE Vision camera (`GvFakeCamera`), started in this process on
//! 127.0.0.1, serving frames of the simulated world: [`open_sim`].
//!
//! The fake camera speaks the real GVCP/GVSP protocols over UDP; only its pixels come from
//! us. Its fill callback (set through `arv_fake_camera_set_fill_pattern`) runs on the fake's
//! own thread when a frame is due. It reads the LED levels lit at that instant from the
//! panel (the simulated LED controller's), takes `rig-sim`'s camera frame for them (the
//! ambient image plus each lit LED's cached image scaled by its level, then the sensor's
//! noise), crops it to the region the host set, applies the gain register and writes it
//! in the pixel format the host chose (Mono8, Mono16, RGB8, Bayer 8-bit). Every LED's
//! image is rendered once when the camera starts, so the callback only sums and quantises.
//!
//! Triggers: software triggers go over GVCP as for any camera. The fake has no input
//! lines, so for [`TriggerMode::Hardware`] the host selects `Software` as the trigger
//! source and [`AravisSim::attach`] wires the simulated controller's trigger pulses to the
//! fake's trigger register in-process; such a frame is lit by the levels at its pulse.
//!
//! One fake camera can listen on 127.0.0.1 at a time (GVCP's port 3956).

use std::collections::VecDeque;
use std::ffi::c_void;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, Weak};
use std::time::Duration;

use async_trait::async_trait;
use glib::translate::ToGlibPtr;
use rig_sim::camera::{CameraConfig, GroundTruth, SimCamera};
use rig_sim::controller::SimController;
use rig_sim::leds::LedPanel;
use rig_sim::render::{RenderOptions, Sensor};
use rig_sim::rig::Rig;
use rig_sim::scenes::World;
use tracing::{info, warn};

use super::{AravisCamera, AravisOptions, StreamStats};
use crate::hw::camera::convert::{ColorMode, PixelFormat};
use crate::hw::camera::{Camera, CameraError, CameraInfo, CameraSettings, Frame, TriggerMode};

/// Registers of aravis's fake camera (its GenICam file).
mod reg {
    pub const WIDTH: u32 = 0x100;
    pub const HEIGHT: u32 = 0x104;
    pub const SENSOR_HEIGHT: u32 = 0x118;
    pub const SENSOR_WIDTH: u32 = 0x11c;
    pub const PIXEL_FORMAT: u32 = 0x128;
    pub const OFFSET_X: u32 = 0x130;
    pub const OFFSET_Y: u32 = 0x134;
    pub const TRIGGER_SOFTWARE: u32 = 0x30c;
}

/// The simulated camera behind the fake.
#[derive(Clone, Debug)]
pub struct SimOptions {
    /// Image size (square), pixels.
    pub size: usize,
    /// The sensor model (noise, bits, black level).
    pub sensor: Sensor,
    /// Noise seed.
    pub seed: u64,
    /// Shadows and the like.
    pub render: RenderOptions,
    /// The pixel format the host asks for.
    pub pixel_format: PixelFormat,
    /// Colour or mono output on the host.
    pub color: ColorMode,
    /// The fake's serial number.
    pub serial: String,
    /// How often the fake looks for a pending trigger, per second (it checks at this
    /// rate; aravis's default, 25, would add up to 40 ms to every frame).
    pub trigger_frequency: f64,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            size: 128,
            sensor: Sensor::default(),
            seed: 1,
            render: RenderOptions::default(),
            pixel_format: PixelFormat::Mono16,
            color: ColorMode::Mono,
            serial: "RIGSIM01".into(),
            trigger_frequency: 1000.0,
        }
    }
}

/// What the fill callback reads; lives until the fake camera has stopped.
struct Fill {
    sim: Arc<SimCamera>,
    panel: Arc<dyn LedPanel>,
    /// `ArvFakeCamera*`, owned by the `GvFakeCamera`.
    fake: *mut aravis_sys::ArvFakeCamera,
    /// Frames triggered by the controller's pulses, lit as at each pulse.
    pulses: Mutex<VecDeque<Vec<u16>>>,
    hardware: AtomicBool,
    fills: std::sync::atomic::AtomicU64,
}

// SAFETY: `fake` is only used for register reads and writes, which aravis's fake camera
// does on plain memory; the object outlives `Fill` (see `FakeServer::drop`).
unsafe impl Send for Fill {}
unsafe impl Sync for Fill {}

impl Fill {
    fn register(&self, address: u32) -> u32 {
        let mut v = 0;
        // SAFETY: see the `Send` impl; the fake is alive while `self` is.
        unsafe { aravis_sys::arv_fake_camera_read_register(self.fake, address, &mut v) };
        v
    }

    /// Renders one frame into `buffer`.
    fn fill(
        &self,
        buffer: *mut aravis_sys::ArvBuffer,
        exposure_us: u32,
        gain: u32,
        pixel_format: u32,
    ) {
        let levels = if self.hardware.load(Ordering::SeqCst) {
            let mut pulses = self.pulses.lock().expect("pulses");
            let levels = pulses.pop_front().unwrap_or_else(|| self.panel.levels());
            // The fake polls its trigger register (every 100 ms while idle), so two pulses
            // can fall into one poll: keep it armed while pulses wait.
            if !pulses.is_empty() {
                // SAFETY: see the `Send` impl; this runs on the fake's own thread.
                unsafe {
                    aravis_sys::arv_fake_camera_write_register(self.fake, reg::TRIGGER_SOFTWARE, 1)
                };
            }
            levels
        } else {
            self.panel.levels()
        };
        let exposure = exposure_us as f32 * 1e-6;
        if (self.sim.config().exposure_s - exposure).abs() > 1e-9 {
            self.sim.set_exposure(exposure);
        }
        let frame = self.sim.capture_with_levels(&levels);
        self.fills.fetch_add(1, Ordering::Relaxed);
        let Some(format) = PixelFormat::from_pfnc(pixel_format) else {
            return;
        };
        // SAFETY: aravis calls us with a live buffer after checking that its allocation
        // holds the payload of the current width, height and format (it refuses smaller
        // buffers before calling), which is what we write. (`arv_buffer_get_data` reports
        // the bytes received so far, 0 here, not the allocation.)
        let (w, h, data) = unsafe {
            let w = aravis_sys::arv_buffer_get_image_width(buffer).max(0) as usize;
            let h = aravis_sys::arv_buffer_get_image_height(buffer).max(0) as usize;
            let p = aravis_sys::arv_buffer_get_data(buffer, std::ptr::null_mut());
            if p.is_null() {
                return;
            }
            (
                w,
                h,
                std::slice::from_raw_parts_mut(p, format.row_bytes(w) * h),
            )
        };
        let (x0, y0) = (
            self.register(reg::OFFSET_X) as usize,
            self.register(reg::OFFSET_Y) as usize,
        );
        let gain = 10f32.powf(gain as f32 / 20.0);
        let img = &frame.image;
        let (ih, iw, _) = img.dim();
        let at = |x: usize, y: usize, c: usize| -> f32 {
            let (sx, sy) = (x0 + x, y0 + y);
            if sx < iw && sy < ih {
                (img[[sy, sx, c]] * gain).clamp(0.0, 1.0)
            } else {
                0.0
            }
        };
        let luma = |x, y| 0.299 * at(x, y, 0) + 0.587 * at(x, y, 1) + 0.114 * at(x, y, 2);
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                match format {
                    PixelFormat::Mono8 => data[i] = (luma(x, y) * 255.0).round() as u8,
                    PixelFormat::Mono16 => {
                        let v = (luma(x, y) * 65535.0).round() as u16;
                        data[2 * i..2 * i + 2].copy_from_slice(&v.to_le_bytes());
                    }
                    PixelFormat::Rgb8 => {
                        for c in 0..3 {
                            data[3 * i + c] = (at(x, y, c) * 255.0).round() as u8;
                        }
                    }
                    PixelFormat::Bayer { cfa, bits: 8 } => {
                        data[i] = (at(x, y, cfa.channel(x, y)) * 255.0).round() as u8;
                    }
                    _ => return,
                }
            }
        }
    }
}

unsafe extern "C" fn fill_callback(
    buffer: *mut aravis_sys::ArvBuffer,
    data: *mut c_void,
    exposure_us: u32,
    gain: u32,
    pixel_format: u32,
) {
    // SAFETY: `data` is the `Fill` registered with this callback, alive until the fake
    // camera has stopped calling it.
    let fill = unsafe { &*(data as *const Fill) };
    // A panic must not unwind into C.
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        fill.fill(buffer, exposure_us, gain, pixel_format)
    }));
    if result.is_err() {
        warn!("the simulated camera's fill callback panicked; the frame is left as it was");
    }
}

/// A running fake GigE Vision camera serving the simulated world.
pub struct FakeServer {
    gv: Mutex<Option<aravis::GvFakeCamera>>,
    fill: *const Fill,
    sim: Arc<SimCamera>,
}

// SAFETY: the `GvFakeCamera` is `Send` and kept behind a mutex; `fill` points at a `Fill`
// (itself `Send + Sync`) that this struct owns.
unsafe impl Send for FakeServer {}
unsafe impl Sync for FakeServer {}

impl FakeServer {
    /// Starts a fake camera on 127.0.0.1 serving `world` lit by `rig`'s LEDs as `panel`
    /// reports them. Renders every LED's image first (seconds for large images).
    pub fn start(
        world: &World,
        rig: Rig,
        panel: Arc<dyn LedPanel>,
        options: &SimOptions,
    ) -> Result<FakeServer, CameraError> {
        let leds = rig.len();
        let sim = Arc::new(SimCamera::new(
            world,
            rig,
            panel.clone(),
            CameraConfig {
                size: options.size,
                sensor: options.sensor.clone(),
                exposure_s: 0.01,
                seed: options.seed,
                options: options.render,
                camera: rig_sim::render_cmd::Camera::Orthographic,
            },
        ));
        let started = std::time::Instant::now();
        for i in 0..leds {
            sim.led_image(i);
        }
        info!(leds, size = options.size, elapsed = ?started.elapsed(), "simulated camera images rendered");
        let gv = aravis::GvFakeCamera::new_full(Some("127.0.0.1"), Some(&options.serial), None);
        if !gv.is_running() {
            return Err(CameraError::Other(
                "aravis's simulated camera could not listen on 127.0.0.1:3956 (is another one running?)".into(),
            ));
        }
        let fake = gv
            .fake_camera()
            .ok_or_else(|| CameraError::Other("the GvFakeCamera has no FakeCamera".into()))?;
        let fake_ptr: *mut aravis_sys::ArvFakeCamera = fake.to_glib_none().0;
        let size = options.size as u32;
        let code = options
            .pixel_format
            .pfnc()
            .ok_or_else(|| CameraError::Config("a V4L2 format on a GenICam camera".into()))?;
        for (r, v) in [
            (reg::SENSOR_WIDTH, size),
            (reg::SENSOR_HEIGHT, size),
            (reg::WIDTH, size),
            (reg::HEIGHT, size),
            (reg::PIXEL_FORMAT, code),
        ] {
            fake.write_register(r, v);
        }
        fake.set_trigger_frequency(options.trigger_frequency);
        let fill = Box::into_raw(Box::new(Fill {
            sim: sim.clone(),
            panel,
            fake: fake_ptr,
            pulses: Mutex::new(VecDeque::new()),
            hardware: AtomicBool::new(false),
            fills: Default::default(),
        }));
        // SAFETY: the fake camera is alive; `fill` stays valid until `Drop`, which stops
        // the fake (joining its thread) before freeing it.
        unsafe {
            aravis_sys::arv_fake_camera_set_fill_pattern(
                fake_ptr,
                Some(fill_callback),
                fill as *mut c_void,
            );
        }
        Ok(FakeServer {
            gv: Mutex::new(Some(gv)),
            fill,
            sim,
        })
    }

    fn fill(&self) -> &Fill {
        // SAFETY: owned by `self`, freed only in `Drop`.
        unsafe { &*self.fill }
    }

    /// A trigger pulse on the fake's (simulated) input line: a frame lit by `levels` is
    /// sent. Ignored unless the host runs in hardware trigger mode.
    pub fn pulse(&self, levels: &[u16]) {
        let fill = self.fill();
        if !fill.hardware.load(Ordering::SeqCst) {
            return;
        }
        fill.pulses
            .lock()
            .expect("pulses")
            .push_back(levels.to_vec());
        // SAFETY: see `Fill`'s `Send` impl.
        unsafe { aravis_sys::arv_fake_camera_write_register(fill.fake, reg::TRIGGER_SOFTWARE, 1) };
    }

    /// Drops this fraction of the GVSP packets the fake sends (0 to 1), to test damaged
    /// and lost frames.
    pub fn set_lost_packet_ratio(&self, ratio: f64) {
        if let Some(gv) = self.gv.lock().expect("fake camera").as_ref() {
            gv.set_gvsp_lost_ratio(ratio.clamp(0.0, 1.0));
        }
    }

    /// Frames the fill callback has rendered.
    pub fn frames_rendered(&self) -> u64 {
        self.fill().fills.load(Ordering::Relaxed)
    }

    /// The simulated camera that renders the frames.
    pub fn sim(&self) -> &Arc<SimCamera> {
        &self.sim
    }
}

impl Drop for FakeServer {
    fn drop(&mut self) {
        // Dropping the GvFakeCamera stops its thread: no callback runs after this.
        drop(self.gv.lock().expect("fake camera").take());
        // SAFETY: made by `Box::into_raw` in `start`; nothing refers to it any more.
        drop(unsafe { Box::from_raw(self.fill as *mut Fill) });
    }
}

/// A GenICam camera over the real GigE Vision protocol on 127.0.0.1, its frames rendered
/// from the simulated world. Implements [`Camera`]; the LED controller's pulses reach it
/// through [`AravisSim::attach`].
pub struct AravisSim {
    // Field order: the host side closes before the fake stops.
    camera: AravisCamera,
    server: Arc<FakeServer>,
    /// A new stream (after `configure`) gets one throwaway frame at its first start.
    prime: AtomicBool,
}

/// Starts aravis's fake GigE Vision camera on 127.0.0.1 serving `world` as lit by `rig`'s
/// LEDs (levels read from `panel`, normally `SimController::panel()`), and opens it over
/// GigE Vision with the aravis backend. One call for `rigd serve --camera aravis-sim`;
/// blocking (renders every LED once, then connects): call it from `spawn_blocking`.
///
/// ```no_run
/// # fn main() -> Result<(), Box<dyn std::error::Error>> {
/// use rigd::hw::camera::aravis::fake::{open_sim, SimOptions};
/// let controller = rig_sim::controller::SimController::spawn()?;
/// let world = rig_sim::scenes::SceneFile::load("sphere")?.build()?;
/// let rig = rig_sim::rig::Rig::rig16();
/// let camera = open_sim(&world, rig, controller.panel(), SimOptions::default())?;
/// camera.attach(&controller); // hardware triggers from the controller's pulses
/// # Ok(()) }
/// ```
pub fn open_sim(
    world: &World,
    rig: Rig,
    panel: Arc<dyn LedPanel>,
    options: SimOptions,
) -> Result<AravisSim, CameraError> {
    let server = Arc::new(FakeServer::start(world, rig, panel, &options)?);
    let camera = AravisCamera::open(
        Some("127.0.0.1"),
        AravisOptions {
            pixel_format: Some(options.pixel_format),
            color: options.color,
            trigger_source: "Software".into(),
            loopback: Some(true),
            reconnect_timeout: Duration::from_secs(2),
            ..AravisOptions::default()
        },
    )?;
    Ok(AravisSim {
        camera,
        server,
        prime: AtomicBool::new(true),
    })
}

impl AravisSim {
    /// Wires the simulated LED controller's camera-trigger line to the fake camera.
    pub fn attach(&self, controller: &SimController) {
        let server: Weak<FakeServer> = Arc::downgrade(&self.server);
        controller.on_pulse(move |pulse| {
            if let Some(s) = server.upgrade() {
                s.pulse(&pulse.levels);
            }
        });
    }

    /// The fake camera.
    pub fn server(&self) -> &Arc<FakeServer> {
        &self.server
    }

    /// The host side: the aravis backend talking to the fake.
    pub fn camera(&self) -> &AravisCamera {
        &self.camera
    }

    /// What the scene really is (full sensor; crop to the region of interest in use).
    pub fn ground_truth(&self) -> GroundTruth {
        self.server.sim.ground_truth()
    }

    /// Frame counts of the host's stream.
    pub async fn stats(&self) -> Result<StreamStats, CameraError> {
        self.camera.stats().await
    }
}

#[async_trait]
impl Camera for AravisSim {
    fn info(&self) -> CameraInfo {
        CameraInfo {
            driver: "aravis-sim".into(),
            hardware_trigger: true,
            ..self.camera.info()
        }
    }

    async fn configure(&self, settings: &CameraSettings) -> Result<(), CameraError> {
        self.camera.configure(settings).await?;
        self.prime.store(true, Ordering::SeqCst);
        self.server
            .fill()
            .hardware
            .store(settings.trigger == TriggerMode::Hardware, Ordering::SeqCst);
        Ok(())
    }

    async fn start(&self) -> Result<(), CameraError> {
        self.server.fill().pulses.lock().expect("pulses").clear();
        self.camera.start().await?;
        // aravis sizes the stream socket's buffer when a frame's first packet arrives, so
        // the first frame of a stream meets the kernel's default buffer (rmem_default); on
        // a busy machine a large first frame overflows it. One throwaway frame here.
        if self.prime.swap(false, Ordering::SeqCst) {
            let fill = self.server.fill();
            let hardware = fill.hardware.swap(false, Ordering::SeqCst);
            let primed = match self.camera.software_trigger().await {
                Ok(()) => self
                    .camera
                    .next_frame(Duration::from_secs(2))
                    .await
                    .map(|_| ()),
                Err(e) => Err(e),
            };
            fill.hardware.store(hardware, Ordering::SeqCst);
            if let Err(e) = primed {
                warn!("the first frame of the stream was lost ({e}); going on");
            }
        }
        Ok(())
    }

    async fn software_trigger(&self) -> Result<(), CameraError> {
        self.camera.software_trigger().await
    }

    async fn next_frame(&self, timeout: Duration) -> Result<Frame, CameraError> {
        self.camera.next_frame(timeout).await
    }

    async fn stop(&self) -> Result<(), CameraError> {
        self.camera.stop().await
    }
}
