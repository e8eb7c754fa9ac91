//! The principled BRDF: GGX microfacet specular (anisotropic, height-correlated Smith
//! masking, Schlick Fresnel) plus a Fresnel-weighted Lambertian diffuse lobe.
//!
//! `f(l, v) = D(h) G2(l, v) F(l.h) / (4 (n.l)(n.v))
//!          + (1 - metallic) base / pi (1 - Fd(n.l)) (1 - Fd(n.v))`
//!
//! with `F0 = lerp(0.08 specular, base, metallic)` and `Fd` Schlick's approximation for the
//! dielectric `F0`. Schlick's grazing reflectance is `min(1, 50 F0)` rather than 1, so that an
//! interface with `F0 = 0` reflects nothing at any angle. Both lobes are symmetric in `l` and `v` (reciprocal), and the diffuse lobe
//! takes only the energy the dielectric interface transmits, so the directional albedo stays
//! below one (tests integrate it). With `specular = 0` and `metallic = 0` it is exactly
//! Lambertian, `base / pi`.

use serde::{Deserialize, Serialize};

use super::math::{V3, v3};

/// The parameters of the principled BRDF at one surface point.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Base colour, linear RGB in 0..=1: diffuse albedo for dielectrics, F0 for metals.
    pub base: [f32; 3],
    /// Perceptual roughness in 0..=1 (the GGX width is its square).
    pub roughness: f32,
    /// 0 dielectric, 1 metal.
    #[serde(default)]
    pub metallic: f32,
    /// Dielectric specular level: F0 = 0.08 specular (0.5 gives 4 %, plastics and ceramics).
    #[serde(default = "default_specular")]
    pub specular: f32,
    /// 0 isotropic; toward 1 the highlight stretches across the brushing direction.
    #[serde(default)]
    pub anisotropy: f32,
    /// Brushing direction: angle of the tangent in the x-y plane, degrees from +x.
    #[serde(default)]
    pub brush_deg: f32,
}

fn default_specular() -> f32 {
    0.5
}

impl Material {
    /// A Lambertian (perfectly matte) material of albedo `albedo`.
    pub const fn lambertian(albedo: [f32; 3]) -> Material {
        Material {
            base: albedo,
            roughness: 1.0,
            metallic: 0.0,
            specular: 0.0,
            anisotropy: 0.0,
            brush_deg: 0.0,
        }
    }

    /// Clamps every parameter into its range.
    pub fn clamped(mut self) -> Material {
        for c in &mut self.base {
            *c = c.clamp(0.0, 1.0);
        }
        self.roughness = self.roughness.clamp(0.0, 1.0);
        self.metallic = self.metallic.clamp(0.0, 1.0);
        self.specular = self.specular.clamp(0.0, 1.0);
        self.anisotropy = self.anisotropy.clamp(0.0, 0.95);
        self
    }

    /// Linear interpolation between two materials (spatial blends).
    pub fn lerp(&self, o: &Material, t: f32) -> Material {
        let l = |a: f32, b: f32| a + (b - a) * t;
        Material {
            base: [
                l(self.base[0], o.base[0]),
                l(self.base[1], o.base[1]),
                l(self.base[2], o.base[2]),
            ],
            roughness: l(self.roughness, o.roughness),
            metallic: l(self.metallic, o.metallic),
            specular: l(self.specular, o.specular),
            anisotropy: l(self.anisotropy, o.anisotropy),
            brush_deg: if t < 0.5 { self.brush_deg } else { o.brush_deg },
        }
    }

    /// The brushing direction in the x-y plane.
    pub fn brush_direction(&self) -> V3 {
        let (s, c) = self.brush_deg.to_radians().sin_cos();
        v3(c, s, 0.0)
    }
}

/// Smallest GGX width: keeps mirror-like presets finite (the highlight of a LED then covers
/// a few pixels, as the emitter's size does on a real chrome sphere).
pub const MIN_ALPHA: f32 = 1e-3;

