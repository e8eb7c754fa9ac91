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
/// If `size <= 2 * halo`.
pub fn axis(n: usize, size: usize, halo: usize) -> Vec<(Range<usize>, Range<usize>)> {
    assert!(
        size > 2 * halo,
        "tile {size} must exceed twice the halo {halo}"
    );
    if n <= size {
        return vec![(0..n, 0..n)];
    }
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

/// The tiles of an `h` x `w` region, row-major.
pub fn tiles(h: usize, w: usize, size: usize, halo: usize) -> Vec<Tile> {
    let ys = axis(h, size, halo);
    let xs = axis(w, size, halo);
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
        assert!(t.iter().all(|t| t.rows.len() == 16 && t.cols.len() == 16));
    }
}
