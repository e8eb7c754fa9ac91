//! The pinhole camera: every pixel's ray (as the written rig model states it) meets the
//! scene where the ground truth says, shapes grow nearer the lens, and highlights follow the
//! per-pixel view direction.

use rig_diligent::rig_model::CameraModel;
use rig_sim::lightset::LightSet;
use rig_sim::render::math::{V3, v3};
use rig_sim::render::{Prepared, RenderOptions, Sensor, Shape};
use rig_sim::render_cmd::{self, Camera, RenderJob, RenderOutput};
use rig_sim::rig::Rig;
use rig_sim::scenes::SceneFile;

fn job(scene: &str, size: usize, focal_px: f32) -> RenderJob {
    RenderJob {
        world: SceneFile::load(scene).unwrap().build().unwrap(),
        lights: LightSet::load("rig16").unwrap(),
        size,
        sensor: Sensor::ideal(),
        exposure_s: 0.01,
        seed: 1,
        options: RenderOptions::default(),
        camera: Camera::Pinhole { focal_px },
    }
}

fn ray(cam: &CameraModel, row: usize, col: usize) -> (V3, V3) {
    let (o, r) = cam.ray(row as f64, col as f64);
    let f = |a: [f64; 3]| v3(a[0] as f32, a[1] as f32, a[2] as f32);
    (f(o), f(r))
}

fn normal_at(out: &RenderOutput, row: usize, col: usize) -> V3 {
    let n = |c: usize| out.normals[[row, col, c]];
    v3(n(0), n(1), n(2))
}

fn sphere_of(j: &RenderJob) -> (V3, f32) {
    j.world
        .scene
        .objects
        .iter()
        .find_map(|o| match o.shape {
            Shape::Sphere { center, radius } if !o.background => {
                Some((V3::from_array(center), radius))
            }
            _ => None,
        })
        .expect("the scene has a sphere")
}

#[test]
fn every_pixel_of_a_pinhole_render_sees_the_sphere_where_its_ray_meets_it() {
    let size = 80;
    let focal = Camera::focal_for(size, 60.0, 78.0);
    let j = job("chrome-sphere", size, focal);
    let out = render_cmd::render(&j);
    let rig = out.stack.rig.as_ref().expect("near LEDs carry a rig model");
    let cam = &rig.camera;
    let CameraModel::Pinhole { fx, fy, cx, cy, .. } = *cam else {
        panic!("the rig model's camera is {cam:?}")
    };
    assert_eq!((fx, fy), (f64::from(focal), f64::from(focal)));
    assert_eq!((cx, cy), (39.5, 39.5));
    let (c, r) = sphere_of(&j);
    let depth = out.depth_along_axis();
    let (mut checked, mut mask_disagrees) = (0, 0);
    for row in 0..size {
        for col in 0..size {
            let (o, d) = ray(cam, row, col);
            let u = d.normalize();
            // the ray against the exact sphere
            let oc = o - c;
            let b = oc.dot(u);
            let disc = b * b - (oc.dot(oc) - r * r);
            let hit = (disc > 0.0).then(|| o + u * (-b - disc.sqrt()));
            if hit.is_some() != out.stack.mask[[row, col]] {
                mask_disagrees += 1;
                continue;
            }
            let Some(p) = hit else { continue };
            let n = (p - c) / r;
            let got = normal_at(&out, row, col);
            assert!(
                (got - n).length() < 1e-3,
                "({row}, {col}): {got:?} vs {n:?}"
            );
            // depth along the axis: the rig model's point at that depth is the hit
            let q = cam.point(row as f64, col as f64, f64::from(depth[[row, col]]));
            let q = v3(q[0] as f32, q[1] as f32, q[2] as f32);
            assert!((q - p).length() < 2e-3, "({row}, {col}): {q:?} vs {p:?}");
            checked += 1;
        }
    }
    assert!(checked > 800, "{checked} sphere pixels");
    assert_eq!(mask_disagrees, 0);

    // Perspective: nearer the lens the sphere looks larger than the orthographic view of the
    // same field shows it (its outline is where rays graze it, not its equator).
    let mut ortho = job("chrome-sphere", size, focal);
    ortho.camera = Camera::Orthographic;
    let flat = render_cmd::render(&ortho);
    let area = |m: &ndarray::Array2<bool>| m.iter().filter(|&&v| v).count() as f32;
    let wd = 78.0 - c.z;
    let grow = area(&out.stack.mask) / area(&flat.stack.mask);
    // the outline's angular radius asin(r / dist) against the equator at the 78 mm plane
    let dist = (wd * wd + c.x * c.x + c.y * c.y).sqrt();
    let want = ((r / dist).asin().tan() * 78.0 / r).powi(2);
    assert!(
        (grow / want - 1.0).abs() < 0.06,
        "area ratio {grow}, expected {want}"
    );
}

