//! Classical photometric stereo: Woodham's least-squares Lambertian fit and a robust
//! variant that discards shadowed and specular observations per pixel.
//!
//! Observations the sensor clipped (any channel at [`SATURATED`] of full scale) are left
//! out of both fits: a clipped value says only "at least this bright". Under near lights
//! ([`Classical::solve_near_with_albedo`]) least squares also leaves out attached shadows
//! (`drop_attached_shadows`); under distant lights it stays Woodham's baseline as published.
//!
//! Both work on the prepared stack (dark frame subtracted, divided by the light
//! intensities, see [`Prepared`]) and fit, per object pixel, the scaled normal `b = rho n`
//! of the Lambertian model `I_k = l_k . b`. The fit runs on grey values, MATLAB's
//! `rgb2gray` weights (0.2989 R + 0.5870 G + 0.1140 B) of the intensity-divided frames, as
//! DiLiGenT's baseline does (on the ball, clipped values included, this gives 4.17 degrees where the plain channel
//! mean gives 4.29: the weak blue channel is the noisiest after division). Least squares is
//! linear, so the grey fit is the weighted sum of the per-channel fits `b_c`, and
//! [`Classical::solve_with_albedo`] adds the RGB albedo `|b_c|` from per-channel fits on the
//! same observations.

use crate::SolverKind;
use ndarray::{Array2, Array3};
use rayon::prelude::*;
use rig_diligent::linalg::solve3;
use rig_diligent::{NormalMap, RigModel, Stack};

use super::Solver;
use super::error::{Result, SolveError};
use super::preprocess::Prepared;

/// The normal written where a pixel's observations determine none (all dark): facing the
/// camera, the least surprising guess for a visible surface.
const FALLBACK_NORMAL: [f32; 3] = [0.0, 0.0, 1.0];

/// Channel weights of the grey value the normal is fitted on (MATLAB's `rgb2gray`).
pub(crate) const GREY: [f64; 3] = [0.2989, 0.5870, 0.1140];

/// Which observations the robust fit drops and how often it refits.
///
/// Shadows are found by brightness relative to the pixel's brightest observation, not by
/// rank: under near LEDs a pixel can be in the shadow of half the lights or of none, and a
/// fixed darkest fraction either keeps shadows or drops lit observations (the earlier
/// rank rule made robust fits worse than plain least squares on the rig: lathe 50.6 vs
/// 28.2 degrees).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobustOptions {
    /// Observations under this fraction of the pixel's brightest are shadows, dropped
    /// before the first fit.
    pub shadow_fraction: f32,
    /// The brightest fraction of the rest dropped before the first fit (specular
    /// highlights).
    pub bright_fraction: f32,
    /// Refits after the first; each keeps observations lit according to the last fit
    /// (`l . n > 0`) whose residual is within `residual_k` robust deviations.
    pub refits: usize,
    /// Residual bound of a refit, in multiples of the median absolute residual.
    pub residual_k: f32,
}

impl Default for RobustOptions {
    fn default() -> Self {
        RobustOptions {
            shadow_fraction: 0.05,
            bright_fraction: 0.10,
            refits: 2,
            residual_k: 3.0,
        }
    }
}

/// Which classical method.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    /// Woodham's least squares over all observations.
    LeastSquares,
    /// Least squares over the observations left after dropping shadows and highlights.
    Robust(RobustOptions),
}

/// A classical solver; [`Solver`] for `ls` and `robust`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Classical {
    /// The method.
    pub method: Method,
}

impl Classical {
    /// Woodham's least squares.
    pub fn least_squares() -> Self {
        Classical {
            method: Method::LeastSquares,
        }
    }

    /// The robust variant with default options.
    pub fn robust() -> Self {
        Classical {
            method: Method::Robust(RobustOptions::default()),
        }
    }

