//! Near-field photometric stereo: every pixel lit from its own surface point, and depth.
//!
//! With a rig model (`rig_model.json`), light k reaches the surface point X of a pixel from
//! the direction `l_k = normalize(P_k - X)` with the irradiance
//! `E_k = e_k r0^2 cos(theta)^mu / |P_k - X|^2`; X depends on the depth. [`reconstruct`]
//! alternates: normals from the lighting of the current depth (at first a plane at the
//! working distance), depth from the normals ([`crate::integrate`]), the depth's distance
//! fitted to the images, lighting again, until the normals change by less than a tolerance.
//! Each round is reported ([`Report`]).
//!
//! How a solver uses the per-pixel lighting is [`crate::Solver::solve_near`]'s business:
//! the classical fits take per-pixel `l_k` and divide by `E_k`; the network gets the frames
//! divided by `E_k` and, with a `mtpscnn-onnx/2` model, every pixel's own `l_k` as its
//! lighting map ([`light_maps`]); a `mtpscnn-onnx/1` model takes one direction per frame,
//! the one seen from the object's mean point.

use ndarray::{Array2, Array3};
use rig_diligent::rig_model::{CameraModel, RigModel};
use rig_diligent::{NormalMap, Stack};
use serde::{Deserialize, Serialize};

use crate::Solver;
use crate::error::{Result, SolveError};
use crate::integrate::{IntegrateOptions, integrate};

/// Which lighting model a reconstruction uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Lighting {
    /// Near lights when the stack carries a rig model, else distant.
    #[default]
    Auto,
    /// The directions and intensities of the light files, one per frame.
    Distant,
    /// The rig model's LEDs, per pixel (an error without a rig model).
    Near,
}

impl std::str::FromStr for Lighting {
    type Err = SolveError;

    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "auto" => Ok(Lighting::Auto),
            "distant" => Ok(Lighting::Distant),
            "near" => Ok(Lighting::Near),
            _ => Err(SolveError::Lights(format!(
                "lighting {s:?}: auto, distant or near"
            ))),
        }
    }
}

impl std::fmt::Display for Lighting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Lighting::Auto => "auto",
            Lighting::Distant => "distant",
            Lighting::Near => "near",
        })
    }
}

/// How [`reconstruct`] runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Options {
    /// Which lighting model.
    pub lighting: Lighting,
    /// Rounds of the near-field alternation at most.
    pub max_iterations: usize,
    /// Stop when the mean normal change of a round is below this, degrees.
    pub tolerance_deg: f64,
    /// Fit the depth's distance from the camera to the images each round (the near-field
    /// model fixes it; off: the mean depth stays at the working distance).
    pub fit_distance: bool,
    /// Depth integration.
    pub integrate: IntegrateOptions,
    /// Integrate depth at all (off: normals only).
    pub depth: bool,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            lighting: Lighting::Auto,
            max_iterations: 8,
            tolerance_deg: 0.05,
            fit_distance: true,
            integrate: IntegrateOptions::default(),
            depth: true,
        }
    }
}

/// One round of the alternation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Round {
    /// Mean angle between this round's normals and the last round's, degrees (0 for the
    /// first round).
    pub change_deg: f64,
    /// Mean depth over the mask after the round, millimetres.
    pub mean_depth_mm: f64,
    /// Mean relative residual of a Lambertian fit under the round's lighting (the quantity
    /// the distance fit minimises); none when no pixel could be fitted (a dark stack).
    pub residual: Option<f64>,
}

/// What the near-field alternation did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// The lighting model used (`distant` or `near`).
    pub lighting: String,
    /// The rounds, in order.
    pub rounds: Vec<Round>,
    /// Whether the last round's change fell under the tolerance.
    pub converged: bool,
    /// How depth is measured (`mm along the camera axis`, or `px` without a rig model).
    pub depth_units: String,
}

/// Normals, and depth when it was integrated.
#[derive(Clone, Debug)]
pub struct Reconstruction {
    /// Unit normals, H x W x 3, zero outside the mask.
    pub normals: NormalMap,
    /// Depth along the camera axis, H x W, zero outside the mask: millimetres with a rig
    /// model, else pixels (an orthographic camera of unit pitch at zero).
    pub depth: Option<Array2<f32>>,
    /// The camera the depth is seen through (a unit-pitch orthographic one without a rig
    /// model), for meshes.
    pub camera: CameraModel,
    /// What happened.
    pub report: Report,
}

