//! [`Backends`]: what `rigd serve` drives, chosen from the configuration in one place.
//!
//! | `camera` / `lights` | sequencer | reconstructor |
//! |---|---|---|
//! | `sim` / `sim` | [`RigSequencer`] over the simulated LED controller (firmware core behind a pty, real serial backend) and the simulated camera (scene [`sim::SCENE`], triggered by the controller's pulses), exact calibration, ground truth saved | **stand-in**: [`FakeReconstructor`] (least squares) until the solvers land |
//! | anything else | refused: the backend is not in this build yet | |
//!
//! [`stand_ins`] builds the capture fakes instead (a software-rendered sphere), for tests
//! that want captures in milliseconds. `/v1/rig` and the start-up log say which is in use.

use std::sync::Arc;

use super::sequencer::{RigSequencer, SequencerOptions};
use super::sim::{self, SimRig};
use crate::capture::fake::{FakeReconstructor, FakeSequencer};
use crate::capture::{BoxFuture, Reconstructor, Sequencer};
use crate::config::{CameraSpec, Config, LightsSpec};
use crate::http::{Component, RigDescription, RigInfo, StaticRig};
use crate::hw::camera::Camera;
use crate::hw::lights::LightController;
use crate::hw::lights::port::PortSpec;
use crate::hw::lights::serial::{SerialLights, SerialOptions};

type Closer = Box<dyn FnOnce() -> BoxFuture<'static, ()> + Send>;

/// The rig and the solvers behind the scheduler, and what `/v1/rig` says of them.
pub struct Backends {
    /// Takes the frames.
    pub sequencer: Arc<dyn Sequencer>,
    /// Turns stacks into normal maps.
    pub reconstructor: Arc<dyn Reconstructor>,
    /// Describes the rig and says whether it is ready.
    pub rig: Arc<dyn RigInfo>,
    /// Logged at start (and shown by `/v1/rig` where the rig includes them).
    pub warnings: Vec<String>,
    /// The LED controller, whose trigger input starts captures ([`super::inputs`]).
    pub lights: Option<Arc<dyn LightController>>,
    closers: Vec<Closer>,
}

impl std::fmt::Debug for Backends {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Backends")
            .field("rig", &self.rig.describe())
            .field("warnings", &self.warnings)
            .finish()
    }
}

impl Backends {
    /// Backends of these parts, with nothing to close.
    pub fn new(
        sequencer: Arc<dyn Sequencer>,
        reconstructor: Arc<dyn Reconstructor>,
        rig: Arc<dyn RigInfo>,
    ) -> Backends {
        Backends {
            sequencer,
            reconstructor,
            rig,
            warnings: Vec::new(),
            lights: None,
            closers: Vec::new(),
        }
    }

    /// Runs `close` when the daemon stops, after the scheduler (LED controller: all off).
    pub fn on_close<F>(mut self, close: F) -> Backends
    where
        F: FnOnce() -> BoxFuture<'static, ()> + Send + 'static,
    {
        self.closers.push(Box::new(close));
        self
    }

    /// Runs the close hooks, in order.
    pub async fn close(self) {
        for c in self.closers {
            c().await;
        }
    }
}

/// What every stand-in warning says.
pub const STAND_IN_WARNING: &str = "STAND-INS: the capture fakes (a software-rendered Lambertian \
sphere, 16 LEDs) and a least-squares fake solver, not the simulated rig; captures show the API \
working, not the rig";

/// The warning while the solvers are not in this build.
pub const SOLVER_WARNING: &str = "the reconstructor is a STAND-IN: least squares \
(capture::fake::FakeReconstructor), not the CNN; normal maps are least-squares maps";

/// The backends `config` names.
pub async fn backends(config: &Config) -> anyhow::Result<Backends> {
    match (&config.camera, &config.lights) {
        (CameraSpec::Sim, LightsSpec::Sim) => simulated(config).await,
        (camera, lights) => anyhow::bail!(
            "camera {camera} with lights {lights} is not in this build yet: only camera = sim \
             with lights = sim runs now"
        ),
    }
}

/// Least squares from the capture fakes, offered as solver `ls` only (the fake's `flat`
/// solver is for tests, not for users).
struct LeastSquares(FakeReconstructor);

impl Reconstructor for LeastSquares {
    fn solvers(&self) -> Vec<String> {
        vec!["ls".into()]
    }

    fn reconstruct(
        &self,
        stack: &rig_diligent::Stack,
        solver: Option<&str>,
    ) -> Result<crate::capture::Reconstruction, crate::capture::BoxError> {
        self.0.reconstruct(stack, solver)
    }
}

/// The rig as it is now: the controller's link and the camera's identity.
struct LiveRig {
    lights: Arc<dyn LightController>,
    camera: Arc<dyn Camera>,
    port: String,
    model: Component,
    simulated: bool,
    warnings: Vec<String>,
}