    /// Normals and RGB albedo (both H x W x 3, zero outside the mask). The albedo is in the
    /// units of the frames divided by the light intensities.
    pub fn solve_with_albedo(&self, stack: &Stack) -> Result<(NormalMap, Array3<f32>)> {
        let p = Prepared::new(stack, 0, 1)?;
        let (h, w) = p.mask.dim();
        let q = p.len();
        let lights: Vec<[f64; 3]> = p.lights.iter().map(|l| l.map(f64::from)).collect();
        let method = self.method;
        // One row per task; each pixel gives its normal and albedo.
        let rows: Vec<Vec<[f32; 6]>> = (0..h)
            .into_par_iter()
            .map(|y| {
                let mut obs = vec![[0.0f64; 3]; q];
                let mut keep = vec![true; q];
                let mut row = vec![[0.0f32; 6]; w];
                for (x, out) in row.iter_mut().enumerate() {
                    if !p.mask[[y, x]] {
                        continue;
                    }
                    let (fy, fx) = (p.region.y0 + y, p.region.x0 + x);
                    for (k, o) in obs.iter_mut().enumerate() {
                        *o = [0, 1, 2].map(|c| f64::from(p.images[[k, c, y, x]]));
                        keep[k] = !saturated(&stack.frames[p.order[k]], fy, fx);
                    }
                    *out = fit_pixel(&lights, &obs, &mut keep, method, false);
                }
                row
            })
            .collect();
        let normals = Array3::from_shape_fn((h, w, 3), |(y, x, c)| rows[y][x][c]);
        let albedo = Array3::from_shape_fn((h, w, 3), |(y, x, c)| rows[y][x][3 + c]);
        Ok((p.uncrop(&normals), p.uncrop(&albedo)))
    }
}

impl Classical {
    /// Normals and RGB albedo under near lights: each pixel lit from its surface point at
    /// `depth` through `rig` (per-pixel directions, frames divided by the per-pixel
    /// irradiance). Observations a light does not reach (behind its emitter) are left out.
    /// The albedo is in the units of the frames divided by the rig's intensities.
    pub fn solve_near_with_albedo(
        &self,
        stack: &Stack,
        rig: &RigModel,
        depth: &Array2<f32>,
    ) -> Result<(NormalMap, Array3<f32>)> {
        let (h, w) = stack.mask.dim();
        // Check the model against the stack without copying the frames (this runs once per
        // near-field round).
        rig.clone().validate(stack.len(), h, w)?;
        if depth.dim() != (h, w) {
            return Err(SolveError::Stack(format!(
                "depth is {:?}, the frames {h}x{w}",
                depth.dim()
            )));
        }
        let q = stack.len();
        let method = self.method;
        let rows: Vec<Vec<[f32; 6]>> = (0..h)
            .into_par_iter()
            .map(|y| {
                let mut lights = vec![[0.0f64; 3]; q];
                let mut obs = vec![[0.0f64; 3]; q];
                let mut keep = vec![true; q];
                let mut row = vec![[0.0f32; 6]; w];
                for (x, out) in row.iter_mut().enumerate() {
                    if !stack.mask[[y, x]] {
                        continue;
                    }
                    let p = rig
                        .camera
                        .point(y as f64, x as f64, f64::from(depth[[y, x]]));
                    for k in 0..q {
                        let inc = rig.incidence(k, p);
                        lights[k] = inc.direction;
                        keep[k] = inc.irradiance.iter().all(|e| *e > 1e-12)
                            && !saturated(&stack.frames[k], y, x);
                        for c in 0..3 {
                            let d = stack.dark.as_ref().map_or(0.0, |d| d[[y, x, c]]);
                            let v = f64::from((stack.frames[k][[y, x, c]] - d).max(0.0));
                            obs[k][c] = if keep[k] { v / inc.irradiance[c] } else { 0.0 };
                        }
                    }
                    *out = fit_pixel(&lights, &obs, &mut keep, method, true);
                }
                row
            })
            .collect();
        let normals = Array3::from_shape_fn((h, w, 3), |(y, x, c)| rows[y][x][c]);
        let albedo = Array3::from_shape_fn((h, w, 3), |(y, x, c)| rows[y][x][3 + c]);
        Ok((normals, albedo))
    }
}

/// Raw frame values at or above this (of full scale) are clipped by the sensor and say
/// nothing about the shading.
pub const SATURATED: f32 = 0.999;

/// Whether any channel of pixel (y, x) of `frame` is at full scale.
pub(crate) fn saturated(frame: &Array3<f32>, y: usize, x: usize) -> bool {
    (0..3).any(|c| frame[[y, x, c]] >= SATURATED)
}

/// One pixel's fit: the normal from the grey values, the RGB albedo from per-channel fits on
/// the same observations. `keep` comes in with the usable observations marked. With
/// `attached`, least squares leaves out what its own fit says faces away from the light
/// ([`drop_attached_shadows`]).
fn fit_pixel(
    lights: &[[f64; 3]],
    obs: &[[f64; 3]],
    keep: &mut [bool],
    method: Method,
    attached: bool,
) -> [f32; 6] {
    let mut out = [0.0f32; 6];
    let grey: Vec<f64> = obs
        .iter()
        .map(|o| GREY[0] * o[0] + GREY[1] * o[1] + GREY[2] * o[2])
        .collect();
    match method {
        Method::Robust(opt) => select_robust(lights, &grey, keep, &opt),
        Method::LeastSquares if attached => drop_attached_shadows(lights, &grey, keep),
        Method::LeastSquares => {}
    }
    let fallback = FALLBACK_NORMAL.map(f64::from);
    let n = fit(lights, &grey, keep)
        .and_then(normalise)
        .unwrap_or(fallback);
    for c in 0..3 {
        out[c] = n[c] as f32;
        let ch: Vec<f64> = obs.iter().map(|o| o[c]).collect();
        out[3 + c] = fit(lights, &ch, keep).map_or(0.0, |b| norm(b) as f32);
    }
    out
}

