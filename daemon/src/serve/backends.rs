//! [`Backends`]: what `rigd serve` drives, chosen from the configuration in one place.
//!
//! | `camera` | `lights` | what runs |
//! |---|---|---|
//! | `sim` | `sim` | the simulated controller (firmware core behind a pty, real serial backend) and the simulated camera, triggered by the controller's pulses ([`super::sim`]) |
//! | `aravis-sim` | `sim` | the same controller; aravis's fake GigE Vision camera on 127.0.0.1 serving the scene over the real protocol (feature `aravis`) |
//! | `aravis[:ID]`, `v4l2[:DEV]` | `serial:PATH`, `serial:usb:VID:PID`, `gpio` | real hardware: a calibration file is required ([`rig_calib::folder::load_calibration`]) |
//!
//! A simulated camera renders what the simulated controller lights, so it needs
//! `lights = sim`; real LEDs cannot light a simulated scene, nor simulated LEDs a real one:
//! both mixes are refused with a message saying so. The solvers are [`SolverSet`]: the CNN
//! (the shipped model, or `model`) unless `solver` names another default.

use std::sync::Arc;

use anyhow::{Context as _, bail};
use rig_solve::CnnOptions;

use super::live_rig::LiveRig;
use super::open::{open_camera, open_gpio, open_serial};
use super::sim::{self, SimRig};
use super::solvers::SolverSet;
use crate::capture::sequencer::{Calibration, RigSequencer, SequencerOptions, SimTruth};
use crate::capture::{Reconstructor, Sequencer};
use crate::config::{CameraSpec, Config, LedsSpec, MaskSpec};
use crate::http::RigInfo;
use crate::hw::camera::Camera;
use crate::hw::camera::watch::WatchedCamera;
use crate::hw::leds::LedController;
use crate::hw::leds::port::PortSpec;
use crate::hw::sim_faults::{FaultInjector, SimRigMetrics};
use crate::prometheus::MetricsSource;
use rig_calib::folder::{load_calibration, load_rig_model};

/// A boxed future: what a [`Closer`] returns.
type BoxFuture<'a, T> = std::pin::Pin<Box<dyn std::future::Future<Output = T> + Send + 'a>>;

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
    pub lights: Option<Arc<dyn LedController>>,
    /// Metrics kept outside the HTTP layer (the inference server's), for `/metrics`.
    pub metrics: Vec<Arc<dyn MetricsSource>>,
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
            metrics: Vec::new(),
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

/// How often the inference server is asked whether it is ready, between requests.
const REMOTE_PROBE_INTERVAL: std::time::Duration = std::time::Duration::from_secs(10);

/// The backends `config` names.
pub async fn backends(config: &Config) -> anyhow::Result<Backends> {
    let model = config.model.clone();
    let solver = config.solver;
    let cnn = CnnOptions {
        flips: config.cnn_flips,
        ..CnnOptions::default()
    };
    let remote = match &config.remote {
        Some(r) => Some((r.options().context("[remote]")?, r.fallback())),
        None => None,
    };
    let solvers = tokio::task::spawn_blocking(move || {
        SolverSet::load_with_remote(solver, model.as_deref(), remote, &cnn)
    })
    .await?
    .context("loading the solvers")?;
    let network = solvers.remote_network().cloned();
    let mut b = rig_backends(config, solvers).await?;
    if let Some(network) = network {
        b.metrics.push(network.health().clone());
        let stop = tokio_util::sync::CancellationToken::new();
        let task = tokio::spawn(probe(network, REMOTE_PROBE_INTERVAL, stop.clone()));
        b = b.on_close(move || {
            Box::pin(async move {
                stop.cancel();
                let _ = task.await;
            })
        });
    }
    Ok(b)
}

/// Asks the inference server whether it is ready every `interval` until `stop`, so that
/// `/readyz` and `/v1/rig` follow it between captures.
async fn probe(
    network: crate::infer::RemoteNetwork,
    interval: std::time::Duration,
    stop: tokio_util::sync::CancellationToken,
) {
    let mut was_up = None;
    loop {
        tokio::select! {
            _ = tokio::time::sleep(interval) => {}
            _ = stop.cancelled() => return,
        }
        let n = network.clone();
        let up = match tokio::task::spawn_blocking(move || n.probe()).await {
            Ok(Ok(())) => true,
            Ok(Err(e)) => {
                if was_up != Some(false) {
                    tracing::warn!(error = %e, "the inference server is down");
                }
                false
            }
            Err(_) => return,
        };
        if up && was_up == Some(false) {
            tracing::info!(server = %network.options().url, "the inference server is back");
        }
        was_up = Some(up);
    }
}