/// The camera of a stack: its rig model's, or an orthographic one of unit pitch whose
/// depth zero is the image plane.
pub fn camera_of(stack: &Stack) -> CameraModel {
    match &stack.rig {
        Some(r) => r.camera.clone(),
        None => CameraModel::Orthographic {
            width: stack.width(),
            height: stack.height(),
            mm_per_pixel: 1.0,
            position_mm: [0.0, 0.0, 0.0],
        },
    }
}

/// Solves `stack` with `solver` under the lighting `options` chooses, and integrates depth.
pub fn reconstruct(
    solver: &dyn Solver,
    stack: &Stack,
    options: &Options,
) -> Result<Reconstruction> {
    reconstruct_cancellable(solver, stack, options, &|| false)
}

/// [`reconstruct`], stopping with [`SolveError::Cancelled`] before any round once
/// `cancelled` says so (a client that went away: its solve need not finish).
pub fn reconstruct_cancellable(
    solver: &dyn Solver,
    stack: &Stack,
    options: &Options,
    cancelled: &dyn Fn() -> bool,
) -> Result<Reconstruction> {
    reconstruct_from(solver, stack, options, None, cancelled)
}

/// [`reconstruct_cancellable`] whose near-field alternation starts from `start` (depth along
/// the camera axis, millimetres, H x W, positive on the mask: the depth of an earlier pass
/// or another sensor) instead of the working-distance plane. With one round
/// (`max_iterations = 1`) the normals are those of the lighting at that depth: given the
/// true depth, what the solver reaches with exact per-pixel lighting. A start depth needs
/// near lighting: under distant lights it would change nothing, so it is an error.
pub fn reconstruct_from(
    solver: &dyn Solver,
    stack: &Stack,
    options: &Options,
    start: Option<&Array2<f32>>,
    cancelled: &dyn Fn() -> bool,
) -> Result<Reconstruction> {
    if let Some(d) = start {
        check_start(d, &stack.mask)?;
    }
    if cancelled() {
        return Err(SolveError::Cancelled);
    }
    let near = match (options.lighting, &stack.rig) {
        (Lighting::Distant, _) | (Lighting::Auto, None) => None,
        (_, Some(rig)) => Some(rig),
        (Lighting::Near, None) => {
            return Err(SolveError::Stack(
                "near lighting needs a rig model (rig_model.json) with the stack".into(),
            ));
        }
    };
    if start.is_some() && near.is_none() {
        return Err(SolveError::Stack(
            "a start depth lights pixels from the rig model: it needs near lighting and \
             rig_model.json"
                .into(),
        ));
    }
    let camera = camera_of(stack);
    let Some(rig) = near else {
        let normals = solver.solve(stack)?;
        let depth = if options.depth {
            // Without a rig model: a unit-pitch orthographic camera, depths in pixels, offset
            // by the image size so that they stay positive.
            let base = stack
                .rig
                .as_ref()
                .map_or(stack.height().max(stack.width()) as f64, |r| {
                    r.working_distance_mm
                });
            let reference = stack.mask.mapv(|m| if m { base as f32 } else { 0.0 });
            Some(integrate(
                &normals,
                &stack.mask,
                &camera,
                &reference,
                &options.integrate,
            )?)
        } else {
            None
        };
        return Ok(Reconstruction {
            normals,
            depth,
            camera,
            report: Report {
                lighting: "distant".into(),
                rounds: Vec::new(),
                converged: true,
                depth_units: if stack.rig.is_some() { "mm" } else { "px" }.into(),
            },
        });
    };
    let mask = &stack.mask;
    let mut depth = match start {
        Some(d) => ndarray::Zip::from(d)
            .and(mask)
            .map_collect(|&d, &m| if m { d } else { 0.0 }),
        None => mask.mapv(|m| {
            if m {
                rig.working_distance_mm as f32
            } else {
                0.0
            }
        }),
    };
    let mut report = Report {
        lighting: "near".into(),
        depth_units: "mm".into(),
        ..Report::default()
    };
    let mut last: Option<NormalMap> = None;
    let mut normals = None;
    for round in 0..options.max_iterations.max(1) {
        if round > 0 && cancelled() {
            return Err(SolveError::Cancelled);
        }
        let n = solver.solve_near(stack, rig, &depth)?;
        let change = last
            .as_ref()
            .map_or(f64::INFINITY, |l| mean_angle(l, &n, mask));
        let integrated = integrate(&n, mask, &rig.camera, &depth, &options.integrate)?;
        depth = if options.fit_distance {
            fit_distance(stack, rig, &integrated)
        } else {
            integrated
        };
        report.rounds.push(Round {
            change_deg: if change.is_finite() { change } else { 0.0 },
            mean_depth_mm: mean_over(&depth, mask),
            residual: Some(lambertian_residual(stack, rig, &depth, 1.0)).filter(|r| r.is_finite()),
        });
        last = Some(n.clone());
        normals = Some(n);
        if change < options.tolerance_deg {
            report.converged = true;
            break;
        }
    }
    let normals = normals.expect("at least one round ran");
    Ok(Reconstruction {
        normals,
        depth: options.depth.then_some(depth),
        camera: rig.camera.clone(),
        report,
    })
}

