//! `rigd reconstruct` (offline) and `rigd serve`'s solvers give the same normals on the same
//! folder: one model loader, one set of defaults (the card's image subset among them).

use std::path::Path;

use ndarray::Array3;
use rig_diligent::npy;
use rig_sim::lightset::LightSet;
use rig_sim::render::{RenderOptions, Sensor};
use rig_sim::render_cmd::{self, RenderJob};
use rig_sim::scenes::SceneFile;
use rig_solve::nearfield::Lighting;
use rig_solve::{LightSelection, SolverKind};
use rigd::capture::Reconstructor;
use rigd::cli::reconstruct::{Args, reconstruct};
use rigd::serve::solvers::SolverSet;

/// Renders `scene` under `lights` into `dir`.
fn render(dir: &Path, scene: &str, lights: &str, size: usize) {
    let job = RenderJob {
        world: SceneFile::load(scene).unwrap().build().unwrap(),
        lights: LightSet::load(lights).unwrap(),
        size,
        sensor: Sensor::preset("mv12").unwrap(),
        exposure_s: 0.01,
        seed: 3,
        options: RenderOptions::default(),
    };
    render_cmd::write(dir, &job, &render_cmd::render(&job)).unwrap();
}

/// `rigd reconstruct DIR --solver S [--subset N]`'s normal.npy.
fn offline(dir: &Path, out: &Path, solver: SolverKind, subset: Option<usize>) -> Array3<f32> {
    let args = Args {
        dir: dir.to_path_buf(),
        solver,
        lights: LightSelection::All,
        model: None,
        out: Some(out.to_path_buf()),
        threads: None,
        tile: None,
        subset,
        lighting: Lighting::Auto,
        max_rounds: 8,
        no_depth: false,
    };
    let report = reconstruct(&args).unwrap();
    npy::read_normals(&report.normal_npy).unwrap()
}

fn max_diff(a: &Array3<f32>, b: &Array3<f32>) -> f32 {
    assert_eq!(a.dim(), b.dim());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn offline_and_daemon_give_the_same_normals() {
    let tmp = tempfile::tempdir().unwrap();
    let set = SolverSet::load(SolverKind::Cnn, None).unwrap();
    // 96 distant lights (more than the shipped model was trained on: subsets apply), and the
    // rig's 16 near LEDs (near-field rounds, depth).
    for (scene, lights) in [("sphere", "dense96"), ("lathe", "rig16")] {
        let dir = tmp.path().join(format!("{scene}-{lights}"));
        render(&dir, scene, lights, 48);
        let stack = rig_diligent::read_folder(&dir).unwrap();
        for kind in [SolverKind::Cnn, SolverKind::Robust] {
            let out = tmp.path().join(format!("{scene}-{lights}-{kind}"));
            let a = offline(&dir, &out, kind, None);
            let b = set.reconstruct(&stack, Some(&kind.to_string())).unwrap();
            let d = max_diff(&a, &b.normals);
            assert!(
                d < 1e-6,
                "{scene} under {lights}, {kind}: offline and daemon differ by {d}"
            );
        }
    }
    // The test can fail: one pass over all 96 images is another answer.
    let dir = tmp.path().join("sphere-dense96");
    let one_pass = offline(&dir, &tmp.path().join("one-pass"), SolverKind::Cnn, Some(0));
    let stack = rig_diligent::read_folder(&dir).unwrap();
    let daemon = set.reconstruct(&stack, None).unwrap();
    let d = max_diff(&one_pass, &daemon.normals);
    assert!(d > 1e-3, "one pass and subsets agree to {d}");
}
