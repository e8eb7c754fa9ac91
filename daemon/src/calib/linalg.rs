//! Tiny dense linear algebra in f64: solving small systems by Gaussian elimination.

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
    fn solves_and_detects_singular() {
        let x = solve(&[2.0, 1.0, 1.0, 3.0], &[3.0, 5.0]).unwrap();
        assert!((x[0] - 0.8).abs() < 1e-12 && (x[1] - 1.4).abs() < 1e-12);
        assert!(solve(&[1.0, 2.0, 2.0, 4.0], &[1.0, 2.0]).is_none());
    }
}
