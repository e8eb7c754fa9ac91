//! The renderer's physics against closed forms: photometric stereo on a Lambertian sphere,
//! cast shadows of known occluders, near-light fall-off, and no self-shadowing of convex
//! shapes.

use rig_sim::render::light::exponent_for_half_angle;
use rig_sim::render::math::{V3, v3};
use rig_sim::render::rng::Rng;
use rig_sim::render::sculpture::{Base, Sculpture};
use rig_sim::render::{
    Light, Material, MaterialMap, Object, Prepared, RenderOptions, Scene, Sensor, Shape, View,
    render,
};

fn object(shape: Shape, m: Material, background: bool) -> Object {
    Object {
        shape,
        material: MaterialMap::uniform(m),
        background,
    }
}

#[test]
fn lambertian_sphere_gives_its_normals_back_by_least_squares() {
    let scene = Scene {
        objects: vec![object(
            Shape::Sphere {
                center: [0.0, 0.0, 0.0],
                radius: 1.0,
            },
            Material::lambertian([0.7, 0.5, 0.3]),
            false,
        )],
        ambient: [0.0; 3],
    };
    let view = View::square(96, 2.2, [0.0, 0.0]);
    let mut rng = Rng::new(5);
    let lights: Vec<Light> = (0..12)
        .map(|_| {
            let (t, p) = (rng.range(0.2, 0.7), rng.range(0.0, std::f32::consts::TAU));
            Light::directional(
                [t.sin() * p.cos(), t.sin() * p.sin(), t.cos()],
                [1.0, 1.0, 1.0],
            )
        })
        .collect();
    let r = render(&scene, &view, &lights, RenderOptions::default());
    // Through the 16-bit ideal sensor, as the frames would be written.
    let sensor = Sensor::ideal();
    let frames: Vec<_> = r
        .frames
        .iter()
        .map(|f| sensor.expose(f.view(), 0.0125, &mut rng))
        .collect();
    let dirs: Vec<V3> = lights
        .iter()
        .map(|l| match l {
            Light::Directional { direction, .. } => *direction,
            _ => unreachable!(),
        })
        .collect();
    let (mut worst, mut used) = (0.0f64, 0);
    for row in 0..96 {
        for col in 0..96 {
            if !r.mask[[row, col]] {
                continue;
            }
            let n = v3(
                r.normals[[row, col, 0]],
                r.normals[[row, col, 1]],
                r.normals[[row, col, 2]],
            );
            // Only pixels lit by every light (no attached shadow).
            if dirs.iter().any(|l| l.dot(n) < 0.05) {
                continue;
            }
            let mut ata = [[0.0f64; 3]; 3];
            let mut atb = [0.0f64; 3];
            for (l, f) in dirs.iter().zip(&frames) {
                let la = [l.x as f64, l.y as f64, l.z as f64];
                let i = f[[row, col, 1]] as f64;
                for a in 0..3 {
                    atb[a] += la[a] * i;
                    for b in 0..3 {
                        ata[a][b] += la[a] * la[b];
                    }
                }
            }
            let g = rig_diligent::linalg::solve3(ata, atb).expect("the lights span 3-D");
            let len = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
            // Albedo 0.5 in green, scaled by the sensor's 0.8 at this exposure's 1.25.
            assert!((len - 0.5).abs() < 2e-3, "albedo {len}");
            let cos = (g[0] * n.x as f64 + g[1] * n.y as f64 + g[2] * n.z as f64) / len;
            worst = worst.max(cos.clamp(-1.0, 1.0).acos().to_degrees());
            used += 1;
        }
    }
    assert!(used > 2000, "{used} pixels");
    assert!(worst < 0.1, "worst angular error {worst} deg");
}

#[test]
fn a_sphere_over_a_table_casts_the_shadow_geometry_predicts() {
    let (c, radius) = (v3(0.1, -0.2, 1.5), 0.5f32);
    let scene = Scene {
        objects: vec![
            object(
                Shape::Sphere {
                    center: c.to_array(),
                    radius,
                },
                Material::lambertian([0.8; 3]),
                false,
            ),
            object(
                Shape::Plane { z: 0.0 },
                Material::lambertian([0.5; 3]),
                true,
            ),
        ],
        ambient: [0.0; 3],
    };
    let view = View::square(128, 6.0, [1.0, 0.0]);
    let l = v3(0.6, 0.25, 1.0).normalize();
    let prepared = Prepared::new(&scene, &view, RenderOptions::default());
    let img = prepared.shade(&Light::directional(l.to_array(), [1.0; 3]));
    let (mut checked, mut shadowed) = (0, 0);
    for row in 0..128 {
        for col in 0..128 {
            let (x, y) = view.xy(row, col);
            if (Shape::Sphere {
                center: c.to_array(),
                radius,
            })
            .top(x, y)
            .is_some()
            {
                continue;
            }
            // Distance from the sphere's centre to the ray from the table point to the light.
            let p = v3(x, y, 0.0);
            let d = c - p;
            let along = d.dot(l);
            let dist = (d - l * along).length();
            if (dist - radius).abs() < 1.5 * view.pixel {
                continue;
            }
            let dark = img[[row, col, 0]] == 0.0;
            assert_eq!(dark, dist < radius, "table pixel ({row}, {col})");
            checked += 1;
            shadowed += dark as usize;
        }
    }
    assert!(checked > 10_000 && shadowed > 300, "{checked} {shadowed}");
    // The mask holds the sphere only, not the table.
    assert_eq!(
        prepared.mask().iter().filter(|&&m| m).count(),
        prepared
            .surfels
            .iter()
            .filter(|s| s.is_some_and(|s| s.object == 0))
            .count()
    );
}

