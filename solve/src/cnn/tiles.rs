//! Cutting a region into equal overlapping tiles whose outputs join without seams.
//!
//! A tile's input window reaches `halo` pixels past the part of the output it owns, so every
//! owned pixel sees all of its receptive field exactly as a pass over the whole region would.
//! At the region's borders windows are clamped inside the region, so they pad there exactly
//! as the whole pass does. All windows have the same size, so one optimised plan runs them.

use std::ops::Range;

/// One tile: its input window and the part of the output it owns, both in region
/// coordinates (rows, columns).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Tile {
    /// Input rows.
    pub rows: Range<usize>,
    /// Input columns.
    pub cols: Range<usize>,
    /// Output rows this tile writes.
    pub own_rows: Range<usize>,
    /// Output columns this tile writes.
    pub own_cols: Range<usize>,
}

/// Windows and owned ranges along one axis of length `n`: windows of `size` (or `n`, if
/// smaller), consecutive windows `size - 2 halo` apart, the last one ending at `n`.
///
/// # Panics
/// If `n > size` and `size <= 2 * halo`.
pub fn axis(n: usize, size: usize, halo: usize) -> Vec<(Range<usize>, Range<usize>)> {
    if n <= size {
        return vec![(0..n, 0..n)];
    }
    assert!(
        size > 2 * halo,
        "tile {size} must exceed twice the halo {halo}"
    );
    let stride = size - 2 * halo;
    let mut starts: Vec<usize> = (0..)
        .map(|i| i * stride)
        .take_while(|s| s + size < n)
        .collect();
    starts.push(n - size);
    let cut = |i: usize| {
        if i == 0 {
            0
        } else if i == starts.len() {
            n
        } else {
            starts[i] + halo
        }
    };
    (0..starts.len())
        .map(|i| (starts[i]..starts[i] + size, cut(i)..cut(i + 1)))
        .collect()
}

/// The smallest window size, at most `max`, that cuts an axis of length `n` into as few
/// equal windows as `max` allows: the work spreads evenly instead of the last window
/// overlapping its neighbour by almost a whole tile.
///
/// # Panics
/// If `max <= 2 * halo`.
pub fn balanced(n: usize, max: usize, halo: usize) -> usize {
    assert!(
        max > 2 * halo,
        "tile {max} must exceed twice the halo {halo}"
    );
    if n <= max {
        return n;
    }
    let parts = (n - 2 * halo).div_ceil(max - 2 * halo);
    (n - 2 * halo).div_ceil(parts) + 2 * halo
}

/// The tiles of an `h` x `w` region, row-major, windows at most `max` on a side and of
/// equal size ([`balanced`] along each axis).
pub fn tiles(h: usize, w: usize, max: usize, halo: usize) -> Vec<Tile> {
    let ys = axis(h, balanced(h, max, halo), halo);
    let xs = axis(w, balanced(w, max, halo), halo);
    let mut out = Vec::with_capacity(ys.len() * xs.len());
    for (rows, own_rows) in &ys {
        for (cols, own_cols) in &xs {
            out.push(Tile {
                rows: rows.clone(),
                cols: cols.clone(),
                own_rows: own_rows.clone(),
                own_cols: own_cols.clone(),
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn owned_ranges_partition_and_sit_inside_valid_windows() {
        for n in 1..120 {
            for size in [7usize, 8, 20, 33] {
                let halo = 3;
                let a = axis(n, size, halo);
                let mut next = 0;
                for (i, (win, own)) in a.iter().enumerate() {
                    assert_eq!(win.len(), size.min(n), "n {n} size {size}");
                    assert!(win.end <= n);
                    assert_eq!(own.start, next, "n {n} size {size}: gap or overlap");
                    assert!(own.end > own.start);
                    next = own.end;
                    // Away from the region's borders an owned pixel is `halo` inside its window.
                    let lo = if win.start == 0 { 0 } else { win.start + halo };
                    let hi = if win.end == n { n } else { win.end - halo };
                    assert!(
                        own.start >= lo && own.end <= hi,
                        "n {n} size {size} tile {i}"
                    );
                }
                assert_eq!(next, n);
            }
        }
    }

    #[test]
    fn tiles_cover_the_region_once() {
        let t = tiles(50, 31, 16, 3);
        let mut count = vec![0u8; 50 * 31];
        for tile in &t {
            for y in tile.own_rows.clone() {
                for x in tile.own_cols.clone() {
                    count[y * 31 + x] += 1;
                }
            }
        }
        assert!(count.iter().all(|&c| c == 1));
        // Balanced: 50 rows in 5 windows of 15, 31 columns in 3 windows of 15.
        assert!(
            t.iter().all(|t| t.rows.len() == 15 && t.cols.len() == 15),
            "{t:?}"
        );
        assert_eq!(t.len(), 15);
    }

    #[test]
    fn balanced_windows_are_as_few_and_small_as_possible() {
        for n in 1..300 {
            for max in [8usize, 20, 64, 208] {
                let halo = 3;
                let size = balanced(n, max, halo);
                assert!(size <= max && size <= n);
                let count = axis(n, size, halo).len();
                let fewest = if n <= max {
                    1
                } else {
                    (n - 6).div_ceil(max - 6)
                };
                assert_eq!(count, fewest, "n {n} max {max} size {size}");
                // One pixel smaller would need another window.
                if n > max && size - 1 > 2 * halo {
                    assert!(axis(n, size - 1, halo).len() > count, "n {n} max {max}");
                }
            }
        }
    }
}
