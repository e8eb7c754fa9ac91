//! Frame rate of the aravis backend against the in-process fake GigE camera on 127.0.0.1:
//! software-triggered round trips (trigger, wait for the frame) at several sizes and
//! formats.
//!
//! `cargo run -p rigd --features aravis --release --example aravis_loopback [frames]`

use std::sync::Arc;
use std::time::{Duration, Instant};

use rig_sim::leds::FixedPanel;
use rig_sim::render::{RenderOptions, Sensor};
use rig_sim::rig::Rig;
use rig_sim::scenes::SceneFile;
use rigd::hw::camera::aravis::fake::{SimOptions, open_sim};
use rigd::hw::camera::convert::{ColorMode, PixelFormat};
use rigd::hw::camera::{Camera, CameraSettings};

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let frames: usize = std::env::args().nth(1).map_or(Ok(100), |s| s.parse())?;
    let world = SceneFile::load("sphere")?.build()?;
    for (size, format, color) in [
        (128, PixelFormat::Mono16, ColorMode::Mono),
        (256, PixelFormat::Mono16, ColorMode::Mono),
        (512, PixelFormat::Mono16, ColorMode::Mono),
        (512, PixelFormat::Rgb8, ColorMode::Rgb),
        (
            512,
            PixelFormat::from_name("BayerRG8").expect("known"),
            ColorMode::Rgb,
        ),
    ] {
        let panel = Arc::new(FixedPanel::new(16));
        let mut levels = vec![0u16; 16];
        levels[3] = 65535;
        panel.set(&levels);
        let (w, p) = (world.clone(), panel.clone());
        let cam = tokio::task::spawn_blocking(move || {
            open_sim(
                &w,
                Rig::rig16(),
                p,
                SimOptions {
                    size,
                    sensor: Sensor::default(),
                    pixel_format: format,
                    color,
                    render: RenderOptions {
                        cast_shadows: false,
                        ..RenderOptions::default()
                    },
                    ..SimOptions::default()
                },
            )
        })
        .await??;
        cam.configure(&CameraSettings {
            exposure_us: 1_000,
            ..CameraSettings::default()
        })
        .await?;
        cam.start().await?;
        let t = Instant::now();
        let mut failed = Vec::new();
        for i in 0..frames {
            cam.software_trigger().await?;
            if let Err(e) = cam.next_frame(Duration::from_secs(5)).await {
                failed.push(format!("frame {i}: {e}"));
            }
        }
        let dt = t.elapsed();
        cam.stop().await?;
        let stats = cam.stats().await?;
        println!(
            "{size}x{size} {:<9} {frames} frames in {dt:.2?}: {:.1} frames/s, {:.1} MB/s on the wire ({} incomplete, {} lost) {failed:?}",
            format.name(),
            frames as f64 / dt.as_secs_f64(),
            (frames * format.row_bytes(size) * size) as f64 / dt.as_secs_f64() / 1e6,
            stats.incomplete,
            stats.lost
        );
    }
    Ok(())
}
