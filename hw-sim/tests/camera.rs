//! The simulated camera: the right LED, dark frames, PWM levels, the trigger queue, and noise
//! statistics against the sensor model.

use std::sync::Arc;
use std::time::Duration;

use rig_sim::camera::{CameraConfig, SimCamera};
use rig_sim::leds::FixedPanel;
use rig_sim::render::rng::Rng;
use rig_sim::render::{Prepared, RenderOptions, Sensor, View};
use rig_sim::rig::Rig;
use rig_sim::scenes::{SceneFile, World};

fn world(name: &str) -> World {
    SceneFile::load(name).unwrap().build().unwrap()
}

fn camera(name: &str, sensor: Sensor, size: usize) -> (SimCamera, Arc<FixedPanel>) {
    let panel = Arc::new(FixedPanel::new(16));
    let config = CameraConfig {
        size,
        sensor,
        ..CameraConfig::default()
    };
    (
        SimCamera::new(&world(name), Rig::rig16(), panel.clone(), config),
        panel,
    )
}

#[test]
fn each_frame_shows_the_led_the_panel_has_on() {
    let (cam, panel) = camera("composed", Sensor::ideal(), 48);
    // Direct renders of every LED, independent of the camera.
    let w = world("composed");
    let view = View::square(48, w.fov_mm, w.center_mm);
    let prepared = Prepared::new(&w.scene, &view, RenderOptions::default());
    let rig = Rig::rig16();
    let direct: Vec<_> = (0..16)
        .map(|i| {
            Sensor::ideal().expose(
                prepared.shade(&rig.light(i, 1.0)).view(),
                0.01,
                &mut Rng::new(0),
            )
        })
        .collect();
    for i in 0..16 {
        let mut levels = vec![0u16; 16];
        levels[i] = 65535;
        panel.set(&levels);
        let f = cam.trigger();
        assert_eq!(f.levels, levels);
        let err = (&f.image - &direct[i])
            .mapv(f32::abs)
            .fold(0.0f32, |a, &b| a.max(b));
        assert!(err <= 1.0 / 65535.0, "LED {i}: max difference {err}");
        // And it is not any other LED's image.
        for (j, d) in direct.iter().enumerate() {
            if j != i {
                let diff = (&f.image - d).mapv(f32::abs).sum();
                assert!(diff > 1.0, "LED {i}'s frame looks like LED {j}'s");
            }
        }
    }
}

#[test]
fn nothing_lit_gives_a_dark_frame_and_levels_scale_linearly() {
    let (cam, panel) = camera("white-target", Sensor::preset("mv12").unwrap(), 32);
    panel.set(&[0; 16]);
    let dark = cam.trigger();
    let s = Sensor::preset("mv12").unwrap();
    let mean = dark.image.mean().unwrap();
    assert!(
        (mean - s.black()).abs() < 1.0 / 4095.0,
        "dark frame mean {mean}"
    );
    let (ideal, panel) = camera("white-target", Sensor::ideal(), 32);
    let mut levels = vec![0u16; 16];
    levels[5] = 65535;
    panel.set(&levels);
    let full = ideal.trigger().image;
    levels[5] = 16384;
    panel.set(&levels);
    let quarter = ideal.trigger().image;
    let (a, b) = (full[[16, 16, 1]], quarter[[16, 16, 1]]);
    assert!(a > 0.3 && (b / a - 0.25).abs() < 1e-3, "{a} {b}");
    // Two LEDs at once add up (at half level, below saturation).
    let mut two = vec![0u16; 16];
    two[5] = 32768;
    let five = ideal.capture_with_levels(&two).image[[16, 16, 1]];
    two[6] = 32768;
    let both = ideal.capture_with_levels(&two).image[[16, 16, 1]];
    two[5] = 0;
    let six = ideal.capture_with_levels(&two).image[[16, 16, 1]];
    assert!(
        both < 1.0 && (both - five - six).abs() < 2.0 / 65535.0,
        "{both} {five} {six}"
    );
}

#[test]
fn trigger_pulses_queue_frames_in_order() {
    let (cam, _panel) = camera("sphere", Sensor::ideal(), 16);
    assert!(cam.wait_frame(Duration::from_millis(10)).is_none());
    for i in 0..3 {
        let mut levels = vec![0u16; 16];
        levels[i] = 65535;
        cam.pulse(&levels);
    }
    assert_eq!(cam.queued(), 3);
    for i in 0..3 {
        let f = cam.wait_frame(Duration::from_millis(10)).unwrap();
        assert_eq!(f.levels[i], 65535);
        assert_eq!(f.index, i as u64);
    }
    assert_eq!(cam.queued(), 0);
}

#[test]
fn frame_noise_matches_the_sensor_model() {
    // 300 frames of the white card under one LED: per-pixel mean and variance in DN against
    // the model's for that pixel's irradiance.
    let sensor = Sensor::preset("mv12").unwrap();
    let (cam, _) = camera("white-target", sensor.clone(), 16);
    let mut levels = vec![0u16; 16];
    levels[2] = 65535;
    let irr = cam.irradiance(&levels);
    let n = 300;
    let frames: Vec<_> = (0..n)
        .map(|_| cam.capture_with_levels(&levels).image)
        .collect();
    let max = sensor.max_dn() as f64;
    let mut checked = 0;
    for row in 4..12 {
        for col in 4..12 {
            let dn: Vec<f64> = frames
                .iter()
                .map(|f| f[[row, col, 1]] as f64 * max)
                .collect();
            let m = dn.iter().sum::<f64>() / n as f64;
            let v = dn.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64;
            let (em, ev) = sensor.expected_dn(irr[[row, col, 1]], 0.01);
            assert!(
                (m - em).abs() < 4.0 * (ev / n as f64).sqrt() + 0.5,
                "mean {m} vs {em}"
            );
            // The sample variance of 300 draws is within about 25 % (3 sigma) of the truth.
            assert!((v / ev - 1.0).abs() < 0.25, "variance {v} vs {ev}");
            checked += 1;
        }
    }
    assert_eq!(checked, 64);
    // Same seed, same frames: a second camera repeats the first's noise.
    let (again, _) = camera("white-target", sensor, 16);
    assert_eq!(again.capture_with_levels(&levels).image, frames[0]);
}

#[test]
fn ground_truth_matches_the_rig() {
    let (cam, _) = camera("lambertian-sphere", Sensor::ideal(), 64);
    let gt = cam.ground_truth();
    assert_eq!(gt.lights.directions.len(), 16);
    assert!(gt.mask.iter().filter(|&&m| m).count() > 1500);
    assert!(gt.target.z > 20.0 && gt.target.z < 50.0, "{:?}", gt.target);
    let d = gt.lights.directions[0];
    // LED 0 sits at +x, 78 mm up; the target is the sphere's mean height.
    let expect = rig_sim::render::math::v3(65.0, 0.0, 78.0 - gt.target.z).normalize();
    assert!(
        (d[0] - expect.x).abs() < 1e-4 && d[1].abs() < 1e-4 && (d[2] - expect.z).abs() < 1e-4,
        "{d:?}"
    );
}
