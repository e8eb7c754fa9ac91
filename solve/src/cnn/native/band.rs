//! The geometry of a pass: its inputs read a pixel at a time, the band of rows a stage
//! holds, and the 2 x 2 output blocks the mask needs.

use ndarray::{ArrayView3, ArrayView4, ArrayView5};

/// The pass's inputs, read a pixel at a time.
pub(super) struct Input<'a> {
    pub(super) images: ArrayView5<'a, f32>,
    pub(super) lights: Lights<'a>,
    pub(super) mask: ArrayView4<'a, f32>,
    pub(super) masked: bool,
}

/// Light directions: 1 x Q x 3, or 1 x Q x 3 x H x W.
pub(super) enum Lights<'a> {
    Frames(ArrayView3<'a, f32>),
    Pixels(ArrayView5<'a, f32>),
}

impl Input<'_> {
    /// Pixels that need the per-pixel stage: any non-zero input (the rest are background).
    pub(super) fn active(&self, h: usize, w: usize) -> Vec<bool> {
        let q = self.images.dim().1;
        let mut active: Vec<bool> = if self.masked {
            self.mask.iter().map(|&m| m != 0.0).collect()
        } else {
            vec![true; h * w]
        };
        for k in 0..q {
            for ch in 0..3 {
                let plane = self.images.slice(ndarray::s![0, k, ch, .., ..]);
                for (a, &v) in active.iter_mut().zip(plane.iter()) {
                    *a |= v != 0.0;
                }
            }
        }
        active
    }

    /// Frame `k`'s six input channels at (y, x): RGB and the (masked) lighting map.
    pub(super) fn gather(&self, k: usize, y: usize, x: usize, out: &mut [f32]) {
        let m = if self.masked {
            self.mask[[0, 0, y, x]]
        } else {
            1.0
        };
        for ch in 0..3 {
            out[ch] = self.images[[0, k, ch, y, x]];
            let l = match &self.lights {
                Lights::Frames(l) => l[[0, k, ch]],
                Lights::Pixels(l) => l[[0, k, ch, y, x]],
            };
            out[3 + ch] = l * m;
        }
    }
}

/// Where a band sits: output rows y0..y1 of an h x w window, the window rows ya.. held in
/// `nb` buffer rows of `wp` cells (a border of `ps` zero cells on every side), `c` channels.
#[derive(Clone, Copy, Debug)]
pub(super) struct Band {
    pub(super) y0: usize,
    pub(super) y1: usize,
    pub(super) ya: usize,
    pub(super) nb: usize,
    pub(super) wp: usize,
    pub(super) w: usize,
    pub(super) h: usize,
    pub(super) ps: usize,
    pub(super) c: usize,
}

impl Band {
    /// Buffer row of window row `y`.
    pub(super) fn row(&self, y: usize) -> usize {
        y - self.ya + self.ps
    }

    /// Window rows a block computes when `after` blocks follow it: the band's output rows
    /// and the receptive halo of those after it.
    pub(super) fn layer_rows(&self, after: usize) -> (usize, usize) {
        let reach = after * self.ps;
        (self.y0.saturating_sub(reach), (self.y1 + reach).min(self.h))
    }

    /// Buffer cell of window pixel (y, x).
    pub(super) fn cell(&self, y: usize, x: usize) -> usize {
        self.row(y) * self.wp + x + self.ps
    }
}

/// The 2 x 2 output blocks (top-left pixel) of window rows r0..r1 a block must compute so
/// that every mask pixel's output is exact: along each row pair, the columns within `reach`
/// pixels (rows and columns) of the mask.
pub(super) fn tiles_2x2(
    mask_rows: &[Option<(usize, usize)>],
    r0: usize,
    r1: usize,
    reach: usize,
    w: usize,
) -> Vec<(usize, usize)> {
    let h = mask_rows.len();
    let span = |y: usize| {
        let near = y.saturating_sub(reach)..(y + reach + 1).min(h);
        mask_rows[near]
            .iter()
            .flatten()
            .fold(None, |acc: Option<(usize, usize)>, &(lo, hi)| {
                let (lo, hi) = (lo.saturating_sub(reach), (hi + reach).min(w));
                Some(acc.map_or((lo, hi), |(a, b)| (a.min(lo), b.max(hi))))
            })
    };
    let mut tiles = Vec::new();
    for oy in (r0..r1).step_by(2) {
        let pair = [span(oy), if oy + 1 < r1 { span(oy + 1) } else { None }];
        let Some((lo, hi)) = pair
            .into_iter()
            .flatten()
            .reduce(|(a, b), (c, d)| (a.min(c), b.max(d)))
        else {
            continue;
        };
        tiles.extend((lo / 2 * 2..hi).step_by(2).map(|ox| (oy, ox)));
    }
    tiles
}

/// Column span [lo, hi) of the non-zero mask pixels of each row.
pub(super) fn mask_spans(mask: &ArrayView4<f32>) -> Vec<Option<(usize, usize)>> {
    let (_, _, h, w) = mask.dim();
    (0..h)
        .map(|y| {
            let lo = (0..w).find(|&x| mask[[0, 0, y, x]] != 0.0)?;
            let hi = (0..w).rev().find(|&x| mask[[0, 0, y, x]] != 0.0)? + 1;
            Some((lo, hi))
        })
        .collect()
}

/// Zeroes the border cells of window rows r0..r1 (left and right of every row).
pub(super) fn zero_border(buf: &mut [f32], geo: &Band, r0: usize, r1: usize) {
    let (c, ps) = (geo.c, geo.ps);
    for y in r0..r1 {
        let row = geo.row(y) * geo.wp;
        buf[row * c..(row + ps) * c].fill(0.0);
        buf[(row + ps + geo.w) * c..(row + geo.wp) * c].fill(0.0);
    }
}
