//! Named material presets and spatially varying materials.
//!
//! Presets cover the classes the rig meets: dark absorptive surfaces (the paper's mask
//! experiment), polished and brushed metals, plastics, ceramics and matte targets.

use serde::{Deserialize, Serialize};

use super::brdf::Material;
use super::noise;

/// The broad class of a material (the dataset balances them).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Class {
    /// Albedo of a few percent: black plastics, rubber, oxide.
    Dark,
    /// Metals, polished or brushed.
    Metal,
    /// Dielectrics with a clear highlight.
    Plastic,
    /// Glazed or unglazed ceramics.
    Ceramic,
    /// Nearly Lambertian surfaces.
    Matte,
}

/// A named preset.
#[derive(Clone, Copy, Debug)]
pub struct Preset {
    /// Name used on the command line and in scene files.
    pub name: &'static str,
    /// Its class.
    pub class: Class,
    /// One line for the README and `rig-sim materials`.
    pub about: &'static str,
    /// The parameters.
    pub material: Material,
}

const fn mat(base: [f32; 3], roughness: f32, metallic: f32, specular: f32, aniso: f32) -> Material {
    Material {
        base,
        roughness,
        metallic,
        specular,
        anisotropy: aniso,
        brush_deg: 0.0,
    }
}

/// Every preset, by name.
pub const PRESETS: &[Preset] = &[
    Preset {
        name: "white-matte",
        class: Class::Matte,
        about: "Lambertian white (albedo 0.9): the intensity-calibration target",
        material: Material::lambertian([0.9, 0.9, 0.9]),
    },
    Preset {
        name: "grey-matte",
        class: Class::Matte,
        about: "Lambertian mid grey (albedo 0.5)",
        material: Material::lambertian([0.5, 0.5, 0.5]),
    },
    Preset {
        name: "pink-felt",
        class: Class::Matte,
        about: "rough pink cloth, faint sheen",
        material: mat([0.80, 0.45, 0.50], 1.0, 0.0, 0.1, 0.0),
    },
    Preset {
        name: "chrome",
        class: Class::Metal,
        about: "mirror chrome: the light-calibration sphere",
        material: mat([0.95, 0.95, 0.95], 0.12, 1.0, 0.5, 0.0),
    },
    Preset {
        name: "polished-steel",
        class: Class::Metal,
        about: "polished stainless steel (the paper's scratched plates)",
        material: mat([0.56, 0.57, 0.58], 0.18, 1.0, 0.5, 0.0),
    },
    Preset {
        name: "brushed-steel",
        class: Class::Metal,
        about: "brushed stainless steel, grooves along x",
        material: mat([0.56, 0.57, 0.58], 0.35, 1.0, 0.5, 0.8),
    },
    Preset {
        name: "brushed-aluminium",
        class: Class::Metal,
        about: "brushed aluminium, grooves along x",
        material: mat([0.91, 0.92, 0.92], 0.30, 1.0, 0.5, 0.7),
    },
    Preset {
        name: "gold",
        class: Class::Metal,
        about: "polished gold",
        material: mat([1.00, 0.78, 0.34], 0.22, 1.0, 0.5, 0.0),
    },
    Preset {
        name: "copper",
        class: Class::Metal,
        about: "satin copper",
        material: mat([0.95, 0.64, 0.54], 0.35, 1.0, 0.5, 0.0),
    },
    Preset {
        name: "silver-paint",
        class: Class::Metal,
        about: "metallic paint: part metal, part diffuse",
        material: mat([0.65, 0.66, 0.68], 0.40, 0.6, 0.5, 0.0),
    },
    Preset {
        name: "black-oxide",
        class: Class::Dark,
        about: "blackened steel: a dark, rough metal",
        material: mat([0.05, 0.05, 0.055], 0.45, 1.0, 0.5, 0.0),
    },
    Preset {
        name: "black-plastic",
        class: Class::Dark,
        about: "glossy black phenolic: dark, with a sharp highlight",
        material: mat([0.02, 0.02, 0.02], 0.22, 0.0, 0.5, 0.0),
    },
    Preset {
        name: "black-rubber",
        class: Class::Dark,
        about: "matte black rubber, albedo 1.5 %",
        material: mat([0.015, 0.015, 0.015], 0.85, 0.0, 0.3, 0.0),
    },
    Preset {
        name: "dark-felt",
        class: Class::Dark,
        about: "dark blue felt, nearly Lambertian",
        material: mat([0.03, 0.03, 0.06], 1.0, 0.0, 0.1, 0.0),
    },
    Preset {
        name: "red-plastic",
        class: Class::Plastic,
        about: "glossy red plastic",
        material: mat([0.60, 0.05, 0.04], 0.25, 0.0, 0.5, 0.0),
    },
    Preset {
        name: "blue-plastic",
        class: Class::Plastic,
        about: "satin blue plastic",
        material: mat([0.05, 0.15, 0.55], 0.40, 0.0, 0.5, 0.0),
    },
    Preset {
        name: "white-plastic",
        class: Class::Plastic,
        about: "glossy white plastic",
        material: mat([0.80, 0.80, 0.78], 0.20, 0.0, 0.5, 0.0),
    },
    Preset {
        name: "glazed-ceramic",
        class: Class::Ceramic,
        about: "white glazed porcelain, very sharp highlight",
        material: mat([0.85, 0.84, 0.80], 0.08, 0.0, 0.6, 0.0),
    },
    Preset {
        name: "terracotta",
        class: Class::Ceramic,
        about: "unglazed fired clay",
        material: mat([0.60, 0.30, 0.20], 0.90, 0.0, 0.3, 0.0),
    },
];

