//! The sensor: exposure, shot noise, full-well saturation, read noise, gain, black level and
//! quantisation, RGB or monochrome.
//!
//! For irradiance `v` (image units: a white Lambertian surface facing a unit light has 1)
//! and exposure `t` seconds: electrons `e ~ Poisson(v t sensitivity)` clipped at the full
//! well, then `DN = round(black + gain (max_dn / full_well) (e + N(0, read_noise)))` clipped
//! to `0..=max_dn`. Frames are returned as `DN / max_dn` (full scale 1.0, black level
//! included, as a camera delivers them).

use ndarray::{Array3, ArrayView3};
use serde::{Deserialize, Serialize};

use super::rng::Rng;

/// A sensor model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Sensor {
    /// ADC bits: 8, 10, 12, 14 or 16.
    pub bits: u8,
    /// Full-well capacity in electrons (at gain 1 it maps to full scale).
    pub full_well: f32,
    /// Read noise, electrons rms.
    pub read_noise: f32,
    /// Black level as a fraction of full scale.
    pub black_level: f32,
    /// Analog gain (1: the full well fills the ADC).
    pub gain: f32,
    /// Electrons per unit irradiance and second.
    pub sensitivity: f32,
    /// One channel (luminance) copied into R, G and B.
    pub mono: bool,
    /// Photon shot noise on or off.
    pub shot_noise: bool,
}

impl Default for Sensor {
    fn default() -> Sensor {
        Sensor::preset("mv12").expect("built-in preset")
    }
}

/// Names of the sensor presets.
pub const SENSOR_PRESETS: &[&str] = &["ideal", "mv8", "mv12", "mono12", "sci16"];

impl Sensor {
    /// A named preset: `ideal` (16-bit, noiseless), `mv8`, `mv12` (machine-vision cameras),
    /// `mono12`, `sci16` (a cooled scientific camera). All give 0.8 of full scale for
    /// irradiance 1 at a 10 ms exposure.
    pub fn preset(name: &str) -> Option<Sensor> {
        let s = |bits, full_well: f32, read_noise, black_level, mono, shot_noise| Sensor {
            bits,
            full_well,
            read_noise,
            black_level,
            gain: 1.0,
            sensitivity: full_well * 80.0,
            mono,
            shot_noise,
        };
        Some(match name {
            "ideal" => s(16, 1.0e5, 0.0, 0.0, false, false),
            "mv8" => s(8, 6000.0, 6.0, 0.03, false, true),
            "mv12" => s(12, 10500.0, 3.0, 0.02, false, true),
            "mono12" => s(12, 10500.0, 3.0, 0.02, true, true),
            "sci16" => s(16, 30000.0, 1.5, 0.01, false, true),
            _ => return None,
        })
    }

    /// The noiseless 16-bit sensor.
    pub fn ideal() -> Sensor {
        Sensor::preset("ideal").expect("built-in preset")
    }

    /// Largest digital number.
    pub fn max_dn(&self) -> f32 {
        ((1u32 << self.bits.clamp(1, 16)) - 1) as f32
    }

    /// Digital numbers per electron.
    pub fn dn_per_electron(&self) -> f32 {
        self.gain * self.max_dn() / self.full_well
    }

    /// The black level in full-scale units, after quantisation.
    pub fn black(&self) -> f32 {
        (self.black_level * self.max_dn()).round() / self.max_dn()
    }

    /// Expected mean and variance in DN for irradiance `v` (below saturation, ignoring
    /// clipping at zero): `mean = black + g e`, `var = g^2 (e + read^2) + 1/12`.
    pub fn expected_dn(&self, v: f32, exposure_s: f32) -> (f64, f64) {
        let e = (v * exposure_s * self.sensitivity) as f64;
        let g = self.dn_per_electron() as f64;
        let shot = if self.shot_noise { e } else { 0.0 };
        let mean = (self.black_level * self.max_dn()).round() as f64 + g * e;
        (
            mean,
            g * g * (shot + (self.read_noise as f64).powi(2)) + 1.0 / 12.0,
        )
    }

    #[inline]
    fn one(
        &self,
        v: f32,
        exposure_s: f32,
        rng: &mut Rng,
        max_dn: f32,
        black_dn: f32,
        g: f32,
    ) -> f32 {
        let mean = (v.max(0.0) * exposure_s * self.sensitivity) as f64;
        let read = self.read_noise as f64;
        let fw = self.full_well as f64;
        let e = if self.shot_noise && mean >= 30.0 && mean + 6.0 * mean.sqrt() < fw {
            // Far from saturation both noises are normal: one draw of their summed variance.
            mean + (mean + read * read).sqrt() * rng.normal()
        } else {
            let mut e = if self.shot_noise {
                rng.poisson(mean)
            } else {
                mean
            };
            e = e.min(fw);
            if read > 0.0 {
                e += read * rng.normal();
            }
            e
        };
        let dn = (black_dn + g * e as f32).round().clamp(0.0, max_dn);
        dn / max_dn
    }

