//! The rig's geometry: LED positions, aim, angular profile and intensities, from a TOML file
//! or the built-in 16-LED ring `rig16`.
//!
//! # Format
//! ```toml
//! name = "my-rig"
//! half_angle_deg = 60.0     # LED profile: half intensity this far off axis (60: Lambertian)
//! reference_mm = 100.0      # intensities are irradiance on axis at this distance
//! aim_mm = [0.0, 0.0, 0.0]  # every LED faces this point unless it sets its own axis
//!
//! # Either a ring generator ...
//! [ring]
//! count = 16
//! radius_mm = 65.0
//! height_mm = 78.0
//! phase_deg = 0.0           # azimuth of LED 0 (then counter-clockwise seen from the camera)
//! spread = 0.05             # LED-to-LED brightness spread (+-5 %, seeded)
//! tint = 0.02               # LED-to-LED colour spread
//! seed = 16
//!
//! # ... or (also) explicit LEDs, appended after the ring's.
//! [[led]]
//! position_mm = [0.0, 50.0, 90.0]
//! intensity = [1.0, 1.0, 1.0]   # optional, default 1
//! axis = [0.0, -0.5, -1.0]      # optional, default toward aim_mm
//! ```
//! Lengths are millimetres in the workspace frame (z toward the camera; the LEDs sit around
//! the lens, the object near z = 0).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::render::light::Projection;
use crate::render::light::exponent_for_half_angle;
use crate::render::math::{V3, v3};
use crate::render::rng::Rng;
use crate::render::{Light, View};

/// What can go wrong loading a rig.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RigError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The file is not valid rig TOML.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (with line and column).
        message: String,
    },
    /// The rig is not usable.
    #[error("{0}")]
    Invalid(String),
}

fn default_half_angle() -> f32 {
    60.0
}
fn default_reference() -> f32 {
    100.0
}
fn ones() -> [f32; 3] {
    [1.0; 3]
}

/// The rig file's contents.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    /// Name of the rig.
    #[serde(default)]
    pub name: String,
    /// LED profile: half intensity this many degrees off axis.
    #[serde(default = "default_half_angle")]
    pub half_angle_deg: f32,
    /// Intensities are the irradiance on axis at this distance, millimetres.
    #[serde(default = "default_reference")]
    pub reference_mm: f32,
    /// The point the LEDs face.
    #[serde(default)]
    pub aim_mm: [f32; 3],
    /// A ring of LEDs.
    #[serde(default)]
    pub ring: Option<RingConfig>,
    /// Explicit LEDs (after the ring's).
    #[serde(default, rename = "led")]
    pub leds: Vec<LedConfig>,
}

/// A ring of evenly spaced LEDs around the lens.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RingConfig {
    /// Number of LEDs.
    pub count: usize,
    /// Ring radius, millimetres.
    pub radius_mm: f32,
    /// Height of the ring above z = 0, millimetres.
    pub height_mm: f32,
    /// Azimuth of LED 0, degrees from +x.
    #[serde(default)]
    pub phase_deg: f32,
    /// Brightness spread (0.05: +-5 %).
    #[serde(default)]
    pub spread: f32,
    /// Colour spread per channel.
    #[serde(default)]
    pub tint: f32,
    /// Seed of the spreads.
    #[serde(default)]
    pub seed: u64,
}

/// One explicit LED.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LedConfig {
    /// Position, millimetres.
    pub position_mm: [f32; 3],
    /// Relative RGB intensity.
    #[serde(default = "ones")]
    pub intensity: [f32; 3],
    /// Direction it faces (default: toward the aim point).
    #[serde(default)]
    pub axis: Option<[f32; 3]>,
}

/// One LED of a rig.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Led {
    /// Position, millimetres.
    pub position: V3,
    /// Unit direction it faces.
    pub axis: V3,
    /// Relative RGB intensity: irradiance on axis at the reference distance, at full level.
    pub intensity: [f32; 3],
}

/// A rig: its LEDs and their common profile.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    /// Name.
    pub name: String,
    /// The LEDs, by index (LED i is what the controller calls channel i).
    pub leds: Vec<Led>,
    /// Profile exponent (`cos^m`).
    pub exponent: f32,
    /// Reference distance, millimetres.
    pub reference_mm: f32,
    /// The configuration it was built from.
    pub config: RigConfig,
}

/// The built-in rig: 16 LEDs evenly on a ring of radius 65 mm, 78 mm above the object
/// (101.5 mm away, 39.8 degrees off the camera axis), +-5 % brightness and +-2 % colour
/// spread, Lambertian emitters aimed at the origin.
pub fn rig16_config() -> RigConfig {
    RigConfig {
        name: "rig16".into(),
        half_angle_deg: 60.0,
        reference_mm: 100.0,
        aim_mm: [0.0; 3],
        ring: Some(RingConfig {
            count: 16,
            radius_mm: 65.0,
            height_mm: 78.0,
            phase_deg: 0.0,
            spread: 0.05,
            tint: 0.02,
            seed: 16,
        }),
        leds: Vec::new(),
    }
}

