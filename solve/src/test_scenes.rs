//! Synthetic stacks with known truth for the crate's unit tests.

use ndarray::Array3;
use rig_diligent::{NormalMap, Stack};

/// A synthetic Lambertian sphere cap with a highlight and attached shadows, under `q`
/// lights spread over azimuth and elevation.
pub(crate) fn sphere(q: usize, specular: bool) -> (Stack, NormalMap) {
    let lights: Vec<[f32; 3]> = (0..q)
        .map(|k| {
            let a = k as f32 * 2.4;
            let el = (0.3 + 0.6 * (k as f32 / q as f32)).asin();
            let (s, c) = el.sin_cos();
            [c * a.cos(), c * a.sin(), s]
        })
        .collect();
    sphere_lit(lights, specular)
}

/// The sphere of [`sphere`] under the given unit light directions.
pub(crate) fn sphere_lit(lights: Vec<[f32; 3]>, specular: bool) -> (Stack, NormalMap) {
    let q = lights.len();
    let (h, w) = (21, 21);
    let (normals, mask) = rig_diligent::synthetic::sphere(h, w, 0.9);
    let e = [1.0, 0.8, 1.3];
    let frames = lights
        .iter()
        .map(|l| {
            Array3::from_shape_fn((h, w, 3), |(y, x, c)| {
                let n = [normals[[y, x, 0]], normals[[y, x, 1]], normals[[y, x, 2]]];
                let d = (n[0] * l[0] + n[1] * l[1] + n[2] * l[2]).max(0.0);
                // Half vector with the view (0, 0, 1).
                let hv = [l[0], l[1], l[2] + 1.0];
                let hn = (hv[0] * hv[0] + hv[1] * hv[1] + hv[2] * hv[2]).sqrt();
                let nh = (n[0] * hv[0] + n[1] * hv[1] + n[2] * hv[2]) / hn;
                let spec = if specular && d > 0.0 {
                    2.0 * nh.powi(200)
                } else {
                    0.0
                };
                0.01 + 0.5 * e[c] * (d + spec) * (0.6 + 0.1 * c as f32)
            })
        })
        .collect();
    let stack = Stack {
        names: (0..q).map(|k| format!("{:03}.png", k + 1)).collect(),
        frames,
        lights,
        intensities: vec![e; q],
        mask,
        dark: Some(Array3::from_elem((h, w, 3), 0.01)),
        rig: None,
    };
    (stack, normals)
}