/// The preset called `name`.
pub fn preset(name: &str) -> Option<&'static Preset> {
    PRESETS.iter().find(|p| p.name == name)
}

/// A material that may vary over the surface (coordinates are world x, y).
///
/// Two materials mixed by a noise pattern, and noise on albedo and roughness. With no second
/// material and zero variations it is uniform.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialMap {
    /// The material (where the pattern is low).
    pub a: Material,
    /// The second material (where the pattern is high), if any.
    #[serde(default)]
    pub b: Option<Material>,
    /// Feature size of the patterns in world units.
    #[serde(default = "one")]
    pub scale: f32,
    /// Pattern threshold in -1..1: where `b` starts.
    #[serde(default)]
    pub threshold: f32,
    /// Relative albedo variation (0.2: +-20 %).
    #[serde(default)]
    pub albedo_variation: f32,
    /// Absolute roughness variation.
    #[serde(default)]
    pub roughness_variation: f32,
    /// Pattern seed.
    #[serde(default)]
    pub seed: u64,
}

fn one() -> f32 {
    1.0
}

impl MaterialMap {
    /// A uniform material.
    pub fn uniform(m: Material) -> MaterialMap {
        MaterialMap {
            a: m,
            b: None,
            scale: 1.0,
            threshold: 0.0,
            albedo_variation: 0.0,
            roughness_variation: 0.0,
            seed: 0,
        }
    }

    /// Whether the material is the same everywhere.
    pub fn is_uniform(&self) -> bool {
        self.b.is_none() && self.albedo_variation == 0.0 && self.roughness_variation == 0.0
    }

    /// The material at world point (x, y).
    pub fn at(&self, x: f32, y: f32) -> Material {
        if self.is_uniform() {
            return self.a;
        }
        let (u, v) = (x / self.scale, y / self.scale);
        let mut m = match &self.b {
            Some(b) => {
                let w = noise::fbm(u, v, self.seed);
                // A soft edge a tenth of the pattern's range wide.
                let t = ((w - self.threshold) / 0.1 + 0.5).clamp(0.0, 1.0);
                self.a.lerp(b, t)
            }
            None => self.a,
        };
        if self.albedo_variation != 0.0 {
            let k = 1.0 + self.albedo_variation * noise::fbm(u * 2.7, v * 2.7, self.seed ^ 0xA1);
            for c in &mut m.base {
                *c *= k;
            }
        }
        if self.roughness_variation != 0.0 {
            m.roughness +=
                self.roughness_variation * noise::fbm(u * 1.9, v * 1.9, self.seed ^ 0xB2);
        }
        m.clamped()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid_and_unique() {
        for (i, p) in PRESETS.iter().enumerate() {
            assert_eq!(p.material, p.material.clamped(), "{}", p.name);
            assert!(PRESETS[i + 1..].iter().all(|q| q.name != p.name));
            if p.class == Class::Dark {
                assert!(p.material.base.iter().all(|&c| c <= 0.06), "{}", p.name);
            }
        }
        assert!(preset("chrome").is_some() && preset("nope").is_none());
    }

    #[test]
    fn maps_vary_where_asked() {
        let a = preset("red-plastic").unwrap().material;
        let b = preset("gold").unwrap().material;
        let u = MaterialMap::uniform(a);
        assert_eq!(u.at(0.3, 0.7), a);
        let mut m = MaterialMap::uniform(a);
        m.b = Some(b);
        m.scale = 0.2;
        let metals = (0..400)
            .filter(|i| {
                m.at((i % 20) as f32 * 0.11, (i / 20) as f32 * 0.11)
                    .metallic
                    > 0.5
            })
            .count();
        assert!(metals > 40 && metals < 360, "{metals}");
    }
}