impl Rig {
    /// The built-in 16-LED rig.
    pub fn rig16() -> Rig {
        Rig::from_config(rig16_config()).expect("the built-in rig is valid")
    }

    /// Reads a rig TOML file.
    pub fn load(path: &Path) -> Result<Rig, RigError> {
        let text = std::fs::read_to_string(path).map_err(|source| RigError::Io {
            path: path.into(),
            source,
        })?;
        let config: RigConfig = toml::from_str(&text).map_err(|e| RigError::Parse {
            path: path.into(),
            message: e.to_string(),
        })?;
        Rig::from_config(config)
    }

    /// Builds the LEDs of `config`.
    pub fn from_config(config: RigConfig) -> Result<Rig, RigError> {
        let aim = V3::from_array(config.aim_mm);
        let mut leds = Vec::new();
        if let Some(r) = &config.ring {
            let mut rng = Rng::new(r.seed);
            for i in 0..r.count {
                let az = (r.phase_deg + 360.0 * i as f32 / r.count as f32).to_radians();
                let p = v3(r.radius_mm * az.cos(), r.radius_mm * az.sin(), r.height_mm);
                let s = 1.0 + rng.range(-r.spread, r.spread);
                let intensity = [0, 1, 2].map(|_| s * (1.0 + rng.range(-r.tint, r.tint)));
                leds.push(Led {
                    position: p,
                    axis: (aim - p).normalize(),
                    intensity,
                });
            }
        }
        for l in &config.leds {
            let p = V3::from_array(l.position_mm);
            let axis = l.axis.map_or(aim - p, V3::from_array).normalize();
            leds.push(Led {
                position: p,
                axis,
                intensity: l.intensity,
            });
        }
        if leds.is_empty() {
            return Err(RigError::Invalid(
                "the rig has no LEDs (give [ring] or [[led]])".into(),
            ));
        }
        for (i, l) in leds.iter().enumerate() {
            let ok = l.position.to_array().iter().all(|v| v.is_finite())
                && l.axis.length() > 0.5
                && l.intensity.iter().all(|v| v.is_finite() && *v > 0.0);
            if !ok {
                return Err(RigError::Invalid(format!(
                    "LED {i}: position, axis and positive intensity needed"
                )));
            }
        }
        if !(1.0..=89.0).contains(&config.half_angle_deg) || config.reference_mm <= 0.0 {
            return Err(RigError::Invalid(
                "half_angle_deg must lie in 1..=89 and reference_mm be positive".into(),
            ));
        }
        Ok(Rig {
            name: config.name.clone(),
            exponent: exponent_for_half_angle(config.half_angle_deg),
            reference_mm: config.reference_mm,
            leds,
            config,
        })
    }

    /// Number of LEDs.
    pub fn len(&self) -> usize {
        self.leds.len()
    }

    /// Whether the rig has no LEDs (never true for a built rig).
    pub fn is_empty(&self) -> bool {
        self.leds.is_empty()
    }

    /// LED `i` as a point light at `level` (0..=1 of full output).
    pub fn light(&self, i: usize, level: f32) -> Light {
        let l = &self.leds[i];
        let k = level * self.reference_mm * self.reference_mm;
        Light::Point {
            position: l.position,
            rgb: V3::from_array(l.intensity) * k,
            axis: l.axis,
            exponent: self.exponent,
        }
    }

    /// [`Rig::directions`] and [`Rig::intensities`] at `target`: the light table of an
    /// object there.
    pub fn table(&self, target: V3) -> rig_diligent::LightTable {
        rig_diligent::LightTable {
            directions: self.directions(target),
            intensities: self.intensities(target),
        }
    }

    /// Unit direction from `target` toward each LED (what `light_directions.txt` holds for
    /// an object at `target`).
    pub fn directions(&self, target: V3) -> Vec<[f32; 3]> {
        self.leds
            .iter()
            .map(|l| (l.position - target).normalize().to_array())
            .collect()
    }

    /// The same rig moved `dz` millimetres along z (toward the camera), its LEDs' axes kept:
    /// the rig on the arm at another working distance.
    pub fn raised(&self, dz: f32) -> Rig {
        let mut r = self.clone();
        for l in &mut r.leds {
            l.position.z += dz;
        }
        r
    }

    /// How far the camera sits above the LEDs' aim point (the table), millimetres.
    pub fn working_distance(&self) -> f32 {
        self.camera_height() - self.config.aim_mm[2]
    }

    /// Height of the camera: the mean height of the LEDs, which sit around the lens.
    pub fn camera_height(&self) -> f32 {
        self.leds.iter().map(|l| l.position.z).sum::<f32>() / self.len() as f32
    }

