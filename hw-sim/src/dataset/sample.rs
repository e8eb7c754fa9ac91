//! One training sample: a random scene, a random crop of it, random lights, a random
//! sensor; rendered into the contract's arrays.

use half::f16;
use serde::Serialize;

use super::DatasetConfig;
use super::lights::{self, Layout};
use crate::render::material::Class;
use crate::render::rng::{Rng, derive};
use crate::render::{
    Light, Material, Object, Prepared, RenderOptions, Scene, Sensor, Shape, View, procedural,
};

/// What `samples.json` records of one sample (its `seed` regenerates it).
#[derive(Clone, Debug, Serialize)]
pub struct SampleMeta {
    /// Index in the dataset.
    pub index: u64,
    /// The sample's own seed (derived from the dataset seed and the index).
    pub seed: u64,
    /// Shape kind: blobby, sculpture, sphere, lathe, turned or composed.
    pub shape: &'static str,
    /// Kinds of the parts (one for simple shapes).
    pub parts: Vec<&'static str>,
    /// Object diameter in pixels of the virtual image the crop was taken from.
    pub scale_px: f32,
    /// The main part's material.
    pub material: MaterialMeta,
    /// The light layout drawn.
    pub lights: Layout,
    /// The sensor.
    pub sensor: SensorMeta,
    /// Level of a white Lambertian surface facing a light of intensity 1 (full scale 1).
    pub level: f32,
    /// Fraction of the crop inside the mask.
    pub mask_fraction: f32,
}

/// A sample's material in `samples.json`.
#[derive(Clone, Debug, Serialize)]
pub struct MaterialMeta {
    /// Preset name, or "random".
    pub name: &'static str,
    /// Its class.
    pub class: Class,
    /// Parameters (of the first material where it varies).
    pub params: Material,
    /// Whether it varies over the surface.
    pub varying: bool,
}

/// A sample's sensor in `samples.json`.
#[derive(Clone, Debug, Serialize)]
pub struct SensorMeta {
    /// Preset it was drawn from.
    pub preset: &'static str,
    /// ADC bits.
    pub bits: u8,
    /// Monochrome.
    pub mono: bool,
    /// Full well, electrons.
    pub full_well: f32,
    /// Read noise, electrons.
    pub read_noise: f32,
}

/// A rendered sample in the contract's layouts.
pub struct Sample {
    /// `[Q, 3, S, S]`, black level removed, not divided by the intensities.
    pub images: Vec<f16>,
    /// `[Q, 3]`.
    pub intensities: Vec<f32>,
    /// `[Q, 3]` unit directions.
    pub lights: Vec<f32>,
    /// `[3, S, S]`, zero outside the mask.
    pub normals: Vec<f32>,
    /// `[S, S]`, 1 on the object.
    pub mask: Vec<u8>,
    /// What it is.
    pub meta: SampleMeta,
}

fn pick_kind(rng: &mut Rng) -> &'static str {
    let u = rng.f32();
    let table = [
        (0.30, "blobby"),
        (0.60, "sculpture"),
        (0.75, "composed"),
        (0.83, "sphere"),
        (0.92, "lathe"),
    ];
    table
        .iter()
        .find(|(p, _)| u < *p)
        .map_or("turned", |(_, k)| k)
}

fn single(rng: &mut Rng, kind: &str, center: [f32; 3], radius: f32) -> Shape {
    match kind {
        "blobby" => Shape::Blobby(procedural::blobby(rng, center, radius)),
        "sculpture" => Shape::Sculpture(procedural::sculpture(rng, center, radius)),
        "sphere" => Shape::Sphere {
            center: [center[0], center[1], center[2]],
            radius,
        },
        "lathe" => Shape::Lathe(procedural::lathe(rng, center, radius)),
        _ => Shape::Turned(procedural::turned(rng, center, radius)),
    }
}

/// A random scene of object radius about 1 around the origin, and the main material.
fn scene(
    rng: &mut Rng,
    cfg: &DatasetConfig,
) -> (Scene, &'static str, Vec<&'static str>, MaterialMeta) {
    let kind = pick_kind(rng);
    let (map, name, class) = procedural::material(rng, cfg.material_weights, 1.0);
    let meta = MaterialMeta {
        name,
        class,
        params: map.a,
        varying: !map.is_uniform(),
    };
    let mut objects = Vec::new();
    let mut parts = Vec::new();
    if kind == "composed" {
        let base_kind = *rng.pick(&["blobby", "sculpture", "sculpture", "turned"]);
        let base = single(rng, base_kind, [0.0, 0.0, 0.0], 1.0);
        parts.push(base_kind);
        objects.push(Object {
            shape: base.clone(),
            material: map.clone(),
            background: false,
        });
        // Parts standing on, floating over or leaning across the base shadow it.
        for _ in 0..1 + rng.below(3) {
            let k = *rng.pick(&["sphere", "sphere", "lathe", "blobby", "turned"]);
            let r = rng.range(0.15, 0.45);
            let (x, y) = (rng.range(-0.8, 0.8), rng.range(-0.8, 0.8));
            let ground = base.top(x, y).map_or(0.0, |t| t.z);
            let z = match k {
                "sphere" => ground + r * rng.range(-0.3, 1.2),
                _ => ground * rng.range(0.5, 1.0),
            };
            let shape = single(rng, k, [x, y, z], r);
            let material = if rng.chance(0.4) {
                procedural::material(rng, cfg.material_weights, 1.0).0
            } else {
                map.clone()
            };
            parts.push(k);
            objects.push(Object {
                shape,
                material,
                background: false,
            });
        }
    } else {
        parts.push(kind);
        let z = if kind == "sphere" {
            rng.range(-0.5, 0.0)
        } else {
            0.0
        };
        objects.push(Object {
            shape: single(rng, kind, [0.0, 0.0, z], 1.0),
            material: map,
            background: false,
        });
    }
    (
        Scene {
            objects,
            ambient: [0.0; 3],
        },
        kind,
        parts,
        meta,
    )
}

