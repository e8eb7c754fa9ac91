//! Light intensities from a diffuse white target: a flat card facing the camera (normal
//! +z everywhere) or a matte sphere (normals from its outline). Each pixel of the target
//! seen under light `k` gives `e_k ∝ I_k / (n . l_k)`; the median over the target is
//! robust to dust, texture and the odd saturated pixel. Optionally the same ratio per
//! pixel, smoothed, is each LED's flat field (its uneven beam).

use ndarray::{Array2, Array3};

use super::circle::Circle;
use super::linalg::NormalEquations;
use super::mask::{self, MaskOptions};
use super::sphere::{self, SphereOptions};
use super::{CalibError, Result, morph, raster};

/// The white target.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Target {
    /// A flat card facing the camera.
    #[default]
    Card,
    /// A matte sphere.
    Sphere,
}

/// How the intensities are scaled.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Normalise {
    /// The mean over lights and channels is 1: colour ratios are kept, as in DiLiGenT's
    /// files (the camera's white balance stays in the intensities).
    #[default]
    Mean,
    /// Each channel's mean over lights is 1: the white target becomes white.
    PerChannel,
}

/// Options of [`calibrate_intensities`].
#[derive(Clone, Debug, PartialEq)]
pub struct IntensityOptions {
    /// The target.
    pub target: Target,
    /// The scaling of the result.
    pub normalise: Normalise,
    /// Pixels whose shading `n . l` is below this are not used (dark, noisy, shadowed).
    pub min_shading: f32,
    /// Raw values at or above this are saturated and not used.
    pub saturation: f32,
    /// On a sphere, only pixels within this fraction of the radius are used.
    pub sphere_inner: f64,
    /// The target's pixels, when known (else found: the mask of the folder, the automatic
    /// mask, or the whole frame for a card that fills it).
    pub mask: Option<Array2<bool>>,
}

impl Default for IntensityOptions {
    fn default() -> Self {
        IntensityOptions {
            target: Target::Card,
            normalise: Normalise::Mean,
            min_shading: 0.2,
            saturation: 0.98,
            sphere_inner: 0.92,
            mask: None,
        }
    }
}

/// Where the target's pixels came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RegionSource {
    /// The given mask.
    Mask,
    /// The automatic mask.
    Auto,
    /// The whole frame (a card filling the view).
    WholeFrame,
    /// The disk inside a sphere's outline.
    Sphere,
}

/// Measured intensities.
#[derive(Clone, Debug)]
pub struct IntensityCalibration {
    /// Relative RGB intensity per light, normalised as asked.
    pub intensities: Vec<[f32; 3]>,
    /// The median of `I / (n . l)` per light and channel, in full-scale units.
    pub raw: Vec<[f64; 3]>,
    /// Relative spread over the target per light and channel (1.4826 MAD / median): the
    /// beam's unevenness plus noise; a flat field is worth it when this is large.
    pub spread: Vec<[f64; 3]>,
    /// Pixels used per light.
    pub pixels: Vec<usize>,
    /// The target's pixels.
    pub region: Array2<bool>,
    /// Where they came from.
    pub source: RegionSource,
    /// The sphere's outline, for a sphere target.
    pub sphere: Option<Circle>,
}

/// The target's normal at a pixel.
fn normal_at(sphere: Option<Circle>, x: usize, y: usize) -> [f32; 3] {
    match sphere {
        None => [0.0, 0.0, 1.0],
        Some(c) => {
            let n = super::highlight::sphere_normal(c, x as f64, y as f64);
            [n[0] as f32, n[1] as f32, n[2] as f32]
        }
    }
}

fn unit(l: [f32; 3]) -> Result<[f32; 3]> {
    let n = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
    if !(n.is_finite() && n > 1e-6) {
        return Err(CalibError::Inconsistent(format!(
            "{l:?} is not a direction"
        )));
    }
    Ok([l[0] / n, l[1] / n, l[2] / n])
}

