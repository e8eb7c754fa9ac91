//! The classical solvers on the real DiLiGenT ball, against its ground truth.

use crate::support::ball;
use rig_diligent::ErrorStats;
use rig_solve::{self as solve, Classical, LightSelection, Solver};

/// `None` when the ball is absent (the test is skipped).
fn mean_error(solver: &dyn Solver, lights: &LightSelection) -> Option<f64> {
    let (stack, gt) = ball()?;
    let n = solve::reconstruct(solver, stack, lights).unwrap();
    let e = ErrorStats::compare(&n, gt, &stack.mask).unwrap();
    eprintln!("{} with {lights} lights: {e:?}", solver.kind());
    Some(e.mean_deg)
}

#[test]
fn least_squares_is_near_the_published_figure() {
    // DiLiGenT publishes 4.10 degrees for least squares on the ball with all 96 lights,
    // every observation used; ours leaves out the clipped highlights (4.17 with them).
    let Some(e) = mean_error(&Classical::least_squares(), &LightSelection::All) else {
        return;
    };
    assert!(e > 3.5 && e < LS_96_BOUND, "{e}");
}

#[test]
fn robust_beats_least_squares_with_96_and_16_lights() {
    for (lights, ls_bound, robust_bound) in [
        (LightSelection::All, LS_96_BOUND, ROBUST_96_BOUND),
        (LightSelection::Spread(16), LS_16_BOUND, ROBUST_16_BOUND),
    ] {
        let Some(ls) = mean_error(&Classical::least_squares(), &lights) else {
            return;
        };
        let rb = mean_error(&Classical::robust(), &lights).unwrap();
        assert!(ls < ls_bound, "least squares, {lights} lights: {ls}");
        assert!(rb < robust_bound, "robust, {lights} lights: {rb}");
        assert!(
            rb < ls,
            "{lights} lights: robust {rb} vs least squares {ls}"
        );
    }
}

// Bounds a little above what was measured (3.78, 4.05, 1.99 and 2.07 degrees; see
// daemon/README.md), so that a regression fails.
const LS_96_BOUND: f64 = 3.81;
const LS_16_BOUND: f64 = 4.08;
const ROBUST_96_BOUND: f64 = 2.02;
const ROBUST_16_BOUND: f64 = 2.10;
