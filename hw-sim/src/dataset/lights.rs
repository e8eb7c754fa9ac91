//! Light layouts for training samples: random over the upper hemisphere (PS-FCN), a
//! DiLiGenT-like planar grid, a ring like the rig's, or a mix; plus LED-to-LED intensity
//! spread.

use serde::{Deserialize, Serialize};

use crate::render::math::{V3, v3};
use crate::render::rng::Rng;

/// How a sample's light directions are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Layout {
    /// Uniform over the spherical cap of polar angle up to `max_polar`.
    Hemisphere,
    /// A random subset of a jittered 12 x 8 planar grid like DiLiGenT's 96 lights.
    Diligent,
    /// Evenly spaced around a ring at one elevation (like the 16-LED rig), jittered.
    Ring,
    /// Per sample: hemisphere 50 %, DiLiGenT-like 30 %, ring 20 %.
    Mixed,
}

/// The 96 directions of a DiLiGenT-like layout: a 12 x 8 grid of LEDs on a plane in front
/// of the object (spacing 0.144 by 0.139 of the distance), x outer loop, y inner.
pub fn dense96() -> Vec<V3> {
    let mut out = Vec::with_capacity(96);
    for i in 0..12 {
        for j in 0..8 {
            let x = (i as f32 - 5.5) * 0.144;
            let y = (j as f32 - 3.5) * 0.139;
            out.push(v3(x, y, 1.0).normalize());
        }
    }
    out
}

/// Polar angle of the default rig's ring, degrees.
pub const RING_POLAR_DEG: f32 = 39.8;

fn from_angles(polar: f32, azimuth: f32) -> V3 {
    let (sp, cp) = polar.sin_cos();
    let (sa, ca) = azimuth.sin_cos();
    v3(sp * ca, sp * sa, cp)
}

/// `q` directions drawn by `layout`, in random order.
pub fn directions(
    rng: &mut Rng,
    layout: Layout,
    q: usize,
    max_polar_deg: f32,
) -> (Vec<V3>, Layout) {
    let layout = match layout {
        Layout::Mixed => match rng.f32() {
            u if u < 0.5 => Layout::Hemisphere,
            u if u < 0.8 => Layout::Diligent,
            _ => Layout::Ring,
        },
        l => l,
    };
    let mut dirs: Vec<V3> = match layout {
        Layout::Hemisphere | Layout::Mixed => {
            let cmin = max_polar_deg.to_radians().cos();
            (0..q)
                .map(|_| {
                    let c = rng.range(cmin, 1.0);
                    from_angles(c.acos(), rng.range(0.0, std::f32::consts::TAU))
                })
                .collect()
        }
        Layout::Diligent => {
            // The grid sheared, scaled and shifted a little, as every rig differs.
            let (sx, sy) = (rng.range(0.9, 1.1), rng.range(0.9, 1.1));
            let shear = rng.range(-0.05, 0.05);
            let (ox, oy) = (rng.range(-0.05, 0.05), rng.range(-0.05, 0.05));
            let mut grid: Vec<V3> = dense96()
                .into_iter()
                .map(|d| {
                    let (x, y) = (d.x / d.z, d.y / d.z);
                    let (x, y) = (sx * x + shear * y + ox, sy * y + oy);
                    v3(
                        x + 0.01 * rng.normal() as f32,
                        y + 0.01 * rng.normal() as f32,
                        1.0,
                    )
                    .normalize()
                })
                .collect();
            rng.shuffle(&mut grid);
            (0..q).map(|k| grid[k % grid.len()]).collect()
        }
        Layout::Ring => {
            let polar = (RING_POLAR_DEG + rng.range(-10.0, 10.0)).to_radians();
            let phase = rng.range(0.0, std::f32::consts::TAU);
            (0..q)
                .map(|k| {
                    let az = phase
                        + k as f32 * std::f32::consts::TAU / q as f32
                        + rng.range(-0.05, 0.05);
                    from_angles(polar + rng.range(-0.035, 0.035), az)
                })
                .collect()
        }
    };
    rng.shuffle(&mut dirs);
    (dirs, layout)
}

/// Relative RGB intensities: a per-sample colour of the light (+-`tint`), and per LED a
/// brightness factor in 1 +- `spread` with a small colour deviation; normalised to mean 1.
pub fn intensities(rng: &mut Rng, q: usize, spread: f32, tint: f32) -> Vec<[f32; 3]> {
    let global = [0, 1, 2].map(|_| 1.0 + rng.range(-tint, tint));
    let mut out: Vec<[f32; 3]> = (0..q)
        .map(|_| {
            let s = 1.0 + rng.range(-spread, spread);
            [0, 1, 2].map(|c| global[c] * s * (1.0 + rng.range(-0.25 * tint, 0.25 * tint)))
        })
        .collect();
    let mean = out.iter().flatten().sum::<f32>() / (3 * q.max(1)) as f32;
    for e in &mut out {
        for c in e.iter_mut() {
            *c /= mean;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hemisphere_respects_the_cap_and_covers_it() {
        let mut rng = Rng::new(2);
        let (d, _) = directions(&mut rng, Layout::Hemisphere, 4000, 70.0);
        let cmin = 70f32.to_radians().cos();
        assert!(
            d.iter()
                .all(|l| (l.length() - 1.0).abs() < 1e-5 && l.z >= cmin - 1e-5)
        );
        // Uniform in solid angle: the mean of z is the middle of [cos 70, 1].
        let mz = d.iter().map(|l| l.z).sum::<f32>() / d.len() as f32;
        assert!((mz - (1.0 + cmin) / 2.0).abs() < 0.01, "{mz}");
        assert!(d.iter().filter(|l| l.x > 0.0).count() > 1800);
    }

    #[test]
    fn dense96_looks_like_diligent() {
        let d = dense96();
        assert_eq!(d.len(), 96);
        let max_polar = d
            .iter()
            .map(|l| l.z.acos().to_degrees())
            .fold(0.0, f32::max);
        assert!((40.0..47.0).contains(&max_polar), "{max_polar}");
        let mut rng = Rng::new(1);
        let (s, _) = directions(&mut rng, Layout::Diligent, 32, 70.0);
        assert_eq!(s.len(), 32);
        assert!(s.iter().all(|l| l.z > 0.65));
    }

    #[test]
    fn ring_is_at_one_elevation_and_intensities_spread() {
        let mut rng = Rng::new(5);
        let (d, _) = directions(&mut rng, Layout::Ring, 16, 70.0);
        let z: Vec<f32> = d.iter().map(|l| l.z).collect();
        let (lo, hi) = z
            .iter()
            .fold((1f32, 0f32), |(a, b), &v| (a.min(v), b.max(v)));
        assert!(hi - lo < 0.06, "{lo} {hi}");
        let e = intensities(&mut rng, 32, 0.3, 0.1);
        let mean = e.iter().flatten().sum::<f32>() / 96.0;
        assert!((mean - 1.0).abs() < 1e-5);
        let (lo, hi) = e
            .iter()
            .map(|v| v[1])
            .fold((9f32, 0f32), |(a, b), v| (a.min(v), b.max(v)));
        assert!(hi / lo > 1.2 && hi / lo < 2.5, "{lo} {hi}");
    }
}
