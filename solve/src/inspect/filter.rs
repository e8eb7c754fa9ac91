//! Masked image filters: Gaussian smoothing by normalised convolution (only object pixels
//! contribute, so the background does not bleed in at the rim) and finite differences that
//! stay inside the mask.

use ndarray::Array2;

/// A normalised 1-D Gaussian of standard deviation `sigma` pixels, radius `ceil(3 sigma)`.
fn kernel(sigma: f32) -> Vec<f32> {
    let r = (3.0 * sigma).ceil().max(1.0) as usize;
    let k: Vec<f32> = (0..=2 * r)
        .map(|i| {
            let d = i as f32 - r as f32;
            (-0.5 * d * d / (sigma * sigma)).exp()
        })
        .collect();
    let s: f32 = k.iter().sum();
    k.into_iter().map(|v| v / s).collect()
}

/// Separable convolution with zero padding.
fn convolve(a: &Array2<f32>, k: &[f32]) -> Array2<f32> {
    let (h, w) = a.dim();
    let r = k.len() / 2;
    let mut rows = Array2::<f32>::zeros((h, w));
    for y in 0..h {
        for x in 0..w {
            let mut s = 0.0;
            for (i, kv) in k.iter().enumerate() {
                let xx = x as isize + i as isize - r as isize;
                if xx >= 0 && (xx as usize) < w {
                    s += kv * a[[y, xx as usize]];
                }
            }
            rows[[y, x]] = s;
        }
    }
    let mut out = Array2::<f32>::zeros((h, w));
    for y in 0..h {
        for x in 0..w {
            let mut s = 0.0;
            for (i, kv) in k.iter().enumerate() {
                let yy = y as isize + i as isize - r as isize;
                if yy >= 0 && (yy as usize) < h {
                    s += kv * rows[[yy as usize, x]];
                }
            }
            out[[y, x]] = s;
        }
    }
    out
}

/// `values` smoothed over the object with a Gaussian of `sigma` pixels, and the coverage:
/// the fraction of the Gaussian's weight that fell on object pixels (1 inside, about 0.5 on
/// a straight rim). Outside the mask both are 0. `sigma <= 0` returns the values as they are.
pub fn smooth(values: &Array2<f32>, mask: &Array2<bool>, sigma: f32) -> (Array2<f32>, Array2<f32>) {
    let m = mask.mapv(|b| if b { 1.0f32 } else { 0.0 });
    if sigma <= 0.0 {
        return (values * &m, m);
    }
    let k = kernel(sigma);
    let num = convolve(&(values * &m), &k);
    let den = convolve(&m, &k);
    let mut out = Array2::<f32>::zeros(values.dim());
    let mut cover = Array2::<f32>::zeros(values.dim());
    for ((y, x), &b) in mask.indexed_iter() {
        if b && den[[y, x]] > 1e-6 {
            out[[y, x]] = num[[y, x]] / den[[y, x]];
            cover[[y, x]] = den[[y, x]];
        }
    }
    (out, cover)
}

