//! Shape from the normals: surface gradient, mean and Gaussian curvature, and the height
//! with its low-pass taken out.
//!
//! The surface is a height field `h(x, y)` toward the camera (x right, y up), so a normal
//! `n` is parallel to `(-p, -q, 1)` with `p = dh/dx = -nx/nz` and `q = dh/dy = -ny/nz`.
//! Curvatures follow the graph-surface formulas (Monge patch), signed so that a bump toward
//! the camera is positive: a sphere of radius R has mean curvature 1/R and Gaussian 1/R^2,
//! a cylinder 1/(2R) and 0, a saddle a negative Gaussian curvature.

use ndarray::{Array2, Array3};

use super::filter::{derivatives, smooth, smooth_poly};

/// The smallest `nz` a normal may have when its slope is taken: grazing normals (the rim)
/// would give unbounded slopes.
const MIN_NZ: f32 = 0.08;

/// Gradient `(p, q)` of the height field (H x W x 2, dimensionless), zero outside the mask.
pub fn gradient(normals: &Array3<f32>, mask: &Array2<bool>) -> Array3<f32> {
    let (h, w, _) = normals.dim();
    let mut g = Array3::<f32>::zeros((h, w, 2));
    for ((y, x), &m) in mask.indexed_iter() {
        if m {
            let nz = normals[[y, x, 2]].max(MIN_NZ);
            g[[y, x, 0]] = -normals[[y, x, 0]] / nz;
            g[[y, x, 1]] = -normals[[y, x, 1]] / nz;
        }
    }
    g
}

/// Mean (channel 0) and Gaussian (channel 1) curvature from the gradient, per pixel of
/// pitch `pitch` (the length unit per pixel: mm with a rig model, 1 for pixels): in 1/unit
/// and 1/unit^2. The gradient is smoothed over `sigma` pixels first (the scale the
/// curvature is measured at: noise in the normals is amplified by the differentiation).
pub fn curvature(
    gradient: &Array3<f32>,
    mask: &Array2<bool>,
    sigma: f32,
    pitch: f32,
) -> Array3<f32> {
    let (h, w, _) = gradient.dim();
    let (p, _) = smooth(
        &gradient.slice(ndarray::s![.., .., 0]).to_owned(),
        mask,
        sigma,
    );
    let (q, _) = smooth(
        &gradient.slice(ndarray::s![.., .., 1]).to_owned(),
        mask,
        sigma,
    );
    let (px, py) = derivatives(&p, mask);
    let (qx, qy) = derivatives(&q, mask);
    let mut out = Array3::<f32>::zeros((h, w, 2));
    for ((y, x), &m) in mask.indexed_iter() {
        if !m {
            continue;
        }
        let (p, q) = (p[[y, x]], q[[y, x]]);
        let (hxx, hyy) = (px[[y, x]] / pitch, qy[[y, x]] / pitch);
        let hxy = 0.5 * (py[[y, x]] + qx[[y, x]]) / pitch;
        let w2 = 1.0 + p * p + q * q;
        out[[y, x, 0]] = -((1.0 + q * q) * hxx - 2.0 * p * q * hxy + (1.0 + p * p) * hyy)
            / (2.0 * w2 * w2.sqrt());
        out[[y, x, 1]] = (hxx * hyy - hxy * hxy) / (w2 * w2);
    }
    out
}

