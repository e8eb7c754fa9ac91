//! [`SimCam`]: the [`Camera`] trait over `rig-sim`'s simulated camera.
//!
//! Software triggers read the LED panel at the instant of the call; hardware triggers are
//! the simulated LED controller's trigger pulses ([`SimCam::attach`] registers the hook),
//! each carrying the LED levels at the pulse. Triggers only queue the levels; frames are
//! rendered in [`Camera::next_frame`] on a blocking thread, so the controller's timing never
//! waits for the renderer. [`SimCameraSettings`] is the `[sim_camera]` table: projection,
//! distance, focal length and frame size.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, Weak};
use std::time::Duration;

use async_trait::async_trait;
use ndarray::s;
use rig_sim::camera::{CameraConfig, GroundTruth, SimCamera};
use rig_sim::controller::SimController;
use rig_sim::leds::LedPanel;
use rig_sim::render_cmd::Camera as SimProjection;
use rig_sim::rig::Rig;
use rig_sim::scenes::World;
use serde::Deserialize;
use tokio::sync::Notify;

use super::{Camera, CameraError, CameraInfo, CameraSettings, Frame, Roi, TriggerMode};

/// The simulated camera's image size unless `[sim_camera]` sets one, pixels (square).
pub const SIZE: usize = 96;

/// The simulated camera as the configuration file's `[sim_camera]` table sets it; every key
/// optional (the default: orthographic, 96 px, the rig at rig16's own 78 mm).
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimCameraSettings {
    /// `orthographic` (parallel rays over the scene's field of view) or `pinhole`.
    #[serde(default)]
    pub projection: Projection,
    /// How far above the table the rig (camera and LEDs) sits, millimetres.
    pub distance_mm: Option<f32>,
    /// A pinhole's focal length, pixels (default: the scene's field of view across the
    /// frame at rig16's own distance).
    pub focal_px: Option<f32>,
    /// The frame's side, pixels (default [`SIZE`]).
    pub size: Option<usize>,
}

/// The simulated camera's projection.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Projection {
    /// Parallel rays.
    #[default]
    Orthographic,
    /// A perspective camera in the LED ring.
    Pinhole,
}

impl SimCameraSettings {
    /// Checks ranges.
    pub fn check(&self) -> Result<(), String> {
        if let Some(d) = self.distance_mm
            && !(d.is_finite() && (10.0..=2000.0).contains(&d))
        {
            return Err(format!("distance_mm {d} is outside 10..=2000"));
        }
        if let Some(f) = self.focal_px
            && !(f.is_finite() && f > 0.0)
        {
            return Err(format!("focal_px {f} must be positive"));
        }
        if self.focal_px.is_some() && self.projection != Projection::Pinhole {
            return Err("focal_px needs projection = \"pinhole\"".into());
        }
        if let Some(n) = self.size
            && !(16..=4096).contains(&n)
        {
            return Err(format!("size {n} is outside 16..=4096"));
        }
        Ok(())
    }

    /// rig16 at the configured distance and the camera settings for `world`.
    pub(crate) fn build(&self, world: &World) -> (Rig, CameraConfig) {
        let rig = Rig::rig16();
        let own = rig.working_distance();
        let size = self.size.unwrap_or(SIZE);
        let camera = match self.projection {
            Projection::Orthographic => SimProjection::Orthographic,
            Projection::Pinhole => SimProjection::Pinhole {
                focal_px: self
                    .focal_px
                    .unwrap_or_else(|| SimProjection::focal_for(size, world.fov_mm, own)),
            },
        };
        let rig = match self.distance_mm {
            Some(d) => rig.raised(d - own),
            None => rig,
        };
        let config = CameraConfig {
            size,
            camera,
            ..CameraConfig::default()
        };
        (rig, config)
    }
}

#[derive(Debug)]
struct State {
    settings: CameraSettings,
    running: bool,
    queue: VecDeque<Vec<u16>>,
    next_id: u64,
}

