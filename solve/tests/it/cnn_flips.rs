//! Test-time averaging over the eight flips and transpositions (`CnnOptions::flips`): the
//! averaged network is equivariant to them (a flipped stack gives the flipped normals), with
//! one direction per frame and with per-pixel maps, where the network alone is not; and what
//! it does to accuracy on a render and on the DiLiGenT ball.

use ndarray::{Array2, Array3};
use rig_diligent::{ErrorStats, Stack};
use rig_sim::scenes::SceneFile;
use rig_solve::cnn::flips::Flip;
use rig_solve::{self as solve, Cnn, CnnOptions, LightSelection, Solver, nearfield};

use crate::support::{ball, render_rig16, render_under};

fn cnn(flips: bool) -> Cnn {
    let options = CnnOptions {
        flips,
        threads: 2,
        ..CnnOptions::default()
    };
    Cnn::embedded(options).expect("embedded model").unwrap()
}

/// Where pixel (y, x) of an h x w image lands under `f`, and the flipped image's size.
/// Written out by hand, not with the library's array views.
fn moved(
    f: Flip,
    (h, w): (usize, usize),
    (y, x): (usize, usize),
) -> ((usize, usize), (usize, usize)) {
    let y = if f.rows { h - 1 - y } else { y };
    let x = if f.cols { w - 1 - x } else { x };
    if f.transpose {
        ((x, y), (w, h))
    } else {
        ((y, x), (h, w))
    }
}

/// An H x W x 3 map flipped, its vectors turned when `vectors`.
fn flip_map(f: Flip, a: &Array3<f32>, vectors: bool) -> Array3<f32> {
    let (h, w, c) = a.dim();
    let (_, (fh, fw)) = moved(f, (h, w), (0, 0));
    let mut out = Array3::zeros((fh, fw, c));
    for y in 0..h {
        for x in 0..w {
            let ((ty, tx), _) = moved(f, (h, w), (y, x));
            let v = [a[[y, x, 0]], a[[y, x, 1]], a[[y, x, 2]]];
            let v = if vectors { f.vector(v) } else { v };
            for k in 0..3 {
                out[[ty, tx, k]] = v[k];
            }
        }
    }
    out
}

fn flip_mask(f: Flip, m: &Array2<bool>) -> Array2<bool> {
    let (h, w) = m.dim();
    let (_, (fh, fw)) = moved(f, (h, w), (0, 0));
    let mut out = Array2::from_elem((fh, fw), false);
    for ((y, x), &v) in m.indexed_iter() {
        let ((ty, tx), _) = moved(f, (h, w), (y, x));
        out[[ty, tx]] = v;
    }
    out
}

/// The whole stack as the flipped camera would have seen it.
fn flip_stack(f: Flip, s: &Stack) -> Stack {
    Stack {
        names: s.names.clone(),
        frames: s.frames.iter().map(|fr| flip_map(f, fr, false)).collect(),
        lights: s.lights.iter().map(|&l| f.vector(l)).collect(),
        intensities: s.intensities.clone(),
        mask: flip_mask(f, &s.mask),
        dark: s.dark.as_ref().map(|d| flip_map(f, d, false)),
        rig: None,
    }
}

/// The largest angle (degrees) between two normal maps over `mask`: atan2 of the cross
/// and dot products, since acos of a float dot product near 1 is off by hundredths of a
/// degree.
fn max_angle(a: &Array3<f32>, b: &Array3<f32>, mask: &Array2<bool>) -> f64 {
    let mut worst = 0.0f64;
    for ((y, x), &m) in mask.indexed_iter() {
        if m {
            let u = [0, 1, 2].map(|k| f64::from(a[[y, x, k]]));
            let v = [0, 1, 2].map(|k| f64::from(b[[y, x, k]]));
            let cross = [
                u[1] * v[2] - u[2] * v[1],
                u[2] * v[0] - u[0] * v[2],
                u[0] * v[1] - u[1] * v[0],
            ];
            let sin = cross.iter().map(|c| c * c).sum::<f64>().sqrt();
            let cos: f64 = (0..3).map(|k| u[k] * v[k]).sum();
            worst = worst.max(sin.atan2(cos).to_degrees());
        }
    }
    worst
}

/// Mirrors and rotations that all move the frames' canonical order.
const SOME: [Flip; 3] = [
    Flip {
        rows: false,
        cols: true,
        transpose: false,
    },
    Flip {
        rows: true,
        cols: false,
        transpose: true,
    },
    Flip {
        rows: true,
        cols: true,
        transpose: false,
    },
];