/// Finds the target's pixels (and a sphere's outline).
fn target_region(
    frames: &[Array3<f32>],
    dark: Option<&Array3<f32>>,
    given: Option<&Array2<bool>>,
    opts: &IntensityOptions,
) -> Result<(Array2<bool>, RegionSource, Option<Circle>)> {
    let (h, w) = raster::check_frames(frames, dark)?;
    if let Some(m) = given
        && m.dim() != (h, w)
    {
        return Err(CalibError::Inconsistent(format!(
            "the mask is {}x{}, the frames {h}x{w}",
            m.nrows(),
            m.ncols()
        )));
    }
    match opts.target {
        Target::Sphere => {
            let spheres = sphere::find_spheres(frames, dark, given, &SphereOptions::default())?;
            let c = spheres
                .iter()
                .map(|s| s.circle())
                .max_by(|a, b| a.r.total_cmp(&b.r))
                .expect("find_spheres returns at least one");
            let inner = opts.sphere_inner;
            let region =
                Array2::from_shape_fn((h, w), |(y, x)| c.rel_distance(x as f64, y as f64) <= inner);
            Ok((region, RegionSource::Sphere, Some(c)))
        }
        Target::Card => {
            if let Some(m) = given {
                // Away from the card's edge, where pixels mix card and background.
                return Ok((morph::erode(m, 2.0), RegionSource::Mask, None));
            }
            match mask::auto_mask(frames, dark, &MaskOptions::default()) {
                Ok(a) => Ok((morph::erode(&a.mask, 2.0), RegionSource::Auto, None)),
                Err(CalibError::NoContrast(_)) => Ok((
                    Array2::from_elem((h, w), true),
                    RegionSource::WholeFrame,
                    None,
                )),
                Err(e) => Err(e),
            }
        }
    }
}

/// Measures each light's relative intensity per channel from frames of a white target,
/// given the lights' directions (one per frame). `dark` is subtracted when given.
pub fn calibrate_intensities(
    frames: &[Array3<f32>],
    dark: Option<&Array3<f32>>,
    lights: &[[f32; 3]],
    opts: &IntensityOptions,
) -> Result<IntensityCalibration> {
    raster::check_frames(frames, dark)?;
    if lights.len() != frames.len() {
        return Err(CalibError::Inconsistent(format!(
            "{} frames but {} light directions",
            frames.len(),
            lights.len()
        )));
    }
    let (region, source, sphere) = target_region(frames, dark, opts.mask.as_ref(), opts)?;
    let mut raw = Vec::with_capacity(frames.len());
    let mut spread = Vec::with_capacity(frames.len());
    let mut pixels = Vec::with_capacity(frames.len());
    for (k, (f, &l)) in frames.iter().zip(lights).enumerate() {
        let l = unit(l)?;
        let mut ratios: [Vec<f32>; 3] = Default::default();
        for ((y, x), &inside) in region.indexed_iter() {
            if !inside {
                continue;
            }
            let n = normal_at(sphere, x, y);
            let s = n[0] * l[0] + n[1] * l[1] + n[2] * l[2];
            if s < opts.min_shading {
                continue;
            }
            let v = [f[[y, x, 0]], f[[y, x, 1]], f[[y, x, 2]]];
            if v.iter().any(|&c| c >= opts.saturation) {
                continue;
            }
            for c in 0..3 {
                let d = dark.map_or(0.0, |d| d[[y, x, c]]);
                ratios[c].push((v[c] - d) / s);
            }
        }
        let n = ratios[0].len();
        if n < 50 {
            return Err(CalibError::TooFew(format!(
                "light {}: only {n} target pixels are lit (n . l >= {}) and unsaturated",
                k + 1,
                opts.min_shading
            )));
        }
        let mut m = [0.0f64; 3];
        let mut sp = [0.0f64; 3];
        for c in 0..3 {
            let med = raster::median(&mut ratios[c]).unwrap_or(0.0);
            let mut dev: Vec<f32> = ratios[c].iter().map(|r| (r - med).abs()).collect();
            let mad = raster::median(&mut dev).unwrap_or(0.0);
            m[c] = f64::from(med);
            sp[c] = if med > 0.0 {
                1.4826 * f64::from(mad) / f64::from(med)
            } else {
                f64::INFINITY
            };
        }
        if m.iter().any(|v| v.is_nan() || *v <= 0.0) {
            return Err(CalibError::TooFew(format!(
                "light {}: the target is black under it ({m:?}); is the LED on?",
                k + 1
            )));
        }
        raw.push(m);
        spread.push(sp);
        pixels.push(n);
    }
    let intensities = normalise(&raw, opts.normalise);
    Ok(IntensityCalibration {
        intensities,
        raw,
        spread,
        pixels,
        region,
        source,
        sphere,
    })
}

