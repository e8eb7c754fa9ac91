//! Reads the real DiLiGenT ball (`rig_diligent::testdata`) and checks the frame convention
//! on it.

use rig_diligent::folder::read_ground_truth;
use rig_diligent::require_data;

#[test]
fn reads_the_ball_and_its_ground_truth() {
    let ball = require_data!("diligent-ball");
    let stack = rig_diligent::read_folder(&ball).unwrap();
    assert_eq!(stack.len(), 96);
    assert_eq!((stack.height(), stack.width()), (512, 612));
    assert!(stack.mask_pixels() > 10_000);
    // Intensities are per channel and not all equal.
    assert!(stack.intensities.iter().any(|e| (e[0] - e[2]).abs() > 0.1));

    let gt = read_ground_truth(&ball).unwrap().expect("Normal_gt.npy");
    assert_eq!(gt.dim(), (512, 612, 3));

    // Ball centre and extent from the mask.
    let (mut sy, mut sx, mut n) = (0.0, 0.0, 0.0);
    let (mut x0, mut x1) = (usize::MAX, 0);
    for ((y, x), &m) in stack.mask.indexed_iter() {
        if m {
            sy += y as f64;
            sx += x as f64;
            n += 1.0;
            x0 = x0.min(x);
            x1 = x1.max(x);
        }
    }
    let (cy, cx) = ((sy / n).round() as usize, (sx / n).round() as usize);
    let r = (x1 - x0) / 2;
    let at = |y: usize, x: usize| [gt[[y, x, 0]], gt[[y, x, 1]], gt[[y, x, 2]]];
    // Unit normals, facing the camera at the centre.
    let c = at(cy, cx);
    assert!(c[2] > 0.99, "centre normal {c:?}");
    // x to the right (image column), y up (against the image row).
    let right = at(cy, cx + r / 2);
    let up = at(cy - r / 2, cx);
    assert!(
        right[0] > 0.4 && right[1].abs() < 0.1,
        "right of centre {right:?}"
    );
    assert!(up[1] > 0.4 && up[0].abs() < 0.1, "above centre {up:?}");
    for v in [c, right, up] {
        let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        assert!((len - 1.0).abs() < 1e-3);
    }
}
