//! Defects: pixels whose detrended height stands out of the part's own relief, grouped into
//! connected regions.
//!
//! The score of a pixel is its detrended height over the robust spread of the detrended
//! height across the part (1.4826 x the median absolute deviation: the standard deviation
//! of a clean surface's noise, untouched by the defects themselves). A pixel is defective
//! when its score reaches the threshold and its relief the minimum height. Pixels near the
//! outline are not scored: a part's edges (chamfers, rounded rims) and the integration's
//! boundary errors are relief too, but not defects.

use ndarray::Array2;
use serde::{Deserialize, Serialize};

/// One connected defect.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Defect {
    /// 1-based, in scan order of the first pixel.
    pub id: usize,
    /// `dent` (below the surroundings: scratches, pits) or `bump`.
    pub kind: String,
    /// Pixels.
    pub area_px: usize,
    /// Square millimetres, when the pixel pitch is known.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub area_mm2: Option<f64>,
    /// Centroid, (column, row) pixels.
    pub centroid_px: [f64; 2],
    /// Bounding box, `[col0, row0, col1, row1]`, inclusive.
    pub bbox_px: [usize; 4],
    /// The detrended height of largest magnitude, signed (negative: a dent), in the
    /// length unit.
    pub peak_height: f64,
    /// The largest score.
    pub max_score: f64,
}

/// The defect map of a part.
#[derive(Clone, Debug)]
pub struct DefectMap {
    /// Per pixel, |detrended height| / spread; 0 where not scored (off the part, the rim).
    pub score: Array2<f32>,
    /// The defective pixels.
    pub defective: Array2<bool>,
    /// The defects, largest first.
    pub defects: Vec<Defect>,
    /// The spread the score divides by, in the length unit.
    pub spread: f64,
}

/// Finds defects in `relief` (detrended height, H x W) over the pixels of `scored` (the
/// object less its rim). `pitch_mm`: the pixel pitch, for areas in mm^2.
pub fn find(
    relief: &Array2<f32>,
    scored: &Array2<bool>,
    threshold: f32,
    min_height: f32,
    min_area_px: usize,
    pitch_mm: Option<f64>,
) -> DefectMap {
    let (h, w) = scored.dim();
    let mut values: Vec<f32> = relief
        .indexed_iter()
        .filter(|(i, _)| scored[*i])
        .map(|(_, v)| *v)
        .collect();
    let spread = robust_spread(&mut values);
    // A noise-free surface has no spread: fall back to a tiny one so that the threshold
    // (and `min_height`) still decide.
    let s = spread.max(1e-9) as f32;
    let score = Array2::from_shape_fn(
        (h, w),
        |i| if scored[i] { relief[i].abs() / s } else { 0.0 },
    );
    let candidates = Array2::from_shape_fn((h, w), |i| {
        scored[i] && score[i] >= threshold && relief[i].abs() >= min_height
    });
    let (mut defects, defective) = components(&candidates, relief, &score, min_area_px, pitch_mm);
    defects.sort_by(|a, b| b.area_px.cmp(&a.area_px).then(a.id.cmp(&b.id)));
    DefectMap {
        score,
        defective,
        defects,
        spread,
    }
}

/// 1.4826 x the median absolute deviation from the median (0 for no values).
fn robust_spread(values: &mut [f32]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(f32::total_cmp);
    let median = values[values.len() / 2];
    let mut dev: Vec<f32> = values.iter().map(|v| (v - median).abs()).collect();
    dev.sort_by(f32::total_cmp);
    1.4826 * f64::from(dev[dev.len() / 2])
}

