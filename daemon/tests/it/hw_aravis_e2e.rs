//! End to end over GigE Vision on loopback: the simulated LED controller lights the LEDs
//! one at a time (over its pty, through the serial backend), aravis's fake camera renders
//! what is lit, the aravis backend receives the frames, least squares recovers the
//! normals; the same scene through the simulated camera directly must come out within
//! 0.5 degrees of it. Needs `--features aravis`.
#![cfg(feature = "aravis")]

use std::sync::Arc;
use std::time::{Duration, Instant};

use ndarray::{Array2, Array3};
use rig_diligent::metrics::ErrorStats;
use rig_sim::camera::{CameraConfig, GroundTruth, SimCamera};
use rig_sim::controller::SimController;
use rig_sim::render::Sensor;
use rig_sim::rig::Rig;
use rig_sim::scenes::SceneFile;
use rigd::hw::camera::aravis::fake::{SimOptions, open_sim};
use rigd::hw::camera::convert::{ColorMode, PixelFormat};
use rigd::hw::camera::sim::SimCam;
use rigd::hw::camera::{Camera, CameraSettings, TriggerMode};
use rigd::hw::leds::port::PortSpec;
use rigd::hw::leds::serial::{SerialLeds, SerialOptions};
use rigd::hw::leds::{LedController, Sequence};

const SIZE: usize = 96;
const EXPOSURE_US: u32 = 8_000;
const TIMEOUT: Duration = Duration::from_secs(3);

fn luma(img: &Array3<f32>) -> Array2<f32> {
    let (h, w, _) = img.dim();
    Array2::from_shape_fn((h, w), |(y, x)| {
        0.299 * img[[y, x, 0]] + 0.587 * img[[y, x, 1]] + 0.114 * img[[y, x, 2]]
    })
}

/// Dark frame, then one frame per LED, each LED alone: the host sets the LED, triggers,
/// waits for the frame, turns the LED off.
async fn software_stack(
    cam: &dyn Camera,
    lights: &dyn LedController,
) -> (Array2<f32>, Vec<Array2<f32>>) {
    cam.configure(&CameraSettings {
        exposure_us: EXPOSURE_US,
        ..CameraSettings::default()
    })
    .await
    .unwrap();
    cam.start().await.unwrap();
    lights.all_off().await.unwrap();
    cam.software_trigger().await.unwrap();
    let dark = luma(&cam.next_frame(TIMEOUT).await.unwrap().image);
    let mut frames = Vec::new();
    for led in rigd::hw::leds::Led::first(16) {
        lights.set_led(led, 65535).await.unwrap();
        cam.software_trigger().await.unwrap();
        let f = cam.next_frame(TIMEOUT).await;
        lights.set_led(led, 0).await.unwrap();
        frames.push(luma(&f.unwrap().image));
    }
    cam.stop().await.unwrap();
    (dark, frames)
}

/// The same with the controller timing every step and pulsing the camera's trigger line.
async fn hardware_stack(cam: &dyn Camera, lights: &dyn LedController) -> Vec<Array2<f32>> {
    cam.configure(&CameraSettings {
        exposure_us: EXPOSURE_US,
        trigger: TriggerMode::Hardware,
        ..CameraSettings::default()
    })
    .await
    .unwrap();
    cam.start().await.unwrap();
    let ms = Duration::from_millis(1);
    let seq =
        Sequence::one_per_led(rigd::hw::leds::Led::first(16), 65535, 2 * ms, 40 * ms, ms).unwrap();
    let run = lights.run(&seq).await.unwrap();
    let mut frames = Vec::new();
    for _ in 0..16 {
        frames.push(luma(&cam.next_frame(TIMEOUT).await.unwrap().image));
    }
    run.finish().await.unwrap();
    cam.stop().await.unwrap();
    frames
}