/// A start depth must cover the mask with finite, positive millimetres.
fn check_start(depth: &Array2<f32>, mask: &Array2<bool>) -> Result<()> {
    if depth.dim() != mask.dim() {
        return Err(SolveError::Stack(format!(
            "the start depth is {:?}, the stack {:?}",
            depth.dim(),
            mask.dim()
        )));
    }
    let bad = depth
        .iter()
        .zip(mask)
        .filter(|&(d, &m)| m && !(d.is_finite() && *d > 0.0))
        .count();
    if bad > 0 {
        return Err(SolveError::Stack(format!(
            "the start depth has no positive millimetres at {bad} object pixels"
        )));
    }
    Ok(())
}

/// The frames divided by each pixel's irradiance from the rig model at `depth` (dark frame
/// subtracted), with unit intensities and the directions seen from the object's mean
/// point: what a solver that takes one direction per frame gets under near lights.
pub fn normalised_stack(stack: &Stack, rig: &RigModel, depth: &Array2<f32>) -> Stack {
    let (h, w) = (stack.height(), stack.width());
    let mut frames = vec![Array3::<f32>::zeros((h, w, 3)); stack.len()];
    // Scale so values stay in the frames' range (the network renormalises anyway).
    let centre = mean_point(stack, rig, depth);
    let e0: Vec<[f64; 3]> = (0..stack.len())
        .map(|k| rig.incidence(k, centre).irradiance)
        .collect();
    for ((y, x), p) in surface_points(&stack.mask, rig, depth) {
        for (k, f) in frames.iter_mut().enumerate() {
            let e = rig.incidence(k, p).irradiance;
            for c in 0..3 {
                let d = stack.dark.as_ref().map_or(0.0, |d| d[[y, x, c]]);
                let v = (stack.frames[k][[y, x, c]] - d).max(0.0);
                f[[y, x, c]] = if e[c] > 1e-12 {
                    (f64::from(v) * e0[k][c].max(1e-12) / e[c]) as f32
                } else {
                    0.0
                };
            }
        }
    }
    Stack {
        names: stack.names.clone(),
        frames,
        lights: rig.directions_at(centre),
        intensities: e0.iter().map(|e| e.map(|v| v.max(1e-12) as f32)).collect(),
        mask: stack.mask.clone(),
        dark: None,
        rig: None,
    }
}

/// Each frame's unit direction toward its LED at every pixel of `mask` (zero elsewhere),
/// H x W x 3 per frame: the per-pixel lighting maps of a `mtpscnn-onnx/2` network.
pub fn light_maps(mask: &Array2<bool>, rig: &RigModel, depth: &Array2<f32>) -> Vec<Array3<f32>> {
    let (h, w) = mask.dim();
    let mut maps = vec![Array3::<f32>::zeros((h, w, 3)); rig.len()];
    for ((y, x), p) in surface_points(mask, rig, depth) {
        for (k, map) in maps.iter_mut().enumerate() {
            let l = rig.incidence(k, p).direction;
            for c in 0..3 {
                map[[y, x, c]] = l[c] as f32;
            }
        }
    }
    maps
}

/// Every pixel of `mask` with its surface point at `depth` (millimetres, the rig's frame).
fn surface_points<'a>(
    mask: &'a Array2<bool>,
    rig: &'a RigModel,
    depth: &'a Array2<f32>,
) -> impl Iterator<Item = ((usize, usize), [f64; 3])> + 'a {
    mask.indexed_iter()
        .filter(|(_, m)| **m)
        .map(move |((y, x), _)| {
            let p = rig
                .camera
                .point(y as f64, x as f64, f64::from(depth[[y, x]]));
            ((y, x), p)
        })
}