/// A material with its derived quantities computed once per surface point.
#[derive(Clone, Copy, Debug)]
pub struct Lobes {
    f0: V3,
    f90: f32,
    f0_dielectric: f32,
    f90_dielectric: f32,
    diffuse: V3,
    ax: f32,
    ay: f32,
}

impl Lobes {
    /// Precomputes the lobes of `m`.
    pub fn new(m: &Material) -> Lobes {
        let base = V3::from_array(m.base);
        let f0d = 0.08 * m.specular;
        let f0 = v3(f0d, f0d, f0d) * (1.0 - m.metallic) + base * m.metallic;
        let alpha = (m.roughness * m.roughness).max(MIN_ALPHA);
        let aspect = (1.0 - 0.9 * m.anisotropy).sqrt();
        Lobes {
            f0,
            f90: (50.0 * (f0.x + f0.y + f0.z) / 3.0).min(1.0),
            f0_dielectric: f0d,
            f90_dielectric: (50.0 * f0d).min(1.0),
            diffuse: base * ((1.0 - m.metallic) / std::f32::consts::PI),
            // Brushing leaves grooves along the tangent: slopes vary across them (y).
            ax: (alpha * aspect).max(MIN_ALPHA),
            ay: (alpha / aspect).max(MIN_ALPHA),
        }
    }

    /// Smith's Lambda for a direction given in the local frame (x along the tangent).
    #[inline]
    fn lambda(&self, w: V3) -> f32 {
        let z2 = (w.z * w.z).max(1e-12);
        let a2 = (self.ax * self.ax * w.x * w.x + self.ay * self.ay * w.y * w.y) / z2;
        0.5 * ((1.0 + a2).sqrt() - 1.0)
    }

    /// The BRDF value (per steradian) for unit `l` and `v` in the local frame
    /// (tangent, bitangent, normal); zero below the horizon.
    #[inline]
    pub fn eval_local(&self, l: V3, v: V3) -> V3 {
        let (s, d) = self.eval_parts(l, v);
        s + d
    }

    /// The specular and the diffuse lobe separately (local frame).
    #[inline]
    pub fn eval_parts(&self, l: V3, v: V3) -> (V3, V3) {
        if l.z <= 0.0 || v.z <= 0.0 {
            return (V3::ZERO, V3::ZERO);
        }
        let h = (l + v).normalize();
        let (hx, hy, hz) = (h.x / self.ax, h.y / self.ay, h.z);
        let k = hx * hx + hy * hy + hz * hz;
        let d = 1.0 / (std::f32::consts::PI * self.ax * self.ay * k * k);
        let g = 1.0 / (1.0 + self.lambda(l) + self.lambda(v));
        let lh = l.dot(h).clamp(0.0, 1.0);
        let s = schlick_weight(lh);
        let f = self.f0 + (v3(self.f90, self.f90, self.f90) - self.f0) * s;
        let spec = f * (d * g / (4.0 * l.z * v.z));
        let (fd, fd90) = (self.f0_dielectric, self.f90_dielectric);
        let td = (1.0 - (fd + (fd90 - fd) * schlick_weight(l.z)))
            * (1.0 - (fd + (fd90 - fd) * schlick_weight(v.z)));
        (spec, self.diffuse * td)
    }

    /// Samples a half vector from `D(h) h.z` (local frame) for uniforms `u1`, `u2`; returns it
    /// with its density. Used to integrate narrow lobes.
    pub fn sample_half(&self, u1: f32, u2: f32) -> (V3, f32) {
        let phi0 = (self.ay / self.ax * (std::f32::consts::TAU * u2).tan()).atan();
        // Put phi in the quadrant of 2 pi u2.
        let q = (4.0 * u2).floor();
        let phi = if q == 1.0 || q == 2.0 {
            phi0 + std::f32::consts::PI
        } else if q == 3.0 {
            phi0 + std::f32::consts::TAU
        } else {
            phi0
        };
        let (sp, cp) = phi.sin_cos();
        let k = cp * cp / (self.ax * self.ax) + sp * sp / (self.ay * self.ay);
        let tan2 = u1 / ((1.0 - u1).max(1e-7) * k);
        let cos = 1.0 / (1.0 + tan2).sqrt();
        let sin = (1.0 - cos * cos).max(0.0).sqrt();
        let h = v3(sin * cp, sin * sp, cos);
        let (hx, hy) = (h.x / self.ax, h.y / self.ay);
        let kk = hx * hx + hy * hy + h.z * h.z;
        let d = 1.0 / (std::f32::consts::PI * self.ax * self.ay * kk * kk);
        (h, d * h.z)
    }

