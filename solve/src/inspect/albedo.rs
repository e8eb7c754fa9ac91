//! RGB albedo for given normals (what the CNN path lacks: the network returns normals only),
//! and the part relit from its normals and albedo.

use ndarray::{Array2, Array3};
use rig_diligent::{NormalMap, RigModel, Stack};

use crate::classical::saturated;

/// Shading below this (of a light facing the surface) is too dark to say anything.
const MIN_SHADING: f64 = 0.1;

/// Per pixel and channel, the albedo `rho` that best explains the frames as
/// `rho * E * max(n . l, 0)` given the normals: the lights are the rig model's near LEDs
/// seen from the surface point at `depth` when both are given, else the stack's distant
/// directions and intensities. Shadowed, grazing and saturated observations are left out,
/// and so are those more than 1.5x (highlights) or under 0.5x (cast shadows) the median
/// ratio of the pixel. Units: the frames divided by the light intensities, as
/// [`crate::Classical::solve_with_albedo`]. Zero outside the mask.
pub fn albedo(
    stack: &Stack,
    normals: &NormalMap,
    near: Option<(&RigModel, &Array2<f32>)>,
) -> Array3<f32> {
    let (h, w) = stack.mask.dim();
    let q = stack.len();
    let mut out = Array3::<f32>::zeros((h, w, 3));
    let mut shading = vec![[0.0f64; 3]; q];
    let mut ratios: Vec<f64> = Vec::with_capacity(q);
    for ((y, x), &m) in stack.mask.indexed_iter() {
        if !m {
            continue;
        }
        let n = [0, 1, 2].map(|c| f64::from(normals[[y, x, c]]));
        let point = near.map(|(rig, depth)| {
            rig.camera
                .point(y as f64, x as f64, f64::from(depth[[y, x]]))
        });
        for (k, s) in shading.iter_mut().enumerate() {
            let (l, e) = match (near, point) {
                (Some((rig, _)), Some(p)) => {
                    let inc = rig.incidence(k, p);
                    (inc.direction, inc.irradiance)
                }
                _ => (
                    stack.lights[k].map(f64::from),
                    stack.intensities[k].map(f64::from),
                ),
            };
            let cos = n[0] * l[0] + n[1] * l[1] + n[2] * l[2];
            *s = if cos >= MIN_SHADING && !saturated(&stack.frames[k], y, x) {
                e.map(|e| e * cos)
            } else {
                [0.0; 3]
            };
        }
        for c in 0..3 {
            let obs = |k: usize| {
                let d = stack.dark.as_ref().map_or(0.0, |d| d[[y, x, c]]);
                f64::from((stack.frames[k][[y, x, c]] - d).max(0.0))
            };
            ratios.clear();
            ratios.extend(
                (0..q)
                    .filter(|&k| shading[k][c] > 0.0)
                    .map(|k| obs(k) / shading[k][c]),
            );
            if ratios.is_empty() {
                continue;
            }
            ratios.sort_by(f64::total_cmp);
            let median = ratios[ratios.len() / 2];
            let (mut num, mut den) = (0.0, 0.0);
            for (k, s) in shading.iter().enumerate() {
                let s = s[c];
                if s <= 0.0 {
                    continue;
                }
                let r = obs(k) / s;
                if r <= 1.5 * median && r >= 0.5 * median {
                    num += obs(k) * s;
                    den += s * s;
                }
            }
            if den > 0.0 {
                out[[y, x, c]] = (num / den) as f32;
            }
        }
    }
    out
}

/// The part lit by a distant light from `light` (unit or not; toward the light, the
/// stack's frame): `albedo * max(n . l, 0)` per channel, zero outside the mask. Inspectors
/// use grazing directions to see scratches; relighting viewers any direction.
pub fn relight(
    normals: &NormalMap,
    albedo: &Array3<f32>,
    mask: &Array2<bool>,
    light: [f32; 3],
) -> Array3<f32> {
    let norm = (light[0] * light[0] + light[1] * light[1] + light[2] * light[2]).sqrt();
    let l = if norm > 0.0 {
        light.map(|v| v / norm)
    } else {
        [0.0, 0.0, 1.0]
    };
    let (h, w) = mask.dim();
    let mut out = Array3::<f32>::zeros((h, w, 3));
    for ((y, x), &m) in mask.indexed_iter() {
        if m {
            let cos = (0..3)
                .map(|c| normals[[y, x, c]] * l[c])
                .sum::<f32>()
                .max(0.0);
            for c in 0..3 {
                out[[y, x, c]] = albedo[[y, x, c]] * cos;
            }
        }
    }
    out
}
