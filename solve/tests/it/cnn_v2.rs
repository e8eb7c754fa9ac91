//! Contract `mtpscnn-onnx/2` in the daemon: per-pixel light maps reach the graph in the
//! images' order, per pixel and per tile; per-frame directions become constant maps; v1 and
//! v2 graphs are told apart. The graph is `tests/data/shading_v2.onnx`
//! (`make_shading_v2.py`): normals = normalize(sum_k mean_c(images_k) * lights_k), which the
//! tests compute by hand.

use std::path::{Path, PathBuf};

use ndarray::{Array2, Array3};
use rig_diligent::Stack;
use rig_solve::cnn::card::{Contract, sha256_hex};
use rig_solve::{Cnn, CnnOptions, SolveError, Solver};

fn data(name: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data")).join(name)
}

fn card(onnx: &[u8], contract: Contract) -> Vec<u8> {
    format!(
        r#"{{"contract": "{contract}", "preprocess": "rms-v1", "order": "azimuth-v1",
           "receptive_radius": 1, "config": {{"width": 8}}, "profile": "test",
           "onnx_sha256": "{}"}}"#,
        sha256_hex(onnx)
    )
    .into_bytes()
}

fn load(file: &str, contract: Contract, options: CnnOptions) -> Result<Cnn, SolveError> {
    let onnx = std::fs::read(data(file)).unwrap();
    Cnn::from_bytes(&onnx, &card(&onnx, contract), Path::new(file), options)
}

fn shading(tile: Option<usize>, subset: Option<usize>) -> Cnn {
    let options = CnnOptions {
        tile,
        subset,
        ..CnnOptions::default()
    };
    load("shading_v2.onnx", Contract::V2, options).unwrap()
}

