//! `rigd reconstruct` (offline) and `rigd serve`'s solvers give the same normals on the same
//! folder: one model loader, one set of defaults (the card's image subset among them).

use std::path::Path;

use ndarray::Array3;
use rig_diligent::npy;
use rig_sim::lightset::LightSet;
use rig_sim::render::{RenderOptions, Sensor};
use rig_sim::render_cmd::{self, Camera, RenderJob};
use rig_sim::scenes::SceneFile;
use rig_solve::nearfield::Lighting;
use rig_solve::{LightSelection, SolverKind};
use rigd::capture::Reconstructor;
use rigd::cli::reconstruct::{Args, reconstruct};
use rigd::serve::solvers::SolverSet;

/// Renders `scene` under `lights` into `dir`.
pub(crate) fn render(dir: &Path, scene: &str, lights: &str, size: usize) {
    render_through(dir, scene, lights, size, Default::default());
}

/// Renders `scene` under `lights` into `dir` through `camera`.
fn render_through(dir: &Path, scene: &str, lights: &str, size: usize, camera: Camera) {
    let job = RenderJob {
        world: SceneFile::load(scene).unwrap().build().unwrap(),
        lights: LightSet::load(lights).unwrap(),
        size,
        sensor: Sensor::preset("mv12").unwrap(),
        exposure_s: 0.01,
        seed: 3,
        options: RenderOptions::default(),
        camera,
    };
    render_cmd::write(dir, &job, &render_cmd::render(&job)).unwrap();
}

/// `rigd reconstruct DIR --solver S [--subset N]`'s normal.npy.
fn offline(dir: &Path, out: &Path, solver: SolverKind, subset: Option<usize>) -> Array3<f32> {
    let report = reconstruct(&args(dir, out, solver, subset)).unwrap();
    npy::read_normals(&report.normal_npy).unwrap()
}

/// The arguments of `rigd reconstruct DIR --out OUT --solver S [--subset N]`.
pub(crate) fn args(dir: &Path, out: &Path, solver: SolverKind, subset: Option<usize>) -> Args {
    Args {
        dir: dir.to_path_buf(),
        solver,
        lights: LightSelection::All,
        model: None,
        out: Some(out.to_path_buf()),
        threads: None,
        tile: None,
        executor: rig_solve::CnnExecutor::Auto,
        subset,
        flips: false,
        lighting: Lighting::Auto,
        max_rounds: 8,
        depth_from: None,
        no_depth: false,
        inspect: false,
        defect_threshold: None,
        min_defect_height: None,
        min_defect_area: None,
        detrend_px: None,
        curvature_px: None,
        curvature_mm: None,
        rim_px: None,
        remote: None,
        remote_model: None,
        remote_version: None,
        remote_timeout: None,
        remote_token_file: None,
        remote_ca: None,
        remote_encoding: None,
        remote_fallback: rigd::infer::Fallback::None,
        rti: None,
        rti_basis: rig_solve::rti::Basis::Hsh3,
    }
}

pub(crate) fn max_diff(a: &Array3<f32>, b: &Array3<f32>) -> f32 {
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
            let b = set.reconstruct(&stack, Some(kind)).unwrap();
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

/// `rigd reconstruct --flips` and `rigd serve` with `cnn_flips` run the same averaged
/// network, and it is another answer than the plain one.
#[test]
fn flips_offline_and_in_the_daemon_agree() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sphere");
    render(&dir, "sphere", "dense96", 40);
    let mut a = args(&dir, &tmp.path().join("flips"), SolverKind::Cnn, None);
    a.flips = true;
    let flipped = npy::read_normals(&reconstruct(&a).unwrap().normal_npy).unwrap();
    let options = rig_solve::CnnOptions {
        flips: true,
        ..Default::default()
    };
    let set = SolverSet::load_with_remote(SolverKind::Cnn, None, None, &options).unwrap();
    let stack = rig_diligent::read_folder(&dir).unwrap();
    let daemon = set.reconstruct(&stack, None).unwrap();
    let d = max_diff(&flipped, &daemon.normals);
    assert!(d < 1e-6, "offline and daemon flips differ by {d}");
    let plain = offline(&dir, &tmp.path().join("plain"), SolverKind::Cnn, None);
    let d = max_diff(&plain, &flipped);
    assert!(d > 1e-3, "the flips change nothing ({d})");
}

