//! The evaluation protocol of DiLiGenT: the angle between estimated and true normal at each
//! object pixel, summarised by its mean (the benchmark's figure), median and the fractions
//! under 10 and 20 degrees.

use ndarray::{Array2, Array3};

use crate::{Error, Result};

/// Per-pixel angular error in degrees between `pred` and `gt` (both H x W x 3; vectors are
/// normalised here, a zero prediction counts as 90 degrees), 0 outside `mask`.
pub fn angular_error_map(
    pred: &Array3<f32>,
    gt: &Array3<f32>,
    mask: &Array2<bool>,
) -> Result<Array2<f32>> {
    let (h, w) = mask.dim();
    if pred.dim() != (h, w, 3) || gt.dim() != (h, w, 3) {
        return Err(Error::Inconsistent(format!(
            "prediction {:?}, ground truth {:?} and mask {:?} differ in size",
            pred.shape(),
            gt.shape(),
            mask.shape()
        )));
    }
    let mut out = Array2::zeros((h, w));
    for ((y, x), &m) in mask.indexed_iter() {
        if !m {
            continue;
        }
        let p = [pred[[y, x, 0]], pred[[y, x, 1]], pred[[y, x, 2]]].map(f64::from);
        let g = [gt[[y, x, 0]], gt[[y, x, 1]], gt[[y, x, 2]]].map(f64::from);
        let np = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        let ng = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        let cos = if np > 0.0 && ng > 0.0 && np.is_finite() {
            (p[0] * g[0] + p[1] * g[1] + p[2] * g[2]) / (np * ng)
        } else {
            0.0
        };
        out[[y, x]] = cos.clamp(-1.0, 1.0).acos().to_degrees() as f32;
    }
    Ok(out)
}

/// Summary figures of an angular-error map over the mask.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ErrorStats {
    /// Number of object pixels evaluated.
    pub pixels: usize,
    /// Mean angular error in degrees (DiLiGenT's figure).
    pub mean_deg: f64,
    /// Median angular error in degrees.
    pub median_deg: f64,
    /// Fraction of pixels with error under 10 degrees.
    pub under_10: f64,
    /// Fraction of pixels with error under 20 degrees.
    pub under_20: f64,
}

impl ErrorStats {
    /// Summarises `errors` (degrees) over `mask`.
    pub fn from_map(errors: &Array2<f32>, mask: &Array2<bool>) -> Result<ErrorStats> {
        let mut v: Vec<f64> = errors
            .iter()
            .zip(mask.iter())
            .filter(|(_, m)| **m)
            .map(|(e, _)| f64::from(*e))
            .collect();
        if v.is_empty() {
            return Err(Error::Inconsistent("the mask is empty".into()));
        }
        let n = v.len();
        let mean = v.iter().sum::<f64>() / n as f64;
        let under = |t: f64| v.iter().filter(|e| **e < t).count() as f64 / n as f64;
        let (under_10, under_20) = (under(10.0), under(20.0));
        v.sort_by(f64::total_cmp);
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
        Ok(ErrorStats {
            pixels: n,
            mean_deg: mean,
            median_deg: median,
            under_10,
            under_20,
        })
    }

    /// Compares `pred` with `gt` over `mask` in one call.
    pub fn compare(
        pred: &Array3<f32>,
        gt: &Array3<f32>,
        mask: &Array2<bool>,
    ) -> Result<ErrorStats> {
        Self::from_map(&angular_error_map(pred, gt, mask)?, mask)
    }
}

/// Root mean square of `a - b` over the mask's pixels (0 for an empty mask): the depth
/// error figure.
pub fn rms_over_mask(
    a: &ndarray::Array2<f32>,
    b: &ndarray::Array2<f32>,
    mask: &ndarray::Array2<bool>,
) -> f64 {
    DepthError::compare(a, b, mask).rms
}

