//! The native executor against tract, its reference: random stacks with masks that have
//! holes, both contracts' light layouts, tiles, and the real DiLiGenT ball.

use ndarray::{Array2, Array4, Array5, ArrayD, IxDyn};
use rig_diligent::{NormalMap, Stack};
use rig_sim::scenes::SceneFile;
use rig_solve::cnn::evaluate::Evaluate;
use rig_solve::{Cnn, CnnExecutor, CnnOptions, LightSelection, Solver};

/// The shipped model with `executor`, `tile` and two threads.
fn cnn(executor: CnnExecutor, tile: Option<usize>) -> Cnn {
    let options = CnnOptions {
        executor,
        tile,
        threads: 2,
        ..CnnOptions::default()
    };
    Cnn::embedded(options)
        .expect("this build embeds model/weights/mtpscnn.onnx")
        .unwrap()
}

/// A deterministic stream in 0..1 (splitmix64).
fn uniform(seed: &mut u64) -> f32 {
    *seed = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *seed;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
}

/// Random network inputs of `q` images of `h` x `w`: a blob mask with holes (images zero
/// off it, as preprocessing leaves them), random positive images, per-pixel unit lights.
fn inputs(q: usize, h: usize, w: usize, seed: u64) -> (Array5<f32>, ArrayD<f32>, Array4<f32>) {
    let mut s = seed;
    let (cy, cx) = (h as f32 / 2.0, w as f32 / 2.0);
    let mask = Array4::from_shape_fn((1, 1, h, w), |(_, _, y, x)| {
        let r = ((y as f32 - cy) / cy).hypot((x as f32 - cx) / cx);
        let hole = (y / 3 + x / 5) % 7 == 0;
        f32::from(r < 0.9 && !hole)
    });
    let images = Array5::from_shape_fn((1, q, 3, h, w), |(_, _, _, y, x)| {
        uniform(&mut s) * mask[[0, 0, y, x]]
    });
    let mut lights = ArrayD::zeros(IxDyn(&[1, q, 3, h, w]));
    for k in 0..q {
        for y in 0..h {
            for x in 0..w {
                let a = uniform(&mut s) * std::f32::consts::TAU;
                let z = 0.3 + 0.7 * uniform(&mut s);
                let r = (1.0 - z * z).sqrt();
                let l = [r * a.cos(), r * a.sin(), z];
                for c in 0..3 {
                    lights[[0, k, c, y, x]] = l[c];
                }
            }
        }
    }
    (images, lights, mask)
}

/// The largest difference of native normals `a` from tract's `b` on the mask; off it the
/// native executor leaves zeros (it computes only what the mask's pixels need).
fn max_diff4(a: &Array4<f32>, b: &Array4<f32>, mask: &Array4<f32>) -> f32 {
    assert_eq!(a.dim(), b.dim());
    let mut d = 0.0f32;
    for ((i, x), y) in a.indexed_iter().zip(b.iter()) {
        if mask[[0, 0, i.2, i.3]] != 0.0 {
            d = d.max((x - y).abs());
        } else {
            assert_eq!(*x, 0.0, "off the mask at {i:?}");
        }
    }
    d
}