fn unit(v: [f32; 3]) -> [f32; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    v.map(|c| c / n)
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

const H: usize = 22;
const W: usize = 19;
const Q: usize = 6;

/// A Lambertian bump lit by Q lights whose direction drifts across the image (as near
/// LEDs' do), frames in an order that is not the canonical one, coloured intensities.
/// Returns the stack (nominal directions) and every frame's per-pixel directions.
fn scene() -> (Stack, Vec<Array3<f32>>) {
    // Azimuths out of order, so that the canonical sort moves frames.
    let azimuths = [2.0f32, -1.0, 0.3, -2.5, 1.2, -0.2];
    let nominal: Vec<[f32; 3]> = azimuths
        .iter()
        .map(|a| unit([0.6 * a.cos(), 0.6 * a.sin(), 0.8]))
        .collect();
    let intensities: Vec<[f32; 3]> = (0..Q)
        .map(|k| [0.5 + 0.1 * k as f32, 0.9, 1.3 - 0.1 * k as f32])
        .collect();
    let mask = Array2::from_shape_fn((H, W), |(y, x)| (2..H - 3).contains(&y) && x > 1);
    let normal = |y: usize, x: usize| {
        let (u, v) = ((x as f32 - 9.0) / 14.0, (11.0 - y as f32) / 14.0);
        unit([u, v, 1.0])
    };
    let maps: Vec<Array3<f32>> = nominal
        .iter()
        .map(|l| {
            let mut m = Array3::zeros((H, W, 3));
            for y in 0..H {
                for x in 0..W {
                    let d = unit([
                        l[0] - 0.02 * (x as f32 - 9.0),
                        l[1] + 0.02 * (y as f32 - 11.0),
                        l[2],
                    ]);
                    for c in 0..3 {
                        m[[y, x, c]] = d[c];
                    }
                }
            }
            m
        })
        .collect();
    let frames = (0..Q)
        .map(|k| {
            Array3::from_shape_fn((H, W, 3), |(y, x, c)| {
                let d = [0, 1, 2].map(|i| maps[k][[y, x, i]]);
                dot(normal(y, x), d).max(0.0) * intensities[k][c]
            })
        })
        .collect();
    let stack = Stack {
        names: (0..Q).map(|k| format!("{:03}.png", k + 1)).collect(),
        frames,
        lights: nominal,
        intensities,
        mask,
        dark: None,
        rig: None,
    };
    (stack, maps)
}

/// What the graph computes at (y, x) for frames `frames` with directions `dir(k)`.
fn expected(
    stack: &Stack,
    frames: &[usize],
    dir: impl Fn(usize) -> [f32; 3],
    y: usize,
    x: usize,
) -> [f32; 3] {
    let mut s = [0.0f32; 3];
    for &k in frames {
        let grey = (0..3)
            .map(|c| stack.frames[k][[y, x, c]] / stack.intensities[k][c])
            .sum::<f32>()
            / 3.0;
        let d = dir(k);
        for c in 0..3 {
            s[c] += grey * d[c];
        }
    }
    unit(s)
}

/// The largest difference between `n` and `want(y, x)` over the mask.
fn max_diff(stack: &Stack, n: &Array3<f32>, want: impl Fn(usize, usize) -> [f32; 3]) -> f32 {
    let mut worst = 0.0f32;
    for ((y, x), &m) in stack.mask.indexed_iter() {
        if m {
            let w = want(y, x);
            for c in 0..3 {
                worst = worst.max((n[[y, x, c]] - w[c]).abs());
            }
        }
    }
    worst
}

#[test]
fn per_pixel_maps_reach_the_graph_in_order_and_per_tile() {
    let (stack, maps) = scene();
    let all: Vec<usize> = (0..Q).collect();
    let at = |k: usize, y: usize, x: usize| [0, 1, 2].map(|c| maps[k][[y, x, c]]);
    for tile in [None, Some(8)] {
        let cnn = shading(tile, None);
        assert_eq!(cnn.contract(), Contract::V2);
        let (n, stats) = cnn.solve_with_directions(&stack, &maps).unwrap();
        assert!(tile.is_none() || stats.tiles > 1, "{stats:?}");
        let d = max_diff(&stack, &n, |y, x| {
            expected(&stack, &all, |k| at(k, y, x), y, x)
        });
        assert!(d < 1e-5, "tile {tile:?}: {d}");
        // The nominal directions instead (a constant map) give something measurably else.
        let nominal = max_diff(&stack, &n, |y, x| {
            expected(&stack, &all, |k| stack.lights[k], y, x)
        });
        assert!(nominal > 1e-2, "{nominal}");
    }
}

#[test]
fn per_frame_directions_are_constant_maps() {
    let (stack, _) = scene();
    let all: Vec<usize> = (0..Q).collect();
    let n = shading(Some(8), None).solve(&stack).unwrap();
    let d = max_diff(&stack, &n, |y, x| {
        expected(&stack, &all, |k| stack.lights[k], y, x)
    });
    assert!(d < 1e-5, "{d}");
}

#[test]
fn subsets_take_their_own_maps() {
    let (stack, maps) = scene();
    let at = |k: usize, y: usize, x: usize| [0, 1, 2].map(|c| maps[k][[y, x, c]]);
    let n = shading(None, Some(3))
        .solve_with_directions(&stack, &maps)
        .unwrap()
        .0;
    // Two interleaved subsets of the canonical order, each solved alone, normals averaged.
    let order = rig_solve::preprocess::canonical_order(&stack.lights);
    let parts: [Vec<usize>; 2] = [0, 1].map(|p| order.iter().skip(p).step_by(2).copied().collect());
    let d = max_diff(&stack, &n, |y, x| {
        let [a, b] = [0, 1].map(|p| expected(&stack, &parts[p], |k| at(k, y, x), y, x));
        unit([a[0] + b[0], a[1] + b[1], a[2] + b[2]])
    });
    assert!(d < 1e-5, "{d}");
}

#[test]
fn contracts_are_told_apart() {
    // A v1 graph under a v2 card, and the other way round.
    let e = load("tiny.onnx", Contract::V2, CnnOptions::default()).unwrap_err();
    assert!(
        e.to_string().contains("lights has rank 3, the contract 5"),
        "{e}"
    );
    let e = load("shading_v2.onnx", Contract::V1, CnnOptions::default()).unwrap_err();
    assert!(
        e.to_string().contains("lights has rank 5, the contract 3"),
        "{e}"
    );
    // A v1 model takes no per-pixel maps; a v2 one wants one map per frame.
    let (stack, maps) = scene();
    let v1 = load("tiny.onnx", Contract::V1, CnnOptions::default()).unwrap();
    let e = v1.solve_with_directions(&stack, &maps).unwrap_err();
    assert!(
        matches!(e, SolveError::Contract { .. }) && e.to_string().contains("per frame"),
        "{e}"
    );
    let e = shading(None, None)
        .solve_with_directions(&stack, &maps[..Q - 1])
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("5 per-pixel light maps for 6 frames"),
        "{e}"
    );
}
