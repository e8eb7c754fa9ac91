//! The simulated camera: when triggered it renders the scene lit by exactly the LEDs the
//! panel reports at that instant, through the sensor, at the configured exposure.
//!
//! Each LED's image at full level is rendered once (on first use) and cached; a frame is the
//! ambient image plus every lit LED's image scaled by its PWM level (`level / 65535`, the
//! duty cycle over an exposure longer than the PWM period), exposed with fresh noise. With
//! every LED off the frame is a dark frame. Frame `k` (counted from 0 since the camera was
//! made) draws its noise from `seed` and `k`, so runs repeat exactly.
//!
//! Two ways in: [`SimCamera::trigger`] reads the panel now (a software trigger);
//! [`SimCamera::pulse`] takes the levels the controller had at its trigger pulse and queues
//! the frame for [`SimCamera::wait_frame`] (a hardware trigger).

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use ndarray::{Array2, Array3};

use crate::leds::LedPanel;
use crate::render::math::V3;
use crate::render::rng::{Rng, derive};
use crate::render::{Prepared, RenderOptions, Sensor};
use crate::render_cmd::{Camera, target_of};
use crate::rig::Rig;
use crate::scenes::World;

/// Settings of the simulated camera.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraConfig {
    /// Image size (square), pixels.
    pub size: usize,
    /// The sensor.
    pub sensor: Sensor,
    /// Exposure, seconds.
    pub exposure_s: f32,
    /// Noise seed.
    pub seed: u64,
    /// Shadows on or off.
    pub options: RenderOptions,
    /// Orthographic or pinhole (a pinhole sits at the rig's camera height).
    pub camera: Camera,
}

impl Default for CameraConfig {
    fn default() -> CameraConfig {
        CameraConfig {
            size: 128,
            sensor: Sensor::default(),
            exposure_s: 0.01,
            seed: 1,
            options: RenderOptions::default(),
            camera: Camera::Orthographic,
        }
    }
}

/// One frame.
#[derive(Clone, Debug)]
pub struct Frame {
    /// H x W x 3, full scale 1.0, black level included (as a camera delivers it).
    pub image: Array3<f32>,
    /// The LED levels it was lit by.
    pub levels: Vec<u16>,
    /// Frame number since the camera was made.
    pub index: u64,
    /// Exposure, seconds.
    pub exposure_s: f32,
}

/// What the scene really is, for checking solvers and calibration.
#[derive(Clone, Debug)]
pub struct GroundTruth {
    /// True unit normals, H x W x 3, zero outside the mask.
    pub normals: Array3<f32>,
    /// Object mask.
    pub mask: Array2<bool>,
    /// Surface height z, millimetres, zero outside the mask.
    pub depth: Array2<f32>,
    /// The object's reference point (view centre at its mean height).
    pub target: V3,
    /// Direction from the target toward each LED, and the irradiance each gives there at
    /// full level.
    pub lights: rig_diligent::LightTable,
    /// The exact rig model of this view: every LED, the orthographic or pinhole camera.
    pub rig_model: rig_diligent::RigModel,
}

impl GroundTruth {
    /// True depth along the camera axis (the rig model's), millimetres, zero off the mask.
    pub fn depth_along_axis(&self) -> Array2<f32> {
        let cz = self.rig_model.camera.position()[2] as f32;
        let mut d = self.depth.mapv(|z| cz - z);
        for (v, &m) in d.iter_mut().zip(&self.mask) {
            if !m {
                *v = 0.0;
            }
        }
        d
    }
}

/// The simulated camera.
pub struct SimCamera {
    rig: Rig,
    prepared: Prepared,
    ambient: Array3<f32>,
    cache: Mutex<Vec<Option<Arc<Array3<f32>>>>>,
    panel: Arc<dyn LedPanel>,
    config: Mutex<CameraConfig>,
    next_index: Mutex<u64>,
    queue: Mutex<VecDeque<Frame>>,
    ready: Condvar,
}