/// The mean surface point of the object at `depth`.
pub fn mean_point(stack: &Stack, rig: &RigModel, depth: &Array2<f32>) -> [f64; 3] {
    let (mut s, mut n) = ([0.0f64; 3], 0.0);
    for (_, p) in surface_points(&stack.mask, rig, depth) {
        for c in 0..3 {
            s[c] += p[c];
        }
        n += 1.0;
    }
    if n == 0.0 {
        return rig.working_point();
    }
    s.map(|v| v / n)
}

/// `depth` moved along the camera axis (orthographic: shifted; pinhole: scaled) to where a
/// Lambertian fit of the images under the rig's lights leaves the least residual.
fn fit_distance(stack: &Stack, rig: &RigModel, depth: &Array2<f32>) -> Array2<f32> {
    let perspective = matches!(rig.camera, CameraModel::Pinhole { .. });
    let wd = rig.working_distance_mm;
    let moved = |t: f64| -> Array2<f32> {
        if perspective {
            depth.mapv(|d| (f64::from(d) * t) as f32)
        } else {
            let mut out = depth.clone();
            for (o, &m) in out.iter_mut().zip(&stack.mask) {
                if m {
                    *o = (f64::from(*o) + t) as f32;
                }
            }
            out
        }
    };
    let cost = |t: f64| lambertian_residual(stack, rig, &moved(t), 0.25);
    // Search a third of the working distance either way per round, and never leave
    // 0.4-1.6 working distances in all (a part that fits no Lambertian model, metal say,
    // must not walk the depth away round after round): coarse, then golden section.
    // The part rests on or above the plane the working distance names (the table): its
    // farthest point stays within FARTHEST of it.
    let m = mean_over(depth, &stack.mask).max(1e-6);
    let far = max_over(depth, &stack.mask).max(1e-6);
    let (lo, hi, identity) = if perspective {
        let beyond = FARTHEST * wd / far;
        let lo = (0.4 * wd / m).max(0.67).min(beyond);
        (lo, (1.6 * wd / m).min(1.5).min(beyond), 1.0f64.min(beyond))
    } else {
        let beyond = FARTHEST * wd - far;
        let lo = (0.4 * wd - m).max(-wd / 3.0).min(beyond);
        (
            lo,
            (1.6 * wd - m).min(wd / 3.0).min(beyond),
            0.0f64.min(beyond),
        )
    };
    if lo >= hi {
        return moved(identity);
    }
    let steps = 24;
    let grid: Vec<f64> = (0..=steps)
        .map(|i| lo + (hi - lo) * i as f64 / steps as f64)
        .collect();
    let costs: Vec<f64> = grid.iter().map(|&t| cost(t)).collect();
    let best = (0..grid.len())
        .min_by(|&a, &b| costs[a].total_cmp(&costs[b]))
        .unwrap_or(0);
    // A part no Lambertian fit explains (bare metal) says nothing about its distance:
    // leave it where it is rather than follow the noise of a meaningless residual.
    if costs[best].is_nan() || costs[best] > MAX_DISTANCE_FIT_RESIDUAL {
        return moved(identity);
    }
    let (mut a, mut b) = (grid[best.saturating_sub(1)], grid[(best + 1).min(steps)]);
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
    let (mut fc, mut fd) = (cost(c), cost(d));
    for _ in 0..20 {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = cost(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = cost(d);
        }
    }
    let t = 0.5 * (a + b);
    // Shading fixes the distance only weakly (the LEDs' fall-off over a part's depth), and
    // gloss or cast shadows can put the residual's minimum anywhere in a flat valley: move
    // only where the minimum is clearly one, the residual rising by MIN_DISTANCE_SHARPNESS
    // (relative) a fifth of the distance either side of it.
    let (near, far) = if perspective {
        (t * 0.8, t * 1.25)
    } else {
        (t - 0.2 * (m + t), t + 0.25 * (m + t))
    };
    let c = cost(t);
    let sharpness = (0.5 * (cost(near) + cost(far)) - c) / c.max(1e-12);
    if sharpness.is_nan() || sharpness < MIN_DISTANCE_SHARPNESS {
        return moved(identity);
    }
    moved(t)
}

