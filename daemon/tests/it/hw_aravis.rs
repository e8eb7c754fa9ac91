//! The aravis backend against aravis's simulated GigE Vision camera on 127.0.0.1: pixel
//! formats, exposure, gain, region of interest, timeouts, damaged and lost frames,
//! reconnection. Needs `--features aravis` (libaravis-dev).
#![cfg(feature = "aravis")]

use std::sync::Arc;
use std::time::Duration;

use ndarray::{Array3, s};
use rig_sim::leds::FixedPanel;
use rig_sim::render::Sensor;
use rig_sim::rig::Rig;
use rig_sim::scenes::{SceneFile, World};
use rigd::hw::camera::aravis::fake::{AravisSim, FakeServer, SimOptions, open_sim};
use rigd::hw::camera::aravis::{AravisCamera, AravisOptions};
use rigd::hw::camera::convert::{ColorMode, PixelFormat};
use rigd::hw::camera::{Camera, CameraError, CameraSettings, Roi};

const SECOND: Duration = Duration::from_secs(1);

use crate::one_at_a_time;

fn world() -> World {
    SceneFile::load("sphere").unwrap().build().unwrap()
}

fn options(format: PixelFormat, color: ColorMode, size: usize) -> SimOptions {
    SimOptions {
        size,
        sensor: Sensor::ideal(),
        pixel_format: format,
        color,
        ..SimOptions::default()
    }
}

fn sim(format: PixelFormat, color: ColorMode, size: usize) -> (AravisSim, Arc<FixedPanel>) {
    let panel = Arc::new(FixedPanel::new(16));
    let cam = open_sim(
        &world(),
        Rig::rig16(),
        panel.clone(),
        options(format, color, size),
    )
    .unwrap();
    (cam, panel)
}

fn one_led(i: usize, level: u16) -> Vec<u16> {
    let mut levels = vec![0u16; 16];
    levels[i] = level;
    levels
}

fn luma(img: &Array3<f32>) -> Array3<f32> {
    let (h, w, _) = img.dim();
    Array3::from_shape_fn((h, w, 3), |(y, x, _)| {
        0.299 * img[[y, x, 0]] + 0.587 * img[[y, x, 1]] + 0.114 * img[[y, x, 2]]
    })
}

fn max_diff(a: &Array3<f32>, b: &Array3<f32>) -> f32 {
    assert_eq!(a.dim(), b.dim());
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

fn mean_diff(a: &Array3<f32>, b: &Array3<f32>) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f32>() / a.len() as f32
}

