//! `SimCam`: the camera trait over rig-sim's simulated camera: software triggers read the
//! panel, hardware pulses carry their levels, regions of interest crop frames and ground
//! truth alike, and what it cannot do is refused.

use std::sync::Arc;
use std::time::Duration;

use ndarray::s;
use rig_sim::camera::{CameraConfig, SimCamera};
use rig_sim::leds::FixedPanel;
use rig_sim::render::Sensor;
use rig_sim::rig::Rig;
use rig_sim::scenes::SceneFile;
use rigd::hw::camera::sim::SimCam;
use rigd::hw::camera::{Camera, CameraError, CameraSettings, Roi, TriggerMode};

fn cam() -> (Arc<SimCam>, Arc<FixedPanel>) {
    let panel = Arc::new(FixedPanel::new(16));
    let world = SceneFile::load("sphere").unwrap().build().unwrap();
    let sim = SimCamera::new(
        &world,
        Rig::rig16(),
        panel.clone(),
        CameraConfig {
            size: 32,
            sensor: Sensor::ideal(),
            ..CameraConfig::default()
        },
    );
    (SimCam::new(Arc::new(sim), panel.clone()), panel)
}

fn led(i: usize) -> Vec<u16> {
    let mut l = vec![0u16; 16];
    l[i] = 65535;
    l
}

#[tokio::test]
async fn software_and_hardware_triggers_give_the_right_frames() {
    let (cam, panel) = cam();
    assert!(cam.software_trigger().await.is_err(), "before start");
    cam.configure(&CameraSettings::default()).await.unwrap();
    cam.start().await.unwrap();
    panel.set(&led(4));
    cam.software_trigger().await.unwrap();
    panel.set(&led(9));
    let f = cam.next_frame(Duration::from_secs(5)).await.unwrap();
    // Lit as at the trigger, not as when the frame is fetched.
    let want = cam.sim().capture_with_levels(&led(4)).image;
    assert!((&f.image - &want).iter().all(|d| d.abs() < 1e-6));
    assert!(matches!(
        cam.next_frame(Duration::from_millis(50)).await,
        Err(CameraError::Timeout(_))
    ));
    // Hardware: pulses queue frames in order; software triggers are refused.
    cam.stop().await.unwrap();
    let hw = CameraSettings {
        trigger: TriggerMode::Hardware,
        ..CameraSettings::default()
    };
    cam.configure(&hw).await.unwrap();
    cam.start().await.unwrap();
    assert!(cam.software_trigger().await.is_err());
    cam.pulse(&led(1));
    cam.pulse(&led(2));
    let a = cam.next_frame(Duration::from_secs(5)).await.unwrap();
    let b = cam.next_frame(Duration::from_secs(5)).await.unwrap();
    assert_eq!(b.frame_id, a.frame_id + 1);
    let want = cam.sim().capture_with_levels(&led(2)).image;
    assert!((&b.image - &want).iter().all(|d| d.abs() < 1e-6));
    cam.stop().await.unwrap();
    cam.pulse(&led(3));
    cam.start().await.unwrap();
    assert!(
        cam.next_frame(Duration::from_millis(50)).await.is_err(),
        "pulses while stopped are not frames"
    );
}

#[tokio::test]
async fn regions_crop_frames_and_ground_truth_and_bad_settings_are_refused() {
    let (cam, panel) = cam();
    let roi = Roi {
        x: 4,
        y: 8,
        width: 16,
        height: 12,
    };
    cam.configure(&CameraSettings {
        roi: Some(roi),
        ..CameraSettings::default()
    })
    .await
    .unwrap();
    cam.start().await.unwrap();
    panel.set(&led(0));
    cam.software_trigger().await.unwrap();
    let f = cam.next_frame(Duration::from_secs(5)).await.unwrap();
    assert_eq!(f.image.dim(), (12, 16, 3));
    let full = cam.sim().capture_with_levels(&led(0)).image;
    assert!(
        (&f.image - &full.slice(s![8..20, 4..20, ..]))
            .iter()
            .all(|d| d.abs() < 1e-6)
    );
    let gt = cam.ground_truth();
    assert_eq!((gt.normals.dim(), gt.mask.dim()), ((12, 16, 3), (12, 16)));
    cam.stop().await.unwrap();
    for bad in [
        CameraSettings {
            gain_db: 3.0,
            ..CameraSettings::default()
        },
        CameraSettings {
            exposure_us: 0,
            ..CameraSettings::default()
        },
        CameraSettings {
            roi: Some(Roi {
                x: 20,
                y: 0,
                width: 16,
                height: 4,
            }),
            ..CameraSettings::default()
        },
    ] {
        assert!(
            matches!(cam.configure(&bad).await, Err(CameraError::Config(_))),
            "{bad:?}"
        );
    }
}

#[tokio::test]
async fn lost_frames_leave_a_gap_and_a_hung_camera_times_out() {
    let (cam, panel) = cam();
    cam.configure(&CameraSettings::default()).await.unwrap();
    cam.start().await.unwrap();
    cam.lose_frames(1);
    for i in [2, 3] {
        panel.set(&led(i));
        cam.software_trigger().await.unwrap();
    }
    // The first frame never comes; the second does, with the id after the lost one.
    let f = cam.next_frame(Duration::from_secs(5)).await.unwrap();
    assert_eq!(f.frame_id, 1);
    let want = cam.sim().capture_with_levels(&led(3)).image;
    assert!((&f.image - &want).iter().all(|d| d.abs() < 1e-6));
    // Hung: triggers are taken, frames never come, until the hang is over.
    cam.hang(Duration::from_millis(1500));
    cam.software_trigger().await.unwrap();
    assert!(matches!(
        cam.next_frame(Duration::from_millis(100)).await,
        Err(CameraError::Timeout(_))
    ));
    tokio::time::sleep(Duration::from_millis(1500)).await;
    cam.software_trigger().await.unwrap();
    assert_eq!(
        cam.next_frame(Duration::from_secs(5))
            .await
            .unwrap()
            .frame_id,
        3
    );
}
