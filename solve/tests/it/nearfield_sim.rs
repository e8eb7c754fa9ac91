//! Near-field photometric stereo on rig-sim renders under rig16's near LEDs: least squares
//! with the rig model against least squares with directions quoted at one point, and the
//! integrated depth against the renderer's `depth_gt`.

use rig_diligent::{ErrorStats, Stack};
use rig_sim::render_cmd::RenderOutput;
use rig_sim::scenes::SceneFile;
use rig_solve::nearfield::{self, Lighting, Options};
use rig_solve::{Classical, Solver};

fn render(scene: &str, size: usize) -> RenderOutput {
    crate::support::render_rig16(&SceneFile::load(scene).unwrap(), size)
}

/// Through a pinhole, the rig 110 mm above the table (where every built-in part fits).
fn render_pinhole(scene: &str, size: usize) -> RenderOutput {
    crate::support::render_rig16_pinhole(&SceneFile::load(scene).unwrap(), size, 110.0)
}

fn error(out: &RenderOutput, stack: &Stack, n: &rig_diligent::NormalMap) -> f64 {
    ErrorStats::compare(n, &out.normals, &stack.mask)
        .unwrap()
        .mean_deg
}

fn lighting(l: Lighting) -> Options {
    Options {
        lighting: l,
        ..Options::default()
    }
}

/// Mean angular error with distant and near lighting, the near run's depth RMS error (mm)
/// and the true depth's extent (mm).
fn compare(scene: &str, solver: &dyn Solver) -> (f64, f64, f64, f64) {
    compare_on(&render(scene, 96), scene, solver)
}

fn compare_on(out: &RenderOutput, scene: &str, solver: &dyn Solver) -> (f64, f64, f64, f64) {
    let stack = &out.stack;
    assert!(stack.rig.is_some(), "a rig16 render carries its rig model");
    let far = nearfield::reconstruct(solver, stack, &lighting(Lighting::Distant)).unwrap();
    let near = nearfield::reconstruct(solver, stack, &lighting(Lighting::Near)).unwrap();
    let truth = out.depth_along_axis();
    let depth = near.depth.as_ref().unwrap();
    let rms = rig_diligent::metrics::rms_over_mask(depth, &truth, &stack.mask);
    let vals: Vec<f32> = truth
        .iter()
        .zip(&stack.mask)
        .filter(|(_, m)| **m)
        .map(|(d, _)| *d)
        .collect();
    let extent = f64::from(
        vals.iter().copied().fold(f32::MIN, f32::max)
            - vals.iter().copied().fold(f32::MAX, f32::min),
    );
    let (ef, en) = (
        error(out, stack, &far.normals),
        error(out, stack, &near.normals),
    );
    eprintln!(
        "{scene} {}: distant {ef:.2} deg, near {en:.2} deg in {} rounds {:?}, depth rms {rms:.3} mm \
         of {extent:.2} mm",
        solver.kind(),
        near.report.rounds.len(),
        near.report
            .rounds
            .iter()
            .map(|r| (r.change_deg, r.mean_depth_mm))
            .collect::<Vec<_>>(),
    );
    (ef, en, rms, extent)
}

#[test]
fn robust_least_squares_on_a_matte_sphere_under_near_leds() {
    // Measured (96 px, mv12, seed 7): distant 25.9 deg, near 1.69 deg, depth rms 0.36 mm
    // of 23 mm.
    let (far, near, rms, extent) = compare("lambertian-sphere", &Classical::robust());
    assert!(far > 10.0, "distant lights should cost the fit: {far}");
    assert!(near < 2.5, "near-field robust least squares: {near} deg");
    assert!(rms < 0.03 * extent, "depth rms {rms} mm of {extent} mm");
}