#[test]
fn a_rasterised_plate_casts_a_shadow_of_the_right_length() {
    // A plate of half width a with a quarter-round edge of radius t (its thickness): light from
    // -x at elevation e; the shadow on the table ends where the ray grazes the rounded edge,
    // at x = (a - t) + t / sin(e).
    let (a, t) = (0.6f32, 0.3f32);
    let plate = Shape::Sculpture(Sculpture {
        center: [0.0, 0.0, 0.0],
        base: Base::Plate {
            half: [a, a],
            thickness: t,
            corner: 0.0,
        },
        features: vec![],
    });
    let scene = Scene {
        objects: vec![
            object(plate, Material::lambertian([0.8; 3]), false),
            object(
                Shape::Plane { z: 0.0 },
                Material::lambertian([0.5; 3]),
                true,
            ),
        ],
        ambient: [0.0; 3],
    };
    let view = View::square(200, 4.0, [1.0, 0.0]);
    for elev in [20f32, 35.0, 50.0] {
        let e = elev.to_radians();
        let l = v3(-e.cos(), 0.0, e.sin());
        let img = Prepared::new(&scene, &view, RenderOptions::default())
            .shade(&Light::directional(l.to_array(), [1.0; 3]));
        let end = (a - t) + t / e.sin();
        let row = 100; // y = -0.01: the plate's middle
        for col in 0..200 {
            let (x, _) = view.xy(row, col);
            if x <= a + 2.0 * view.pixel || (x - end).abs() < 2.0 * view.pixel {
                continue;
            }
            let dark = img[[row, col, 0]] == 0.0;
            assert_eq!(
                dark,
                x < end,
                "elevation {elev}: x = {x}, shadow should end at {end}"
            );
        }
    }
}

#[test]
fn convex_shapes_do_not_shadow_themselves() {
    let dome = Shape::Sculpture(Sculpture {
        center: [0.0, 0.0, 0.0],
        base: Base::Dome {
            radius: 1.0,
            height: 0.8,
        },
        features: vec![],
    });
    let scene = Scene {
        objects: vec![object(dome, Material::lambertian([0.8; 3]), false)],
        ambient: [0.0; 3],
    };
    let view = View::square(80, 2.0, [0.0, 0.0]);
    let with = Prepared::new(&scene, &view, RenderOptions::default());
    let without = Prepared::new(
        &scene,
        &view,
        RenderOptions {
            cast_shadows: false,
            ..RenderOptions::default()
        },
    );
    let mut rng = Rng::new(8);
    for _ in 0..12 {
        let (th, ph) = (rng.range(0.0, 1.3), rng.range(0.0, std::f32::consts::TAU));
        let l = Light::directional(
            [th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()],
            [1.0; 3],
        );
        let (a, b) = (with.shade(&l), without.shade(&l));
        let mut bad = 0;
        for (k, s) in with.surfels.iter().enumerate() {
            let Some(s) = s else { continue };
            let (row, col) = (k / 80, k % 80);
            let ld = match l {
                Light::Directional { direction, .. } => direction,
                _ => unreachable!(),
            };
            if s.n.dot(ld) > 0.03 && a[[row, col, 0]] != b[[row, col, 0]] {
                bad += 1;
            }
        }
        assert_eq!(bad, 0, "self-shadowed pixels for light at {th} rad");
    }
}

#[test]
fn a_near_led_falls_off_with_the_inverse_square_and_its_profile() {
    let scene = Scene {
        objects: vec![object(
            Shape::Plane { z: 0.0 },
            Material::lambertian([1.0; 3]),
            false,
        )],
        ambient: [0.0; 3],
    };
    let view = View::square(64, 200.0, [0.0, 0.0]);
    let pos = v3(20.0, 10.0, 100.0);
    let axis = v3(-0.2, -0.1, -1.0).normalize();
    let m = exponent_for_half_angle(40.0);
    let led = Light::Point {
        position: pos,
        rgb: v3(1e4, 1e4, 1e4),
        axis,
        exponent: m,
    };
    let img = Prepared::new(&scene, &view, RenderOptions::default()).shade(&led);
    for (row, col) in [(0, 0), (10, 50), (32, 32), (63, 5), (40, 20)] {
        let (x, y) = view.xy(row, col);
        let d = pos - v3(x, y, 0.0);
        let r = d.length();
        let l = d / r;
        let expect = 1e4 * (-l).dot(axis).powf(m) * l.z / (r * r);
        let got = img[[row, col, 0]];
        assert!(
            (got / expect - 1.0).abs() < 1e-4,
            "({row}, {col}): {got} vs {expect}"
        );
    }
}
