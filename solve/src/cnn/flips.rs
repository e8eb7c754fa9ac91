//! The eight flips and transpositions of the image plane (the dihedral group of the square),
//! for test-time averaging: each pass's inputs are turned by one of them, with the light
//! directions turned to match, and its normals turned back.
//!
//! The network is trained on all eight (`model/mtpscnn/data.py`), but nothing in its
//! weights makes it exactly equivariant to them; the average over the eight is (a test).

use ndarray::{Array2, Array3, Array4, ArrayView2, ArrayView3, ArrayView4, Axis};

/// One of the eight: first the rows and columns are reversed where asked, then the image is
/// transposed where asked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Flip {
    /// Reverse the row order (y to -y).
    pub rows: bool,
    /// Reverse the column order (x to -x).
    pub cols: bool,
    /// Swap rows and columns after the reversals ((x, y) to (-y, -x): x is the column, y
    /// points against the row).
    pub transpose: bool,
}

impl Flip {
    /// The identity first, then the other seven.
    pub const ALL: [Flip; 8] = {
        let mut all = [Flip {
            rows: false,
            cols: false,
            transpose: false,
        }; 8];
        let mut i = 0;
        while i < 8 {
            all[i] = Flip {
                rows: i & 1 != 0,
                cols: i & 2 != 0,
                transpose: i & 4 != 0,
            };
            i += 1;
        }
        all
    };

    /// Whether this is the identity.
    pub fn is_identity(self) -> bool {
        !(self.rows || self.cols || self.transpose)
    }

    /// A direction (light or normal, in the rig's frame) as the flipped image sees it.
    pub fn vector(self, v: [f32; 3]) -> [f32; 3] {
        let [mut x, mut y, z] = v;
        if self.rows {
            y = -y;
        }
        if self.cols {
            x = -x;
        }
        if self.transpose {
            (x, y) = (-y, -x);
        }
        [x, y, z]
    }

    /// The inverse of [`vector`](Self::vector): a direction of the flipped image back in the
    /// original one.
    pub fn unvector(self, v: [f32; 3]) -> [f32; 3] {
        let [mut x, mut y, z] = v;
        if self.transpose {
            (x, y) = (-y, -x);
        }
        if self.rows {
            y = -y;
        }
        if self.cols {
            x = -x;
        }
        [x, y, z]
    }

    /// Frames (Q x C x h x w) flipped in their last two axes.
    pub fn images(self, a: ArrayView4<f32>) -> Array4<f32> {
        self.view(a, Axis(2), Axis(3))
            .as_standard_layout()
            .into_owned()
    }

    /// A mask (h x w) flipped.
    pub fn mask(self, m: ArrayView2<bool>) -> Array2<bool> {
        self.view(m, Axis(0), Axis(1))
            .as_standard_layout()
            .into_owned()
    }

    /// A normal map of the flipped image (h' x w' x 3) back in the original image: the
    /// pixels moved back and every normal turned back.
    pub fn unflip_normals(self, n: ArrayView3<f32>) -> Array3<f32> {
        let mut v = n;
        // The inverse of "reverse, then transpose" is "transpose, then reverse".
        if self.transpose {
            v.swap_axes(0, 1);
        }
        if self.rows {
            v.invert_axis(Axis(0));
        }
        if self.cols {
            v.invert_axis(Axis(1));
        }
        let mut out = v.as_standard_layout().into_owned();
        for mut px in out.lanes_mut(Axis(2)) {
            let [x, y, z] = self.unvector([px[0], px[1], px[2]]);
            px[0] = x;
            px[1] = y;
            px[2] = z;
        }
        out
    }

    /// `a` with the flip applied as a view, `rows` and `cols` naming the image axes.
    fn view<'a, T, D: ndarray::Dimension>(
        self,
        a: ndarray::ArrayView<'a, T, D>,
        rows: Axis,
        cols: Axis,
    ) -> ndarray::ArrayView<'a, T, D> {
        let mut v = a;
        if self.rows {
            v.invert_axis(rows);
        }
        if self.cols {
            v.invert_axis(cols);
        }
        if self.transpose {
            v.swap_axes(rows.index(), cols.index());
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;

    #[test]
    fn eight_distinct_with_the_identity_first() {
        assert!(Flip::ALL[0].is_identity());
        for (i, a) in Flip::ALL.iter().enumerate() {
            for b in &Flip::ALL[i + 1..] {
                assert_ne!(a, b);
            }
        }
    }

    #[test]
    fn unvector_undoes_vector() {
        let v = [0.3, -0.5, 0.81];
        for f in Flip::ALL {
            let back = f.unvector(f.vector(v));
            assert_eq!(back, v, "{f:?}");
        }
    }

    /// A pixel's position (x = column, y = minus row) moves as its directions do: a
    /// height field's normal at a pixel, flipped with the image, is the flipped field's
    /// normal at the moved pixel.
    #[test]
    fn directions_move_with_the_pixels() {
        let (h, w) = (5usize, 7usize);
        // z = a x + b y over the grid: the normal is (-a, -b, 1), normalised.
        let (a, b) = (0.4f32, -0.7f32);
        let field = Array3::from_shape_fn((1, h, w), |(_, r, c)| a * c as f32 + b * -(r as f32));
        let flipped = Flip::ALL.map(|f| f.view(field.view(), Axis(1), Axis(2)).to_owned());
        for (f, g) in Flip::ALL.iter().zip(&flipped) {
            let (fh, fw) = (g.shape()[1], g.shape()[2]);
            // The flipped field's slope by finite differences: along x (columns) and y
            // (against the rows).
            let sx = g[[0, 1, 2]] - g[[0, 1, 1]];
            let sy = g[[0, 1, 1]] - g[[0, 2, 1]];
            assert!(fh > 2 && fw > 2);
            let n = f.vector([-a, -b, 1.0]);
            assert!(
                (n[0] + sx).abs() < 1e-5 && (n[1] + sy).abs() < 1e-5,
                "{f:?}"
            );
        }
    }

    #[test]
    fn normals_come_back_where_they_were() {
        let (h, w) = (4usize, 6usize);
        let n = Array3::from_shape_fn((h, w, 3), |(y, x, c)| (y * 100 + x * 10 + c) as f32);
        for f in Flip::ALL {
            let mut moved = f
                .view(n.view(), Axis(0), Axis(1))
                .as_standard_layout()
                .into_owned();
            for mut px in moved.lanes_mut(Axis(2)) {
                let v = f.vector([px[0], px[1], px[2]]);
                px.assign(&ndarray::arr1(&v));
            }
            assert_eq!(f.unflip_normals(moved.view()), n, "{f:?}");
        }
    }
}