#[test]
fn the_near_field_model_helps_on_glossy_and_flat_parts() {
    // Measured (96 px, mv12, seed 7): sphere robust 30.0 -> 7.2; steel-plate ls
    // 38.7 -> 29.7; relief ls 12.8 -> 3.7.
    let (far, near, _, _) = compare("sphere", &Classical::robust());
    assert!(
        near < 10.0 && near < 0.5 * far,
        "sphere robust: near {near}, distant {far}"
    );
    let (far, near, _, _) = compare("steel-plate", &Classical::least_squares());
    assert!(near < far, "steel-plate ls: near {near}, distant {far}");
    let (far, near, _, _) = compare("relief", &Classical::least_squares());
    assert!(near < 0.7 * far, "relief ls: near {near}, distant {far}");
}

#[test]
fn near_field_perspective_solves_on_pinhole_renders() {
    // Measured (96 px, mv12, seed 7, pinhole, rig 110 mm up): lambertian-sphere robust
    // distant 13.58 -> near 0.27 deg, depth rms 0.69 mm of 16.4 mm; least squares bowl
    // 9.11 -> 4.26, blobby 8.10 -> 4.18, relief 11.80 -> 2.65.
    let sphere = render_pinhole("lambertian-sphere", 96);
    assert!(matches!(
        sphere.stack.rig.as_ref().unwrap().camera,
        rig_diligent::rig_model::CameraModel::Pinhole { .. }
    ));
    let (far, near, rms, extent) = compare_on(&sphere, "lambertian-sphere", &Classical::robust());
    assert!(far > 5.0, "distant lights should cost the fit: {far}");
    assert!(
        near < 1.0,
        "pinhole near-field robust least squares: {near} deg"
    );
    assert!(rms < 0.06 * extent, "depth rms {rms} mm of {extent} mm");
    for scene in ["bowl", "blobby", "relief"] {
        let (far, near, _, _) = compare_on(
            &render_pinhole(scene, 96),
            scene,
            &Classical::least_squares(),
        );
        assert!(near < 0.75 * far, "{scene} ls: near {near}, distant {far}");
    }
}

#[test]
fn near_field_least_squares_leaves_out_attached_shadows() {
    // Measured (96 px, mv12, seed 7): least squares near on lambertian-sphere 0.31 deg
    // through the pinhole (2.58 while it kept attached shadows), 0.27 orthographic (17.16);
    // the bound is 1.5. Metal has no attached shadows to find: steel-plate ls near
    // stays 29.7 orthographic, below its distant 38.7.
    let (far, near, rms, extent) = compare_on(
        &render_pinhole("lambertian-sphere", 96),
        "lambertian-sphere",
        &Classical::least_squares(),
    );
    assert!(far > 5.0, "distant lights should cost the fit: {far}");
    assert!(near < 1.5, "pinhole near-field least squares: {near} deg");
    assert!(rms < 0.06 * extent, "depth rms {rms} mm of {extent} mm");
    let (_, near, rms, extent) = compare("lambertian-sphere", &Classical::least_squares());
    assert!(
        near < 1.5,
        "orthographic near-field least squares: {near} deg"
    );
    assert!(rms < 0.03 * extent, "depth rms {rms} mm of {extent} mm");
}

#[test]
fn the_alternation_converges_and_reports_its_rounds() {
    let out = render("lambertian-sphere", 64);
    let near = nearfield::reconstruct(
        &Classical::least_squares(),
        &out.stack,
        &lighting(Lighting::Near),
    )
    .unwrap();
    let r = &near.report;
    assert_eq!(r.lighting, "near");
    assert!(r.converged, "{r:?}");
    assert!(r.rounds.len() >= 2, "{r:?}");
    // The changes shrink toward the tolerance.
    let last = r.rounds.last().unwrap().change_deg;
    assert!(last < Options::default().tolerance_deg, "{r:?}");
    assert!(r.rounds[1].change_deg > last, "{r:?}");
}

#[test]
fn near_lighting_without_a_rig_model_is_an_error() {
    let mut out = render("lambertian-sphere", 32);
    out.stack.rig = None;
    let e = nearfield::reconstruct(
        &Classical::least_squares(),
        &out.stack,
        &lighting(Lighting::Near),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("rig model"), "{e}");
    // Auto falls back to the light files.
    let auto = nearfield::reconstruct(&Classical::least_squares(), &out.stack, &Options::default())
        .unwrap();
    assert_eq!(auto.report.lighting, "distant");
}