#[test]
fn averaged_over_the_flips_the_network_is_equivariant_to_them() {
    let out = render_rig16(&SceneFile::load("blobby").unwrap(), 40);
    let stack = Stack {
        rig: None,
        ..out.stack.clone()
    };
    let (plain, averaged) = (cnn(false), cnn(true));
    let base = averaged.solve(&stack).unwrap();
    let base_plain = plain.solve(&stack).unwrap();
    for f in SOME {
        let flipped = flip_stack(f, &stack);
        let want = flip_map(f, &base, true);
        let got = averaged.solve(&flipped).unwrap();
        let d = max_angle(&got, &want, &flipped.mask);
        assert!(
            d < 1e-3,
            "{f:?}: averaged, {d} deg from the flipped normals"
        );
        // The network alone is not: the test would see a broken average.
        let d = max_angle(
            &plain.solve(&flipped).unwrap(),
            &flip_map(f, &base_plain, true),
            &flipped.mask,
        );
        assert!(
            d > 0.5,
            "{f:?}: the plain network is within {d} deg of equivariant"
        );
    }
}

#[test]
fn with_per_pixel_lights_too() {
    let out = render_rig16(&SceneFile::load("blobby").unwrap(), 40);
    let rig = out.stack.rig.clone().unwrap();
    let depth = Array2::from_elem(out.stack.mask.dim(), rig.working_distance_mm as f32);
    let stack = nearfield::normalised_stack(&out.stack, &rig, &depth);
    let maps = nearfield::light_maps(&stack.mask, &rig, &depth);
    let averaged = cnn(true);
    let (base, _) = averaged.solve_with_directions(&stack, &maps).unwrap();
    for f in SOME {
        let flipped = flip_stack(f, &stack);
        let fmaps: Vec<Array3<f32>> = maps.iter().map(|m| flip_map(f, m, true)).collect();
        let (got, _) = averaged.solve_with_directions(&flipped, &fmaps).unwrap();
        let d = max_angle(&got, &flip_map(f, &base, true), &flipped.mask);
        assert!(
            d < 1e-3,
            "{f:?}: averaged with maps, {d} deg from the flipped normals"
        );
    }
}

/// Mean angular error of the network with and without the flips.
fn errors(stack: &Stack, gt: &Array3<f32>, lights: &LightSelection) -> (f64, f64) {
    let e = |flips| {
        let n = solve::reconstruct(&cnn(flips), stack, lights).unwrap();
        ErrorStats::compare(&n, gt, &stack.mask).unwrap().mean_deg
    };
    (e(false), e(true))
}

#[test]
fn the_average_on_renders() {
    for scene in ["blobby", "sphere"] {
        // The 96 distant lights of `dense96`.
        let out = render_under(&SceneFile::load(scene).unwrap(), "dense96", 64);
        for lights in [LightSelection::Spread(16), LightSelection::All] {
            let (plain, averaged) = errors(&out.stack, &out.normals, &lights);
            eprintln!("{scene}, {lights} distant lights: plain {plain:.3}, flips {averaged:.3}");
            assert!(
                averaged < plain + FLIPS_RENDER_MARGIN,
                "{scene} {lights}: {plain} -> {averaged}"
            );
        }
    }
}

#[test]
fn the_average_on_the_ball() {
    let Some((stack, gt)) = ball() else {
        return;
    };
    let (p16, a16) = errors(stack, gt, &LightSelection::Spread(16));
    let (p96, a96) = errors(stack, gt, &LightSelection::All);
    eprintln!("ball: 16 lights {p16:.3} -> {a16:.3}; 96 in subsets {p96:.3} -> {a96:.3}");
    assert!(a16 < BALL_16_FLIPS_BOUND, "{a16}");
    assert!(a96 < BALL_96_FLIPS_BOUND, "{a96}");
}

// Measured with the shipped cpu32 weights (step 4700): blobby 3.010 -> 2.525 (16 lights),
// 2.216 -> 2.094 (96 in subsets of 16); sphere 2.277 -> 1.536 and 2.188 -> 1.666. The
// average must gain on every one of them.
const FLIPS_RENDER_MARGIN: f64 = 0.0;
// Measured 2.373 (16 lights; 2.995 without) and 2.097 (96 in subsets; 2.484 without).
const BALL_16_FLIPS_BOUND: f64 = 2.45;
const BALL_96_FLIPS_BOUND: f64 = 2.2;
