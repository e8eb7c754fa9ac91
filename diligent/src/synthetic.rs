//! Stacks with known truth for tests, the workspace's one copy: a sphere seen along `-z`
//! (orthographic), its normals and its Lambertian frames.
//!
//! The sphere fills the frame: centre `((w - 1) / 2, (h - 1) / 2)`, radius `min(h, w) / 2`
//! pixels; the mask is where `x^2 + y^2` (in radii) is below `cap`, so a `cap` under 1 keeps
//! the grazing rim out.

use ndarray::{Array2, Array3};

use crate::NormalMap;

/// The sphere's true normals (zero off the object) and its mask in an `h` x `w` frame.
pub fn sphere(h: usize, w: usize, cap: f32) -> (NormalMap, Array2<bool>) {
    let r = 0.5 * h.min(w) as f32;
    let (cy, cx) = (0.5 * (h as f32 - 1.0), 0.5 * (w as f32 - 1.0));
    let mut n = Array3::zeros((h, w, 3));
    let mut mask = Array2::from_elem((h, w), false);
    for y in 0..h {
        for x in 0..w {
            let u = (x as f32 - cx) / r;
            let v = (cy - y as f32) / r; // y up
            let r2 = u * u + v * v;
            if r2 < cap.min(1.0) {
                n[[y, x, 0]] = u;
                n[[y, x, 1]] = v;
                n[[y, x, 2]] = (1.0 - r2).sqrt();
                mask[[y, x]] = true;
            }
        }
    }
    (n, mask)
}

/// `max(0, n . l)` at every pixel of `normals` (zero off the object): a Lambertian frame of
/// unit albedo under the unit direction `l`, one channel.
pub fn shading(normals: &NormalMap, l: [f32; 3]) -> Array2<f32> {
    let (h, w, _) = normals.dim();
    Array2::from_shape_fn((h, w), |(y, x)| {
        (0..3)
            .map(|c| normals[[y, x, c]] * l[c])
            .sum::<f32>()
            .max(0.0)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sphere_is_unit_and_centred_and_its_shading_is_n_dot_l() {
        let (n, mask) = sphere(24, 24, 0.8);
        let len = |y: usize, x: usize| (0..3).map(|c| n[[y, x, c]].powi(2)).sum::<f32>();
        for ((y, x), &m) in mask.indexed_iter() {
            if m {
                assert!((len(y, x) - 1.0).abs() < 1e-5);
            } else {
                assert_eq!(len(y, x), 0.0);
            }
        }
        // Symmetric about the centre; the mask is the cap.
        assert_eq!(n[[3, 5, 0]], -n[[3, 18, 0]]);
        assert_eq!(n[[5, 3, 1]], -n[[18, 3, 1]]);
        assert!(mask[[12, 12]] && !mask[[0, 0]]);
        let s = shading(&n, [0.0, 0.0, 1.0]);
        assert_eq!(s[[12, 12]], n[[12, 12, 2]]);
        assert_eq!(shading(&n, [0.0, 0.0, -1.0]).sum(), 0.0);
    }
}