/// Mean over (a subsample of at most ~3000) object pixels of the relative residual of a
/// Lambertian least-squares fit to the grey values divided by the irradiance at `depth`.
/// Each pixel leaves out its clipped values, its shadows (under 5 % of its brightest
/// value; a median-relative bound would keep the noise of many shadowed frames) and its
/// brightest tenth (highlights). `stride_scale` below 1 subsamples more sparsely.
fn lambertian_residual(
    stack: &Stack,
    rig: &RigModel,
    depth: &Array2<f32>,
    stride_scale: f64,
) -> f64 {
    let pixels: Vec<(usize, usize)> = stack
        .mask
        .indexed_iter()
        .filter(|(_, m)| **m)
        .map(|(p, _)| p)
        .collect();
    let target = (3000.0 * stride_scale).max(200.0) as usize;
    let stride = (pixels.len() / target).max(1);
    let q = stack.len();
    let (mut sum, mut n) = (0.0, 0.0);
    for &(y, x) in pixels.iter().step_by(stride) {
        let p = rig
            .camera
            .point(y as f64, x as f64, f64::from(depth[[y, x]]));
        let mut obs: Vec<([f64; 3], f64)> = Vec::with_capacity(q);
        for k in 0..q {
            let inc = rig.incidence(k, p);
            let mut v = 0.0;
            let mut ok = !crate::classical::saturated(&stack.frames[k], y, x);
            for (c, wgt) in crate::classical::GREY.iter().enumerate() {
                let d = stack.dark.as_ref().map_or(0.0, |d| d[[y, x, c]]);
                let i = f64::from((stack.frames[k][[y, x, c]] - d).max(0.0));
                if inc.irradiance[c] <= 1e-12 {
                    ok = false;
                    break;
                }
                v += wgt * i / inc.irradiance[c];
            }
            if ok {
                obs.push((inc.direction, v));
            }
        }
        let brightest = obs.iter().map(|o| o.1).fold(0.0, f64::max);
        obs.retain(|o| o.1 > SHADOW * brightest);
        obs.sort_by(|a, b| a.1.total_cmp(&b.1));
        let kept = &obs[..obs.len() - obs.len() / 10];
        if kept.len() < 4 {
            continue;
        }
        let lights: Vec<[f64; 3]> = kept.iter().map(|o| o.0).collect();
        let values: Vec<f64> = kept.iter().map(|o| o.1).collect();
        let keep = vec![true; kept.len()];
        let Some(b) = crate::classical::fit(&lights, &values, &keep) else {
            continue;
        };
        let (mut r, mut t) = (0.0, 0.0);
        for (l, v) in lights.iter().zip(&values) {
            let s = l[0] * b[0] + l[1] * b[1] + l[2] * b[2];
            r += (v - s).powi(2);
            t += v * v;
        }
        if t > 0.0 {
            sum += r / t;
            n += 1.0;
        }
    }
    if n == 0.0 { f64::INFINITY } else { sum / n }
}

/// The distance fit moves depth only where the best Lambertian residual is below this
/// (matte and glossy parts reach 3e-5 to 6e-4 on rig-sim's scenes; metal lies far above).
const MAX_DISTANCE_FIT_RESIDUAL: f64 = 0.01;

/// The distance fit keeps a part's farthest point within this many working distances.
const FARTHEST: f64 = 1.05;

/// How much (relative) the distance fit's residual must rise a fifth of the distance either
/// side of its minimum for the fit to move the depth there.
const MIN_DISTANCE_SHARPNESS: f64 = 0.05;

/// Observations under this fraction of a pixel's brightest are shadows to the distance fit.
const SHADOW: f64 = 0.05;

/// Mean angle between two normal maps over the mask, degrees.
pub fn mean_angle(a: &NormalMap, b: &NormalMap, mask: &Array2<bool>) -> f64 {
    let (mut s, mut n) = (0.0, 0.0);
    for ((y, x), &m) in mask.indexed_iter() {
        if m {
            let d: f64 = (0..3)
                .map(|c| f64::from(a[[y, x, c]]) * f64::from(b[[y, x, c]]))
                .sum();
            s += d.clamp(-1.0, 1.0).acos().to_degrees();
            n += 1.0;
        }
    }
    if n == 0.0 { 0.0 } else { s / n }
}

fn max_over(a: &Array2<f32>, mask: &Array2<bool>) -> f64 {
    a.iter()
        .zip(mask)
        .filter(|(_, m)| **m)
        .fold(0.0f64, |acc, (v, _)| acc.max(f64::from(*v)))
}

fn mean_over(a: &Array2<f32>, mask: &Array2<bool>) -> f64 {
    let (mut s, mut n) = (0.0, 0.0);
    for (v, &m) in a.iter().zip(mask) {
        if m {
            s += f64::from(*v);
            n += 1.0;
        }
    }
    if n == 0.0 { 0.0 } else { s / n }
}