/// The rig `config` names, with `solvers` behind it.
async fn rig_backends(config: &Config, solvers: SolverSet) -> anyhow::Result<Backends> {
    match (&config.camera, &config.lights) {
        (CameraSpec::Sim | CameraSpec::AravisSim, LedsSpec::Sim) => {
            simulated(config, solvers).await
        }
        (camera @ (CameraSpec::Sim | CameraSpec::AravisSim), lights) => bail!(
            "camera {camera} renders the LEDs of the simulated controller: it needs lights = sim, \
             not {lights}"
        ),
        (camera, LedsSpec::Sim) => bail!(
            "lights = sim cannot light what the real camera {camera} sees: use lights = \
             serial:PATH or gpio, or camera = sim"
        ),
        (camera, lights) => hardware(config, camera, lights, solvers).await,
    }
}

/// The parts every rig is assembled from.
struct Parts {
    lights: Arc<dyn LedController>,
    camera: Arc<dyn Camera>,
    calibration: Calibration,
    ground_truth: Option<SimTruth>,
    controller_driver: &'static str,
    port: String,
    simulated: bool,
    /// Dropped after the LEDs are off at shutdown (the simulated controller, a fake camera).
    keep: Box<dyn std::any::Any + Send>,
    /// The simulated rig's fault injector: stopped before the LEDs are turned off.
    faults: Option<FaultInjector>,
}

fn assemble(parts: Parts, solvers: SolverSet, mut warnings: Vec<String>) -> Backends {
    warnings.extend(solvers.warnings().iter().cloned());
    let rig_model = parts.calibration.rig.clone();
    let camera = WatchedCamera::new(parts.camera);
    let sequencer = RigSequencer::new(
        parts.lights.clone(),
        camera.clone(),
        parts.calibration,
        parts.ground_truth,
        SequencerOptions::default(),
    );
    let solvers = Arc::new(solvers);
    let info = LiveRig {
        lights: parts.lights.clone(),
        camera,
        controller_driver: parts.controller_driver.into(),
        port: parts.port,
        solvers: solvers.clone(),
        simulated: parts.simulated,
        rig_model,
        warnings: warnings.clone(),
    };
    let lights = parts.lights;
    let input_lights = lights.clone();
    let keep = parts.keep;
    let faults = parts.faults;
    let mut b = Backends::new(Arc::new(sequencer), solvers, Arc::new(info)).on_close(move || {
        Box::pin(async move {
            drop(faults);
            if let Err(e) = lights.shutdown().await {
                tracing::warn!(error = %e, "LED controller shutdown");
            }
            drop(keep);
        })
    });
    b.warnings = warnings;
    b.lights = Some(input_lights);
    b
}

/// The mask a configuration asks for; `scene` is the simulated camera's exact one.
fn mask_of(
    spec: &MaskSpec,
    scene: Option<&ndarray::Array2<bool>>,
) -> anyhow::Result<Option<ndarray::Array2<bool>>> {
    Ok(match spec {
        MaskSpec::Auto => None,
        MaskSpec::Scene => match scene {
            Some(m) => Some(m.clone()),
            None => bail!("mask = scene is for simulated cameras: use auto or a PNG"),
        },
        MaskSpec::File(p) => Some(
            rig_diligent::png::read_mask(p)
                .with_context(|| format!("reading the mask {}", p.display()))?,
        ),
    })
}

/// The simulated rig, with the simulated camera or aravis's fake GigE Vision camera.
async fn simulated(config: &Config, solvers: SolverSet) -> anyhow::Result<Backends> {
    let mut warnings = Vec::new();
    let (controller, camera, truth, sim_cam): SimParts = match &config.camera {
        CameraSpec::AravisSim => aravis_sim(&config.scene).await?,
        _ => {
            let rig = SimRig::start_with(&config.scene, &config.sim_camera, true).await?;
            let truth = rig.camera.ground_truth();
            (rig.controller, rig.camera.clone(), truth, Some(rig.camera))
        }
    };
    let controller = Arc::new(controller);
    let port = controller.path().display().to_string();
    let lights = open_serial(&PortSpec::Path(controller.path().into()), &port).await?;
    let faults = if config.sim_faults.any() {
        warnings.push("the simulated rig injects faults ([sim_faults])".into());
        Some(FaultInjector::start(
            &config.sim_faults,
            controller.clone(),
            sim_cam,
        )?)
    } else {
        None
    };
    let metrics = SimRigMetrics {
        on_time: controller.on_time(),
        faults: faults.as_ref().map(FaultInjector::counts),
    };
    let mut calibration = sim::calibration_of(&truth);
    if let Some(path) = &config.calibration {
        let table = load_calibration(path, calibration.leds())?;
        warnings.push(format!(
            "simulated rig with the light calibration {} instead of its exact lights",
            path.display()
        ));
        calibration.lights = table;
        // A light calibration replaces the exact lights, the near-light model included.
        calibration.rig = None;
    }
    calibration.mask = mask_of(
        config.mask.as_ref().unwrap_or(&MaskSpec::Scene),
        Some(&truth.mask),
    )?;
    tracing::info!(scene = %config.scene, size = crate::hw::camera::sim::SIZE, camera = %config.camera, "simulated rig up");
    let mut b = assemble(
        Parts {
            lights,
            camera,
            calibration,
            ground_truth: Some(SimTruth {
                depth: truth.depth_along_axis(),
                normals: truth.normals,
            }),
            controller_driver: "sim",
            port,
            simulated: true,
            keep: Box::new(controller),
            faults,
        },
        solvers,
        warnings,
    );
    b.metrics.push(Arc::new(metrics));
    Ok(b)
}