    /// Exposes a frame: `irradiance` is H x W x 3; the result is raw, in full-scale units.
    pub fn expose(
        &self,
        irradiance: ArrayView3<f32>,
        exposure_s: f32,
        rng: &mut Rng,
    ) -> Array3<f32> {
        let mut out = Array3::zeros(irradiance.raw_dim());
        let src = irradiance.as_standard_layout();
        self.expose_into(
            src.as_slice().expect("standard layout"),
            exposure_s,
            rng,
            out.as_slice_mut().expect("standard layout"),
        );
        out
    }

    /// [`Sensor::expose`] on flat RGB-interleaved buffers of equal length.
    pub fn expose_into(&self, irradiance: &[f32], exposure_s: f32, rng: &mut Rng, out: &mut [f32]) {
        let max_dn = self.max_dn();
        let black_dn = (self.black_level * max_dn).round();
        let g = self.dn_per_electron();
        for (px, o) in irradiance.chunks_exact(3).zip(out.chunks_exact_mut(3)) {
            if self.mono {
                let y = 0.2126 * px[0] + 0.7152 * px[1] + 0.0722 * px[2];
                let v = self.one(y, exposure_s, rng, max_dn, black_dn, g);
                o.fill(v);
            } else {
                for c in 0..3 {
                    o[c] = self.one(px[c], exposure_s, rng, max_dn, black_dn, g);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn moments(s: &Sensor, v: f32, t: f32) -> (f64, f64) {
        let n = 200 * 200;
        let irr = Array3::from_elem((200, 200, 3), v);
        let out = s.expose(irr.view(), t, &mut Rng::new(11));
        let dn: Vec<f64> = out
            .iter()
            .step_by(3)
            .map(|&x| x as f64 * s.max_dn() as f64)
            .collect();
        let m = dn.iter().sum::<f64>() / n as f64;
        let var = dn.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64;
        (m, var)
    }

    #[test]
    fn noise_statistics_match_the_model() {
        for name in ["mv8", "mv12", "sci16"] {
            let s = Sensor::preset(name).unwrap();
            for v in [0.05f32, 0.3, 0.7] {
                let (m, var) = moments(&s, v, 0.01);
                let (em, evar) = s.expected_dn(v, 0.01);
                assert!(
                    (m - em).abs() < 0.01 * em + 0.05,
                    "{name} {v}: mean {m} vs {em}"
                );
                assert!(
                    (var / evar - 1.0).abs() < 0.05,
                    "{name} {v}: variance {var} vs {evar}"
                );
            }
        }
        // Variance grows linearly with the signal (shot noise): doubling electrons doubles it.
        let s = Sensor::preset("sci16").unwrap();
        let (_, a) = moments(&s, 0.2, 0.01);
        let (_, b) = moments(&s, 0.4, 0.01);
        assert!((b / a - 2.0).abs() < 0.1, "{a} {b}");
    }

    #[test]
    fn saturation_black_level_and_quantisation() {
        let s = Sensor::preset("mv8").unwrap();
        let mut rng = Rng::new(1);
        let hot = s.expose(Array3::from_elem((10, 10, 3), 5.0).view(), 0.01, &mut rng);
        assert!(hot.iter().all(|&x| x == 1.0));
        let dark = s.expose(Array3::zeros((50, 50, 3)).view(), 0.01, &mut rng);
        let mean = dark.mean().unwrap();
        assert!((mean - s.black()).abs() < 0.5 / 255.0, "{mean}");
        assert!(
            dark.iter()
                .all(|&x| (x * 255.0 - (x * 255.0).round()).abs() < 1e-4)
        );
        let ideal = Sensor::ideal();
        let out = ideal.expose(Array3::from_elem((2, 2, 3), 0.5).view(), 0.01, &mut rng);
        assert!((out[[0, 0, 0]] - 0.4).abs() < 1.0 / 65535.0);
    }

    #[test]
    fn mono_copies_luminance() {
        let mut s = Sensor::ideal();
        s.mono = true;
        let mut irr = Array3::zeros((1, 1, 3));
        irr[[0, 0, 1]] = 1.0;
        let out = s.expose(irr.view(), 0.01, &mut Rng::new(0));
        assert!((out[[0, 0, 0]] - 0.8 * 0.7152).abs() < 1e-4 && out[[0, 0, 0]] == out[[0, 0, 2]]);
    }
}