/// Lambertian least squares on dark-subtracted, intensity-normalised luma.
fn least_squares(dark: &Array2<f32>, frames: &[Array2<f32>], gt: &GroundTruth) -> Array3<f32> {
    let (h, w) = dark.dim();
    let l: Vec<[f64; 3]> = gt
        .lights
        .directions
        .iter()
        .map(|d| d.map(f64::from))
        .collect();
    let e: Vec<f64> = gt
        .lights
        .intensities
        .iter()
        .map(|i| f64::from(0.299 * i[0] + 0.587 * i[1] + 0.114 * i[2]))
        .collect();
    let mut ata = [[0.0f64; 3]; 3];
    for d in &l {
        for r in 0..3 {
            for c in 0..3 {
                ata[r][c] += d[r] * d[c];
            }
        }
    }
    let inv = rig_diligent::linalg::inverse3(ata).expect("the lights span 3-D");
    let mut out = Array3::zeros((h, w, 3));
    for y in 0..h {
        for x in 0..w {
            if !gt.mask[[y, x]] {
                continue;
            }
            let mut atb = [0.0f64; 3];
            for (k, f) in frames.iter().enumerate() {
                let v = f64::from(f[[y, x]] - dark[[y, x]]) / e[k];
                for r in 0..3 {
                    atb[r] += l[k][r] * v;
                }
            }
            let n: Vec<f64> = (0..3)
                .map(|r| (0..3).map(|c| inv[r][c] * atb[c]).sum())
                .collect();
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt().max(1e-12);
            for c in 0..3 {
                out[[y, x, c]] = (n[c] / len) as f32;
            }
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn normals_over_gige_match_the_simulated_camera_within_half_a_degree() {
    let _g = crate::one_at_a_time().await;
    let controller = SimController::spawn().unwrap();
    let lights = SerialLeds::open(
        PortSpec::Path(controller.path().into()),
        SerialOptions {
            ack_timeout: Duration::from_millis(500),
            retries: 5,
            ..SerialOptions::default()
        },
    )
    .await
    .unwrap();
    let world = SceneFile::load("sphere").unwrap().build().unwrap();
    let sensor = Sensor::default();

    // Directly through the simulated camera.
    let direct = Arc::new(SimCamera::new(
        &world,
        Rig::rig16(),
        controller.panel(),
        CameraConfig {
            size: SIZE,
            sensor: sensor.clone(),
            ..CameraConfig::default()
        },
    ));
    let simcam = SimCam::new(direct, controller.panel());
    simcam.attach(&controller);
    let gt = simcam.ground_truth();
    let (dark, frames) = software_stack(simcam.as_ref(), lights.as_ref()).await;
    let sim_err =
        ErrorStats::compare(&least_squares(&dark, &frames, &gt), &gt.normals, &gt.mask).unwrap();

    // Over GigE Vision.
    let started = Instant::now();
    let (w, panel) = (world.clone(), controller.panel());
    let gige = tokio::task::spawn_blocking(move || {
        open_sim(
            &w,
            Rig::rig16(),
            panel,
            SimOptions {
                size: SIZE,
                sensor,
                pixel_format: PixelFormat::Mono16,
                color: ColorMode::Mono,
                ..SimOptions::default()
            },
        )
    })
    .await
    .unwrap()
    .unwrap();
    gige.attach(&controller);
    let opened = started.elapsed();
    let t = Instant::now();
    let (gdark, gframes) = software_stack(&gige, lights.as_ref()).await;
    let software_time = t.elapsed();
    let gige_err =
        ErrorStats::compare(&least_squares(&gdark, &gframes, &gt), &gt.normals, &gt.mask).unwrap();

    // The controller times the steps and pulses the trigger line.
    let t = Instant::now();
    let hframes = hardware_stack(&gige, lights.as_ref()).await;
    let hardware_time = t.elapsed();
    let hw_err =
        ErrorStats::compare(&least_squares(&gdark, &hframes, &gt), &gt.normals, &gt.mask).unwrap();
    let stats = gige.stats().await.unwrap();
    eprintln!(
        "mean angular error: simulated camera {:.3} deg, GigE software-triggered {:.3} deg, \
         GigE hardware-triggered {:.3} deg ({} pixels); open {opened:?}; 17 frames software-triggered \
         in {software_time:?} ({:.1} frames/s); 16 hardware-triggered in {hardware_time:?}; {stats:?}",
        sim_err.mean_deg,
        gige_err.mean_deg,
        hw_err.mean_deg,
        gt.mask.iter().filter(|m| **m).count(),
        17.0 / software_time.as_secs_f64()
    );
    assert!(
        sim_err.mean_deg < 30.0,
        "least squares failed outright: {sim_err:?}"
    );
    assert!(
        (gige_err.mean_deg - sim_err.mean_deg).abs() < 0.5,
        "{gige_err:?} vs {sim_err:?}"
    );
    assert!(
        (hw_err.mean_deg - sim_err.mean_deg).abs() < 0.5,
        "{hw_err:?} vs {sim_err:?}"
    );
    assert_eq!((stats.incomplete, stats.lost), (0, 0));
    // Frames are not interchangeable: a stack with two LEDs swapped is visibly worse.
    let mut swapped = gframes.clone();
    swapped.swap(0, 8);
    let bad =
        ErrorStats::compare(&least_squares(&gdark, &swapped, &gt), &gt.normals, &gt.mask).unwrap();
    assert!(bad.mean_deg > gige_err.mean_deg + 2.0, "{bad:?}");
    lights.shutdown().await.unwrap();
}
