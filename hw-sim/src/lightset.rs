//! The lights of a render: the rig's LEDs (near point lights) or directional lights.
//!
//! Named sets: `rig16` (the built-in 16-LED rig, [`crate::rig::Rig::rig16`]) and `dense96`
//! (96 directional lights on a DiLiGenT-like 12 x 8 grid, intensities 1 +- 20 %). Files:
//! `*.toml` is a rig; anything else a light table as [`LightTable::read`] reads it (a
//! DiLiGenT folder with its intensities, a Relight `.lp`, a bare `light_directions.txt`).

use std::path::Path;

use rig_diligent::LightTable;

use crate::dataset::lights::dense96;
use crate::render::Light;
use crate::render::math::V3;
use crate::render::rng::Rng;
use crate::rig::{Rig, RigError};

/// What can go wrong loading lights.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LightsError {
    /// A rig file's problem.
    #[error(transparent)]
    Rig(#[from] RigError),
    /// A light file's problem.
    #[error(transparent)]
    File(#[from] rig_diligent::Error),
    /// Neither a name nor a file.
    #[error("no light set {0:?} (named: rig16, dense96) and no such file")]
    Unknown(String),
}

/// A set of lights.
#[derive(Clone, Debug, PartialEq)]
pub enum LightSet {
    /// LEDs at their positions.
    Rig(Rig),
    /// Lights at infinity.
    Directional {
        /// Name (or file).
        name: String,
        /// Unit directions toward the lights and their RGB intensities.
        lights: LightTable,
    },
}

impl LightSet {
    /// The set called `spec`, or read from the file at `spec`.
    pub fn load(spec: &str) -> Result<LightSet, LightsError> {
        match spec {
            "rig16" => return Ok(LightSet::Rig(Rig::rig16())),
            "dense96" => {
                let mut rng = Rng::new(96);
                let directions: Vec<[f32; 3]> = dense96().iter().map(|d| d.to_array()).collect();
                let intensities = directions
                    .iter()
                    .map(|_| [rng.range(0.8, 1.2); 3])
                    .collect();
                return Ok(LightSet::Directional {
                    name: "dense96".into(),
                    lights: LightTable {
                        directions,
                        intensities,
                    },
                });
            }
            _ => {}
        }
        let path = Path::new(spec);
        if !path.exists() {
            return Err(LightsError::Unknown(spec.into()));
        }
        if path.extension().is_some_and(|e| e == "toml") {
            return Ok(LightSet::Rig(Rig::load(path)?));
        }
        Ok(LightSet::Directional {
            name: spec.into(),
            lights: LightTable::read(path)?,
        })
    }

    /// Number of lights.
    pub fn len(&self) -> usize {
        match self {
            LightSet::Rig(r) => r.len(),
            LightSet::Directional { lights, .. } => lights.len(),
        }
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Light `i` at full output.
    pub fn light(&self, i: usize) -> Light {
        match self {
            LightSet::Rig(r) => r.light(i, 1.0),
            LightSet::Directional { lights, .. } => {
                Light::directional(lights.directions[i], lights.intensities[i])
            }
        }
    }

    /// Directions and intensities as seen from `target` (for the light files).
    pub fn nominal(&self, target: V3) -> LightTable {
        match self {
            LightSet::Rig(r) => r.table(target),
            LightSet::Directional { lights, .. } => lights.clone(),
        }
    }

    /// Its name.
    pub fn name(&self) -> &str {
        match self {
            LightSet::Rig(r) => &r.name,
            LightSet::Directional { name, .. } => name,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn named_and_file_sets() {
        assert_eq!(LightSet::load("rig16").unwrap().len(), 16);
        let d = LightSet::load("dense96").unwrap();
        assert_eq!(d.len(), 96);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("light_directions.txt");
        std::fs::write(&p, "0 0 2\n0.5 0 0.8\n").unwrap();
        let s = LightSet::load(p.to_str().unwrap()).unwrap();
        assert_eq!(s.nominal(V3::ZERO).directions[0], [0.0, 0.0, 1.0]);
        std::fs::write(dir.path().join("light_intensities.txt"), "1 1 1\n").unwrap();
        assert!(matches!(
            LightSet::load(dir.path().to_str().unwrap()),
            Err(LightsError::File(rig_diligent::Error::Invalid { .. }))
        ));
        assert!(matches!(
            LightSet::load("nope"),
            Err(LightsError::Unknown(_))
        ));
        // The real DiLiGenT layout loads too, with its intensities from the folder.
        let ball = rig_diligent::require_data!("diligent-ball");
        let s = LightSet::load(ball.to_str().unwrap()).unwrap();
        let LightSet::Directional { lights, .. } = &s else {
            panic!("{s:?}")
        };
        assert_eq!(lights.len(), 96);
        assert_ne!(lights.intensities[0], [1.0; 3]);
    }
}
