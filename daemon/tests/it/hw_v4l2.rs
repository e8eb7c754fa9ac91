//! The V4L2 backend on a real device, for machines that have one (no V4L2 device exists in
//! CI's container). With the kernel's virtual camera:
//!
//! ```sh
//! sudo modprobe vivid n_devs=1 node_types=0x1
//! RIGD_V4L2_DEVICE=/dev/video0 cargo test -p rigd --features v4l2 --test hw_v4l2 -- --ignored
//! ```
#![cfg(feature = "v4l2")]

use std::path::PathBuf;
use std::time::Duration;

use rigd::hw::camera::uvc::UvcOptions;
use rigd::hw::camera::v4l2::V4l2Camera;
use rigd::hw::camera::{Camera, CameraError, CameraSettings, TriggerMode};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs a V4L2 device: set RIGD_V4L2_DEVICE (see the file's doc)"]
async fn frames_after_a_trigger_come_from_the_device() {
    let path = PathBuf::from(std::env::var("RIGD_V4L2_DEVICE").expect("RIGD_V4L2_DEVICE"));
    let cam = V4l2Camera::open(Some(&path), UvcOptions::default()).unwrap();
    let info = cam.info();
    eprintln!("{info:?}");
    assert!(!info.hardware_trigger);
    let hw = CameraSettings {
        trigger: TriggerMode::Hardware,
        ..CameraSettings::default()
    };
    assert!(matches!(
        cam.configure(&hw).await,
        Err(CameraError::Config(_))
    ));
    match cam.configure(&CameraSettings::default()).await {
        Ok(()) => {}
        // vivid's webcam input has no manual exposure: say so rather than fail.
        Err(CameraError::Config(m)) if m.contains("manual exposure") => {
            eprintln!("skipped: {m}");
            return;
        }
        Err(e) => panic!("{e}"),
    }
    cam.start().await.unwrap();
    for _ in 0..3 {
        cam.software_trigger().await.unwrap();
        let f = cam.next_frame(Duration::from_secs(3)).await.unwrap();
        assert_eq!(
            f.image.dim(),
            (info.height as usize, info.width as usize, 3)
        );
        assert!(f.image.iter().all(|v| (0.0..=1.0).contains(v)));
    }
    cam.stop().await.unwrap();
}