impl Solver for Classical {
    fn kind(&self) -> SolverKind {
        match self.method {
            Method::LeastSquares => SolverKind::Ls,
            Method::Robust(_) => SolverKind::Robust,
        }
    }

    fn solve(&self, stack: &Stack) -> Result<NormalMap> {
        Ok(self.solve_with_albedo(stack)?.0)
    }

    fn solve_near(&self, stack: &Stack, rig: &RigModel, depth: &Array2<f32>) -> Result<NormalMap> {
        Ok(self.solve_near_with_albedo(stack, rig, depth)?.0)
    }
}

fn norm(b: [f64; 3]) -> f64 {
    (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt()
}

fn normalise(b: [f64; 3]) -> Option<[f64; 3]> {
    let n = norm(b);
    (n > 1e-12 && n.is_finite()).then(|| b.map(|v| v / n))
}

/// Least-squares `b` with `l_k . b = v_k` over the kept observations, through the 3 x 3
/// normal equations; `None` when the kept lights do not span three dimensions.
pub(crate) fn fit(lights: &[[f64; 3]], v: &[f64], keep: &[bool]) -> Option<[f64; 3]> {
    let mut a = [[0.0f64; 3]; 3];
    let mut r = [0.0f64; 3];
    for ((l, &val), _) in lights.iter().zip(v).zip(keep).filter(|(_, k)| **k) {
        for i in 0..3 {
            r[i] += l[i] * val;
            for j in 0..3 {
                a[i][j] += l[i] * l[j];
            }
        }
    }
    solve3(a, r)
}

/// Least squares under the Lambertian model with its attached shadows,
/// `I_k = max(0, l_k . b)`: from Woodham's fit, leave out the observations the fit says face
/// away from their light (`l . b <= 0`, where the model predicts black whatever the albedo)
/// and fit again, for as long as that lowers the model's squared error over every usable
/// observation (at most [`ATTACHED_ROUNDS`] refits). The result is taken only where the last
/// fit explains what it kept (relative residual at most [`ATTACHED_MAX_RESIDUAL`]); other
/// pixels keep Woodham's fit. Under near LEDs every pixel has its own attached shadows, and
/// keeping them biases the fit toward the camera: on a matte sphere seen through a pinhole
/// this is 2.58 degrees against 0.31 (`bench/scenes.sh`). Highlights and cast shadows are
/// kept: they are the robust fit's business.
fn drop_attached_shadows(lights: &[[f64; 3]], v: &[f64], keep: &mut [bool]) {
    let usable = keep.to_vec();
    let shade = |b: &[f64; 3], k: usize| {
        let l = lights[k];
        l[0] * b[0] + l[1] * b[1] + l[2] * b[2]
    };
    let cost = |b: &[f64; 3]| -> f64 {
        (0..v.len())
            .filter(|&k| usable[k])
            .map(|k| (v[k] - shade(b, k).max(0.0)).powi(2))
            .sum()
    };
    let Some(mut b) = fit(lights, v, keep) else {
        return;
    };
    let mut best = cost(&b);
    let total: f64 = (0..v.len())
        .filter(|&k| usable[k])
        .map(|k| v[k] * v[k])
        .sum();
    let woodham_fits = best <= ATTACHED_MAX_RESIDUAL * total;
    let mut kept = usable.clone();
    let mut trial = vec![false; v.len()];
    for _ in 0..ATTACHED_ROUNDS {
        for (k, t) in trial.iter_mut().enumerate() {
            *t = usable[k] && shade(&b, k) > 0.0;
        }
        if trial.iter().filter(|t| **t).count() < 4 || trial == kept {
            break;
        }
        let Some(next) = fit(lights, v, &trial) else {
            break;
        };
        let c = cost(&next);
        // Also stops on a NaN cost.
        if c.partial_cmp(&best) != Some(std::cmp::Ordering::Less) {
            break;
        }
        kept.copy_from_slice(&trial);
        (b, best) = (next, c);
    }
    let (mut r, mut t) = (0.0, 0.0);
    for k in (0..v.len()).filter(|&k| kept[k]) {
        r += (v[k] - shade(&b, k)).powi(2);
        t += v[k] * v[k];
    }
    if (woodham_fits && r <= ATTACHED_MAX_RESIDUAL * t) || r <= ATTACHED_EXACT * t {
        keep.copy_from_slice(&kept);
    }
}

/// Refits of [`drop_attached_shadows`] at most.
const ATTACHED_ROUNDS: usize = 4;

/// [`drop_attached_shadows`]'s result is taken only where its fit leaves at most this
/// fraction of the kept observations' squared values unexplained. With attached shadows
/// left out a diffuse pixel fits to its noise; a pixel no Lambertian model explains (bare
/// metal's highlights on black) has no attached shadows to find, and dropping its dark
/// observations only lets the highlights pull harder (pinhole `lathe`: 37.2 degrees with
/// this bound, 58.7 without).
const ATTACHED_MAX_RESIDUAL: f64 = 0.1;

/// ... or where Woodham's fit did not, but the refit explains the kept observations to this
/// fraction: a diffuse pixel in the shadow of half its lights.
const ATTACHED_EXACT: f64 = 0.01;

/// Marks in `keep` (which comes in with the usable observations) the ones the robust fit
/// uses: first the shadows (under `shadow_fraction` of the brightest) and the brightest
/// fraction of the rest go, then refits keep what the last fit calls lit and within the
/// residual bound. A step that would leave fewer than four observations is not taken.
fn select_robust(lights: &[[f64; 3]], v: &[f64], keep: &mut [bool], opt: &RobustOptions) {
    let q = v.len();
    let usable = keep.to_vec();
    let brightest = (0..q)
        .filter(|&k| keep[k])
        .map(|k| v[k])
        .fold(0.0, f64::max);
    let shadow = f64::from(opt.shadow_fraction.clamp(0.0, 1.0)) * brightest;
    let mut lit: Vec<usize> = (0..q).filter(|&k| keep[k] && v[k] > shadow).collect();
    if lit.len() < 4 {
        return;
    }
    lit.sort_by(|&a, &b| v[a].total_cmp(&v[b]).then(a.cmp(&b)));
    let drop_bright = (opt.bright_fraction.clamp(0.0, 1.0) * lit.len() as f32).floor() as usize;
    let drop_bright = drop_bright.min(lit.len() - 4);
    keep.iter_mut().for_each(|k| *k = false);
    for &i in &lit[..lit.len() - drop_bright] {
        keep[i] = true;
    }
    let mut trial = vec![false; q];
    for _ in 0..opt.refits {
        let Some(b) = fit(lights, v, keep) else {
            return;
        };
        let shade: Vec<f64> = lights
            .iter()
            .map(|l| l[0] * b[0] + l[1] * b[1] + l[2] * b[2])
            .collect();
        let mut res: Vec<f64> = (0..q)
            .filter(|&k| keep[k])
            .map(|k| (v[k] - shade[k]).abs())
            .collect();
        res.sort_by(f64::total_cmp);
        let mad = res[res.len() / 2].max(1e-12 * norm(b));
        let bound = f64::from(opt.residual_k) * mad;
        for k in 0..q {
            trial[k] = usable[k] && shade[k] > 0.0 && (v[k] - shade[k]).abs() <= bound;
        }
        if trial.iter().filter(|t| **t).count() < 4 {
            return;
        }
        if trial == keep {
            return;
        }
        keep.copy_from_slice(&trial);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_scenes::sphere;

    fn mean_error(stack: &Stack, pred: &NormalMap, gt: &NormalMap) -> f64 {
        rig_diligent::ErrorStats::compare(pred, gt, &stack.mask)
            .unwrap()
            .mean_deg
    }

    #[test]
    fn least_squares_is_exact_on_lit_lambertian_pixels() {
        let (mut stack, gt) = sphere(12, false);
        // Only pixels every light reaches are exact for plain least squares.
        for ((y, x), m) in stack.mask.indexed_iter_mut() {
            let n = [gt[[y, x, 0]], gt[[y, x, 1]], gt[[y, x, 2]]];
            *m &= stack
                .lights
                .iter()
                .all(|l| n[0] * l[0] + n[1] * l[1] + n[2] * l[2] > 0.0);
        }
        let (n, albedo) = Classical::least_squares()
            .solve_with_albedo(&stack)
            .unwrap();
        assert!(mean_error(&stack, &n, &gt) < 1e-3);
        // Albedo per channel after dividing by the intensities: 0.5 * (0.6 + 0.1 c).
        let (y, x) = (10, 10);
        for c in 0..3 {
            let want = 0.5 * (0.6 + 0.1 * c as f32);
            assert!(
                (albedo[[y, x, c]] - want).abs() < 1e-4,
                "{c}: {}",
                albedo[[y, x, c]]
            );
        }
        // Zero outside the mask.
        assert!(n[[0, 0, 2]] == 0.0 && albedo[[0, 0, 0]] == 0.0);
    }

    #[test]
    fn robust_beats_least_squares_with_shadows_and_highlights() {
        let (stack, gt) = sphere(40, true);
        let ls = mean_error(
            &stack,
            &Classical::least_squares().solve(&stack).unwrap(),
            &gt,
        );
        let rb = mean_error(&stack, &Classical::robust().solve(&stack).unwrap(), &gt);
        assert!(ls > 2.0, "the scene should trouble least squares: {ls}");
        assert!(rb < 0.5 * ls, "robust {rb} vs least squares {ls}");
    }

    /// A pixel's observations under `lights` with normal `n`: diffuse with attached
    /// shadows, plus `spec` times a sharp lobe around the mirror direction.
    fn pixel(lights: &[[f64; 3]], n: [f64; 3], spec: f64) -> Vec<[f64; 3]> {
        lights
            .iter()
            .map(|l| {
                let d = (l[0] * n[0] + l[1] * n[1] + l[2] * n[2]).max(0.0);
                let h = [l[0], l[1], l[2] + 1.0];
                let hn = norm(h);
                let nh = (h[0] * n[0] + h[1] * n[1] + h[2] * n[2]) / hn;
                let v = 0.02 * d + spec * nh.max(0.0).powi(400);
                [v; 3]
            })
            .collect()
    }

    fn ring(q: usize, polar_deg: f64) -> Vec<[f64; 3]> {
        let (s, c) = polar_deg.to_radians().sin_cos();
        (0..q)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / q as f64;
                [s * a.cos(), s * a.sin(), c]
            })
            .collect()
    }

    fn angle(a: [f32; 6], n: [f64; 3]) -> f64 {
        let d = f64::from(a[0]) * n[0] + f64::from(a[1]) * n[1] + f64::from(a[2]) * n[2];
        d.clamp(-1.0, 1.0).acos().to_degrees()
    }

    #[test]
    fn attached_shadows_are_left_out_of_the_near_fit() {
        // 16 lights 40 deg off axis (the rig's ring); a normal 65 deg from the camera is in
        // the attached shadow of about a third of them.
        let lights = ring(16, 40.0);
        let t = 65f64.to_radians();
        let n = [t.sin() * 0.6, t.sin() * 0.8, t.cos()];
        let obs = pixel(&lights, n, 0.0);
        let shadowed = lights
            .iter()
            .filter(|l| l[0] * n[0] + l[1] * n[1] + l[2] * n[2] <= 0.0)
            .count();
        assert!(
            shadowed >= 3,
            "the pixel should have attached shadows: {shadowed}"
        );
        let woodham = fit_pixel(&lights, &obs, &mut [true; 16], Method::LeastSquares, false);
        let near = fit_pixel(&lights, &obs, &mut [true; 16], Method::LeastSquares, true);
        assert!(angle(woodham, n) > 3.0, "{}", angle(woodham, n));
        assert!(angle(near, n) < 0.01, "{}", angle(near, n));
    }

    #[test]
    fn a_highlight_on_black_keeps_woodhams_fit() {
        // Bare metal: no diffuse light, a mirror lobe that catches two LEDs. Leaving out
        // what the first fit calls "facing away" would fit the highlights alone.
        let lights = ring(16, 40.0);
        let t = 20f64.to_radians();
        let n = [t.sin(), 0.0, t.cos()];
        let obs: Vec<[f64; 3]> = pixel(&lights, n, 1.0)
            .into_iter()
            .map(|o| o.map(|v| v + 1e-4))
            .collect();
        let woodham = fit_pixel(&lights, &obs, &mut [true; 16], Method::LeastSquares, false);
        let mut keep = [true; 16];
        let near = fit_pixel(&lights, &obs, &mut keep, Method::LeastSquares, true);
        assert_eq!(near, woodham);
        assert!(keep.iter().all(|k| *k));
    }

    #[test]
    fn singular_lights_give_the_fallback_normal() {
        let (mut stack, _) = sphere(3, false);
        stack.lights = vec![[0.0, 0.0, 1.0]; 3];
        let n = Classical::least_squares().solve(&stack).unwrap();
        assert_eq!(
            [n[[10, 10, 0]], n[[10, 10, 1]], n[[10, 10, 2]]],
            FALLBACK_NORMAL
        );
    }
}
