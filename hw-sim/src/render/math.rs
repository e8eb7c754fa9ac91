//! A small 3-vector for the renderer (f32, value type).

use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub};

/// A 3-vector: a point or a direction in the workspace frame (x right, y up, z toward the
/// camera).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct V3 {
    /// x (image column direction).
    pub x: f32,
    /// y (up in the image).
    pub y: f32,
    /// z (toward the camera).
    pub z: f32,
}

/// Shorthand constructor.
pub const fn v3(x: f32, y: f32, z: f32) -> V3 {
    V3 { x, y, z }
}

impl V3 {
    /// The zero vector.
    pub const ZERO: V3 = v3(0.0, 0.0, 0.0);
    /// The unit vector toward the camera.
    pub const Z: V3 = v3(0.0, 0.0, 1.0);

    /// From an array.
    pub fn from_array(a: [f32; 3]) -> V3 {
        v3(a[0], a[1], a[2])
    }

    /// As an array.
    pub fn to_array(self) -> [f32; 3] {
        [self.x, self.y, self.z]
    }

    /// Dot product.
    #[inline]
    pub fn dot(self, o: V3) -> f32 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }

    /// Cross product.
    #[inline]
    pub fn cross(self, o: V3) -> V3 {
        v3(
            self.y * o.z - self.z * o.y,
            self.z * o.x - self.x * o.z,
            self.x * o.y - self.y * o.x,
        )
    }

    /// Euclidean length.
    #[inline]
    pub fn length(self) -> f32 {
        self.dot(self).sqrt()
    }

    /// The unit vector along `self` (zero stays zero).
    #[inline]
    pub fn normalize(self) -> V3 {
        let n = self.length();
        if n > 0.0 { self / n } else { self }
    }

    /// Component-wise product.
    #[inline]
    pub fn mul_elem(self, o: V3) -> V3 {
        v3(self.x * o.x, self.y * o.y, self.z * o.z)
    }
}

impl Add for V3 {
    type Output = V3;
    #[inline]
    fn add(self, o: V3) -> V3 {
        v3(self.x + o.x, self.y + o.y, self.z + o.z)
    }
}

impl AddAssign for V3 {
    #[inline]
    fn add_assign(&mut self, o: V3) {
        *self = *self + o;
    }
}

impl Sub for V3 {
    type Output = V3;
    #[inline]
    fn sub(self, o: V3) -> V3 {
        v3(self.x - o.x, self.y - o.y, self.z - o.z)
    }
}

impl Mul<f32> for V3 {
    type Output = V3;
    #[inline]
    fn mul(self, s: f32) -> V3 {
        v3(self.x * s, self.y * s, self.z * s)
    }
}

impl Div<f32> for V3 {
    type Output = V3;
    #[inline]
    fn div(self, s: f32) -> V3 {
        v3(self.x / s, self.y / s, self.z / s)
    }
}

impl Neg for V3 {
    type Output = V3;
    #[inline]
    fn neg(self) -> V3 {
        v3(-self.x, -self.y, -self.z)
    }
}

/// Unit normal of a height field z = h(x, y) with gradient (hx, hy).
#[inline]
pub fn normal_from_gradient(hx: f32, hy: f32) -> V3 {
    v3(-hx, -hy, 1.0).normalize()
}

/// A unit vector perpendicular to `n` (for building tangent frames).
pub fn any_perpendicular(n: V3) -> V3 {
    let a = if n.x.abs() < 0.9 {
        v3(1.0, 0.0, 0.0)
    } else {
        v3(0.0, 1.0, 0.0)
    };
    a.cross(n).normalize()
}

/// Hermite smoothstep on [e0, e1].
#[inline]
pub fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}
