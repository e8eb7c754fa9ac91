//! Tiny dense linear algebra in f64, the workspace's one copy: 3 x 3 systems and inverses
//! (Cramer's rule, for per-pixel least squares), small square systems by Gaussian
//! elimination and weighted least squares through the normal equations (calibration fits).

/// The determinant of a 3 x 3 matrix.
pub fn det3(m: &[[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// Whether `a` is too near singular to solve: its determinant (NaN included) is below
/// `1e-9` times its trace cubed, a scale-free test for the normal matrices `L^T L` of
/// light directions.
fn near_singular(a: &[[f64; 3]; 3], d: f64) -> bool {
    let scale = a[0][0] + a[1][1] + a[2][2];
    d.abs().is_nan() || d.abs() <= 1e-9 * scale.abs().powi(3)
}

/// Solves the 3 x 3 system `a x = r` by Cramer's rule; `None` when `a` is near singular.
pub fn solve3(a: [[f64; 3]; 3], r: [f64; 3]) -> Option<[f64; 3]> {
    let d = det3(&a);
    if near_singular(&a, d) {
        return None;
    }
    let mut x = [0.0; 3];
    for (col, xc) in x.iter_mut().enumerate() {
        let mut m = a;
        for row in 0..3 {
            m[row][col] = r[row];
        }
        *xc = det3(&m) / d;
    }
    Some(x)
}

/// The inverse of `a` (its adjugate over its determinant); `None` when `a` is near singular.
/// For many right-hand sides with one matrix (least squares at every pixel).
pub fn inverse3(a: [[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let d = det3(&a);
    if near_singular(&a, d) {
        return None;
    }
    // The adjugate's entries are cofactors of the transposed position.
    Some(std::array::from_fn(|i| {
        std::array::from_fn(|j| {
            let (r1, r2) = ((j + 1) % 3, (j + 2) % 3);
            let (c1, c2) = ((i + 1) % 3, (i + 2) % 3);
            (a[r1][c1] * a[r2][c2] - a[r1][c2] * a[r2][c1]) / d
        })
    }))
}

/// `L^T L` of unit light directions `L` (q x 3), the normal matrix of Lambertian least
/// squares.
pub fn normal_matrix(lights: &[[f32; 3]]) -> [[f64; 3]; 3] {
    let mut a = [[0f64; 3]; 3];
    for l in lights {
        for r in 0..3 {
            for c in 0..3 {
                a[r][c] += f64::from(l[r]) * f64::from(l[c]);
            }
        }
    }
    a
}

/// Solves `a x = b` for square `a` (n x n, row-major) by Gaussian elimination with partial
/// pivoting. `None` when `a` is singular to working precision (a pivot below `1e-12` times
/// the largest entry).
pub fn solve(a: &[f64], b: &[f64]) -> Option<Vec<f64>> {
    let n = b.len();
    debug_assert_eq!(a.len(), n * n);
    let mut m = a.to_vec();
    let mut x = b.to_vec();
    let scale = m.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    if scale == 0.0 || !scale.is_finite() {
        return None;
    }
    for col in 0..n {
        let piv =
            (col..n).max_by(|&i, &j| m[i * n + col].abs().total_cmp(&m[j * n + col].abs()))?;
        if m[piv * n + col].abs() <= 1e-12 * scale {
            return None;
        }
        if piv != col {
            for k in 0..n {
                m.swap(col * n + k, piv * n + k);
            }
            x.swap(col, piv);
        }
        for row in col + 1..n {
            let f = m[row * n + col] / m[col * n + col];
            if f == 0.0 {
                continue;
            }
            for k in col..n {
                m[row * n + k] -= f * m[col * n + k];
            }
            x[row] -= f * x[col];
        }
    }
    for col in (0..n).rev() {
        let mut s = x[col];
        for k in col + 1..n {
            s -= m[col * n + k] * x[k];
        }
        x[col] = s / m[col * n + col];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Least squares through the normal equations: accumulates rows `(a_i, b_i, w_i)` and
/// solves `(A^T W A) x = A^T W b`.
#[derive(Clone, Debug)]
pub struct NormalEquations {
    n: usize,
    ata: Vec<f64>,
    atb: Vec<f64>,
}

impl NormalEquations {
    /// An empty system of `n` unknowns.
    pub fn new(n: usize) -> Self {
        NormalEquations {
            n,
            ata: vec![0.0; n * n],
            atb: vec![0.0; n],
        }
    }

    /// Adds one weighted row.
    pub fn add(&mut self, row: &[f64], b: f64, w: f64) {
        for (i, ri) in row.iter().enumerate().take(self.n) {
            let wi = w * ri;
            self.atb[i] += wi * b;
            for (a, rj) in self.ata[i * self.n..(i + 1) * self.n].iter_mut().zip(row) {
                *a += wi * rj;
            }
        }
    }

    /// Solves the system; `None` when it is singular.
    pub fn solve(&self) -> Option<Vec<f64>> {
        solve(&self.ata, &self.atb)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_by_three_solves_inverts_and_refuses_singular() {
        let a = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]];
        let x = solve3(a, [1.0, 2.0, 3.0]).unwrap();
        let inv = inverse3(a).unwrap();
        for (r, row) in a.iter().enumerate() {
            let back: f64 = row.iter().zip(&x).map(|(a, x)| a * x).sum();
            assert!((back - [1.0, 2.0, 3.0][r]).abs() < 1e-12);
            let id: [f64; 3] = std::array::from_fn(|c| (0..3).map(|k| row[k] * inv[k][c]).sum());
            let want: [f64; 3] = std::array::from_fn(|c| f64::from(u8::from(r == c)));
            assert!(
                id.iter().zip(want).all(|(i, w)| (i - w).abs() < 1e-12),
                "{id:?}"
            );
        }
        // Lights in one plane: L^T L is singular, at any scale.
        let flat = normal_matrix(&[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.6, 0.8, 0.0]]);
        assert!(solve3(flat, [1.0; 3]).is_none() && inverse3(flat).is_none());
        assert!(solve3([[f64::NAN; 3]; 3], [1.0; 3]).is_none());
    }

    #[test]
    fn solves_and_detects_singular() {
        let x = solve(&[2.0, 1.0, 1.0, 3.0], &[3.0, 5.0]).unwrap();
        assert!((x[0] - 0.8).abs() < 1e-12 && (x[1] - 1.4).abs() < 1e-12);
        assert!(solve(&[1.0, 2.0, 2.0, 4.0], &[1.0, 2.0]).is_none());
    }
}
