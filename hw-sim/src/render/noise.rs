//! Smooth 2-D value noise (seeded, deterministic) for spatially varying materials.

use super::rng::splitmix64;

#[inline]
fn lattice(ix: i32, iy: i32, seed: u64) -> f32 {
    let h = splitmix64(seed ^ (((ix as u32 as u64) << 32) | iy as u32 as u64));
    (h >> 40) as f32 * (2.0 / (1u32 << 24) as f32) - 1.0
}

#[inline]
fn fade(t: f32) -> f32 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// Value noise in about -1..1 with unit feature size.
pub fn value(x: f32, y: f32, seed: u64) -> f32 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i32, fy as i32);
    let (tx, ty) = (fade(x - fx), fade(y - fy));
    let a = lattice(ix, iy, seed);
    let b = lattice(ix + 1, iy, seed);
    let c = lattice(ix, iy + 1, seed);
    let d = lattice(ix + 1, iy + 1, seed);
    let ab = a + (b - a) * tx;
    let cd = c + (d - c) * tx;
    ab + (cd - ab) * ty
}

/// Three octaves of value noise, about -1..1.
pub fn fbm(x: f32, y: f32, seed: u64) -> f32 {
    let mut sum = 0.0;
    let mut amp = 0.57;
    let (mut x, mut y) = (x, y);
    for o in 0..3u64 {
        sum += amp * value(x, y, seed.wrapping_add(o * 0x9E37));
        x = x * 2.03 + 17.1;
        y = y * 2.03 - 5.3;
        amp *= 0.5;
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooth_bounded_and_seeded() {
        let mut lo: f32 = 0.0;
        let mut hi: f32 = 0.0;
        for i in 0..2000 {
            let x = i as f32 * 0.013;
            let a = fbm(x, 0.3 * x, 5);
            let b = fbm(x + 1e-3, 0.3 * x, 5);
            assert!((a - b).abs() < 0.02, "not smooth at {x}");
            lo = lo.min(a);
            hi = hi.max(a);
        }
        assert!(lo > -1.0 && hi < 1.0 && hi - lo > 0.5, "{lo} {hi}");
        assert_ne!(fbm(0.5, 0.5, 1), fbm(0.5, 0.5, 2));
    }
}