/// The 8-connected regions of `on` with at least `min_area` pixels, and their pixels.
fn components(
    on: &Array2<bool>,
    relief: &Array2<f32>,
    score: &Array2<f32>,
    min_area: usize,
    pitch_mm: Option<f64>,
) -> (Vec<Defect>, Array2<bool>) {
    let (h, w) = on.dim();
    let mut seen = Array2::from_elem((h, w), false);
    let mut kept = Array2::from_elem((h, w), false);
    let mut out = Vec::new();
    let mut stack = Vec::new();
    let mut pixels = Vec::new();
    for ((y0, x0), &b) in on.indexed_iter() {
        if !b || seen[[y0, x0]] {
            continue;
        }
        seen[[y0, x0]] = true;
        stack.push((y0, x0));
        pixels.clear();
        let (mut area, mut sx, mut sy) = (0usize, 0.0f64, 0.0f64);
        let mut bbox = [x0, y0, x0, y0];
        let (mut peak, mut max_score) = (0.0f32, 0.0f32);
        while let Some((y, x)) = stack.pop() {
            pixels.push((y, x));
            area += 1;
            sx += x as f64;
            sy += y as f64;
            bbox = [
                bbox[0].min(x),
                bbox[1].min(y),
                bbox[2].max(x),
                bbox[3].max(y),
            ];
            if relief[[y, x]].abs() > peak.abs() {
                peak = relief[[y, x]];
            }
            max_score = max_score.max(score[[y, x]]);
            for dy in -1isize..=1 {
                for dx in -1isize..=1 {
                    let (yy, xx) = (y as isize + dy, x as isize + dx);
                    if yy < 0 || xx < 0 || yy as usize >= h || xx as usize >= w {
                        continue;
                    }
                    let (yy, xx) = (yy as usize, xx as usize);
                    if on[[yy, xx]] && !seen[[yy, xx]] {
                        seen[[yy, xx]] = true;
                        stack.push((yy, xx));
                    }
                }
            }
        }
        if area >= min_area.max(1) {
            for &p in &pixels {
                kept[p] = true;
            }
            out.push(Defect {
                id: out.len() + 1,
                kind: if peak < 0.0 { "dent" } else { "bump" }.into(),
                area_px: area,
                area_mm2: pitch_mm.map(|p| area as f64 * p * p),
                centroid_px: [sx / area as f64, sy / area as f64],
                bbox_px: bbox,
                peak_height: f64::from(peak),
                max_score: f64::from(max_score),
            });
        }
    }
    (out, kept)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dent_and_a_bump_in_noise_are_found_and_the_noise_is_not() {
        let (h, w) = (64, 64);
        let mask = Array2::from_elem((h, w), true);
        // Deterministic pseudo-noise of spread ~0.01.
        let mut relief = Array2::from_shape_fn((h, w), |(y, x)| {
            let t = ((y * 131 + x * 71) % 97) as f32 / 97.0 - 0.5;
            0.03 * t
        });
        for y in 10..13 {
            for x in 10..30 {
                relief[[y, x]] = -0.2; // a scratch
            }
        }
        for y in 40..44 {
            for x in 40..44 {
                relief[[y, x]] = 0.15; // a bump
            }
        }
        relief[[55, 5]] = 0.3; // one hot pixel: below the minimum area
        let m = find(&relief, &mask, 5.0, 0.0, 3, Some(0.1));
        assert_eq!(m.defects.len(), 2, "{:?}", m.defects);
        let scratch = &m.defects[0];
        assert_eq!((scratch.kind.as_str(), scratch.area_px), ("dent", 60));
        assert_eq!(scratch.bbox_px, [10, 10, 29, 12]);
        assert!((scratch.peak_height + 0.2).abs() < 1e-6);
        assert!((scratch.area_mm2.unwrap() - 0.6).abs() < 1e-9);
        let bump = &m.defects[1];
        assert_eq!((bump.kind.as_str(), bump.area_px), ("bump", 16));
        assert_eq!(bump.centroid_px, [41.5, 41.5]);
        assert!(!m.defective[[55, 5]]);
        assert!(m.spread > 0.005 && m.spread < 0.02, "{}", m.spread);
    }

    #[test]
    fn the_rim_is_not_scored_and_a_minimum_height_silences_small_relief() {
        let (h, w) = (20, 20);
        let mut scored = Array2::from_elem((h, w), true);
        scored.row_mut(0).fill(false);
        let mut relief = Array2::<f32>::zeros((h, w));
        relief.row_mut(0).fill(-1.0);
        for x in 5..10 {
            relief[[10, x]] = -0.01;
        }
        let m = find(&relief, &scored, 5.0, 0.0, 3, None);
        assert_eq!(m.defects.len(), 1);
        assert_eq!(m.defects[0].bbox_px, [5, 10, 9, 10]);
        assert_eq!(m.score[[0, 3]], 0.0);
        let m = find(&relief, &scored, 5.0, 0.02, 3, None);
        assert!(m.defects.is_empty());
    }
}
