//! What every solver does before solving: canonical image order (`azimuth-v1`), cropping to
//! the mask, dark-frame subtraction and division by the light intensities, and the per-pixel
//! RMS normalisation of `rms-v1` that the network was trained with (`model/CONTRACT.md`).

use ndarray::{Array2, Array3, Array4, s};
use rig_diligent::Stack;
pub use rig_diligent::window::{Rect, mask_bbox};

use super::error::{Result, SolveError};

/// Name of the preprocessing this module implements, as model cards write it.
pub const PREPROCESS: &str = "rms-v1";
/// Name of the canonical image order this module implements, as model cards write it.
pub const ORDER: &str = "azimuth-v1";

/// Azimuths closer than this (radians) count as equal in `azimuth-v1`.
const AZIMUTH_TIE: f64 = 1e-6;
/// RMS at or below this leaves a pixel at zero in `rms-v1`.
const RMS_FLOOR: f64 = 1e-8;

/// The canonical order `azimuth-v1` of `lights`: indices sorted by azimuth
/// `atan2(l_y, l_x)` ascending; azimuths within 1e-6 rad go by larger `l_z` first, then by
/// original index.
pub fn canonical_order(lights: &[[f32; 3]]) -> Vec<usize> {
    let az: Vec<f64> = lights
        .iter()
        .map(|l| {
            let a = f64::from(l[1]).atan2(f64::from(l[0]));
            // atan2(-0.0, x < 0) is -pi; the contract's range is (-pi, pi].
            if a <= -std::f64::consts::PI {
                std::f64::consts::PI
            } else {
                a
            }
        })
        .collect();
    let mut idx: Vec<usize> = (0..lights.len()).collect();
    // A plain sort with a tolerance in the comparator would not be a total order; sort by
    // azimuth first, then settle runs of near-equal azimuths (chained within the tolerance).
    idx.sort_by(|&a, &b| az[a].total_cmp(&az[b]).then(a.cmp(&b)));
    let mut start = 0;
    while start < idx.len() {
        let mut end = start + 1;
        while end < idx.len() && az[idx[end]] - az[idx[end - 1]] <= AZIMUTH_TIE {
            end += 1;
        }
        idx[start..end].sort_by(|&a, &b| {
            f64::from(lights[b][2])
                .total_cmp(&f64::from(lights[a][2]))
                .then(a.cmp(&b))
        });
        start = end;
    }
    idx
}

/// A stack made ready for a solver: frames in canonical order, cropped, dark frame
/// subtracted and divided by the light intensities (steps 1-3 of `rms-v1`).
#[derive(Clone, Debug)]
pub struct Prepared {
    /// Where the crop sits in the full frame.
    pub region: Rect,
    /// Full frame size (rows, columns).
    pub full: (usize, usize),
    /// `order[j]` is the stack index of prepared frame `j`.
    pub order: Vec<usize>,
    /// Unit light directions in prepared order.
    pub lights: Vec<[f32; 3]>,
    /// Frames, Q x 3 x h x w (the network's layout), 0 outside the mask.
    pub images: Array4<f32>,
    /// The mask inside the crop.
    pub mask: Array2<bool>,
}

impl Prepared {
    /// Prepares `stack`, cropping to the mask's bounding box grown by `margin` pixels (the
    /// network needs its receptive radius around the object to see what the whole frame
    /// would show it), its sides rounded up to multiples of `quantum` where the frame allows.
    /// The stack's lights must be unit vectors ([`Stack::validate`]).
    pub fn new(stack: &Stack, margin: usize, quantum: usize) -> Result<Prepared> {
        check(stack)?;
        let (h, w) = (stack.height(), stack.width());
        let region = mask_bbox(&stack.mask)
            .ok_or_else(|| SolveError::Stack("the mask has no object pixels".into()))?
            .grow(margin, h, w)
            .round_up(quantum, h, w);
        let order = canonical_order(&stack.lights);
        let mask = stack
            .mask
            .slice(s![region.y0..region.y1, region.x0..region.x1])
            .to_owned();
        let (rh, rw) = (region.height(), region.width());
        let mut images = Array4::<f32>::zeros((order.len(), 3, rh, rw));
        let dark = stack
            .dark
            .as_ref()
            .map(|d| d.slice(s![region.y0..region.y1, region.x0..region.x1, ..]));
        for (j, &k) in order.iter().enumerate() {
            let frame = stack.frames[k].slice(s![region.y0..region.y1, region.x0..region.x1, ..]);
            let e = stack.intensities[k];
            for ((y, x), &m) in mask.indexed_iter() {
                if !m {
                    continue;
                }
                for c in 0..3 {
                    let d = dark.as_ref().map_or(0.0, |d| d[[y, x, c]]);
                    images[[j, c, y, x]] = (frame[[y, x, c]] - d).max(0.0) / e[c];
                }
            }
        }
        Ok(Prepared {
            region,
            full: (h, w),
            lights: order.iter().map(|&k| stack.lights[k]).collect(),
            order,
            images,
            mask,
        })
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.order.len()
    }

    /// Whether there are no frames.
    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// Writes a normal map of the crop (h x w x 3) into a zero full-frame map, zero outside
    /// the mask.
    pub fn uncrop(&self, crop: &Array3<f32>) -> Array3<f32> {
        let (h, w) = self.full;
        let mut out = Array3::zeros((h, w, 3));
        let r = self.region;
        for ((y, x), &m) in self.mask.indexed_iter() {
            if m {
                for c in 0..3 {
                    out[[r.y0 + y, r.x0 + x, c]] = crop[[y, x, c]];
                }
            }
        }
        out
    }
}