/// Depth against the truth over a mask: the absolute error, and the shape's error once the
/// mean offset is taken out (how far the distance is off is a separate question from
/// whether the surface is right: shading fixes the first only weakly).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DepthError {
    /// RMS of `depth - truth`, in the depth's units.
    pub rms: f64,
    /// Mean of `depth - truth`: positive where the estimate lies farther than the truth.
    pub mean_offset: f64,
    /// RMS of `depth - truth` less its mean: the shape's error.
    pub shape_rms: f64,
    /// The truth's range over the mask (largest less smallest).
    pub extent: f64,
}

impl DepthError {
    /// Compares `depth` with `truth` over `mask` (all zero for an empty mask).
    pub fn compare(
        depth: &ndarray::Array2<f32>,
        truth: &ndarray::Array2<f32>,
        mask: &ndarray::Array2<bool>,
    ) -> DepthError {
        let (mut s, mut s2, mut n) = (0.0, 0.0, 0.0);
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for ((d, t), &m) in depth.iter().zip(truth).zip(mask) {
            if m {
                let e = f64::from(*d) - f64::from(*t);
                s += e;
                s2 += e * e;
                n += 1.0;
                lo = lo.min(f64::from(*t));
                hi = hi.max(f64::from(*t));
            }
        }
        if n == 0.0 {
            return DepthError {
                rms: 0.0,
                mean_offset: 0.0,
                shape_rms: 0.0,
                extent: 0.0,
            };
        }
        let mean = s / n;
        DepthError {
            rms: (s2 / n).sqrt(),
            mean_offset: mean,
            shape_rms: (s2 / n - mean * mean).max(0.0).sqrt(),
            extent: hi - lo,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_error_separates_offset_from_shape() {
        let mask = Array2::from_shape_fn((1, 4), |(_, x)| x < 3);
        let truth = Array2::from_shape_vec((1, 4), vec![10.0f32, 12.0, 14.0, 99.0]).unwrap();
        // Shifted by 1, one pixel 3 off on top: errors 1, 1, 4 (mean 2).
        let depth = Array2::from_shape_vec((1, 4), vec![11.0f32, 13.0, 18.0, 0.0]).unwrap();
        let e = DepthError::compare(&depth, &truth, &mask);
        assert!((e.rms - 6f64.sqrt()).abs() < 1e-9, "{e:?}");
        assert!((e.mean_offset - 2.0).abs() < 1e-9, "{e:?}");
        assert!((e.shape_rms - 2f64.sqrt()).abs() < 1e-9, "{e:?}");
        assert_eq!(e.extent, 4.0);
        assert!((e.rms - rms_over_mask(&depth, &truth, &mask)).abs() < 1e-9);
    }

    #[test]
    fn known_angles() {
        let mask = Array2::from_elem((1, 3), true);
        let gt = Array3::from_shape_fn((1, 3, 3), |(_, _, c)| if c == 2 { 1.0 } else { 0.0 });
        let mut pred = gt.clone();
        // 0, 45 and 90 degrees.
        pred[[0, 1, 0]] = 1.0;
        pred[[0, 2, 0]] = 1.0;
        pred[[0, 2, 2]] = 0.0;
        let s = ErrorStats::compare(&pred, &gt, &mask).unwrap();
        assert!((s.mean_deg - 45.0).abs() < 1e-4, "{s:?}");
        assert!((s.median_deg - 45.0).abs() < 1e-4);
        assert!((s.under_10 - 1.0 / 3.0).abs() < 1e-9);
    }

    #[test]
    fn zero_prediction_is_ninety_and_background_is_ignored() {
        let mut mask = Array2::from_elem((1, 2), true);
        mask[[0, 1]] = false;
        let gt = Array3::from_shape_fn((1, 2, 3), |(_, _, c)| if c == 2 { 1.0 } else { 0.0 });
        let pred = Array3::zeros((1, 2, 3));
        let s = ErrorStats::compare(&pred, &gt, &mask).unwrap();
        assert_eq!(s.pixels, 1);
        assert!((s.mean_deg - 90.0).abs() < 1e-4);
    }
}