impl RigInfo for LiveRig {
    fn describe(&self) -> RigDescription {
        let health = self.lights.health().borrow().clone();
        let mut controller = Component {
            driver: if self.simulated { "sim" } else { "serial" }.into(),
            description: self.port.clone(),
            up: health.is_connected(),
            details: Default::default(),
        };
        match (&health, self.lights.info()) {
            (crate::hw::lights::Health::Disconnected(why), _) => {
                controller.details.insert("error".into(), why.clone());
            }
            (_, Some(i)) => {
                controller
                    .details
                    .insert("firmware".into(), i.firmware.to_string());
                controller
                    .details
                    .insert("protocol".into(), i.version.to_string());
                controller.details.insert("leds".into(), i.leds.to_string());
            }
            _ => {}
        }
        let ci = self.camera.info();
        let mut camera = Component {
            driver: ci.driver.clone(),
            description: ci.model.clone(),
            up: true,
            details: Default::default(),
        };
        camera
            .details
            .insert("size".into(), format!("{} x {}", ci.width, ci.height));
        camera
            .details
            .insert("hardware_trigger".into(), ci.hardware_trigger.to_string());
        RigDescription {
            controller,
            camera,
            model: self.model.clone(),
            simulated: self.simulated,
            warnings: self.warnings.clone(),
        }
    }
}

/// The simulated rig: controller behind its pty, simulated camera, exact calibration.
async fn simulated(config: &Config) -> anyhow::Result<Backends> {
    let rig = SimRig::start(true).await?;
    let port = rig.controller.path().display().to_string();
    let lights = SerialLights::open(
        PortSpec::Path(rig.controller.path().to_path_buf()),
        SerialOptions::default(),
    )
    .await
    .map_err(|e| anyhow::anyhow!("opening the simulated LED controller on {port}: {e}"))?;
    let lights: Arc<dyn LightController> = lights;
    let camera: Arc<dyn Camera> = rig.camera.clone();
    let sequencer = RigSequencer::new(
        lights.clone(),
        camera.clone(),
        rig.calibration.clone(),
        Some(rig.ground_truth.clone()),
        SequencerOptions::default(),
    );
    let mut warnings = vec![SOLVER_WARNING.to_owned()];
    if let Some(m) = &config.model {
        warnings.push(format!(
            "model {} is not used: the stand-in solver is least squares",
            m.display()
        ));
    }
    let info = LiveRig {
        lights: lights.clone(),
        camera,
        port,
        model: Component {
            driver: "stand-in".into(),
            description: "least squares (capture::fake::FakeReconstructor)".into(),
            up: true,
            details: Default::default(),
        },
        simulated: true,
        warnings: warnings.clone(),
    };
    tracing::info!(scene = sim::SCENE, size = sim::SIZE, "simulated rig up");
    let controller = rig.controller;
    let input_lights = lights.clone();
    let mut b = Backends::new(
        Arc::new(sequencer),
        Arc::new(LeastSquares(FakeReconstructor::new())),
        Arc::new(info),
    )
    .on_close(move || {
        Box::pin(async move {
            if let Err(e) = lights.shutdown().await {
                tracing::warn!(error = %e, "LED controller shutdown");
            }
            drop(controller);
        })
    });
    b.warnings = warnings;
    b.lights = Some(input_lights);
    Ok(b)
}

/// The capture fakes, sized for a demo (16 LEDs, 64 x 64 frames, 20 ms a frame).
pub fn stand_ins(config: &Config) -> Backends {
    let leds = 16;
    let seq = FakeSequencer::new()
        .with_leds(leds)
        .with_size(64, 64)
        .with_frame_time(std::time::Duration::from_millis(20));
    let part = |driver: &str, description: &str| Component {
        driver: driver.into(),
        description: description.into(),
        up: true,
        details: Default::default(),
    };
    let mut warnings = vec![STAND_IN_WARNING.to_owned()];
    if let Some(m) = &config.model {
        warnings.push(format!(
            "model {} is not used: the stand-in solver is least squares",
            m.display()
        ));
    }
    let mut controller = part("stand-in", "capture::fake::FakeSequencer");
    controller.details.insert("leds".into(), leds.to_string());
    let rig = StaticRig::new(RigDescription {
        controller,
        camera: part("stand-in", "software-rendered Lambertian sphere, 64 x 64"),
        model: part(
            "stand-in",
            "capture::fake::FakeReconstructor (least squares)",
        ),
        simulated: true,
        warnings: warnings.clone(),
    });
    let mut b = Backends::new(
        Arc::new(seq),
        Arc::new(LeastSquares(FakeReconstructor::new())),
        rig,
    );
    b.warnings = warnings;
    b
}