    /// The rig model of this rig seen through `view` (orthographic or pinhole) from a camera
    /// at [`Rig::camera_height`] (`rig_model.json`): one light per LED, the exact positions,
    /// axes, profile and intensities the renderer uses, working distance to the aim point.
    pub fn model(&self, view: &View) -> rig_diligent::RigModel {
        use rig_diligent::rig_model::{CameraModel, FORMAT, PointLight, RigModel};
        let cz = f64::from(self.camera_height());
        let f = |v: V3| [v.x, v.y, v.z].map(f64::from);
        let position_mm = [f64::from(view.center[0]), f64::from(view.center[1]), cz];
        let camera = match view.projection {
            Projection::Orthographic => CameraModel::Orthographic {
                width: view.width,
                height: view.height,
                mm_per_pixel: f64::from(view.pixel),
                position_mm,
            },
            Projection::Pinhole { focal_px, .. } => CameraModel::Pinhole {
                width: view.width,
                height: view.height,
                fx: f64::from(focal_px),
                fy: f64::from(focal_px),
                cx: (view.width as f64 - 1.0) * 0.5,
                cy: (view.height as f64 - 1.0) * 0.5,
                k1: 0.0,
                k2: 0.0,
                position_mm,
            },
        };
        RigModel {
            format: FORMAT.into(),
            name: self.name.clone(),
            reference_mm: f64::from(self.reference_mm),
            working_distance_mm: cz - f64::from(self.config.aim_mm[2]),
            camera,
            lights: self
                .leds
                .iter()
                .enumerate()
                .map(|(i, l)| PointLight {
                    led: Some(i),
                    position_mm: f(l.position),
                    axis: f(l.axis),
                    mu: f64::from(self.exponent),
                    intensity: l.intensity.map(f64::from),
                })
                .collect(),
        }
    }

    /// Irradiance at `target` on a surface facing each LED, at full level: intensity,
    /// profile and inverse-square fall-off (what `light_intensities.txt` holds).
    pub fn intensities(&self, target: V3) -> Vec<[f32; 3]> {
        (0..self.len())
            .map(|i| match self.light(i, 1.0).at(target) {
                Some((_, e, _)) => e.to_array(),
                None => [0.0; 3],
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rig16_is_a_ring_a_hands_width_away() {
        let rig = Rig::rig16();
        assert_eq!(rig.len(), 16);
        for (i, l) in rig.leds.iter().enumerate() {
            let d = l.position.length();
            assert!((d - 101.5).abs() < 0.5, "{d}");
            assert!((l.axis + l.position.normalize()).length() < 1e-5);
            let az = l
                .position
                .y
                .atan2(l.position.x)
                .to_degrees()
                .rem_euclid(360.0);
            assert!((az - 22.5 * i as f32).abs() < 1e-3);
            assert!(l.intensity.iter().all(|&c| (0.93..1.08).contains(&c)));
        }
        let spread = rig
            .leds
            .iter()
            .map(|l| l.intensity[1])
            .fold((9f32, 0f32), |(a, b), v| (a.min(v), b.max(v)));
        assert!(spread.1 - spread.0 > 0.02, "the LEDs differ");
        let e = rig.intensities(V3::ZERO);
        // At 101.5 mm instead of 100 on axis: (100 / 101.5)^2.
        assert!(
            (e[0][1] / rig.leds[0].intensity[1] - 0.9707).abs() < 1e-3,
            "{:?}",
            e[0]
        );
        let d = rig.directions(V3::ZERO);
        assert!((d[0][2] - 78.0 / 101.5).abs() < 1e-3, "{:?}", d[0]);
    }

    #[test]
    fn toml_round_trip_and_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("rig.toml");
        std::fs::write(&p, toml::to_string(&rig16_config()).unwrap()).unwrap();
        assert_eq!(Rig::load(&p).unwrap(), Rig::rig16());
        std::fs::write(
            &p,
            "name = \"x\"\n[[led]]\nposition_mm = [0.0, 0.0, 100.0]\n",
        )
        .unwrap();
        let r = Rig::load(&p).unwrap();
        assert_eq!(r.len(), 1);
        assert_eq!(r.leds[0].axis, v3(0.0, 0.0, -1.0));
        std::fs::write(&p, "name = \"x\"\n").unwrap();
        assert!(matches!(Rig::load(&p), Err(RigError::Invalid(_))));
        std::fs::write(&p, "name = \"x\"\n[[led]]\nposition = [0.0, 0.0, 100.0]\n").unwrap();
        let e = Rig::load(&p).unwrap_err().to_string();
        assert!(e.contains("rig.toml") && e.contains("position"), "{e}");
        assert!(matches!(
            Rig::load(&dir.path().join("none.toml")),
            Err(RigError::Io { .. })
        ));
    }
}
