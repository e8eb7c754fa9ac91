//! The simulated rig for `camera = sim`, `lights = sim`: the simulated LED controller (the
//! real firmware core behind a pseudo-terminal, driven by the real serial backend), the
//! simulated camera (renders the scene lit by exactly what the controller has on, triggered
//! by the controller's pulses), and its exact calibration and ground truth.
//!
//! # Layout
//! - [`SimCameraBackend`]: [`Camera`] over `rig_sim::camera::SimCamera`.
//! - [`SimRig`]: all of it built and wired; [`SimRig::start`].

use std::sync::{Arc, Mutex, mpsc};
use std::time::Duration;

use async_trait::async_trait;
use rig_sim::camera::{CameraConfig, SimCamera};
use rig_sim::controller::SimController;
use rig_sim::leds::LedPanel;
use rig_sim::rig::Rig;
use rig_sim::scenes::SceneFile;

use super::sequencer::Calibration;
use crate::hw::camera::{Camera, CameraError, CameraInfo, CameraSettings, Frame, TriggerMode};
use crate::hw::lights::MAX_LEDS;

/// The scene the simulated rig looks at.
pub const SCENE: &str = "sphere";
/// Its image size, pixels (square).
pub const SIZE: usize = 96;

/// [`Camera`] over the simulated camera. In hardware-trigger mode each controller pulse
/// renders a frame (on a thread of its own: the pulse hook must return at once); in
/// software mode a trigger renders what the panel has on now.
pub struct SimCameraBackend {
    camera: Arc<SimCamera>,
    panel: Arc<dyn LedPanel>,
    mode: Mutex<TriggerMode>,
    hardware_trigger: bool,
}

impl SimCameraBackend {
    /// A backend over `camera` (lit by `panel`), fed by `pulses` (the controller's trigger
    /// pulses, as LED levels). `hardware_trigger: false` makes it a camera without a
    /// trigger line (the sequencer then triggers in software).
    pub fn new(
        camera: Arc<SimCamera>,
        panel: Arc<dyn LedPanel>,
        pulses: mpsc::Receiver<[u16; MAX_LEDS]>,
        hardware_trigger: bool,
    ) -> Arc<SimCameraBackend> {
        let b = Arc::new(SimCameraBackend {
            camera,
            panel,
            mode: Mutex::new(TriggerMode::Software),
            hardware_trigger,
        });
        let weak = Arc::downgrade(&b);
        std::thread::Builder::new()
            .name("sim-camera".into())
            .spawn(move || {
                for levels in pulses {
                    let Some(b) = weak.upgrade() else { return };
                    if b.hardware_trigger && *b.mode.lock().expect("mode") == TriggerMode::Hardware
                    {
                        b.camera.pulse(&levels);
                    }
                }
            })
            .expect("spawning the simulated camera's thread");
        b
    }

    /// The simulated camera itself (for tests: reference frames, ground truth).
    pub fn sim(&self) -> &Arc<SimCamera> {
        &self.camera
    }

    fn drain(&self) {
        while self.camera.wait_frame(Duration::ZERO).is_some() {}
    }
}

#[async_trait]
impl Camera for SimCameraBackend {
    fn info(&self) -> CameraInfo {
        let (w, h) = self.camera.size();
        CameraInfo {
            driver: "sim".into(),
            model: format!("rig-sim SimCamera ({SCENE})"),
            serial: "sim-0".into(),
            width: w as u32,
            height: h as u32,
            pixel_format: "RGB32F".into(),
            hardware_trigger: self.hardware_trigger,
        }
    }

    async fn configure(&self, settings: &CameraSettings) -> Result<(), CameraError> {
        if settings.trigger == TriggerMode::Hardware && !self.hardware_trigger {
            return Err(CameraError::Config(
                "this camera has no trigger line".into(),
            ));
        }
        self.camera.set_exposure(settings.exposure_us as f32 * 1e-6);
        *self.mode.lock().expect("mode") = settings.trigger;
        Ok(())
    }

    async fn start(&self) -> Result<(), CameraError> {
        self.drain();
        Ok(())
    }

    async fn software_trigger(&self) -> Result<(), CameraError> {
        let (camera, panel) = (self.camera.clone(), self.panel.clone());
        tokio::task::spawn_blocking(move || camera.pulse(&panel.levels()))
            .await
            .map_err(|e| CameraError::Other(e.to_string()))
    }

    async fn next_frame(&self, timeout: Duration) -> Result<Frame, CameraError> {
        let camera = self.camera.clone();
        let f = tokio::task::spawn_blocking(move || camera.wait_frame(timeout))
            .await
            .map_err(|e| CameraError::Other(e.to_string()))?;
        let f = f.ok_or(CameraError::Timeout(timeout))?;
        Ok(Frame {
            image: f.image,
            frame_id: f.index,
            timestamp_us: None,
        })
    }

    async fn stop(&self) -> Result<(), CameraError> {
        *self.mode.lock().expect("mode") = TriggerMode::Software;
        self.drain();
        Ok(())
    }
}

/// The simulated rig, built: its controller (keep it alive while the daemon runs), the
/// camera backend, the exact calibration and the ground truth.
pub struct SimRig {
    /// The simulated controller behind its pty.
    pub controller: SimController,
    /// The camera.
    pub camera: Arc<SimCameraBackend>,
    /// Exact light directions and intensities (at the scene's target point) and the mask.
    pub calibration: Calibration,
    /// The true normals.
    pub ground_truth: ndarray::Array3<f32>,
}

impl SimRig {
    /// Spawns the simulated controller, builds the scene and the camera (rendering every
    /// LED's image once, so that the first capture is as fast as the rest).
    pub async fn start(hardware_trigger: bool) -> anyhow::Result<SimRig> {
        let controller = SimController::spawn()
            .map_err(|e| anyhow::anyhow!("starting the simulated LED controller: {e}"))?;
        let (tx, rx) = mpsc::channel::<[u16; MAX_LEDS]>();
        let tx = Mutex::new(tx);
        controller.on_pulse(move |p| {
            let _ = tx.lock().expect("pulse channel").send(p.levels);
        });
        let panel = controller.panel();
        let p = panel.clone();
        let camera = tokio::task::spawn_blocking(move || -> anyhow::Result<SimCamera> {
            let world = SceneFile::load(SCENE)?.build()?;
            let camera = SimCamera::new(
                &world,
                Rig::rig16(),
                p,
                CameraConfig {
                    size: SIZE,
                    ..CameraConfig::default()
                },
            );
            for i in 0..camera.rig().len() {
                camera.led_image(i);
            }
            Ok(camera)
        })
        .await??;
        let truth = camera.ground_truth();
        let calibration = Calibration {
            directions: truth.directions.clone(),
            intensities: truth.intensities.clone(),
            mask: Some(truth.mask.clone()),
        };
        let camera = SimCameraBackend::new(Arc::new(camera), panel, rx, hardware_trigger);
        Ok(SimRig {
            controller,
            camera,
            calibration,
            ground_truth: truth.normals,
        })
    }
}