    /// The BRDF for world-space directions and a shading frame (`n` unit normal, `t` unit
    /// tangent perpendicular to it).
    #[inline]
    pub fn eval(&self, n: V3, t: V3, l: V3, v: V3) -> V3 {
        let b = n.cross(t);
        let to_local = |w: V3| v3(w.dot(t), w.dot(b), w.dot(n));
        self.eval_local(to_local(l), to_local(v))
    }

    /// Approximate hemispherical reflectance under uniform ambient light (for the ambient
    /// term): diffuse albedo plus the average Fresnel of the specular lobe.
    pub fn ambient_albedo(&self) -> V3 {
        let fd = 1.0 - self.f0_dielectric;
        self.diffuse * (std::f32::consts::PI * fd * fd) + self.f0 * 0.9 + v3(0.05, 0.05, 0.05)
    }
}

#[inline]
fn schlick_weight(c: f32) -> f32 {
    let m = (1.0 - c).clamp(0.0, 1.0);
    let m2 = m * m;
    m2 * m2 * m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::rng::Rng;

    fn dir(theta: f32, phi: f32) -> V3 {
        let (st, ct) = theta.sin_cos();
        let (sp, cp) = phi.sin_cos();
        v3(st * cp, st * sp, ct)
    }

    /// Directional albedo by importance sampling: the specular lobe through half vectors
    /// drawn from D(h) h.z, the diffuse lobe through cosine-weighted directions.
    fn albedo_sampled(lobes: &Lobes, v: V3) -> f32 {
        let n = 256;
        let mut sum = 0.0f64;
        for i in 0..n {
            for j in 0..n {
                let (u1, u2) = ((i as f32 + 0.5) / n as f32, (j as f32 + 0.5) / n as f32);
                let (h, pdf_h) = lobes.sample_half(u1, u2);
                let vh = v.dot(h);
                if vh > 0.0 {
                    let l = h * (2.0 * vh) - v;
                    if l.z > 0.0 {
                        let (s, _) = lobes.eval_parts(l, v);
                        sum += (s.x * l.z / (pdf_h / (4.0 * vh))) as f64;
                    }
                }
                let (r, t) = (u1.sqrt(), std::f32::consts::TAU * u2);
                let l = v3(r * t.cos(), r * t.sin(), (1.0 - u1).max(0.0).sqrt());
                let (_, d) = lobes.eval_parts(l, v);
                sum += (d.x * std::f32::consts::PI) as f64;
            }
        }
        (sum / (n * n) as f64) as f32
    }

    /// Directional albedo: the integral over the hemisphere of f cos(theta_l), by a
    /// midpoint rule in (cos theta, phi), which is exact in the solid-angle measure.
    fn albedo(lobes: &Lobes, v: V3) -> V3 {
        let (nt, np) = (400, 200);
        let mut sum = V3::ZERO;
        for i in 0..nt {
            let mu = (i as f32 + 0.5) / nt as f32;
            let theta = mu.acos();
            for j in 0..np {
                let phi = (j as f32 + 0.5) / np as f32 * std::f32::consts::TAU;
                let l = dir(theta, phi);
                sum += lobes.eval_local(l, v) * mu;
            }
        }
        sum * (std::f32::consts::TAU / (nt * np) as f32)
    }

    #[test]
    fn lambertian_is_base_over_pi() {
        let m = Material::lambertian([0.8, 0.5, 0.2]);
        let lobes = Lobes::new(&m);
        let f = lobes.eval_local(dir(0.7, 0.3), dir(0.2, 2.0));
        let pi = std::f32::consts::PI;
        assert!(
            (f.x - 0.8 / pi).abs() < 1e-6 && (f.z - 0.2 / pi).abs() < 1e-6,
            "{f:?}"
        );
        // A white Lambertian reflects everything.
        let a = albedo(&lobes, dir(0.5, 0.0));
        assert!((a.x / 0.8 - 1.0).abs() < 2e-3, "{a:?}");
    }

    #[test]
    fn white_furnace_albedo_never_exceeds_one() {
        let mut worst: f32 = 0.0;
        for &metallic in &[0.0, 0.5, 1.0] {
            for &roughness in &[0.05, 0.2, 0.5, 1.0] {
                for &anisotropy in &[0.0, 0.8] {
                    let m = Material {
                        base: [1.0; 3],
                        roughness,
                        metallic,
                        specular: 1.0,
                        anisotropy,
                        brush_deg: 0.0,
                    };
                    let lobes = Lobes::new(&m);
                    for &theta_v in &[0.0f32, 0.6, 1.2, 1.5] {
                        let v = dir(theta_v, 0.4);
                        let a = albedo_sampled(&lobes, v);
                        worst = worst.max(a);
                        assert!(
                            a <= 1.0 + 5e-3,
                            "albedo {a} for metallic {metallic} roughness {roughness} \
                             anisotropy {anisotropy} view {theta_v}"
                        );
                        // Where the quadrature resolves the lobe, both integrals agree.
                        if roughness >= 0.5 {
                            let q = albedo(&lobes, v).x;
                            assert!((q - a).abs() < 0.01, "quadrature {q} vs sampled {a}");
                        }
                    }
                }
            }
        }
        // Rough white materials reflect most of the light, so the bound is not vacuous.
        assert!(worst > 0.85, "{worst}");
    }

    #[test]
    fn reciprocal() {
        let mut rng = Rng::new(3);
        for _ in 0..2000 {
            let m = Material {
                base: [rng.f32(), rng.f32(), rng.f32()],
                roughness: rng.range(0.05, 1.0),
                metallic: rng.f32(),
                specular: rng.f32(),
                anisotropy: rng.range(0.0, 0.9),
                brush_deg: rng.range(0.0, 180.0),
            };
            let lobes = Lobes::new(&m);
            let l = dir(rng.range(0.0, 1.55), rng.range(0.0, std::f32::consts::TAU));
            let v = dir(rng.range(0.0, 1.55), rng.range(0.0, std::f32::consts::TAU));
            let a = lobes.eval_local(l, v);
            let b = lobes.eval_local(v, l);
            let rel = (a - b).length() / a.length().max(1e-6);
            assert!(rel < 1e-4, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn highlight_is_at_the_mirror_direction() {
        let m = Material {
            base: [0.9; 3],
            roughness: 0.2,
            metallic: 1.0,
            specular: 0.5,
            anisotropy: 0.0,
            brush_deg: 0.0,
        };
        let lobes = Lobes::new(&m);
        let v = dir(0.5, 0.0);
        let mirror = dir(0.5, std::f32::consts::PI);
        let peak = lobes.eval_local(mirror, v).x;
        for off in [0.05f32, 0.1, 0.2] {
            assert!(lobes.eval_local(dir(0.5 + off, std::f32::consts::PI), v).x < peak);
            assert!(lobes.eval_local(dir(0.5 - off, std::f32::consts::PI), v).x < peak);
        }
    }

    #[test]
    fn brushed_highlight_stretches_across_the_tangent() {
        let m = Material {
            base: [0.9; 3],
            roughness: 0.3,
            metallic: 1.0,
            specular: 0.5,
            anisotropy: 0.8,
            brush_deg: 0.0,
        };
        let lobes = Lobes::new(&m);
        let v = V3::Z;
        // Tilting the light along the brushing direction (x) falls off faster than across it.
        let along = lobes.eval_local(dir(0.3, 0.0), v).x;
        let across = lobes.eval_local(dir(0.3, std::f32::consts::FRAC_PI_2), v).x;
        assert!(across > 2.0 * along, "{along} {across}");
    }
}