fn max_diff(a: &NormalMap, b: &NormalMap) -> f32 {
    a.iter()
        .zip(b.iter())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn the_shipped_model_runs_natively_by_default() {
    let auto = cnn(CnnExecutor::Auto, None);
    assert!(auto.native().is_some(), "{}", auto.runs_on());
    assert!(auto.runs_on().starts_with("native"), "{}", auto.runs_on());
    let tract = cnn(CnnExecutor::Tract, None);
    assert!(tract.native().is_none());
    assert!(tract.runs_on().starts_with("tract"), "{}", tract.runs_on());
}

/// Every pixel of the mask equals tract's, for frame counts below,
/// at and above the inter-frame kernel (circular padding wrapping more than once), and for
/// windows taller than one band would be at these sizes.
#[test]
fn random_stacks_with_holes_equal_tracts_pass() {
    let native = cnn(CnnExecutor::Native, None);
    let tract = cnn(CnnExecutor::Tract, None);
    for (q, h, w, seed) in [
        (1, 9, 7, 1),
        (2, 12, 11, 2),
        (3, 16, 16, 3),
        (16, 37, 29, 4),
    ] {
        let (images, lights, mask) = inputs(q, h, w, seed);
        let what = format!("q {q}, {h} x {w}");
        assert_passes_agree(&native, &tract, images, lights, mask, &what);
    }
}

/// Non-zero images off the mask are computed, not taken for background.
#[test]
fn images_off_the_mask_are_not_background() {
    let native = cnn(CnnExecutor::Native, None);
    let tract = cnn(CnnExecutor::Tract, None);
    let (q, h, w) = (8, 14, 13);
    let (mut images, lights, mask) = inputs(q, h, w, 7);
    let mut s = 99;
    images.mapv_inplace(|v| if v == 0.0 { uniform(&mut s) } else { v });
    assert_passes_agree(&native, &tract, images, lights, mask, "images off the mask");
}

/// The native executor's bare pass equals tract's within 1e-4 on the mask (and is zero off
/// it).
fn assert_passes_agree(
    native: &Cnn,
    tract: &Cnn,
    images: Array5<f32>,
    lights: ArrayD<f32>,
    mask: Array4<f32>,
    what: &str,
) {
    let got = native
        .native()
        .unwrap()
        .run(images.clone(), lights.clone(), mask.clone());
    let want = tract
        .network()
        .unwrap()
        .run(images, lights, mask.clone())
        .unwrap();
    let d = max_diff4(&got.unwrap(), &want, &mask);
    assert!(d < 1e-4, "{what}: native differs from tract by {d}");
}

/// A rig-sim render under rig16's near LEDs, solved with per-pixel directions (and with
/// distant ones), whole and in small tiles.
#[test]
fn the_solver_equals_tract_whole_and_in_tiles() {
    let out = crate::support::render_rig16(&SceneFile::load("blobby").unwrap(), 64);
    let stack: &Stack = &out.stack;
    let rig = stack.rig.as_ref().unwrap();
    let depth = Array2::from_elem(stack.mask.dim(), rig.working_distance_mm as f32);
    let tract = cnn(CnnExecutor::Tract, None);
    let near = tract.solve_near(stack, rig, &depth).unwrap();
    let far = tract.solve(stack).unwrap();
    for tile in [None, Some(24)] {
        let native = cnn(CnnExecutor::Native, tile);
        let d = max_diff(&native.solve_near(stack, rig, &depth).unwrap(), &near);
        assert!(
            d < 1e-4,
            "near, tile {tile:?}: native differs from tract by {d}"
        );
        let d = max_diff(&native.solve(stack).unwrap(), &far);
        assert!(
            d < 1e-4,
            "distant, tile {tile:?}: native differs from tract by {d}"
        );
    }
}

#[test]
fn the_diligent_ball_equals_tract() {
    let Some(dir) = rig_diligent::testdata::find("diligent-ball") else {
        return;
    };
    let ball = rig_diligent::read_folder(&dir).unwrap();
    let ball = LightSelection::Spread(16).apply(&ball).unwrap();
    let want = cnn(CnnExecutor::Tract, None).solve(&ball).unwrap();
    let got = cnn(CnnExecutor::Native, Some(64)).solve(&ball).unwrap();
    let d = max_diff(&got, &want);
    assert!(d < 1e-4, "native differs from tract on the ball by {d}");
    let mask: &Array2<bool> = &ball.mask;
    assert!(mask.iter().filter(|&&m| m).count() > 10_000);
}

fn data(name: &str) -> std::path::PathBuf {
    std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data")).join(name)
}

/// A random contract-v1 network (zero frame padding, one direction per frame; exported by
/// `python -m mtpscnn.export --random --width 8 --v1`) equals tract too.
#[test]
fn a_v1_network_equals_tracts_pass() {
    let load = |executor| {
        let options = CnnOptions {
            executor,
            threads: 2,
            ..CnnOptions::default()
        };
        Cnn::load(&data("random_v1_w8.onnx"), options).unwrap()
    };
    let (native, tract) = (load(CnnExecutor::Native), load(CnnExecutor::Tract));
    for (q, seed) in [(2, 11), (7, 12)] {
        let (images, _, mask) = inputs(q, 15, 18, seed);
        let lights = ArrayD::from_shape_fn(IxDyn(&[1, q, 3]), |i| {
            let a = i[1] as f32 * 0.9;
            [0.5 * a.cos(), 0.5 * a.sin(), 0.75f32.sqrt()][i[2]]
        });
        assert_passes_agree(&native, &tract, images, lights, mask, &format!("q {q}"));
    }
}

/// A graph outside the family runs on tract under `auto`, and `native` says why it cannot.
#[test]
fn other_graphs_fall_back_to_tract() {
    let onnx = std::fs::read(data("tiny.onnx")).unwrap();
    let card = format!(
        r#"{{"contract": "mtpscnn-onnx/1", "preprocess": "rms-v1", "order": "azimuth-v1",
           "receptive_radius": 3, "config": {{"width": 8, "n": 3, "l": 3}},
           "profile": "test", "onnx_sha256": "{}"}}"#,
        rig_solve::cnn::card::sha256_hex(&onnx)
    );
    let load = |executor| {
        let options = CnnOptions {
            executor,
            ..CnnOptions::default()
        };
        Cnn::from_bytes(
            &onnx,
            card.as_bytes(),
            std::path::Path::new("tiny.onnx"),
            options,
        )
    };
    let auto = load(CnnExecutor::Auto).unwrap();
    assert!(auto.native().is_none() && auto.runs_on().starts_with("tract"));
    let err = load(CnnExecutor::Native).unwrap_err().to_string();
    assert!(err.contains("native executor cannot run"), "{err}");
}
