//! [`LiveRig`]: what `/v1/rig` says of a running rig: the controller's link, the camera's
//! identity and how its last calls went, the model and the warnings.

use std::sync::Arc;

use super::solvers::SolverSet;
use crate::http::{Component, RigDescription, RigInfo};
use crate::hw::camera::Camera as _;
use crate::hw::camera::watch::WatchedCamera;
use crate::hw::leds::LedController;

/// The rig as it is now: the controller's link, the camera's identity and how its last
/// calls went.
pub(super) struct LiveRig {
    pub(super) lights: Arc<dyn LedController>,
    pub(super) camera: Arc<WatchedCamera>,
    pub(super) controller_driver: String,
    pub(super) port: String,
    pub(super) solvers: Arc<SolverSet>,
    pub(super) simulated: bool,
    pub(super) rig_model: Option<rig_diligent::RigModel>,
    pub(super) warnings: Vec<String>,
}

impl RigInfo for LiveRig {
    fn describe(&self) -> RigDescription {
        let health = self.lights.health().borrow().clone();
        let mut controller = Component {
            driver: self.controller_driver.clone(),
            description: self.port.clone(),
            up: health.is_connected(),
            details: Default::default(),
        };
        match (&health, self.lights.info()) {
            (crate::hw::leds::Health::Disconnected(why), _) => {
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
        let health = self.camera.health();
        let mut camera = Component {
            driver: ci.driver.clone(),
            description: ci.model.clone(),
            up: health.up(),
            details: Default::default(),
        };
        if let Some(e) = &health.last_error {
            camera.details.insert("last_error".into(), e.clone());
        }
        camera.details.insert(
            "consecutive_failures".into(),
            health.consecutive_failures.to_string(),
        );
        camera
            .details
            .insert("frames".into(), health.frames.to_string());
        camera
            .details
            .insert("size".into(), format!("{} x {}", ci.width, ci.height));
        camera
            .details
            .insert("pixel_format".into(), ci.pixel_format.clone());
        camera
            .details
            .insert("hardware_trigger".into(), ci.hardware_trigger.to_string());
        RigDescription {
            controller,
            camera,
            model: self.solvers.component(),
            simulated: self.simulated,
            rig_model: self.rig_model.clone(),
            warnings: self.warnings.clone(),
        }
    }
}
