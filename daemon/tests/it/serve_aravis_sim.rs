//! `rigd serve --camera aravis-sim`: the daemon's own backends (simulated LED controller
//! behind its pty, aravis's fake GigE Vision camera on 127.0.0.1) take a capture over the
//! real protocol, and its normals are as good as the simulated camera's on the same scene.

#![cfg(feature = "aravis")]

use rig_diligent::ErrorStats;
use rig_solve::SolverKind;
use rigd::capture::FrameSink;
use rigd::config::{CameraSpec, Config};
use rigd::record::CaptureRequest;
use rigd::serve::backends;
use rigd::store::CaptureId;

/// One capture through the backends `camera` names, solved by least squares: (driver,
/// mean angular error against the scene's truth, frames).
async fn capture(camera: CameraSpec) -> (String, f64, usize) {
    let data = tempfile::tempdir().unwrap();
    let mut cfg = Config::defaults(&|_| None);
    cfg.data = data.path().into();
    cfg.camera = camera;
    cfg.solver = SolverKind::Ls;
    let b = backends(&cfg).await.unwrap();
    let driver = b.rig.describe().camera.driver;
    let c = b
        .sequencer
        .capture(
            &CaptureRequest::default(),
            FrameSink::discard(CaptureId::parse("t1").unwrap()),
        )
        .await
        .unwrap();
    let r = b.reconstructor.reconstruct(&c.stack, None).unwrap();
    assert_eq!(r.versions["solver"], "ls");
    let gt = c.ground_truth.as_ref().unwrap();
    let e = ErrorStats::compare(&r.normals, gt, &c.stack.mask).unwrap();
    b.close().await;
    (driver, e.mean_deg, c.stack.len())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serve_over_gige_vision_matches_the_simulated_camera() {
    let _g = crate::one_at_a_time().await;
    let (sim_driver, sim_err, n) = capture(CameraSpec::Sim).await;
    let (gige_driver, gige_err, m) = capture(CameraSpec::AravisSim).await;
    println!("least squares: sim camera {sim_err:.3} deg, aravis-sim {gige_err:.3} deg");
    assert_eq!(
        (sim_driver.as_str(), gige_driver.as_str()),
        ("sim", "aravis-sim")
    );
    assert_eq!((n, m), (16, 16));
    // Least squares on the default metal part is poor (see README), but mislabelled frames
    // would be far worse.
    assert!(sim_err < 40.0, "{sim_err}");
    assert!((gige_err - sim_err).abs() < 0.5, "{gige_err} vs {sim_err}");
}
