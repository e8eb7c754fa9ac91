//! `rig-sim render`: a scene under a light set, through the sensor, written as a DiLiGenT
//! folder with the ground truth.
//!
//! # Output
//! ```text
//! DIR/filenames.txt light_directions.txt light_intensities.txt mask.png 001.png ...
//! DIR/dark.png        the frame with every light off (black level, ambient, noise)
//! DIR/Normal_gt.npy   float32 H x W x 3, true unit normals, 0 outside the mask
//! DIR/depth_gt.npy    float32 H x W, depth along the camera axis in millimetres (from the
//!                     camera at render.json's camera_mm), 0 outside the mask
//! DIR/rig_model.json  under near LEDs: the rig model (LEDs, the orthographic or pinhole camera)
//! DIR/render.json     scene, lights, size, sensor, exposure, seed, target point, camera
//! DIR/defects_gt.png  scenes with carved defects only: 8-bit labels, 0 off every defect,
//!                     k on the k-th defect of defects_gt.json (the first 255)
//! DIR/defects_gt.json their kind, depth and size (mm), area and bounding box (pixels)
//! ```
//! Directions and intensities are those seen from the target point: the image centre at the
//! mean height of the object. For a rig (near LEDs) they hold only there.

use std::path::Path;

use ndarray::{Array2, Array3};
use rig_diligent::{LightTable, Stack};
use serde::Serialize;

use crate::lightset::LightSet;
use crate::render::defect_truth::{DefectTruth, defect_truth};
use crate::render::math::{V3, v3};
use crate::render::rng::{Rng, derive};
use crate::render::{Prepared, RenderOptions, Sensor, View};
use crate::scenes::World;

/// One render.
#[derive(Clone, Debug)]
pub struct RenderJob {
    /// What to render.
    pub world: World,
    /// Under which lights.
    pub lights: LightSet,
    /// Image size (square), pixels.
    pub size: usize,
    /// Through which sensor.
    pub sensor: Sensor,
    /// Exposure, seconds.
    pub exposure_s: f32,
    /// Noise seed.
    pub seed: u64,
    /// Shadows on or off.
    pub options: RenderOptions,
    /// The camera.
    pub camera: Camera,
}

/// The camera of a render: it looks down -z from the rig's camera height (the LEDs' mean
/// height; [`DISTANT_CAMERA_Z`] under distant lights) over the scene's centre.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Camera {
    /// Parallel rays; the scene's `fov_mm` across the frame.
    #[default]
    Orthographic,
    /// A pinhole (perspective) camera with this focal length in pixels.
    Pinhole {
        /// Focal length, pixels.
        focal_px: f32,
    },
}

impl Camera {
    /// The focal length that shows `fov_mm` across `size` pixels on a plane `distance_mm`
    /// from the lens.
    pub fn focal_for(size: usize, fov_mm: f32, distance_mm: f32) -> f32 {
        size as f32 * distance_mm / fov_mm
    }

    /// The view of `world` at `size` pixels from a camera at `camera_z`; a pinhole's nominal
    /// pitch is that on the plane `plane_z` (the rig's aim).
    pub fn view(self, world: &World, size: usize, camera_z: f32, plane_z: f32) -> View {
        match self {
            Camera::Orthographic => View::square(size, world.fov_mm, world.center_mm),
            Camera::Pinhole { focal_px } => {
                View::pinhole(size, focal_px, world.center_mm, camera_z, plane_z)
            }
        }
    }
}

/// A rendered stack and its ground truth.
#[derive(Clone, Debug)]
pub struct RenderOutput {
    /// Frames (as the sensor delivers them), lights, intensities, mask, dark frame.
    pub stack: Stack,
    /// True normals, H x W x 3.
    pub normals: Array3<f32>,
    /// True surface height z, H x W, millimetres.
    pub depth: Array2<f32>,
    /// Height of the camera (a pinhole's optical centre): depth along its axis is `camera_z - z`.
    pub camera_z: f32,
    /// Where the light files' directions are seen from.
    pub target: V3,
    /// The carved defects and their pixels (empty for scenes without any).
    pub defects: DefectTruth,
}

/// The camera height of renders under directional lights, millimetres.
pub const DISTANT_CAMERA_Z: f32 = 100.0;

impl RenderOutput {
    /// True depth along the camera axis, millimetres, 0 outside the mask.
    pub fn depth_along_axis(&self) -> Array2<f32> {
        let mut d = self.depth.mapv(|z| self.camera_z - z);
        for (v, &m) in d.iter_mut().zip(&self.stack.mask) {
            if !m {
                *v = 0.0;
            }
        }
        d
    }
}

/// The orthographic view of a world at `size` pixels.
pub fn view_of(world: &World, size: usize) -> View {
    View::square(size, world.fov_mm, world.center_mm)
}

/// The point light directions are quoted from: the view's centre at the object's mean height.
pub fn target_of(view: &View, mask: &Array2<bool>, depth: &Array2<f32>) -> V3 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for (m, d) in mask.iter().zip(depth.iter()) {
        if *m {
            sum += *d as f64;
            n += 1;
        }
    }
    v3(
        view.center[0],
        view.center[1],
        if n > 0 { (sum / n as f64) as f32 } else { 0.0 },
    )
}