/// `values` low-passed over the object by a local polynomial: at each object pixel, the
/// value at that pixel of the plane (`order` 1) or quadric (`order` 2) fitted by least
/// squares to the object pixels around it, weighted by a Gaussian of `sigma` pixels
/// (normalised convolution of higher order). A tilted surface (order 1), or a curved one
/// (order 2), stays unbiased up to the rim, where a weighted mean would not. Also returns the
/// coverage, as [`smooth`].
pub fn smooth_poly(
    values: &Array2<f32>,
    mask: &Array2<bool>,
    sigma: f32,
    order: usize,
) -> (Array2<f32>, Array2<f32>) {
    let order = order.clamp(1, 2);
    let (h, w) = values.dim();
    let k = kernel(sigma.max(1e-3));
    let r = (k.len() / 2) as isize;
    // Monomials dx^a dy^b of the fit, a + b <= order.
    let terms: Vec<(usize, usize)> = (0..=order)
        .flat_map(|t| (0..=t).map(move |b| (t - b, b)))
        .collect();
    let n = terms.len();
    let mom = 2 * order + 1; // powers 0..=2 order of dx (and of dy)
    // Horizontal pass: per pixel, sums of w m dx^a (a <= 2 order) and w m v dx^a (a <= order).
    let stride = mom + order + 1;
    let mut rows = vec![0.0f64; h * w * stride];
    for y in 0..h {
        for x in 0..w {
            let s = &mut rows[(y * w + x) * stride..(y * w + x + 1) * stride];
            for (i, kv) in k.iter().enumerate() {
                let d = i as isize - r;
                let xx = x as isize + d;
                if xx < 0 || xx as usize >= w || !mask[[y, xx as usize]] {
                    continue;
                }
                let (kv, d, v) = (
                    f64::from(*kv),
                    d as f64,
                    f64::from(values[[y, xx as usize]]),
                );
                let mut p = kv;
                for a in 0..mom {
                    s[a] += p;
                    if a <= order {
                        s[mom + a] += p * v;
                    }
                    p *= d;
                }
            }
        }
    }
    let mut out = Array2::<f32>::zeros((h, w));
    let mut cover = Array2::<f32>::zeros((h, w));
    let mut sm = vec![0.0f64; mom * mom]; // sum w m dx^a dy^b
    let mut vm = vec![0.0f64; (order + 1) * (order + 1)]; // sum w m v dx^a dy^b
    let mut a = vec![0.0f64; n * (n + 1)];
    for y in 0..h {
        for x in 0..w {
            if !mask[[y, x]] {
                continue;
            }
            sm.fill(0.0);
            vm.fill(0.0);
            for (i, kv) in k.iter().enumerate() {
                let d = i as isize - r;
                let yy = y as isize + d;
                if yy < 0 || yy as usize >= h {
                    continue;
                }
                let row = &rows[(yy as usize * w + x) * stride..(yy as usize * w + x + 1) * stride];
                let mut p = f64::from(*kv);
                for b in 0..mom {
                    for aa in 0..mom - b {
                        sm[aa * mom + b] += p * row[aa];
                    }
                    if b <= order {
                        for aa in 0..=order - b {
                            vm[aa * (order + 1) + b] += p * row[mom + aa];
                        }
                    }
                    p *= d as f64;
                }
            }
            let s00 = sm[0];
            if s00 <= 1e-9 {
                continue;
            }
            cover[[y, x]] = s00 as f32;
            // Normal equations [S | V] over the monomials; the fit's constant is the value.
            for (i, &(ai, bi)) in terms.iter().enumerate() {
                for (j, &(aj, bj)) in terms.iter().enumerate() {
                    a[i * (n + 1) + j] = sm[(ai + aj) * mom + bi + bj];
                }
                a[i * (n + 1) + n] = vm[ai * (order + 1) + bi];
            }
            let value = solve_first(&mut a, n).unwrap_or(vm[0] / s00);
            out[[y, x]] = value as f32;
        }
    }
    (out, cover)
}

/// The first unknown of the `n` x `n` system held as rows of `[A | b]` (Gaussian
/// elimination with partial pivoting); none when it is near singular (too few or collinear
/// neighbours).
fn solve_first(a: &mut [f64], n: usize) -> Option<f64> {
    let m = n + 1;
    let scale = (0..n)
        .map(|i| a[i * m + i].abs())
        .fold(0.0, f64::max)
        .max(1e-300);
    for c in 0..n {
        let p = (c..n).max_by(|&i, &j| a[i * m + c].abs().total_cmp(&a[j * m + c].abs()))?;
        if a[p * m + c].abs() < 1e-10 * scale {
            return None;
        }
        if p != c {
            for j in 0..m {
                a.swap(p * m + j, c * m + j);
            }
        }
        for i in c + 1..n {
            let f = a[i * m + c] / a[c * m + c];
            for j in c..m {
                a[i * m + j] -= f * a[c * m + j];
            }
        }
    }
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        let s: f64 = (i + 1..n).map(|j| a[i * m + j] * x[j]).sum();
        x[i] = (a[i * m + n] - s) / a[i * m + i];
    }
    Some(x[0])
}