/// A simulated camera behind the [`Camera`] trait.
pub struct SimCam {
    camera: Arc<SimCamera>,
    panel: Arc<dyn LedPanel>,
    state: Mutex<State>,
    ready: Notify,
    trigger_line: AtomicBool,
    faults: Mutex<CameraFaults>,
}

/// Faults asked for by [`SimCam::lose_frames`] and [`SimCam::hang`].
#[derive(Debug, Default)]
struct CameraFaults {
    /// Frames still to lose.
    lose: usize,
    /// Every frame is lost until then.
    hung_until: Option<std::time::Instant>,
}

impl CameraFaults {
    /// Whether the frame taken now is lost.
    fn take(&mut self) -> bool {
        if self
            .hung_until
            .is_some_and(|t| std::time::Instant::now() < t)
        {
            return true;
        }
        self.hung_until = None;
        if self.lose > 0 {
            self.lose -= 1;
            return true;
        }
        false
    }
}

impl SimCam {
    /// Wraps `camera`; software triggers read `panel` (give it the panel the camera reads).
    pub fn new(camera: Arc<SimCamera>, panel: Arc<dyn LedPanel>) -> Arc<SimCam> {
        Arc::new(SimCam {
            camera,
            panel,
            state: Mutex::new(State {
                settings: CameraSettings::default(),
                running: false,
                queue: VecDeque::new(),
                next_id: 0,
            }),
            ready: Notify::new(),
            trigger_line: AtomicBool::new(false),
            faults: Mutex::new(CameraFaults::default()),
        })
    }

    /// Loses the next `n` frames: triggered and counted (a gap in the frame ids), never
    /// delivered, as a dropped GigE Vision block.
    pub fn lose_frames(&self, n: usize) {
        self.faults.lock().expect("sim camera faults").lose += n;
    }

    /// Stops answering for `duration`: every frame triggered meanwhile is lost, so a reader
    /// times out.
    pub fn hang(&self, duration: Duration) {
        self.faults.lock().expect("sim camera faults").hung_until =
            Some(std::time::Instant::now() + duration);
    }

    /// Wires the simulated controller's trigger line to this camera: in hardware trigger
    /// mode, each pulse queues a frame lit by the levels at the pulse. Until then the camera
    /// says it has no trigger line ([`CameraInfo::hardware_trigger`]), so a sequencer
    /// triggers it in software.
    pub fn attach(self: &Arc<Self>, controller: &SimController) {
        self.trigger_line.store(true, Ordering::Relaxed);
        let me: Weak<SimCam> = Arc::downgrade(self);
        controller.on_pulse(move |pulse| {
            if let Some(cam) = me.upgrade() {
                cam.pulse(&pulse.levels);
            }
        });
    }

    /// A hardware trigger pulse with the LED levels at that instant (ignored unless running
    /// in hardware trigger mode).
    pub fn pulse(&self, levels: &[u16]) {
        let mut st = self.state.lock().expect("sim camera state");
        if st.running && st.settings.trigger == TriggerMode::Hardware {
            st.queue.push_back(levels.to_vec());
            drop(st);
            self.ready.notify_one();
        }
    }

    /// The simulated camera.
    pub fn sim(&self) -> &Arc<SimCamera> {
        &self.camera
    }

    /// What the scene really is (cropped to the region of interest in use).
    pub fn ground_truth(&self) -> GroundTruth {
        let mut gt = self.camera.ground_truth();
        if let Some(r) = self.state.lock().expect("sim camera state").settings.roi {
            let (x0, y0) = (r.x as usize, r.y as usize);
            let (x1, y1) = (x0 + r.width as usize, y0 + r.height as usize);
            gt.normals = gt.normals.slice(s![y0..y1, x0..x1, ..]).to_owned();
            gt.mask = gt.mask.slice(s![y0..y1, x0..x1]).to_owned();
            gt.depth = gt.depth.slice(s![y0..y1, x0..x1]).to_owned();
            gt.rig_model = gt.rig_model.crop(y0, x0, y1 - y0, x1 - x0);
        }
        gt
    }
}

