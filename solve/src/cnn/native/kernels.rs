//! The native executor's building blocks: one matrix product (the `gemm` crate), bias with
//! LeakyReLU, the padding of the frame axis, and disjoint writes from several threads.

use super::weights::SLOPE;

/// `c (+)= a · b`: `a` is `m x k` with rows `lda` floats apart (rows may overlap: a row of
/// consecutive cells is one long input row), `b` is `k x n` row-major, `c` is `m x n` with
/// rows `ldc` apart. Without `accumulate`, `c` is overwritten. Single-threaded: the
/// executor parallelises around it.
///
/// # Panics
/// If a slice is shorter than the shape needs.
#[allow(clippy::too_many_arguments)]
pub(super) fn matmul(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    lda: usize,
    b: &[f32],
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(a.len() >= (m - 1) * lda + k, "a is too short");
    assert!(b.len() >= k * n, "b is too short");
    assert!(c.len() >= (m - 1) * ldc + n, "c is too short");
    if k == 0 {
        if !accumulate {
            for row in c.chunks_mut(ldc).take(m) {
                row[..n].fill(0.0);
            }
        }
        return;
    }
    // SAFETY: the asserts above keep every element gemm reads or writes inside the slices
    // (row strides as given, unit column strides); `c` does not alias `a` or `b` (one is
    // borrowed mutably).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            ldc as isize,
            accumulate,
            a.as_ptr(),
            1,
            lda as isize,
            b.as_ptr(),
            1,
            n as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// Whether this CPU runs the AVX2 and FMA builds of the hot loops.
#[cfg(target_arch = "x86_64")]
pub(super) fn has_avx2() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

/// Adds `bias` to every row of `x` (rows of `bias.len()`), then LeakyReLU when `act`.
pub(super) fn bias_act(x: &mut [f32], bias: &[f32], act: bool) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: the CPU has AVX2 and FMA (checked just above).
        return unsafe { bias_act_avx2(x, bias, act) };
    }
    bias_act_body(x, bias, act);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn bias_act_avx2(x: &mut [f32], bias: &[f32], act: bool) {
    bias_act_body(x, bias, act);
}

#[inline(always)]
fn bias_act_body(x: &mut [f32], bias: &[f32], act: bool) {
    for row in x.chunks_exact_mut(bias.len()) {
        for (v, b) in row.iter_mut().zip(bias) {
            let s = *v + b;
            *v = if act && s < 0.0 { SLOPE * s } else { s };
        }
    }
}

/// Fills the `pad` blocks before the `q` interior blocks of `x` and those after them up to
/// `total` blocks (blocks of `block` floats): circularly, block i of the padded axis is
/// interior block `(i - pad) mod q` (wrapping as often as needed when q < pad); otherwise
/// with zeros.
pub(super) fn frame_pad(
    x: &mut [f32],
    q: usize,
    pad: usize,
    total: usize,
    block: usize,
    circular: bool,
) {
    for i in (0..pad).chain(pad + q..total) {
        let dst = i * block;
        if circular {
            let src = (pad + (i as isize - pad as isize).rem_euclid(q as isize) as usize) * block;
            x.copy_within(src..src + block, dst);
        } else {
            x[dst..dst + block].fill(0.0);
        }
    }
}

/// A float buffer that threads write disjoint ranges of.
pub(super) struct SharedOut {
    ptr: *mut f32,
    len: usize,
}

// SAFETY: `write` is unsafe and its callers promise disjoint ranges; the buffer outlives
// the parallel section that holds this (it is borrowed mutably for `'_` by `new`'s caller).
unsafe impl Sync for SharedOut {}
unsafe impl Send for SharedOut {}

impl SharedOut {
    /// Borrows `buf` for disjoint writes.
    pub fn new(buf: &mut [f32]) -> SharedOut {
        SharedOut {
            ptr: buf.as_mut_ptr(),
            len: buf.len(),
        }
    }

    /// Copies `src` to `at..at + src.len()`.
    ///
    /// # Safety
    /// No other thread writes or reads that range meanwhile, and the buffer given to
    /// [`new`](Self::new) is alive and not otherwise borrowed.
    pub unsafe fn write(&self, at: usize, src: &[f32]) {
        assert!(at + src.len() <= self.len, "write past the buffer");
        // SAFETY: in bounds (asserted); exclusivity is the caller's promise.
        unsafe { std::ptr::copy_nonoverlapping(src.as_ptr(), self.ptr.add(at), src.len()) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matmul_matches_a_plain_loop_with_overlapping_rows() {
        let (m, k, n, lda) = (7, 6, 5, 2);
        let a: Vec<f32> = (0..(m - 1) * lda + k)
            .map(|i| (i as f32 * 0.37).sin())
            .collect();
        let b: Vec<f32> = (0..k * n).map(|i| (i as f32 * 0.11).cos()).collect();
        let mut c = vec![1.0; m * n];
        matmul(m, k, n, &a, lda, &b, &mut c, n, true);
        for i in 0..m {
            for j in 0..n {
                let want: f32 = 1.0 + (0..k).map(|t| a[i * lda + t] * b[t * n + j]).sum::<f32>();
                assert!((c[i * n + j] - want).abs() < 1e-5, "{i} {j}");
            }
        }
    }

    #[test]
    fn circular_padding_wraps_as_often_as_needed() {
        // Q = 3, pad 2 (M = 5): the contract's `1 2 | 0 1 2 | 0 1`.
        let mut x = vec![9.0, 9.0, 0.0, 1.0, 2.0, 9.0, 9.0];
        frame_pad(&mut x, 3, 2, 7, 1, true);
        assert_eq!(x, [1.0, 2.0, 0.0, 1.0, 2.0, 0.0, 1.0]);
        // Q = 1 sees its one frame five times.
        let mut x = vec![9.0, 9.0, 4.0, 9.0, 9.0];
        frame_pad(&mut x, 1, 2, 5, 1, true);
        assert_eq!(x, [4.0; 5]);
        let mut x = vec![9.0, 9.0, 4.0, 5.0, 9.0, 9.0];
        frame_pad(&mut x, 2, 2, 6, 1, false);
        assert_eq!(x, [0.0, 0.0, 4.0, 5.0, 0.0, 0.0]);
    }
}