impl SimCamera {
    /// A camera over `world`, lit by `rig`'s LEDs as `panel` reports them.
    pub fn new(
        world: &World,
        rig: Rig,
        panel: Arc<dyn LedPanel>,
        config: CameraConfig,
    ) -> SimCamera {
        let view = config.camera.view(
            world,
            config.size,
            rig.camera_height(),
            rig.config.aim_mm[2],
        );
        let prepared = Prepared::new(&world.scene, &view, config.options);
        let ambient = prepared.ambient();
        SimCamera {
            cache: Mutex::new(vec![None; rig.len()]),
            rig,
            prepared,
            ambient,
            panel,
            config: Mutex::new(config),
            next_index: Mutex::new(0),
            queue: Mutex::new(VecDeque::new()),
            ready: Condvar::new(),
        }
    }

    /// The rig.
    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// Image width and height.
    pub fn size(&self) -> (usize, usize) {
        (self.prepared.view.width, self.prepared.view.height)
    }

    /// The current settings.
    pub fn config(&self) -> CameraConfig {
        self.config.lock().expect("camera lock").clone()
    }

    /// Sets the exposure.
    pub fn set_exposure(&self, seconds: f32) {
        self.config.lock().expect("camera lock").exposure_s = seconds.max(0.0);
    }

    /// The noise-free irradiance image of LED `i` at full level (rendered once).
    pub fn led_image(&self, i: usize) -> Arc<Array3<f32>> {
        if let Some(img) = &self.cache.lock().expect("camera lock")[i] {
            return img.clone();
        }
        // Render outside the lock; two racing renders give the same image.
        let img = Arc::new(self.prepared.shade(&self.rig.light(i, 1.0)));
        self.cache.lock().expect("camera lock")[i] = Some(img.clone());
        img
    }

    /// The noise-free irradiance under `levels` (ambient included). Levels beyond the rig's
    /// LEDs light nothing; missing ones are off.
    pub fn irradiance(&self, levels: &[u16]) -> Array3<f32> {
        let mut irr = self.ambient.clone();
        for (i, &level) in levels.iter().enumerate().take(self.rig.len()) {
            if level > 0 {
                irr.scaled_add(level as f32 / 65535.0, &*self.led_image(i));
            }
        }
        irr
    }

    /// Takes a frame lit by `levels` now.
    pub fn capture_with_levels(&self, levels: &[u16]) -> Frame {
        let index = {
            let mut n = self.next_index.lock().expect("camera lock");
            *n += 1;
            *n - 1
        };
        let config = self.config();
        let irr = self.irradiance(levels);
        let mut rng = Rng::new(derive(config.seed, index));
        Frame {
            image: config
                .sensor
                .expose(irr.view(), config.exposure_s, &mut rng),
            levels: levels.to_vec(),
            index,
            exposure_s: config.exposure_s,
        }
    }

    /// A software trigger: a frame lit by what the panel has on now.
    pub fn trigger(&self) -> Frame {
        self.capture_with_levels(&self.panel.levels())
    }

    /// A hardware trigger pulse with the LED levels at that instant: the frame is taken and
    /// queued for [`SimCamera::wait_frame`].
    pub fn pulse(&self, levels: &[u16]) {
        let frame = self.capture_with_levels(levels);
        self.queue.lock().expect("camera lock").push_back(frame);
        self.ready.notify_all();
    }

    /// The oldest queued frame, waiting up to `timeout` for one.
    pub fn wait_frame(&self, timeout: Duration) -> Option<Frame> {
        let q = self.queue.lock().expect("camera lock");
        let (mut q, _) = self
            .ready
            .wait_timeout_while(q, timeout, |q| q.is_empty())
            .expect("camera lock");
        q.pop_front()
    }

    /// Frames queued and not yet taken.
    pub fn queued(&self) -> usize {
        self.queue.lock().expect("camera lock").len()
    }

    /// The ground truth of the scene in this camera's view.
    pub fn ground_truth(&self) -> GroundTruth {
        let (mask, depth) = (self.prepared.mask(), self.prepared.depth());
        let target = target_of(&self.prepared.view, &mask, &depth);
        GroundTruth {
            normals: self.prepared.normals(),
            lights: self.rig.table(target),
            rig_model: self.rig.model(&self.prepared.view),
            mask,
            depth,
            target,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_camera_can_be_shared_between_threads() {
        fn shared<T: Send + Sync>() {}
        shared::<SimCamera>();
        shared::<Frame>();
    }
}