/// Step 4 of `rms-v1` in place on Q x 3 x h x w frames: each pixel divided by the root mean
/// square over frames and channels, left at zero where that is at most 1e-8.
pub fn rms_normalise(images: &mut Array4<f32>) {
    let (q, c, h, w) = images.dim();
    let n = (q * c) as f64;
    // Plane by plane (contiguous rows), not pixel by pixel across planes: the same sums.
    let mut sum = Array2::<f64>::zeros((h, w));
    for plane in images
        .outer_iter()
        .flat_map(|frame| frame.into_outer_iter())
    {
        ndarray::Zip::from(&mut sum)
            .and(&plane)
            .for_each(|s, &v| *s += f64::from(v).powi(2));
    }
    let scale = sum.mapv(|s| {
        let rms = (s / n).sqrt();
        if rms > RMS_FLOOR {
            (1.0 / rms) as f32
        } else {
            0.0
        }
    });
    for mut frame in images.outer_iter_mut() {
        for mut plane in frame.outer_iter_mut() {
            plane *= &scale;
        }
    }
}

/// The checks every solver needs beyond [`Stack::validate`]'s: frames and sizes agree, the
/// lights are unit vectors.
fn check(stack: &Stack) -> Result<()> {
    if stack.is_empty() {
        return Err(SolveError::Stack("the stack has no frames".into()));
    }
    if stack.names.len() != stack.len()
        || stack.lights.len() != stack.len()
        || stack.intensities.len() != stack.len()
    {
        return Err(SolveError::Stack(format!(
            "{} frames but {} names, {} lights and {} intensities",
            stack.len(),
            stack.names.len(),
            stack.lights.len(),
            stack.intensities.len()
        )));
    }
    let shape = [stack.height(), stack.width(), 3];
    for (name, f) in stack.names.iter().zip(&stack.frames) {
        if f.shape() != shape {
            return Err(SolveError::Stack(format!(
                "frame {name} is {:?}, the mask {}x{}",
                f.shape(),
                shape[0],
                shape[1]
            )));
        }
    }
    if let Some(d) = &stack.dark
        && d.shape() != shape
    {
        return Err(SolveError::Stack(format!(
            "the dark frame is {:?}, the mask {}x{}",
            d.shape(),
            shape[0],
            shape[1]
        )));
    }
    for (k, l) in stack.lights.iter().enumerate() {
        let n = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
        if !n.is_finite() || (n - 1.0).abs() > 1e-3 {
            return Err(SolveError::Stack(format!(
                "light direction {} ({l:?}) is not a unit vector",
                k + 1
            )));
        }
    }
    for (k, e) in stack.intensities.iter().enumerate() {
        if e.iter().any(|v| !v.is_finite() || *v <= 0.0) {
            return Err(SolveError::Stack(format!(
                "light intensity {} ({e:?}) must be finite and positive",
                k + 1
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn azimuth_order_with_ties() {
        let lights = [
            [0.0, 1.0, 0.0],   // +90 deg
            [1.0, 0.0, 0.0],   // 0
            [-1.0, 0.0, 0.0],  // 180 (pi, the top of the range)
            [0.0, -1.0, 0.0],  // -90
            [0.6, 0.0, 0.8],   // 0, higher l_z than light 1
            [0.0, 0.0, 1.0],   // atan2(0, 0) = 0, highest l_z
            [0.6, 1e-8, 0.8],  // within 1e-6 of 0: a tie with 4, later index
            [-0.6, -0.0, 0.8], // atan2 gives -pi: counts as pi, a tie with 2
        ];
        assert_eq!(canonical_order(&lights), vec![3, 5, 4, 6, 1, 0, 7, 2]);
    }

    #[test]
    fn bbox_and_grow() {
        let mut m = Array2::from_elem((10, 12), false);
        assert_eq!(mask_bbox(&m), None);
        m[[2, 3]] = true;
        m[[5, 10]] = true;
        let b = mask_bbox(&m).unwrap();
        assert_eq!(
            b,
            Rect {
                y0: 2,
                x0: 3,
                y1: 6,
                x1: 11
            }
        );
        assert_eq!(
            b.grow(3, 10, 12),
            Rect {
                y0: 0,
                x0: 0,
                y1: 9,
                x1: 12
            }
        );
        // 4 x 8 rounded to 16: rows grow to the bottom edge then upward, columns clip at 12.
        let r = b.round_up(16, 10, 12);
        assert_eq!((r.y0, r.y1, r.x0, r.x1), (0, 10, 0, 12));
        let r = b.round_up(3, 10, 12);
        assert_eq!((r.height() % 3, r.width() % 3), (0, 0));
        assert!(r.y0 <= 2 && r.y1 >= 6 && r.x0 <= 3 && r.x1 >= 11);
    }

    #[test]
    fn rms_is_per_pixel_and_leaves_dark_pixels_zero() {
        let mut a = Array4::from_shape_fn((2, 3, 1, 2), |(k, c, _, x)| {
            if x == 0 { (k * 3 + c + 1) as f32 } else { 0.0 }
        });
        rms_normalise(&mut a);
        let ms: f32 = a.slice(s![.., .., 0, 0]).iter().map(|v| v * v).sum::<f32>() / 6.0;
        assert!((ms - 1.0).abs() < 1e-6);
        assert!(a.slice(s![.., .., 0, 1]).iter().all(|v| *v == 0.0));
    }
}