/// A sensor drawn at random (or the ideal one), with its preset's name.
fn sensor(rng: &mut Rng, noise: bool) -> (Sensor, &'static str) {
    if !noise {
        return (Sensor::ideal(), "ideal");
    }
    let name = match rng.f32() {
        u if u < 0.1 => "ideal",
        u if u < 0.3 => "mv8",
        u if u < 0.7 => "mv12",
        _ => "sci16",
    };
    let mut s = Sensor::preset(name).expect("preset");
    if name != "ideal" {
        s.full_well *= rng.range(0.5, 2.0);
        s.read_noise *= rng.range(0.5, 2.0);
        s.black_level = rng.range(0.0, 0.05);
        s.sensitivity = s.full_well * 80.0;
    }
    s.mono = rng.chance(0.25);
    (s, name)
}

/// Picks a crop: a window of S x S pixels whose centre lies near a point of the object and
/// which holds at least `min_mask` object pixels.
fn crop(
    rng: &mut Rng,
    scene: &Scene,
    s: usize,
    pixel: f32,
    min_mask: f32,
    options: RenderOptions,
) -> Prepared {
    let mut best: Option<Prepared> = None;
    for _ in 0..8 {
        let mut c = [0.0f32, 0.0];
        for _ in 0..20 {
            let p = [rng.range(-1.2, 1.2), rng.range(-1.2, 1.2)];
            if scene
                .objects
                .iter()
                .any(|o| o.shape.top(p[0], p[1]).is_some())
            {
                c = p;
                break;
            }
        }
        let half = 0.5 * s as f32 * pixel;
        let center = [c[0] + rng.range(-half, half), c[1] + rng.range(-half, half)];
        let p = Prepared::surfaces_only(scene, &View::square(s, s as f32 * pixel, center), options);
        if p.mask_fraction() >= min_mask {
            return p;
        }
        if best
            .as_ref()
            .is_none_or(|b| p.mask_fraction() > b.mask_fraction())
        {
            best = Some(p);
        }
    }
    best.expect("eight tries")
}

/// Renders sample `index` of the dataset described by `cfg`.
pub fn make(cfg: &DatasetConfig, index: u64) -> Sample {
    let seed = derive(cfg.seed, index);
    let mut rng = Rng::new(seed);
    let (q, s) = (cfg.images, cfg.size);
    let (scene, shape, parts, material) = scene(&mut rng, cfg);
    let scale_px = (s as f32 * 1.2) * (5.0f32 / 1.2).powf(rng.f32());
    let pixel = 2.0 / scale_px;
    let options = RenderOptions {
        cast_shadows: cfg.shadows,
        shadow_margin: None,
        max_grid: cfg.max_grid,
    };
    let mut prepared = crop(&mut rng, &scene, s, pixel, cfg.min_mask, options);
    prepared.build_occluders(&scene);

    let (dirs, layout) = lights::directions(&mut rng, cfg.lights, q, cfg.max_polar_deg);
    let intensities = lights::intensities(&mut rng, q, cfg.intensity_spread, cfg.tint);
    let (sensor, preset) = sensor(&mut rng, cfg.noise);
    let level = rng.range(0.25, 0.9);
    let ambient = if cfg.ambient > 0.0 {
        rng.range(0.0, cfg.ambient) * level
    } else {
        0.0
    };
    // Exposure such that the sensor reports irradiance 1 as full scale.
    let exposure = sensor.full_well / sensor.sensitivity;
    let black = sensor.black();
    let npx = s * s;
    let mut images = Vec::with_capacity(q * 3 * npx);
    let mut irr = vec![0.0f32; npx * 3];
    let mut raw = vec![0.0f32; npx * 3];
    let mut noise_rng = Rng::new(derive(seed, 0x5E45));
    for k in 0..q {
        irr.fill(ambient);
        let e = intensities[k];
        let light = Light::directional(
            dirs[k].to_array(),
            [e[0] * level, e[1] * level, e[2] * level],
        );
        prepared.shade_into(&light, &mut irr);
        sensor.expose_into(&irr, exposure, &mut noise_rng, &mut raw);
        for c in 0..3 {
            images.extend((0..npx).map(|p| f16::from_f32(raw[p * 3 + c] - black)));
        }
    }
    let n = prepared.normals();
    let m = prepared.mask();
    let mut normals = Vec::with_capacity(3 * npx);
    for c in 0..3 {
        normals.extend(n.iter().skip(c).step_by(3).copied());
    }
    let mask_fraction = prepared.mask_fraction();
    Sample {
        images,
        intensities: intensities.iter().flatten().copied().collect(),
        lights: dirs.iter().flat_map(|d| d.to_array()).collect(),
        normals,
        mask: m.iter().map(|&b| b as u8).collect(),
        meta: SampleMeta {
            index,
            seed,
            shape,
            parts,
            scale_px,
            material,
            lights: layout,
            sensor: SensorMeta {
                preset,
                bits: sensor.bits,
                mono: sensor.mono,
                full_well: sensor.full_well,
                read_noise: sensor.read_noise,
            },
            level,
            mask_fraction,
        },
    }
}
