//! Lights and the camera's view (orthographic or pinhole).

use super::math::{V3, v3};

/// A light source.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Light {
    /// A light at infinity: the same direction and irradiance everywhere.
    Directional {
        /// Unit direction from the surface toward the light.
        direction: V3,
        /// RGB irradiance on a surface facing the light.
        rgb: V3,
    },
    /// A near point light (a LED): inverse-square fall-off and an angular profile
    /// `cos(angle off axis)^exponent`.
    Point {
        /// Position.
        position: V3,
        /// RGB irradiance on axis at unit distance (radiant intensity).
        rgb: V3,
        /// Unit direction the emitter faces.
        axis: V3,
        /// Profile exponent (1: a Lambertian emitter, half intensity at 60 degrees).
        exponent: f32,
    },
}

/// The profile exponent that halves the intensity at `half_angle_deg` off axis.
pub fn exponent_for_half_angle(half_angle_deg: f32) -> f32 {
    let c = half_angle_deg.to_radians().cos().clamp(1e-6, 1.0 - 1e-6);
    0.5f32.ln() / c.ln()
}

impl Light {
    /// A directional light toward `direction` (normalised here).
    pub fn directional(direction: [f32; 3], rgb: [f32; 3]) -> Light {
        Light::Directional {
            direction: V3::from_array(direction).normalize(),
            rgb: V3::from_array(rgb),
        }
    }

    /// Direction toward the light, irradiance and distance at point `p` (`None` behind a
    /// point light's emitter).
    #[inline]
    pub fn at(&self, p: V3) -> Option<(V3, V3, f32)> {
        match *self {
            Light::Directional { direction, rgb } => Some((direction, rgb, f32::INFINITY)),
            Light::Point {
                position,
                rgb,
                axis,
                exponent,
            } => {
                let d = position - p;
                let dist2 = d.dot(d);
                let dist = dist2.sqrt();
                let l = d / dist;
                let c = -l.dot(axis);
                if c <= 0.0 {
                    return None;
                }
                let profile = if exponent == 1.0 { c } else { c.powf(exponent) };
                Some((l, rgb * (profile / dist2), dist))
            }
        }
    }

    /// The same light with its output scaled by `k` (PWM level, exposure).
    pub fn scaled(&self, k: f32) -> Light {
        let mut l = *self;
        match &mut l {
            Light::Directional { rgb, .. } | Light::Point { rgb, .. } => *rgb = *rgb * k,
        }
        l
    }
}

/// How a view maps pixels to rays.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Projection {
    /// Parallel rays along -z: pixel (row, col) sees the vertical line through
    /// x = center.x + (col + 0.5 - width / 2) pixel, y = center.y - (row + 0.5 - height / 2) pixel.
    Orthographic,
    /// A pinhole at (center.x, center.y, `eye_z`) looking along -z, principal point at the
    /// image centre (OpenCV's convention: pixel centres at integers, so cx = (width - 1) / 2):
    /// pixel (row, col) sees along ((col - cx) / f, -(row - cy) / f, -1).
    Pinhole {
        /// Height of the optical centre.
        eye_z: f32,
        /// Focal length, pixels.
        focal_px: f32,
    },
}

/// A camera looking along -z, orthographic or pinhole.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Pixel pitch in world units (a pinhole's on the plane it was set up for).
    pub pixel: f32,
    /// World x, y at the image centre (a pinhole's optical axis).
    pub center: [f32; 2],
    /// Orthographic or pinhole.
    pub projection: Projection,
}

impl View {
    /// A square orthographic view of `n` pixels spanning `fov` world units around `center`.
    pub fn square(n: usize, fov: f32, center: [f32; 2]) -> View {
        View {
            width: n,
            height: n,
            pixel: fov / n as f32,
            center,
            projection: Projection::Orthographic,
        }
    }

    /// A square pinhole view of `n` pixels from height `eye_z` with focal length `focal_px`;
    /// `pixel` is the pitch on the plane z = `plane_z`.
    pub fn pinhole(n: usize, focal_px: f32, center: [f32; 2], eye_z: f32, plane_z: f32) -> View {
        View {
            width: n,
            height: n,
            pixel: (eye_z - plane_z) / focal_px,
            center,
            projection: Projection::Pinhole { eye_z, focal_px },
        }
    }

