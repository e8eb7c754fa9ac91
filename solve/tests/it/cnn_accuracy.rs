//! The shipped network's accuracy on the real DiLiGenT ball (least squares and the robust
//! fit are in `classical_ball.rs`): bounds a little above the measured figures, and agreement
//! with the figures ONNX Runtime gave the Python side (the model card's `evaluation`).

use crate::support::ball;
use rig_diligent::ErrorStats;
use rig_solve::{self as solve, Cnn, CnnOptions, LightSelection};

/// Needs the ball: call after [`ball`] returned `Some`.
fn mean_error(options: CnnOptions, lights: LightSelection) -> f64 {
    let (stack, gt) = ball().expect("the ball was found");
    let cnn = Cnn::embedded(options).expect("embedded model").unwrap();
    let n = solve::reconstruct(&cnn, stack, &lights).unwrap();
    let e = ErrorStats::compare(&n, gt, &stack.mask).unwrap();
    eprintln!(
        "cnn, {lights} lights, subset {:?}: {e:?}",
        cnn.parts(stack.len())
    );
    e.mean_deg
}

#[test]
fn the_shipped_network_on_the_ball() {
    if ball().is_none() {
        return;
    }
    let card = Cnn::embedded(CnnOptions::default())
        .unwrap()
        .unwrap()
        .card()
        .clone();
    assert!(!card.is_untrained(), "the shipped model is a placeholder");
    let e16 = mean_error(CnnOptions::default(), LightSelection::Spread(16));
    let one_pass = CnnOptions {
        subset: Some(0),
        ..CnnOptions::default()
    };
    let e96 = mean_error(one_pass, LightSelection::All);
    let subsets = CnnOptions {
        subset: Some(16),
        ..CnnOptions::default()
    };
    let e96s = mean_error(subsets, LightSelection::All);
    assert!(e16 < CNN_16_BOUND, "{e16}");
    assert!(e96 < CNN_96_BOUND, "{e96}");
    assert!(e96s < CNN_96_SUBSETS_BOUND, "{e96s}");

    // tract and the daemon's preprocessing, crop, order and subsets give what ONNX Runtime
    // and the Python side gave (the card rounds to 0.001 degrees).
    let results = &card.evaluation()["diligent_ball"]["results"];
    for (got, path) in [
        (e16, ["spread_16", "cnn"]),
        (e96, ["all_96", "cnn"]),
        (e96s, ["all_96", "cnn_subsets_16"]),
    ] {
        let want = results[path[0]][path[1]]["mean_deg"]
            .as_f64()
            .unwrap_or_else(|| panic!("the card has no evaluation {path:?}"));
        assert!(
            (got - want).abs() < 0.002,
            "{path:?}: tract {got}, ONNX Runtime {want}"
        );
    }
}

// Measured 2.995, 19.397 and 2.484 degrees with the cpu32 weights of 2026-12-19 (width 32,
// contract v2, 16 images; the run's best validation checkpoint, step 4700, the end of its
// anneal; model/README.md); least squares gives 4.05 and 3.78 (`classical_ball.rs`).
// Trained on 16 images, the network is far off in one pass over 96 (step 3000 gave 16.90:
// the anneal fitted it closer to 16 images), so the daemon's default is subsets of 16.
const CNN_16_BOUND: f64 = 3.1;
const CNN_96_BOUND: f64 = 19.5;
const CNN_96_SUBSETS_BOUND: f64 = 2.6;