/// Scales raw intensities as asked.
pub fn normalise(raw: &[[f64; 3]], how: Normalise) -> Vec<[f32; 3]> {
    let q = raw.len().max(1) as f64;
    match how {
        Normalise::Mean => {
            let mean = raw.iter().flatten().sum::<f64>() / (3.0 * q);
            raw.iter().map(|r| r.map(|v| (v / mean) as f32)).collect()
        }
        Normalise::PerChannel => {
            let mut mean = [0.0; 3];
            for r in raw {
                for c in 0..3 {
                    mean[c] += r[c] / q;
                }
            }
            raw.iter()
                .map(|r| [0, 1, 2].map(|c| (r[c] / mean[c]) as f32))
                .collect()
        }
    }
}

/// Monomials `u^i v^j`, `i + j <= degree`.
fn monomials(u: f64, v: f64, degree: usize, out: &mut Vec<f64>) {
    out.clear();
    for total in 0..=degree {
        for j in 0..=total {
            out.push(u.powi((total - j) as i32) * v.powi(j as i32));
        }
    }
}

/// Each light's flat field: per pixel and channel, the target's `I / (n . l)` over the
/// light's [`IntensityCalibration::raw`] intensity, smoothed by a least-squares polynomial
/// of `degree` in the image coordinates (fitted on the target, evaluated everywhere and
/// clamped to 0.1..10). H x W x 3 per light, about 1 on average over the target: frame
/// `k` divided by `intensity_k * flat_k` is as if every LED lit the field evenly.
pub fn flat_fields(
    frames: &[Array3<f32>],
    dark: Option<&Array3<f32>>,
    lights: &[[f32; 3]],
    cal: &IntensityCalibration,
    degree: usize,
    min_shading: f32,
    saturation: f32,
) -> Result<Vec<Array3<f32>>> {
    let (h, w) = raster::check_frames(frames, dark)?;
    if cal.region.dim() != (h, w) || lights.len() != frames.len() || cal.raw.len() != frames.len() {
        return Err(CalibError::Inconsistent(
            "the calibration does not belong to these frames".into(),
        ));
    }
    let (hu, hv) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let coord = |x: usize, y: usize| ((x as f64 - hu) / hu.max(1.0), (y as f64 - hv) / hv.max(1.0));
    let n_terms = (degree + 1) * (degree + 2) / 2;
    let inside = cal.region.iter().filter(|&&b| b).count();
    let stride = (inside / 40_000).max(1);
    let mut basis = Vec::with_capacity(n_terms);
    let mut out = Vec::with_capacity(frames.len());
    for (k, (f, &l)) in frames.iter().zip(lights).enumerate() {
        let l = unit(l)?;
        let mut systems = [
            NormalEquations::new(n_terms),
            NormalEquations::new(n_terms),
            NormalEquations::new(n_terms),
        ];
        let mut used = 0usize;
        for (i, ((y, x), _)) in cal.region.indexed_iter().filter(|(_, b)| **b).enumerate() {
            if i % stride != 0 {
                continue;
            }
            let n = normal_at(cal.sphere, x, y);
            let s = n[0] * l[0] + n[1] * l[1] + n[2] * l[2];
            if s < min_shading || (0..3).any(|c| f[[y, x, c]] >= saturation) {
                continue;
            }
            let (u, v) = coord(x, y);
            monomials(u, v, degree, &mut basis);
            for c in 0..3 {
                let d = dark.map_or(0.0, |d| d[[y, x, c]]);
                let r = f64::from((f[[y, x, c]] - d) / s) / cal.raw[k][c];
                systems[c].add(&basis, r, 1.0);
            }
            used += 1;
        }
        if used < 4 * n_terms {
            return Err(CalibError::TooFew(format!(
                "light {}: {used} usable pixels for a flat field of {n_terms} terms",
                k + 1
            )));
        }
        let coeffs: Vec<Vec<f64>> = systems
            .iter()
            .map(|s| s.solve())
            .collect::<Option<_>>()
            .ok_or_else(|| {
                CalibError::TooFew(format!(
                    "light {}: the target does not span the frame enough for a degree-{degree} fit",
                    k + 1
                ))
            })?;
        let mut map = Array3::<f32>::zeros((h, w, 3));
        for y in 0..h {
            for x in 0..w {
                let (u, v) = coord(x, y);
                monomials(u, v, degree, &mut basis);
                for c in 0..3 {
                    let val: f64 = basis.iter().zip(&coeffs[c]).map(|(b, a)| b * a).sum();
                    map[[y, x, c]] = val.clamp(0.1, 10.0) as f32;
                }
            }
        }
        out.push(map);
    }
    Ok(out)
}