/// Per object pixel, its distance in pixels to the nearest pixel off the object (or off the
/// image): a chamfer (3-4) distance transform, within 8 % of Euclidean. 0 off the object.
pub fn distance_to_outline(mask: &Array2<bool>) -> Array2<f32> {
    let (h, w) = mask.dim();
    let big = u32::MAX / 2;
    let mut d = Array2::from_shape_fn((h, w), |i| if mask[i] { big } else { 0 });
    let at = |d: &Array2<u32>, y: isize, x: isize| -> u32 {
        if y < 0 || x < 0 || y as usize >= h || x as usize >= w {
            0 // off the image counts as off the object
        } else {
            d[[y as usize, x as usize]]
        }
    };
    for y in 0..h as isize {
        for x in 0..w as isize {
            if d[[y as usize, x as usize]] == 0 {
                continue;
            }
            let v = [(-1, -1, 4), (-1, 0, 3), (-1, 1, 4), (0, -1, 3)]
                .iter()
                .map(|&(dy, dx, c)| at(&d, y + dy, x + dx) + c)
                .min()
                .unwrap_or(big);
            let cell = &mut d[[y as usize, x as usize]];
            *cell = (*cell).min(v);
        }
    }
    for y in (0..h as isize).rev() {
        for x in (0..w as isize).rev() {
            if d[[y as usize, x as usize]] == 0 {
                continue;
            }
            let v = [(1, 1, 4), (1, 0, 3), (1, -1, 4), (0, 1, 3)]
                .iter()
                .map(|&(dy, dx, c)| at(&d, y + dy, x + dx) + c)
                .min()
                .unwrap_or(big);
            let cell = &mut d[[y as usize, x as usize]];
            *cell = (*cell).min(v);
        }
    }
    d.mapv(|v| v as f32 / 3.0)
}