/// Renders the job (multi-threaded).
pub fn render(job: &RenderJob) -> RenderOutput {
    let (camera_z, plane_z) = match &job.lights {
        LightSet::Rig(r) => (r.camera_height(), r.config.aim_mm[2]),
        _ => (DISTANT_CAMERA_Z, 0.0),
    };
    let view = job.camera.view(&job.world, job.size, camera_z, plane_z);
    let prepared = Prepared::new(&job.world.scene, &view, job.options);
    let ambient = prepared.ambient();
    let (mask, depth, normals) = (prepared.mask(), prepared.depth(), prepared.normals());
    let defects = defect_truth(&job.world.scene, &prepared);
    let target = target_of(&view, &mask, &depth);
    let LightTable {
        directions: lights,
        intensities,
    } = job.lights.nominal(target);
    let frames: Vec<Array3<f32>> = (0..job.lights.len())
        .map(|i| {
            let irr = prepared.shade(&job.lights.light(i)) + &ambient;
            job.sensor.expose(
                irr.view(),
                job.exposure_s,
                &mut Rng::new(derive(job.seed, i as u64)),
            )
        })
        .collect();
    let dark = job.sensor.expose(
        ambient.view(),
        job.exposure_s,
        &mut Rng::new(derive(job.seed, u64::MAX)),
    );
    let rig = match &job.lights {
        LightSet::Rig(r) => Some(r.model(&view)),
        _ => None,
    };
    let stack = Stack {
        names: (1..=frames.len()).map(|k| format!("{k:03}.png")).collect(),
        frames,
        lights,
        intensities,
        mask,
        dark: Some(dark),
        rig,
    };
    RenderOutput {
        stack,
        normals,
        depth,
        camera_z,
        target,
        defects,
    }
}

/// What can go wrong writing a render.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WriteError {
    /// The DiLiGenT folder or the ground truth could not be written.
    #[error(transparent)]
    Folder(#[from] rig_diligent::Error),
    /// `render.json` could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
}

#[derive(Serialize)]
struct RenderMeta<'a> {
    generator: String,
    scene: &'a str,
    lights: &'a str,
    size: usize,
    fov_mm: f32,
    camera: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    focal_px: Option<f32>,
    sensor: &'a Sensor,
    exposure_ms: f32,
    seed: u64,
    cast_shadows: bool,
    target_mm: [f32; 3],
    camera_mm: [f32; 3],
    depth_gt: &'static str,
}

/// Writes `out` into `dir` as a DiLiGenT folder with `Normal_gt.npy`, `depth_gt.npy` and
/// `render.json`.
pub fn write(dir: &Path, job: &RenderJob, out: &RenderOutput) -> Result<(), WriteError> {
    rig_diligent::write_folder(dir, &out.stack)?;
    rig_diligent::npy::write_normals(&dir.join("Normal_gt.npy"), &out.normals)?;
    rig_diligent::npy::write_map(&dir.join("depth_gt.npy"), &out.depth_along_axis())?;
    let meta = RenderMeta {
        generator: format!("rig-sim {}", env!("CARGO_PKG_VERSION")),
        scene: &job.world.name,
        lights: job.lights.name(),
        size: job.size,
        fov_mm: job.world.fov_mm,
        camera: match job.camera {
            Camera::Orthographic => "orthographic",
            Camera::Pinhole { .. } => "pinhole",
        },
        focal_px: match job.camera {
            Camera::Orthographic => None,
            Camera::Pinhole { focal_px } => Some(focal_px),
        },
        sensor: &job.sensor,
        exposure_ms: job.exposure_s * 1e3,
        seed: job.seed,
        cast_shadows: job.options.cast_shadows,
        target_mm: out.target.to_array(),
        camera_mm: [job.world.center_mm[0], job.world.center_mm[1], out.camera_z],
        depth_gt: "mm along the camera axis (looking down -z) from camera_mm (a pinhole's optical centre)",
    };
    let io = |p: std::path::PathBuf| move |source| WriteError::Io { path: p, source };
    if !out.defects.is_empty() {
        let (h, w) = out.defects.labels.dim();
        let bytes: Vec<u8> = out
            .defects
            .labels
            .iter()
            .map(|&l| u8::try_from(l).unwrap_or(0))
            .collect();
        rig_diligent::png::write_grey8(&dir.join("defects_gt.png"), w, h, &bytes)?;
        let p = dir.join("defects_gt.json");
        let doc = serde_json::json!({ "defects": out.defects.defects });
        std::fs::write(&p, serde_json::to_vec_pretty(&doc).expect("serialisable"))
            .map_err(io(p.clone()))?;
    }
    let p = dir.join("render.json");
    std::fs::write(&p, serde_json::to_vec_pretty(&meta).expect("serialisable"))
        .map_err(io(p.clone()))
}
