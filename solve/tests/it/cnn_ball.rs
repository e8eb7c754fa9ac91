//! The shipped network on the real DiLiGenT ball: canonical order, seamless tiling, plan
//! reuse.

use std::sync::OnceLock;

use ndarray::{ArrayD, Axis};
use rig_diligent::{NormalMap, Stack};
use rig_solve::preprocess::{Prepared, rms_normalise};
use rig_solve::{Cnn, CnnOptions, LightSelection, Solver};

/// The ball with 16 spread lights (the network's cost grows with the number of images), or
/// `None` (the test is skipped) when the data is absent.
fn ball16() -> Option<&'static Stack> {
    static BALL: OnceLock<Stack> = OnceLock::new();
    let dir = rig_diligent::testdata::find("diligent-ball")?;
    Some(BALL.get_or_init(|| {
        let stack = rig_diligent::read_folder(&dir).unwrap();
        LightSelection::Spread(16).apply(&stack).unwrap()
    }))
}

fn cnn(tile: Option<usize>) -> Cnn {
    let options = CnnOptions {
        tile,
        ..CnnOptions::default()
    };
    Cnn::embedded(options)
        .expect("this build embeds model/weights/mtpscnn.onnx")
        .unwrap()
}

fn max_diff(a: &NormalMap, b: &NormalMap) -> f32 {
    a.iter()
        .zip(b.iter())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// A quarter of the ball with 16 lights, touching the frame's top and left borders, or
/// `None` when the ball is absent.
fn quarter() -> Option<Stack> {
    let ball = ball16()?;
    let bbox = rig_solve::preprocess::mask_bbox(&ball.mask).unwrap();
    Some(cut(ball, (bbox.y0 + bbox.y1) / 2, (bbox.x0 + bbox.x1) / 2))
}

#[test]
fn the_solver_applies_the_canonical_order() {
    let Some(stack) = &quarter() else {
        return;
    };
    let solver = cnn(None);
    let sorted = solver.solve(stack).unwrap();
    // The same frames shuffled: the solver sorts them back and gets the same normals.
    let shuffled: Vec<usize> = (0..stack.len())
        .map(|i| (i * 7 + 3) % stack.len())
        .collect();
    let again = solver.solve(&stack.select(&shuffled)).unwrap();
    assert!(
        max_diff(&sorted, &again) < 1e-6,
        "{}",
        max_diff(&sorted, &again)
    );

    // The network itself is order-sensitive, so the test above can fail: fed the frames in
    // another order without sorting, it answers differently.
    let mut p = Prepared::new(stack, solver.card().receptive_radius, 8).unwrap();
    rms_normalise(&mut p.images);
    let run = |order: &[usize]| {
        let images = p.images.select(Axis(0), order).insert_axis(Axis(0));
        // One direction per frame, or (contract v2) the same as a constant per-pixel map.
        let (h, w) = p.mask.dim();
        let shape = solver
            .network()
            .expect("local")
            .lights_shape(order.len(), h, w);
        let lights = ArrayD::from_shape_fn(shape, |i| p.lights[order[i[1]]][i[2]]);
        let mask = p
            .mask
            .mapv(|m| if m { 1.0f32 } else { 0.0 })
            .insert_axis(Axis(0))
            .insert_axis(Axis(0));
        solver
            .network()
            .expect("local")
            .run(images, lights.into_dyn(), mask)
            .unwrap()
    };
    let canonical: Vec<usize> = (0..p.len()).collect();
    let reversed: Vec<usize> = (0..p.len()).rev().collect();
    let (a, b) = (run(&canonical), run(&reversed));
    let on_object = p
        .mask
        .indexed_iter()
        .filter(|(_, m)| **m)
        .map(|((y, x), _)| {
            (0..3)
                .map(|c| (a[[0, c, y, x]] - b[[0, c, y, x]]).abs())
                .fold(0.0f32, f32::max)
        });
    let d = on_object.fold(0.0f32, f32::max);
    assert!(
        d > 1e-4,
        "the network ignores the order ({d}); the order test proves nothing"
    );
}

/// The stack from row `y0` and column `x0` on: the object then touches the frame's top and
/// left borders, where tiles clamp and the network pads.
fn cut(stack: &Stack, y0: usize, x0: usize) -> Stack {
    use ndarray::s;
    let mut out = stack.clone();
    for f in &mut out.frames {
        *f = f.slice(s![y0.., x0.., ..]).to_owned();
    }
    out.mask = stack.mask.slice(s![y0.., x0..]).to_owned();
    out
}

#[test]
fn tiles_join_without_seams() {
    let Some(stack) = &quarter() else {
        return;
    };
    let whole = cnn(Some(4096)).solve(stack).unwrap();
    let tiled_solver = cnn(Some(24));
    let (tiled, stats) = tiled_solver.solve_with_stats(stack).unwrap();
    // Several tiles; the corner away from the quarter ball owns no object pixel and is skipped.
    assert!(stats.tiles > 4 && stats.ran < stats.tiles, "{stats:?}");
    let d = max_diff(&whole, &tiled);
    assert!(d < 1e-4, "tiled differs from whole by {d}");
    // Unit normals on the object, zero off it.
    for ((y, x), &m) in stack.mask.indexed_iter() {
        let v = [0, 1, 2].map(|c| tiled[[y, x, c]]);
        let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        assert!(
            if m {
                (len - 1.0).abs() < 1e-3
            } else {
                len == 0.0
            },
            "({y}, {x}) {v:?}"
        );
    }
    // Equal tiles: one tract plan for all of them (the native executor needs none).
    assert_eq!(tiled_solver.network().expect("local").cached_plans(), 0);
    let tract = Cnn::embedded(CnnOptions {
        tile: Some(24),
        executor: rig_solve::CnnExecutor::Tract,
        ..CnnOptions::default()
    })
    .unwrap()
    .unwrap();
    let tract_tiled = tract.solve(stack).unwrap();
    let d = max_diff(&whole, &tract_tiled);
    assert!(
        d < 1e-4,
        "tract's tiles differ from the native whole by {d}"
    );
    assert_eq!(tract.network().expect("local").cached_plans(), 1);
    let _ = tract.solve(stack).unwrap();
    assert_eq!(tract.network().expect("local").cached_plans(), 1);
}

#[test]
fn subsets_average_interleaved_passes() {
    let Some(stack) = &quarter() else {
        return;
    };
    let options = CnnOptions {
        subset: Some(8),
        ..CnnOptions::default()
    };
    let solver = Cnn::embedded(options).unwrap().unwrap();
    assert_eq!(solver.parts(16), 2);
    let averaged = solver.solve(stack).unwrap();
    // By hand: the two interleaved halves of the canonical order, each solved alone.
    let order = rig_solve::preprocess::canonical_order(&stack.lights);
    let single = cnn(None);
    let halves: Vec<NormalMap> = (0..2)
        .map(|p| {
            let idx: Vec<usize> = order.iter().copied().skip(p).step_by(2).collect();
            single.solve(&stack.select(&idx)).unwrap()
        })
        .collect();
    let mut want = &halves[0] + &halves[1];
    for mut v in want.lanes_mut(Axis(2)) {
        let len = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        if len > 0.0 {
            v /= len;
        }
    }
    let d = max_diff(&averaged, &want);
    assert!(d < 1e-5, "{d}");
    assert!(
        max_diff(&averaged, &halves[0]) > 1e-4,
        "the halves should differ"
    );
}