#[test]
fn a_cancelled_reconstruction_stops_between_rounds() {
    let out = render("lambertian-sphere", 32);
    let asked = std::cell::Cell::new(0);
    // Nobody waits any more once the first round has run.
    let cancelled = || {
        asked.set(asked.get() + 1);
        asked.get() > 1
    };
    let e = nearfield::reconstruct_cancellable(
        &Classical::least_squares(),
        &out.stack,
        &lighting(Lighting::Near),
        &cancelled,
    )
    .unwrap_err();
    assert!(matches!(e, rig_solve::SolveError::Cancelled), "{e}");
    assert_eq!(
        asked.get(),
        2,
        "asked before the first and the second round"
    );
    // Not cancelled: the same call runs to the end (several rounds).
    let done = nearfield::reconstruct_cancellable(
        &Classical::least_squares(),
        &out.stack,
        &lighting(Lighting::Near),
        &|| false,
    )
    .unwrap();
    assert!(done.report.rounds.len() >= 2);
}

#[test]
fn a_start_depth_lights_every_pixel_from_there() {
    // Measured (96 px pinhole, mv12): least squares in one round from the true depth 0.2-0.4
    // deg on the matte sphere, where one round from the working-distance plane is ~11 deg.
    let out = render_pinhole("lambertian-sphere", 96);
    let stack = &out.stack;
    let truth = out.depth_along_axis();
    let one_round = Options {
        lighting: Lighting::Near,
        max_iterations: 1,
        ..Options::default()
    };
    let ls = Classical::least_squares();
    let at = |start: Option<&ndarray::Array2<f32>>| {
        nearfield::reconstruct_from(&ls, stack, &one_round, start, &|| false).unwrap()
    };
    let (plane, exact) = (at(None), at(Some(&truth)));
    let (ep, ee) = (
        error(&out, stack, &plane.normals),
        error(&out, stack, &exact.normals),
    );
    eprintln!("one round from the plane {ep:.2} deg, from the true depth {ee:.2} deg");
    assert!(ee < 0.6 && ep > 5.0 * ee, "plane {ep}, true depth {ee}");
    // A start depth must fit the stack and be positive on the mask.
    let wrong = ndarray::Array2::<f32>::from_elem((3, 3), 100.0);
    let holes = truth.mapv(|_| 0.0f32);
    for bad in [&wrong, &holes] {
        let e = nearfield::reconstruct_from(&ls, stack, &one_round, Some(bad), &|| false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("start depth"), "{e}");
    }
    // Under distant lights a start depth would change nothing: refused, not ignored.
    let distant = Options {
        lighting: Lighting::Distant,
        ..one_round
    };
    let e = nearfield::reconstruct_from(&ls, stack, &distant, Some(&truth), &|| false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("near lighting"), "{e}");
}

#[test]
fn a_dark_stack_has_no_residual_and_its_report_reads_back() {
    // Every frame black (an exposure far too short): no pixel can be fitted, so a round
    // has no residual. It was an infinity, which JSON writes as null and a number field
    // then refuses: the capture's record could not be read back.
    let mut stack = render("lambertian-sphere", 32).stack;
    for f in &mut stack.frames {
        f.fill(0.0);
    }
    let r = nearfield::reconstruct(
        &Classical::least_squares(),
        &stack,
        &lighting(Lighting::Near),
    )
    .unwrap();
    assert!(!r.report.rounds.is_empty());
    assert!(
        r.report.rounds.iter().all(|r| r.residual.is_none()),
        "{:?}",
        r.report
    );
    let json = serde_json::to_string(&r.report).unwrap();
    let back: nearfield::Report = serde_json::from_str(&json).unwrap();
    assert_eq!(back, r.report);
}
