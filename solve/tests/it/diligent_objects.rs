//! The ten DiLiGenT objects (the benchmark's standard crops, `rig_diligent::testdata`): each
//! solver's mean angular error per object, with 96 and with 16 spread lights, held to bounds
//! a little above what was measured, so that a regression on any one object fails. The same
//! figures are `bench/diligent.sh`'s table (`bench/README.md`).

use rig_diligent::ErrorStats;
use rig_diligent::folder::read_ground_truth;
use rig_solve::{self as solve, Classical, Cnn, CnnOptions, LightSelection, Solver};

/// The objects in the benchmark's order.
const OBJECTS: [&str; 10] = [
    "ball", "cat", "pot1", "bear", "pot2", "buddha", "goblet", "reading", "cow", "harvest",
];

/// How far above the measured figure an object's bound sits (degrees).
const SLACK: f64 = 0.1;

/// Mean angular error per object, or `None` (the test is skipped) when the data is absent.
fn errors(solver: &dyn Solver, lights: &LightSelection) -> Option<[f64; 10]> {
    let root = rig_diligent::testdata::find("diligent-crop")?;
    Some(OBJECTS.map(|o| {
        let dir = root.join(format!("{o}PNG"));
        let stack = rig_diligent::read_folder(&dir).unwrap();
        let gt = read_ground_truth(&dir).unwrap().expect("Normal_gt.npy");
        let n = solve::reconstruct(solver, &stack, lights).unwrap();
        ErrorStats::compare(&n, &gt, &stack.mask).unwrap().mean_deg
    }))
}

/// Checks every object against `measured + SLACK` and returns the average (`None`: skipped).
fn check(
    name: &str,
    solver: &dyn Solver,
    lights: &LightSelection,
    measured: [f64; 10],
) -> Option<f64> {
    let got = errors(solver, lights)?;
    let shown: Vec<String> = got.iter().map(|e| format!("{e:.2}")).collect();
    eprintln!("{name} ({lights} lights): {}", shown.join(" "));
    let over: Vec<String> = OBJECTS
        .iter()
        .zip(got.iter().zip(measured))
        .filter(|(_, (g, m))| **g > m + SLACK)
        .map(|(o, (g, m))| format!("{o} {g:.3} (measured {m})"))
        .collect();
    assert!(
        over.is_empty(),
        "{name}, {lights} lights, regressed on: {over:?}"
    );
    Some(got.iter().sum::<f64>() / 10.0)
}

fn cnn() -> Cnn {
    Cnn::embedded(CnnOptions::default())
        .expect("this build embeds model/weights/mtpscnn.onnx")
        .unwrap()
}

// Measured 2026-12-18 (bench/diligent.sh, the same figures on this test's build); the
// network's on 2026-12-19: the shipped cpu32 model (step 4700, the end of its anneal) with
// its default subsets of 16 images.
const LS_96: [f64; 10] = [
    4.09, 8.76, 9.83, 8.53, 15.86, 14.90, 18.55, 19.86, 26.67, 31.57,
];
const ROBUST_96: [f64; 10] = [
    2.62, 7.08, 8.11, 5.88, 13.52, 10.02, 14.06, 15.27, 24.20, 29.43,
];
const CNN_96: [f64; 10] = [
    2.39, 7.50, 8.86, 7.51, 13.04, 12.95, 14.40, 12.19, 18.77, 19.85,
];
const LS_16: [f64; 10] = [
    4.37, 9.10, 10.24, 8.96, 16.22, 15.21, 18.70, 19.84, 26.63, 31.45,
];
const ROBUST_16: [f64; 10] = [
    2.89, 7.27, 8.67, 6.15, 14.91, 10.59, 15.08, 16.36, 25.99, 30.95,
];
const CNN_16: [f64; 10] = [
    2.94, 7.87, 9.47, 8.28, 13.30, 13.27, 14.21, 13.39, 18.32, 20.06,
];

/// Least squares and the robust fit per object, and the robust fit better on average.
fn classical(lights: LightSelection, ls_measured: [f64; 10], robust_measured: [f64; 10]) {
    let Some(ls) = check("ls", &Classical::least_squares(), &lights, ls_measured) else {
        return;
    };
    let rb = check("robust", &Classical::robust(), &lights, robust_measured).unwrap();
    assert!(rb < ls, "robust {rb} vs least squares {ls} on average");
}

#[test]
fn classical_solvers_with_96_lights() {
    classical(LightSelection::All, LS_96, ROBUST_96);
}

#[test]
fn classical_solvers_with_16_lights() {
    classical(LightSelection::Spread(16), LS_16, ROBUST_16);
}

/// Six passes per object: the slowest test of the workspace (about 8 minutes on two cores,
/// a third of CI's test time), so it runs on request. The 96-light path itself (subsets
/// averaged) is checked on every run on the ball (`cnn_accuracy`), and the ten objects at
/// 16 lights below; `bench/diligent.sh` prints these figures too.
#[test]
#[ignore = "8 minutes: cargo test -p rig-solve --test it -- --ignored"]
fn the_shipped_network_with_96_lights() {
    check("cnn", &cnn(), &LightSelection::All, CNN_96);
}

#[test]
fn the_shipped_network_with_16_lights() {
    check("cnn", &cnn(), &LightSelection::Spread(16), CNN_16);
}
