//! [`Backends`]: what `rigd serve` drives, chosen from the configuration in one place.
//!
//! | `camera` / `lights` | sequencer | reconstructor |
//! |---|---|---|
//! | `sim` / `sim` | **stand-in**: [`FakeSequencer`] (a Lambertian sphere rendered in software, 16 LEDs, with ground truth) | **stand-in**: [`FakeReconstructor`] (least squares) |
//! | anything else | refused: the backend is not in this build yet | |
//!
//! The stand-ins are the capture fakes; the simulated LED controller (behind its pty), the
//! simulated camera and the solvers replace them here as they land, and `/v1/rig` and the
//! start-up log say loudly which are in use.

use std::sync::Arc;

use crate::capture::fake::{FakeReconstructor, FakeSequencer};
use crate::capture::{BoxFuture, Reconstructor, Sequencer};
use crate::config::{CameraSpec, Config, LightsSpec};
use crate::http::{Component, RigDescription, RigInfo, StaticRig};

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
pub const STAND_IN_WARNING: &str = "camera = sim and lights = sim run on STAND-INS: the capture fakes \
(a software-rendered Lambertian sphere, 16 LEDs) and a least-squares fake solver, not the simulated \
LED controller, simulated camera and CNN; captures show the API working, not the rig";

/// The backends `config` names.
pub async fn backends(config: &Config) -> anyhow::Result<Backends> {
    match (&config.camera, &config.lights) {
        (CameraSpec::Sim, LightsSpec::Sim) => Ok(stand_ins(config)),
        (camera, lights) => anyhow::bail!(
            "camera {camera} with lights {lights} is not in this build yet: only camera = sim \
             with lights = sim runs now"
        ),
    }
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
    let mut b = Backends::new(Arc::new(seq), Arc::new(FakeReconstructor::new()), rig);
    b.warnings = warnings;
    b
}