    /// World x, y seen by pixel (row, col) of an orthographic view (a pinhole's: on the
    /// plane its `pixel` pitch holds for).
    #[inline]
    pub fn xy(&self, row: usize, col: usize) -> (f32, f32) {
        (
            self.center[0] + (col as f32 + 0.5 - self.width as f32 * 0.5) * self.pixel,
            self.center[1] - (row as f32 + 0.5 - self.height as f32 * 0.5) * self.pixel,
        )
    }

    /// The pinhole's optical centre and the unit ray of pixel (row, col); `None` for an
    /// orthographic view.
    #[inline]
    pub fn pinhole_ray(&self, row: usize, col: usize) -> Option<(V3, V3)> {
        match self.projection {
            Projection::Orthographic => None,
            Projection::Pinhole { eye_z, focal_px } => {
                let cx = (self.width as f32 - 1.0) * 0.5;
                let cy = (self.height as f32 - 1.0) * 0.5;
                let d = v3(
                    (col as f32 - cx) / focal_px,
                    -(row as f32 - cy) / focal_px,
                    -1.0,
                );
                Some((self.eye(eye_z), d.normalize()))
            }
        }
    }

    fn eye(&self, eye_z: f32) -> V3 {
        v3(self.center[0], self.center[1], eye_z)
    }

    /// The x-y window seen, `[x0, y0, x1, y1]` (a pinhole's: on the plane of its `pixel`).
    pub fn region(&self) -> [f32; 4] {
        let hw = self.width as f32 * 0.5 * self.pixel;
        let hh = self.height as f32 * 0.5 * self.pixel;
        [
            self.center[0] - hw,
            self.center[1] - hh,
            self.center[0] + hw,
            self.center[1] + hh,
        ]
    }

    /// The unit direction from surface point `p` toward the camera.
    #[inline]
    pub fn toward_camera(&self, p: V3) -> V3 {
        match self.projection {
            Projection::Orthographic => V3::Z,
            Projection::Pinhole { eye_z, .. } => (self.eye(eye_z) - p).normalize(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_light_falls_off_with_distance_and_angle() {
        let led = Light::Point {
            position: v3(0.0, 0.0, 100.0),
            rgb: v3(1e4, 1e4, 1e4),
            axis: v3(0.0, 0.0, -1.0),
            exponent: exponent_for_half_angle(30.0),
        };
        let (l, e, d) = led.at(V3::ZERO).unwrap();
        assert_eq!(l, V3::Z);
        assert!((e.x - 1.0).abs() < 1e-5 && (d - 100.0).abs() < 1e-4);
        let (_, e2, _) = led.at(v3(0.0, 0.0, 50.0)).unwrap();
        assert!((e2.x - 4.0).abs() < 1e-4);
        // 30 degrees off axis at the same distance: half.
        let p = v3(
            100.0 * 30f32.to_radians().sin(),
            0.0,
            100.0 - 100.0 * 30f32.to_radians().cos(),
        );
        let (_, e3, _) = led.at(p).unwrap();
        assert!((e3.x - 0.5).abs() < 1e-3, "{e3:?}");
        assert!(led.at(v3(0.0, 0.0, 150.0)).is_none());
    }

    #[test]
    fn view_maps_rows_up() {
        let v = View::square(4, 2.0, [0.0, 0.0]);
        assert_eq!(v.xy(0, 0), (-0.75, 0.75));
        assert_eq!(v.xy(3, 3), (0.75, -0.75));
        assert_eq!(v.region(), [-1.0, -1.0, 1.0, 1.0]);
    }

    #[test]
    fn pinhole_rays_leave_the_optical_centre_through_the_pixel_grid() {
        // 5 x 5 pixels, f = 10 px, eye 20 above the plane z = 0: a pitch of 2 there.
        let v = View::pinhole(5, 10.0, [1.0, 2.0], 20.0, 0.0);
        assert_eq!(v.pixel, 2.0);
        let (o, d) = v.pinhole_ray(2, 2).unwrap();
        assert_eq!((o, d), (v3(1.0, 2.0, 20.0), v3(0.0, 0.0, -1.0)));
        // the top-right pixel: 2 px right, 2 up; its ray meets z = 0 at 2 pitches from the axis
        let (o, d) = v.pinhole_ray(0, 4).unwrap();
        let p = o + d * (20.0 / -d.z);
        assert!((p - v3(5.0, 6.0, 0.0)).length() < 1e-5, "{p:?}");
        assert!((v.toward_camera(p) + d).length() < 1e-6);
        assert!(View::square(4, 2.0, [0.0, 0.0]).pinhole_ray(0, 0).is_none());
    }
}