/// Derivatives of `v` along +column (`d/dx`) and along -row (`d/dy`, y up), per pixel:
/// central differences where both neighbours are object pixels, one-sided where one is, 0
/// where neither is.
pub fn derivatives(v: &Array2<f32>, mask: &Array2<bool>) -> (Array2<f32>, Array2<f32>) {
    let (h, w) = v.dim();
    let inside = |y: isize, x: isize| {
        y >= 0 && x >= 0 && (y as usize) < h && (x as usize) < w && mask[[y as usize, x as usize]]
    };
    let diff = |y: usize, x: usize, dy: isize, dx: isize| -> f32 {
        let (yi, xi) = (y as isize, x as isize);
        let ahead = inside(yi + dy, xi + dx);
        let behind = inside(yi - dy, xi - dx);
        let at = |oy: isize, ox: isize| v[[(yi + oy) as usize, (xi + ox) as usize]];
        match (ahead, behind) {
            (true, true) => 0.5 * (at(dy, dx) - at(-dy, -dx)),
            (true, false) => at(dy, dx) - at(0, 0),
            (false, true) => at(0, 0) - at(-dy, -dx),
            (false, false) => 0.0,
        }
    };
    let mut dx = Array2::<f32>::zeros((h, w));
    let mut dy = Array2::<f32>::zeros((h, w));
    for ((y, x), &b) in mask.indexed_iter() {
        if b {
            dx[[y, x]] = diff(y, x, 0, 1);
            // y is up: the row index grows downward.
            dy[[y, x]] = -diff(y, x, 1, 0);
        }
    }
    (dx, dy)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smoothing_keeps_a_plane_up_to_the_rim_and_ignores_the_background() {
        let (h, w) = (20, 20);
        let mask = Array2::from_shape_fn((h, w), |(y, x)| {
            (4..16).contains(&y) && (4..16).contains(&x)
        });
        // A plane inside, garbage outside: normalised convolution must not see the garbage.
        let v = Array2::from_shape_fn((h, w), |(y, x)| {
            if mask[[y, x]] {
                2.0 + 0.5 * x as f32
            } else {
                1e6
            }
        });
        let (s, cover) = smooth(&v, &mask, 2.0);
        // Inside, far from the rim, a linear function is kept exactly.
        assert!((s[[10, 10]] - v[[10, 10]]).abs() < 0.02, "{}", s[[10, 10]]);
        assert!((cover[[10, 10]] - 1.0).abs() < 0.02);
        // On the rim, still on the plane's range, never pulled toward the background.
        assert!(s[[4, 4]] > 3.0 && s[[4, 4]] < 6.0, "{}", s[[4, 4]]);
        assert!(cover[[4, 4]] < 0.4, "{}", cover[[4, 4]]);
        assert_eq!(s[[0, 0]], 0.0);
    }

    #[test]
    fn the_planar_low_pass_keeps_a_tilted_plane_exactly_up_to_the_rim() {
        let (h, w) = (24, 24);
        let mask = Array2::from_shape_fn((h, w), |(y, x)| {
            (3..20).contains(&y) && (2..21).contains(&x)
        });
        let v = Array2::from_shape_fn((h, w), |(y, x)| 10.0 + 0.3 * x as f32 - 0.2 * y as f32);
        let (s, cover) = smooth_poly(&v, &mask, 3.0, 1);
        for ((y, x), &m) in mask.indexed_iter() {
            if m {
                assert!(
                    (s[[y, x]] - v[[y, x]]).abs() < 1e-3,
                    "({y}, {x}): {}",
                    s[[y, x]]
                );
            }
        }
        assert!(cover[[3, 2]] < 0.4 && cover[[11, 11]] > 0.95);
        // The weighted mean is biased at the corner.
        let (m, _) = smooth(&v, &mask, 3.0);
        assert!(
            (m[[3, 2]] - v[[3, 2]]).abs() > 0.1,
            "{}",
            m[[3, 2]] - v[[3, 2]]
        );
    }

    #[test]
    fn the_quadric_low_pass_keeps_a_bowl_exactly() {
        let (h, w) = (30, 30);
        let mask = Array2::from_shape_fn((h, w), |(y, x)| {
            (y as f32 - 15.0).hypot(x as f32 - 15.0) < 12.0
        });
        let v = Array2::from_shape_fn((h, w), |(y, x)| {
            let (u, t) = (x as f32 - 15.0, y as f32 - 15.0);
            1.0 + 0.1 * u + 0.02 * u * u - 0.03 * u * t + 0.01 * t * t
        });
        let (s, _) = smooth_poly(&v, &mask, 4.0, 2);
        let (p, _) = smooth_poly(&v, &mask, 4.0, 1);
        let mut worst_plane = 0.0f32;
        for ((y, x), &m) in mask.indexed_iter() {
            if m {
                assert!(
                    (s[[y, x]] - v[[y, x]]).abs() < 2e-3,
                    "({y}, {x}): {}",
                    s[[y, x]] - v[[y, x]]
                );
                worst_plane = worst_plane.max((p[[y, x]] - v[[y, x]]).abs());
            }
        }
        // A plane cannot follow the curvature.
        assert!(worst_plane > 0.1, "{worst_plane}");
    }

    #[test]
    fn the_distance_to_the_outline_grows_inward() {
        let mask = Array2::from_shape_fn((21, 21), |(y, x)| {
            (1..20).contains(&y) && (1..20).contains(&x)
        });
        let d = distance_to_outline(&mask);
        assert_eq!(d[[0, 0]], 0.0);
        assert_eq!(d[[1, 10]], 1.0);
        assert_eq!(d[[10, 10]], 10.0);
        assert!((d[[4, 4]] - 4.0).abs() < 0.5, "{}", d[[4, 4]]);
    }

    #[test]
    fn derivatives_follow_x_right_and_y_up() {
        let (h, w) = (8, 8);
        let mask = Array2::from_elem((h, w), true);
        // v = 3 x + 2 y with y up = -row.
        let v = Array2::from_shape_fn((h, w), |(r, c)| 3.0 * c as f32 - 2.0 * r as f32);
        let (dx, dy) = derivatives(&v, &mask);
        for r in 0..h {
            for c in 0..w {
                assert!((dx[[r, c]] - 3.0).abs() < 1e-5);
                assert!((dy[[r, c]] - 2.0).abs() < 1e-5);
            }
        }
    }
}
