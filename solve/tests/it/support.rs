//! What several test files share: the real DiLiGenT ball, read once; rig-sim renders under
//! the rig's near LEDs.

use std::sync::OnceLock;

use rig_diligent::folder::read_ground_truth;
use rig_diligent::{NormalMap, Stack};
use rig_sim::lightset::LightSet;
use rig_sim::render::{RenderOptions, Sensor};
use rig_sim::render_cmd::{self, RenderJob, RenderOutput};
use rig_sim::scenes::SceneFile;

/// The ball's stack and true normals, or `None` (the calling test is skipped) when the data
/// is absent; see `rig_diligent::testdata`.
pub fn ball() -> Option<&'static (Stack, NormalMap)> {
    static BALL: OnceLock<(Stack, NormalMap)> = OnceLock::new();
    let dir = rig_diligent::testdata::find("diligent-ball")?;
    Some(BALL.get_or_init(|| {
        let stack = rig_diligent::read_folder(&dir).unwrap();
        let gt = read_ground_truth(&dir).unwrap().unwrap();
        (stack, gt)
    }))
}

/// `scene` rendered under rig16's near LEDs at `size` pixels (mv12 sensor, 10 ms, seed 7:
/// the bench's settings), with its truth.
pub fn render_rig16(scene: &SceneFile, size: usize) -> RenderOutput {
    render_under(scene, "rig16", size)
}

/// `scene` rendered under `lights` (a `LightSet::load` name) through the orthographic camera,
/// otherwise as [`render_rig16`].
pub fn render_under(scene: &SceneFile, lights: &str, size: usize) -> RenderOutput {
    render_cmd::render(&RenderJob {
        world: scene.build().unwrap(),
        lights: LightSet::load(lights).unwrap(),
        size,
        sensor: Sensor::preset("mv12").unwrap(),
        exposure_s: 0.01,
        seed: 7,
        options: RenderOptions::default(),
        camera: Default::default(),
    })
}

/// [`render_rig16`] through a pinhole, with the rig (camera and LEDs) `distance_mm` above the
/// table; the lens shows the scene's field of view at rig16's own 78 mm.
pub fn render_rig16_pinhole(scene: &SceneFile, size: usize, distance_mm: f32) -> RenderOutput {
    let world = scene.build().unwrap();
    let rig = rig_sim::rig::Rig::rig16();
    let own = rig.working_distance();
    let focal_px = render_cmd::Camera::focal_for(size, world.fov_mm, own);
    render_cmd::render(&RenderJob {
        world,
        lights: LightSet::Rig(rig.raised(distance_mm - own)),
        size,
        sensor: Sensor::preset("mv12").unwrap(),
        exposure_s: 0.01,
        seed: 7,
        options: RenderOptions::default(),
        camera: render_cmd::Camera::Pinhole { focal_px },
    })
}
