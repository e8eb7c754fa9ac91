//! 8-bit RGB views of the inspection maps (row-major, 3 bytes a pixel, black off the part),
//! for PNGs: a person looks at these; programs read the float32 `.npy` files.

use ndarray::{Array2, Array3};

/// The `q`-quantile of `values` (0 for none).
fn quantile(mut values: Vec<f32>, q: f32) -> f32 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(f32::total_cmp);
    let i = ((values.len() - 1) as f32 * q).round() as usize;
    values[i]
}

fn srgb(v: f32) -> u8 {
    (v.clamp(0.0, 1.0).powf(1.0 / 2.2) * 255.0).round() as u8
}

/// A linear RGB image (albedo, a relit part) scaled so that its 99th percentile is white,
/// gamma-encoded for display. `scale` overrides the percentile (to show several images on
/// one scale).
pub fn linear_rgb(image: &Array3<f32>, mask: &Array2<bool>, scale: Option<f32>) -> Vec<u8> {
    let (h, w, _) = image.dim();
    let top = scale.unwrap_or_else(|| white_of(image, mask));
    let k = if top > 0.0 { 1.0 / top } else { 0.0 };
    let mut out = vec![0u8; h * w * 3];
    for ((y, x), &m) in mask.indexed_iter() {
        if m {
            for c in 0..3 {
                out[(y * w + x) * 3 + c] = srgb(image[[y, x, c]] * k);
            }
        }
    }
    out
}

/// The 99th percentile of the largest channel over the mask: the scale [`linear_rgb`]
/// uses by default.
pub fn white_of(image: &Array3<f32>, mask: &Array2<bool>) -> f32 {
    quantile(
        mask.indexed_iter()
            .filter(|(_, m)| **m)
            .map(|((y, x), _)| (0..3).map(|c| image[[y, x, c]]).fold(0.0, f32::max))
            .collect(),
        0.99,
    )
}

/// A signed map on a diverging scale: blue below zero, white at zero, red above, saturating
/// at the 98th percentile of |value|.
pub fn signed(map: &Array2<f32>, mask: &Array2<bool>) -> Vec<u8> {
    let (h, w) = map.dim();
    let top = quantile(
        map.indexed_iter()
            .filter(|(i, _)| mask[*i])
            .map(|(_, v)| v.abs())
            .collect(),
        0.98,
    );
    let k = if top > 0.0 { 1.0 / top } else { 0.0 };
    let mut out = vec![0u8; h * w * 3];
    for ((y, x), &m) in mask.indexed_iter() {
        if m {
            let t = (map[[y, x]] * k).clamp(-1.0, 1.0);
            let fade = ((1.0 - t.abs()) * 255.0).round() as u8;
            let px = if t >= 0.0 {
                [255, fade, fade]
            } else {
                [fade, fade, 255]
            };
            out[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&px);
        }
    }
    out
}

/// The relief in grey (mid-grey at zero, black and white at -/+ 4 spreads) with the
/// defective pixels in red.
pub fn defects(
    relief: &Array2<f32>,
    spread: f64,
    defective: &Array2<bool>,
    mask: &Array2<bool>,
) -> Vec<u8> {
    let (h, w) = relief.dim();
    let k = if spread > 0.0 {
        (1.0 / (8.0 * spread)) as f32
    } else {
        0.0
    };
    let mut out = vec![0u8; h * w * 3];
    for ((y, x), &m) in mask.indexed_iter() {
        if m {
            let g = ((0.5 + relief[[y, x]] * k).clamp(0.0, 1.0) * 255.0).round() as u8;
            let px = if defective[[y, x]] {
                [255, 0, 0]
            } else {
                [g, g, g]
            };
            out[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&px);
        }
    }
    out
}