/// One software-triggered frame lit by `levels`.
async fn shot(
    cam: &AravisSim,
    panel: &FixedPanel,
    levels: &[u16],
) -> Result<rigd::hw::camera::Frame, CameraError> {
    panel.set(levels);
    cam.software_trigger().await?;
    cam.next_frame(2 * SECOND).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn software_triggered_frames_show_the_lit_led_in_mono16() {
    let _g = one_at_a_time().await;
    let (cam, panel) = sim(PixelFormat::Mono16, ColorMode::Mono, 64);
    let info = cam.info();
    assert_eq!((info.width, info.height), (64, 64));
    assert_eq!(
        (info.driver.as_str(), info.pixel_format.as_str()),
        ("aravis-sim", "Mono16")
    );
    cam.configure(&CameraSettings::default()).await.unwrap();
    cam.start().await.unwrap();
    let mut last_id = None;
    for i in [0, 5, 10, 15] {
        let levels = one_led(i, 65535);
        let f = shot(&cam, &panel, &levels).await.unwrap();
        let want = luma(&cam.server().sim().capture_with_levels(&levels).image);
        let d = max_diff(&f.image, &want);
        assert!(d <= 1.0 / 65535.0, "LED {i}: off by {d}");
        // Not some other LED's frame.
        let other = luma(
            &cam.server()
                .sim()
                .capture_with_levels(&one_led((i + 1) % 16, 65535))
                .image,
        );
        assert!(
            mean_diff(&f.image, &other) > 0.01,
            "LED {i} looks like LED {}",
            (i + 1) % 16
        );
        if let Some(l) = last_id {
            assert_eq!(f.frame_id, l + 1);
        }
        last_id = Some(f.frame_id);
        assert!(f.timestamp_us.is_some());
    }
    // With every LED off, the ambient-lit dark frame.
    let dark = shot(&cam, &panel, &[0; 16]).await.unwrap();
    assert!(dark.image.mean().unwrap() < 0.01);
    cam.stop().await.unwrap();
    let stats = cam.stats().await.unwrap();
    // Five frames and the throwaway frame `AravisSim` takes when a stream starts.
    assert_eq!((stats.delivered, stats.incomplete, stats.lost), (6, 0, 0));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_pixel_format_arrives_linear_and_in_place() {
    let _g = one_at_a_time().await;
    for (format, color, tolerance) in [
        (PixelFormat::Mono8, ColorMode::Mono, 0.6 / 255.0),
        (PixelFormat::Rgb8, ColorMode::Rgb, 0.6 / 255.0),
        (
            PixelFormat::from_name("BayerRG8").unwrap(),
            ColorMode::Rgb,
            0.0,
        ),
        (
            PixelFormat::from_name("BayerBG8").unwrap(),
            ColorMode::Mono,
            0.0,
        ),
    ] {
        let (cam, panel) = sim(format, color, 48);
        assert_eq!(cam.info().pixel_format, format.name());
        cam.configure(&CameraSettings::default()).await.unwrap();
        cam.start().await.unwrap();
        let levels = one_led(3, 65535);
        let f = shot(&cam, &panel, &levels).await.unwrap();
        let truth = cam.server().sim().capture_with_levels(&levels).image;
        let want = match color {
            ColorMode::Mono => luma(&truth),
            ColorMode::Rgb => truth.clone(),
        };
        if tolerance > 0.0 {
            let d = max_diff(&f.image, &want);
            assert!(d <= tolerance, "{}: off by {d}", format.name());
        } else {
            // Demosaiced: exact where the image is smooth, close on average.
            let d = mean_diff(&f.image, &want);
            assert!(d < 0.02, "{}: mean difference {d}", format.name());
            let inner = s![20..28, 20..28, ..];
            let di = mean_diff(
                &f.image.slice(inner).to_owned(),
                &want.slice(inner).to_owned(),
            );
            assert!(
                di < 0.01,
                "{}: centre off by {di} on average",
                format.name()
            );
        }
        if color == ColorMode::Rgb {
            // The red sphere stays red: R above B in the middle.
            assert!(
                f.image[[24, 24, 0]] > 1.5 * f.image[[24, 24, 2]],
                "{}",
                format.name()
            );
        }
        cam.stop().await.unwrap();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn exposure_gain_and_region_reach_the_camera() {
    let _g = one_at_a_time().await;
    let (cam, panel) = sim(PixelFormat::Mono16, ColorMode::Mono, 64);
    let levels = one_led(7, 65535);
    let mut settings = CameraSettings {
        exposure_us: 4_000,
        ..CameraSettings::default()
    };
    let take = async |s: &CameraSettings| {
        cam.configure(s).await.unwrap();
        cam.start().await.unwrap();
        let f = shot(&cam, &panel, &levels).await.unwrap();
        cam.stop().await.unwrap();
        f.image
    };
    let base = take(&settings).await;
    settings.exposure_us = 8_000;
    let double = take(&settings).await;
    settings.exposure_us = 4_000;
    settings.gain_db = 6.0;
    let gained = take(&settings).await;
    let p = [32, 32, 0];
    assert!(base[p] > 0.02 && base[p] < 0.4, "{}", base[p]);
    assert!(
        (double[p] / base[p] - 2.0).abs() < 0.01,
        "exposure: {} {}",
        double[p],
        base[p]
    );
    let g = 10f32.powf(0.3);
    assert!(
        (gained[p] / base[p] - g).abs() < 0.01,
        "gain: {} {}",
        gained[p],
        base[p]
    );
    // A region of interest: the same pixels, offset.
    settings.gain_db = 0.0;
    settings.roi = Some(Roi {
        x: 8,
        y: 4,
        width: 32,
        height: 16,
    });
    let roi = take(&settings).await;
    assert_eq!(roi.dim(), (16, 32, 3));
    let d = max_diff(&roi, &base.slice(s![4..20, 8..40, ..]).to_owned());
    assert!(d <= 1.0 / 65535.0, "region off by {d}");
    // Settings the camera cannot take are refused, naming what is wrong.
    for (bad, what) in [
        (
            CameraSettings {
                exposure_us: 5,
                ..CameraSettings::default()
            },
            "exposure",
        ),
        (
            CameraSettings {
                gain_db: 40.0,
                ..CameraSettings::default()
            },
            "gain",
        ),
        (
            CameraSettings {
                roi: Some(Roi {
                    x: 40,
                    y: 0,
                    width: 32,
                    height: 8,
                }),
                ..CameraSettings::default()
            },
            "does not fit",
        ),
    ] {
        match cam.configure(&bad).await {
            Err(CameraError::Config(m)) => assert!(m.contains(what), "{m}"),
            other => panic!("{what}: {other:?}"),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_trigger_times_out_and_damaged_frames_are_never_passed_on() {
    let _g = one_at_a_time().await;
    let (cam, panel) = sim(PixelFormat::Mono16, ColorMode::Mono, 64);
    cam.configure(&CameraSettings::default()).await.unwrap();
    cam.start().await.unwrap();
    match cam.next_frame(Duration::from_millis(300)).await {
        Err(CameraError::Timeout(t)) => assert_eq!(t, Duration::from_millis(300)),
        other => panic!("{other:?}"),
    }
    // Lose packets on the wire: a fifth of them.
    cam.server().set_lost_packet_ratio(0.2);
    let levels = one_led(2, 65535);
    // The exposure the camera renders with (CameraSettings' default, 20 ms).
    cam.server().sim().set_exposure(0.02);
    let want = luma(&cam.server().sim().capture_with_levels(&levels).image);
    let (mut good, mut damaged, mut lost, mut silent) = (0, 0, 0, 0);
    // Until both kinds have been seen a few times (random losses; at most 150 frames).
    for _ in 0..150 {
        if good >= 3 && damaged + lost + silent >= 3 {
            break;
        }
        match shot(&cam, &panel, &levels).await {
            Ok(f) => {
                good += 1;
                let d = max_diff(&f.image, &want);
                assert!(
                    d <= 1.0 / 65535.0,
                    "a damaged frame was passed on: off by {d}"
                );
            }
            Err(CameraError::Incomplete(_)) => damaged += 1,
            Err(CameraError::Dropped { .. }) => {
                lost += 1;
                // The frame after the gap comes next.
                let f = cam.next_frame(SECOND).await.unwrap();
                assert!(max_diff(&f.image, &want) <= 1.0 / 65535.0);
            }
            Err(CameraError::Timeout(_)) => silent += 1,
            Err(e) => panic!("{e}"),
        }
    }
    cam.server().set_lost_packet_ratio(0.0);
    eprintln!("good {good}, damaged {damaged}, lost {lost}, no frame {silent}");
    let stats = cam.stats().await.unwrap();
    assert!(
        damaged + lost + silent > 0 && stats.incomplete + stats.lost > 0,
        "{stats:?}"
    );
    assert!(good > 0);
    // Clean again: frames come through whole.
    cam.stop().await.unwrap();
    cam.start().await.unwrap();
    let f = shot(&cam, &panel, &levels).await.unwrap();
    assert!(max_diff(&f.image, &want) <= 1.0 / 65535.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_camera_that_goes_away_is_reported_and_reconnected_when_it_is_back() {
    let _g = one_at_a_time().await;
    let panel = Arc::new(FixedPanel::new(16));
    let opts = options(PixelFormat::Mono16, ColorMode::Mono, 32);
    let server = FakeServer::start(&world(), Rig::rig16(), panel.clone(), &opts).unwrap();
    let cam = tokio::task::spawn_blocking(|| {
        AravisCamera::open(
            Some("127.0.0.1"),
            AravisOptions {
                pixel_format: Some(PixelFormat::Mono16),
                color: ColorMode::Mono,
                loopback: Some(true),
                trigger_source: "Software".into(),
                reconnect_timeout: 2 * SECOND,
                ..AravisOptions::default()
            },
        )
    })
    .await
    .unwrap()
    .unwrap();
    let settings = CameraSettings {
        exposure_us: 5_000,
        ..CameraSettings::default()
    };
    cam.configure(&settings).await.unwrap();
    cam.start().await.unwrap();
    let levels = one_led(9, 65535);
    panel.set(&levels);
    cam.software_trigger().await.unwrap();
    let before = cam.next_frame(2 * SECOND).await.unwrap();
    // Unplugged.
    drop(server);
    let mut gone = None;
    for _ in 0..5 {
        match cam.software_trigger().await {
            Ok(()) => {}
            Err(e) => {
                gone = Some(e);
                break;
            }
        }
        if let Err(e) = cam.next_frame(Duration::from_millis(500)).await
            && !matches!(e, CameraError::Timeout(_))
        {
            gone = Some(e);
            break;
        }
    }
    assert!(
        matches!(gone, Some(CameraError::Disconnected(_))),
        "{gone:?}"
    );
    // While it is away, calls fail after the reconnect timeout.
    assert!(matches!(
        cam.software_trigger().await,
        Err(CameraError::Disconnected(_))
    ));
    // Plugged back in: the next call reconnects, restores the settings and the stream.
    let server = FakeServer::start(&world(), Rig::rig16(), panel.clone(), &opts).unwrap();
    cam.software_trigger().await.unwrap();
    let after = cam.next_frame(2 * SECOND).await.unwrap();
    assert!(max_diff(&before.image, &after.image) <= 1.0 / 65535.0);
    let stats = cam.stats().await.unwrap();
    assert_eq!(stats.reconnects, 1, "{stats:?}");
    cam.stop().await.unwrap();
    drop(cam);
    drop(server);
}
