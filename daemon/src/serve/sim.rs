//! The simulated rig for `lights = sim`: the simulated LED controller (the real firmware core
//! behind a pseudo-terminal, driven by the real serial backend), the scene, and a camera that
//! sees it lit by exactly what the controller has on: the simulated camera
//! ([`crate::hw::camera::sim::SimCam`], `camera = sim`) or, with feature `aravis`, aravis's
//! fake GigE Vision camera on 127.0.0.1 (`camera = aravis-sim`). Both are triggered by the
//! controller's pulses; the exact calibration and the ground truth come with them.

use std::sync::Arc;

use rig_sim::camera::{GroundTruth, SimCamera};
use rig_sim::controller::SimController;
use rig_sim::scenes::{SceneFile, World};

use crate::capture::sequencer::{Calibration, SimTruth};
use crate::hw::camera::sim::{SimCam, SimCameraSettings};

/// The scene the simulated rig looks at unless the configuration names another.
pub const SCENE: &str = crate::config::DEFAULT_SCENE;

/// The simulated rig, built: its controller (keep it alive while the daemon runs), the
/// camera, the exact calibration and the ground truth.
pub struct SimRig {
    /// The simulated controller behind its pty.
    pub controller: SimController,
    /// The camera.
    pub camera: Arc<SimCam>,
    /// Exact light directions and intensities (at the scene's target point) and the mask.
    pub calibration: Calibration,
    /// The true normals and depth.
    pub ground_truth: SimTruth,
}

/// The exact calibration of a simulated camera.
pub fn calibration_of(truth: &GroundTruth) -> Calibration {
    Calibration {
        lights: truth.lights.clone(),
        mask: Some(truth.mask.clone()),
        rig: Some(truth.rig_model.clone()),
    }
}

/// Spawns the simulated LED controller and builds `scene` (a built-in name or a scene
/// file; off the async threads).
pub async fn controller_and_world(scene: &str) -> anyhow::Result<(SimController, World)> {
    let name = scene.to_owned();
    let world = tokio::task::spawn_blocking(move || SceneFile::load(&name)?.build())
        .await?
        .map_err(|e| anyhow::anyhow!("the simulated scene {scene:?}: {e}"))?;
    let controller = SimController::spawn()
        .map_err(|e| anyhow::anyhow!("starting the simulated LED controller: {e}"))?;
    Ok((controller, world))
}

impl SimRig {
    /// Spawns the simulated controller, builds the scene and the camera (rendering every
    /// LED's image once, so that the first capture is as fast as the rest).
    /// `hardware_trigger: false` leaves the camera without a trigger line, so a sequencer
    /// triggers it in software.
    pub async fn start(hardware_trigger: bool) -> anyhow::Result<SimRig> {
        Self::start_scene(SCENE, hardware_trigger).await
    }

    /// [`SimRig::start`] looking at `scene` (a built-in name or a scene file).
    pub async fn start_scene(scene: &str, hardware_trigger: bool) -> anyhow::Result<SimRig> {
        Self::start_with(scene, &SimCameraSettings::default(), hardware_trigger).await
    }

    /// [`SimRig::start_scene`] with the camera `settings` set.
    pub async fn start_with(
        scene: &str,
        settings: &SimCameraSettings,
        hardware_trigger: bool,
    ) -> anyhow::Result<SimRig> {
        settings
            .check()
            .map_err(|e| anyhow::anyhow!("sim_camera: {e}"))?;
        let (controller, world) = controller_and_world(scene).await?;
        let panel = controller.panel();
        let p = panel.clone();
        let settings = settings.clone();
        let camera = tokio::task::spawn_blocking(move || {
            let (rig, config) = settings.build(&world);
            let camera = SimCamera::new(&world, rig, p, config);
            for i in 0..camera.rig().len() {
                camera.led_image(i);
            }
            camera
        })
        .await?;
        let truth = camera.ground_truth();
        let camera = SimCam::new(Arc::new(camera), panel);
        if hardware_trigger {
            camera.attach(&controller);
        }
        Ok(SimRig {
            controller,
            camera,
            calibration: calibration_of(&truth),
            ground_truth: SimTruth {
                depth: truth.depth_along_axis(),
                normals: truth.normals,
            },
        })
    }
}