#[test]
fn reconstruct_inspect_writes_the_inspection_files_and_finds_the_plate_defects() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("plate");
    render(&dir, "defect-plate", "rig16", 128);
    let out = tmp.path().join("out");
    let mut a = args(&dir, &out, SolverKind::Ls, None);
    a.inspect = true;
    a.defect_threshold = Some(6.0);
    a.curvature_mm = Some(0.6);
    a.rti = Some(tmp.path().join("rti"));
    let report = reconstruct(&a).unwrap();
    // The relightable image beside it, in Relight's web layout.
    let (rti, residual) = report.rti.clone().expect("an RTI");
    for name in [
        "info.json",
        "plane_0.jpg",
        "plane_8.jpg",
        "lights.lp",
        "index.html",
    ] {
        assert!(rti.join(name).is_file(), "no {name}");
    }
    assert!(
        residual < 0.05,
        "the fit's residual on its frames: {residual}"
    );
    let summary = report.inspection.expect("inspected");
    assert_eq!(summary.length_unit, "mm");
    assert_eq!(summary.options.threshold, 6.0);
    // 0.6 mm on the part, at about 0.31 mm per pixel (40 mm over 128 px at the plate).
    let want = 0.6 / summary.pixel_pitch;
    assert!(
        (f64::from(summary.curvature_sigma_px) - want).abs() < 1e-4,
        "{summary:?}"
    );
    assert!(
        (1.7..2.2).contains(&summary.curvature_sigma_px),
        "{summary:?}"
    );
    for (name, _) in rig_solve::inspect::files::FILES {
        assert!(out.join(name).is_file(), "no {name}");
    }
    let doc: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("defects.json")).unwrap()).unwrap();
    let defects = doc["defects"].as_array().unwrap();
    assert_eq!(defects.len(), summary.defect_count);
    // Eight carved defects; the deepest ones at least, all dents.
    assert!((6..=12).contains(&defects.len()), "{defects:?}");
    assert!(defects.iter().all(|d| d["kind"] == "dent"), "{defects:?}");
    let curvature = npy::read_channels(&out.join("curvature.npy")).unwrap();
    assert_eq!(curvature.dim(), (128, 128, 2));
}

/// A small object in a large frame: `rigd reconstruct` keeps only the object's window of each
/// frame, and its full-frame outputs equal the solvers' on the whole frame.
#[test]
fn a_small_object_in_a_large_frame_solves_in_its_window() {
    let tmp = tempfile::tempdir().unwrap();
    let set = SolverSet::load(SolverKind::Cnn, None).unwrap();
    let size = 256;
    let fov = SceneFile::load("lathe").unwrap().build().unwrap().fov_mm;
    // A wide lens: the part covers a small part of the frame.
    let camera = Camera::Pinhole {
        focal_px: Camera::focal_for(size, fov, 120.0) / 4.0,
    };
    let dir = tmp.path().join("small");
    render_through(&dir, "lathe", "rig16", size, camera);
    let whole = rig_diligent::read_folder(&dir).unwrap();
    let (part, window) =
        rig_diligent::read_folder_window(&dir, rigd::cli::reconstruct::WINDOW_MARGIN).unwrap();
    let (r, frame) = (window.region, size * size);
    assert!(
        r.height() * r.width() * 3 < frame,
        "the window {r:?} is not small in the frame"
    );
    assert_eq!(part.len(), whole.len());
    for kind in [SolverKind::Cnn, SolverKind::Ls] {
        let out = tmp.path().join(format!("small-{kind}"));
        let a = offline(&dir, &out, kind, None);
        assert_eq!(a.dim(), (size, size, 3));
        let b = set.reconstruct(&whole, Some(kind)).unwrap();
        let d = max_diff(&a, &b.normals);
        assert!(
            d < 1e-4,
            "{kind}: the window and the whole frame differ by {d}"
        );
        let mask = rig_diligent::png::read_mask(&out.join("mask.png")).unwrap();
        assert_eq!(mask, whole.mask);
        let depth = npy::read_map(&out.join("depth.npy")).unwrap();
        assert_eq!(depth.dim(), (size, size));
        assert!(
            depth
                .indexed_iter()
                .all(|(p, &z)| whole.mask[p] || z == 0.0)
        );
        assert!(
            depth
                .indexed_iter()
                .any(|(p, &z)| whole.mask[p] && z != 0.0)
        );
    }
}

#[test]
fn depth_from_starts_the_lighting_at_a_given_depth_in_the_frame() {
    // A small matte sphere in a large pinhole frame: the full-frame depth is cut to the
    // window like the frames are.
    let tmp = tempfile::tempdir().unwrap();
    let size = 192;
    let fov = SceneFile::load("lambertian-sphere")
        .unwrap()
        .build()
        .unwrap()
        .fov_mm;
    let camera = Camera::Pinhole {
        focal_px: Camera::focal_for(size, fov, 120.0) / 2.0,
    };
    let dir = tmp.path().join("sphere");
    render_through(&dir, "lambertian-sphere", "rig16", size, camera);
    let run = |depth_from: Option<&Path>, name: &str| {
        let mut a = args(&dir, &tmp.path().join(name), SolverKind::Ls, None);
        a.lighting = Lighting::Near;
        a.max_rounds = 1;
        a.depth_from = depth_from.map(Path::to_path_buf);
        reconstruct(&a)
    };
    let plane = run(None, "plane").unwrap().error.unwrap().mean_deg;
    let exact = run(Some(&dir.join("depth_gt.npy")), "exact")
        .unwrap()
        .error
        .unwrap()
        .mean_deg;
    assert!(
        exact < 1.0 && plane > 3.0 * exact,
        "plane {plane}, true depth {exact}"
    );
    // A depth of another size is refused, naming both sizes.
    let small = tmp.path().join("small.npy");
    npy::write_map(&small, &ndarray::Array2::from_elem((8, 8), 100.0f32)).unwrap();
    let e = format!("{:#}", run(Some(&small), "small").unwrap_err());
    assert!(e.contains("(8, 8)") && e.contains("(192, 192)"), "{e}");
}