#[test]
fn a_marched_relief_lies_on_its_pixels_rays_and_on_its_own_surface() {
    // `bowl` is a turned height field over a table: no exact intersection, the ray march.
    let size = 64;
    let j = job("bowl", size, Camera::focal_for(size, 60.0, 78.0));
    let out = render_cmd::render(&j);
    let cam = &out.stack.rig.as_ref().unwrap().camera;
    let depth = out.depth_along_axis();
    let shape = &j
        .world
        .scene
        .objects
        .iter()
        .find(|o| !o.background)
        .unwrap()
        .shape;
    let mut seen = 0;
    for row in 0..size {
        for col in 0..size {
            if !out.stack.mask[[row, col]] {
                continue;
            }
            let q = cam.point(row as f64, col as f64, f64::from(depth[[row, col]]));
            let p = v3(q[0] as f32, q[1] as f32, q[2] as f32);
            let Some(top) = shape.top(p.x, p.y) else {
                continue; // the rim's wall
            };
            if (p.z - top.z).abs() > 1e-2 {
                continue; // a wall or the underside
            }
            let n = normal_at(&out, row, col);
            assert!((n - top.n).length() < 1e-3, "({row}, {col})");
            seen += 1;
        }
    }
    let inside = out.stack.mask.iter().filter(|&&m| m).count();
    assert!(
        seen as f32 > 0.9 * inside as f32,
        "{seen} of {inside} pixels on the top surface"
    );
}

#[test]
fn a_pinhole_highlight_halves_the_angle_to_the_eye_not_to_the_zenith() {
    // A mirror sphere under one LED: the brightest pixel's normal bisects the directions
    // toward the LED and toward the optical centre. The zenith would miss it by degrees.
    let size = 200;
    let j = job("chrome-sphere", size, Camera::focal_for(size, 60.0, 78.0));
    let out = render_cmd::render(&j);
    let view = j.camera.view(&j.world, size, 78.0, 0.0);
    let prepared = Prepared::new(&j.world.scene, &view, RenderOptions::default());
    let rig = Rig::rig16();
    let eye = v3(0.0, 0.0, 78.0);
    let mut zenith_worst = 0.0f32;
    for i in (0..16).step_by(3) {
        let f = prepared.shade(&rig.light(i, 1.0));
        let (mut best, mut at) = (0.0f32, (0, 0));
        for row in 0..size {
            for col in 0..size {
                if out.stack.mask[[row, col]] && f[[row, col, 0]] > best {
                    best = f[[row, col, 0]];
                    at = (row, col);
                }
            }
        }
        let s = prepared.surfels[at.0 * size + at.1].unwrap();
        let l = (rig.leds[i].position - s.p).normalize();
        let angle = |h: V3| s.n.dot(h).clamp(-1.0, 1.0).acos().to_degrees();
        let err = angle((l + (eye - s.p).normalize()).normalize());
        zenith_worst = zenith_worst.max(angle((l + V3::Z).normalize()));
        assert!(err < 1.5, "LED {i}: highlight normal off by {err} deg");
    }
    assert!(
        zenith_worst > 2.0,
        "the test tells the two apart: {zenith_worst}"
    );
}