/// The height toward the camera (`-depth`) minus its low-pass (a local quadric fitted with
/// Gaussian weights of `sigma` pixels, [`smooth_poly`], so that the part's own curvature
/// is not relief): what is left is the local relief (scratches negative, bumps positive), in the
/// depth's unit.
pub fn detrended_height(depth: &Array2<f32>, mask: &Array2<bool>, sigma: f32) -> Array2<f32> {
    let height = depth.mapv(|d| -d);
    let (low, _) = smooth_poly(&height, mask, sigma, 2);
    let mut out = Array2::<f32>::zeros(depth.dim());
    for ((y, x), &m) in mask.indexed_iter() {
        if m {
            out[[y, x]] = height[[y, x]] - low[[y, x]];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Unit normals of the height field `f` (x right, y up, pixel units) where `inside`.
    fn normals_of(
        (h, w): (usize, usize),
        grad: impl Fn(f32, f32) -> Option<(f32, f32)>,
    ) -> (Array3<f32>, Array2<bool>) {
        let mut n = Array3::<f32>::zeros((h, w, 3));
        let mut mask = Array2::from_elem((h, w), false);
        for r in 0..h {
            for c in 0..w {
                let (x, y) = (c as f32 - w as f32 / 2.0, h as f32 / 2.0 - r as f32);
                if let Some((p, q)) = grad(x, y) {
                    let l = (1.0 + p * p + q * q).sqrt();
                    n[[r, c, 0]] = -p / l;
                    n[[r, c, 1]] = -q / l;
                    n[[r, c, 2]] = 1.0 / l;
                    mask[[r, c]] = true;
                }
            }
        }
        (n, mask)
    }

    fn mean_over(a: &Array3<f32>, ch: usize, sel: impl Fn(usize, usize) -> bool) -> f32 {
        let mut s = 0.0;
        let mut k = 0;
        for ((r, c, cc), v) in a.indexed_iter() {
            if cc == ch && sel(r, c) {
                s += v;
                k += 1;
            }
        }
        s / k as f32
    }

    #[test]
    fn a_sphere_has_mean_curvature_one_over_r_and_gaussian_one_over_r_squared() {
        let radius = 40.0f32;
        let (n, mask) = normals_of((96, 96), |x, y| {
            let z2 = radius * radius - x * x - y * y;
            (z2 > 0.0).then(|| (-x / z2.sqrt(), -y / z2.sqrt()))
        });
        let pitch = 0.25; // mm per pixel: curvature in 1/mm
        let k = curvature(&gradient(&n, &mask), &mask, 1.0, pitch);
        let r_mm = radius * pitch;
        // Within half the radius of the centre, where slopes are moderate.
        let near = |r: usize, c: usize| {
            let (x, y) = (c as f32 - 48.0, 48.0 - r as f32);
            x * x + y * y < (0.5 * radius).powi(2)
        };
        let hm = mean_over(&k, 0, near);
        let gk = mean_over(&k, 1, near);
        assert!((hm * r_mm - 1.0).abs() < 0.03, "H R = {}", hm * r_mm);
        assert!(
            (gk * r_mm * r_mm - 1.0).abs() < 0.06,
            "K R^2 = {}",
            gk * r_mm * r_mm
        );
    }

    #[test]
    fn a_cylinder_has_half_the_mean_curvature_and_no_gaussian_curvature() {
        let radius = 30.0f32;
        // Axis along y: h = sqrt(R^2 - x^2).
        let (n, mask) = normals_of((80, 80), |x, _| {
            let z2 = radius * radius - x * x;
            (z2 > 0.0).then(|| (-x / z2.sqrt(), 0.0))
        });
        let k = curvature(&gradient(&n, &mask), &mask, 1.0, 1.0);
        let near = |r: usize, c: usize| (c as f32 - 40.0).abs() < 12.0 && (10..70).contains(&r);
        let hm = mean_over(&k, 0, near);
        let gk = mean_over(&k, 1, near);
        assert!((hm * radius - 0.5).abs() < 0.02, "H R = {}", hm * radius);
        assert!(
            gk.abs() * radius * radius < 0.01,
            "K R^2 = {}",
            gk * radius * radius
        );
    }

    #[test]
    fn a_saddle_has_negative_gaussian_curvature_and_a_bowl_negative_mean() {
        // h = (x^2 - y^2) / 200: K = -(1/100)^2 at the centre, H = 0.
        let (n, mask) = normals_of((64, 64), |x, y| Some((x / 100.0, -y / 100.0)));
        let k = curvature(&gradient(&n, &mask), &mask, 1.0, 1.0);
        let c = |r: usize, c: usize| (r as i32 - 32).abs() < 3 && (c as i32 - 32).abs() < 3;
        assert!((mean_over(&k, 1, c) * 1e4 + 1.0).abs() < 0.05);
        assert!(mean_over(&k, 0, c).abs() < 1e-4);
        // A bowl (concave toward the camera): h = (x^2 + y^2) / 200, H = -1/100.
        let (n, mask) = normals_of((64, 64), |x, y| Some((x / 100.0, y / 100.0)));
        let k = curvature(&gradient(&n, &mask), &mask, 1.0, 1.0);
        assert!((mean_over(&k, 0, c) * 100.0 + 1.0).abs() < 0.02);
    }

    #[test]
    fn detrending_keeps_a_dent_and_removes_the_tilt() {
        let (h, w) = (60, 60);
        let mask = Array2::from_elem((h, w), true);
        // A tilted plane 100 mm away with a 0.05 mm dent of 2 px radius at (30, 30).
        let depth = Array2::from_shape_fn((h, w), |(r, c)| {
            let d2 = (r as f32 - 30.0).powi(2) + (c as f32 - 30.0).powi(2);
            100.0 + 0.02 * c as f32 + 0.05 * (-d2 / 8.0).exp()
        });
        let rel = detrended_height(&depth, &mask, 6.0);
        assert!(rel[[30, 30]] < -0.04, "{}", rel[[30, 30]]);
        assert!(rel[[30, 50]].abs() < 2e-3, "{}", rel[[30, 50]]);
    }
}