/// The simulated controller, the camera, the ground truth and the simulated camera itself
/// (none for aravis's fake camera).
type SimParts = (
    rig_sim::controller::SimController,
    Arc<dyn Camera>,
    rig_sim::camera::GroundTruth,
    Option<Arc<crate::hw::camera::sim::SimCam>>,
);

#[cfg(feature = "aravis")]
async fn aravis_sim(scene: &str) -> anyhow::Result<SimParts> {
    use crate::hw::camera::aravis::fake::{SimOptions, open_sim};
    let (controller, world) = sim::controller_and_world(scene).await?;
    let panel = controller.panel();
    let camera = tokio::task::spawn_blocking(move || {
        open_sim(
            &world,
            rig_sim::rig::Rig::rig16(),
            panel,
            SimOptions {
                size: crate::hw::camera::sim::SIZE,
                ..SimOptions::default()
            },
        )
    })
    .await?
    .context("starting aravis's fake GigE Vision camera on 127.0.0.1")?;
    camera.attach(&controller);
    let truth = camera.ground_truth();
    Ok((controller, Arc::new(camera), truth, None))
}

#[cfg(not(feature = "aravis"))]
async fn aravis_sim(_: &str) -> anyhow::Result<SimParts> {
    bail!("camera aravis-sim needs rigd built with --features aravis (Debian: libaravis-dev)")
}

/// Real hardware: the camera, the LED controller and the calibration file.
async fn hardware(
    config: &Config,
    camera: &CameraSpec,
    lights: &LedsSpec,
    solvers: SolverSet,
) -> anyhow::Result<Backends> {
    if config.sim_faults.any() {
        bail!("sim_faults is for the simulated rig (lights = sim)");
    }
    let Some(cal_path) = &config.calibration else {
        bail!(
            "real LEDs need a light calibration: calibration = DIR (light_directions.txt and \
             light_intensities.txt, from rigd calibrate lights and rigd calibrate intensities)"
        );
    };
    let mask = mask_of(config.mask.as_ref().unwrap_or(&MaskSpec::Auto), None)?;
    let (lights, driver, port): (Arc<dyn LedController>, _, _) = match lights {
        LedsSpec::Serial(p) => {
            let label = p.display().to_string();
            let spec: PortSpec = label.parse().map_err(|e: String| anyhow::anyhow!(e))?;
            (open_serial(&spec, &label).await?, "serial", label)
        }
        LedsSpec::Gpio => (open_gpio(config).await?, "gpio", "Raspberry Pi GPIO".into()),
        LedsSpec::Sim => unreachable!("handled by backends()"),
    };
    let leds = lights.info().map_or(0, |i| usize::from(i.leds));
    let table = load_calibration(cal_path, leds)?;
    let rig = load_rig_model(cal_path, leds)?;
    let camera = match open_camera(camera).await {
        Ok(c) => c,
        Err(e) => {
            // Nothing may stay lit because the camera failed.
            let _ = lights.shutdown().await;
            return Err(e);
        }
    };
    tracing::info!(camera = %camera.info().model, port, "rig up");
    Ok(assemble(
        Parts {
            lights,
            camera,
            calibration: Calibration {
                lights: table,
                mask,
                rig,
            },
            ground_truth: None,
            controller_driver: driver,
            port,
            simulated: false,
            keep: Box::new(()),
            faults: None,
        },
        solvers,
        Vec::new(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn mixing_simulated_and_real_parts_is_refused_with_a_reason() {
        let data = tempfile::tempdir().unwrap();
        let mut cfg = Config::defaults(&|_| None);
        cfg.data = data.path().into();
        cfg.solver = rig_solve::SolverKind::Ls;
        cfg.lights = LedsSpec::Serial("/dev/ttyACM0".into());
        let e = backends(&cfg).await.unwrap_err().to_string();
        assert!(e.contains("needs lights = sim"), "{e}");
        cfg.camera = CameraSpec::V4l2 { device: None };
        cfg.lights = LedsSpec::Sim;
        let e = backends(&cfg).await.unwrap_err().to_string();
        assert!(e.contains("cannot light"), "{e}");
        // Real parts without a calibration: refused before any port is opened.
        cfg.lights = LedsSpec::Serial("/nonexistent/tty".into());
        let e = backends(&cfg).await.unwrap_err().to_string();
        assert!(e.contains("need a light calibration"), "{e}");
    }
}