fn check_roi(roi: &Option<Roi>, (w, h): (usize, usize)) -> Result<(), CameraError> {
    if let Some(r) = roi
        && (r.width == 0
            || r.height == 0
            || (r.x + r.width) as usize > w
            || (r.y + r.height) as usize > h)
    {
        return Err(CameraError::Config(format!(
            "region {}x{} at ({}, {}) does not fit the {w}x{h} sensor",
            r.width, r.height, r.x, r.y
        )));
    }
    Ok(())
}

#[async_trait]
impl Camera for SimCam {
    fn info(&self) -> CameraInfo {
        let (w, h) = self.camera.size();
        CameraInfo {
            driver: "sim".into(),
            model: "rig-sim simulated camera".into(),
            serial: "sim".into(),
            width: w as u32,
            height: h as u32,
            pixel_format: if self.camera.config().sensor.mono {
                "Mono (linear f32)".into()
            } else {
                "RGB (linear f32)".into()
            },
            hardware_trigger: self.trigger_line.load(Ordering::Relaxed),
        }
    }

    async fn configure(&self, settings: &CameraSettings) -> Result<(), CameraError> {
        if settings.exposure_us == 0 {
            return Err(CameraError::Config("exposure must be above 0 us".into()));
        }
        if settings.gain_db != 0.0 {
            return Err(CameraError::Config(format!(
                "the simulated camera has no analogue gain ({} dB asked); set its sensor instead",
                settings.gain_db
            )));
        }
        check_roi(&settings.roi, self.camera.size())?;
        self.camera.set_exposure(settings.exposure_us as f32 * 1e-6);
        self.state.lock().expect("sim camera state").settings = settings.clone();
        Ok(())
    }

    async fn start(&self) -> Result<(), CameraError> {
        let mut st = self.state.lock().expect("sim camera state");
        st.running = true;
        st.queue.clear();
        Ok(())
    }

    async fn software_trigger(&self) -> Result<(), CameraError> {
        let levels = self.panel.levels();
        let mut st = self.state.lock().expect("sim camera state");
        if !st.running {
            return Err(CameraError::Other("triggered before start".into()));
        }
        if st.settings.trigger != TriggerMode::Software {
            return Err(CameraError::Config(
                "software trigger in hardware trigger mode".into(),
            ));
        }
        st.queue.push_back(levels);
        drop(st);
        self.ready.notify_one();
        Ok(())
    }

    async fn next_frame(&self, timeout: Duration) -> Result<Frame, CameraError> {
        let deadline = tokio::time::Instant::now() + timeout;
        let (levels, roi, id) = 'frame: loop {
            let notified = self.ready.notified();
            {
                let mut st = self.state.lock().expect("sim camera state");
                while let Some(levels) = st.queue.pop_front() {
                    st.next_id += 1;
                    if !self.faults.lock().expect("sim camera faults").take() {
                        break 'frame (levels, st.settings.roi, st.next_id - 1);
                    }
                }
            }
            if tokio::time::timeout_at(deadline, notified).await.is_err() {
                return Err(CameraError::Timeout(timeout));
            }
        };
        let camera = self.camera.clone();
        let frame = tokio::task::spawn_blocking(move || camera.capture_with_levels(&levels))
            .await
            .map_err(|e| CameraError::Other(format!("renderer failed: {e}")))?;
        let image = match roi {
            None => frame.image,
            Some(r) => {
                let (x0, y0) = (r.x as usize, r.y as usize);
                frame
                    .image
                    .slice(s![
                        y0..y0 + r.height as usize,
                        x0..x0 + r.width as usize,
                        ..
                    ])
                    .to_owned()
            }
        };
        Ok(Frame {
            image,
            frame_id: id,
            timestamp_us: None,
        })
    }

    async fn stop(&self) -> Result<(), CameraError> {
        let mut st = self.state.lock().expect("sim camera state");
        st.running = false;
        st.queue.clear();
        Ok(())
    }
}
