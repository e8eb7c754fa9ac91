//! Winograd's F(2, 5) for the inter-frame convolutions (M = 5) along the frame axis: each
//! pair of output frames is 6 channel products of transformed windows of 6 frames instead of
//! 10 products. Points 0, 1, -1, 2, -2 and infinity (those of F(4x4, 3x3)); the matrices are
//! the Cook-Toom construction's, checked against the direct sum in the tests.

use super::kernels::matmul;
use super::weights::{Conv, SLOPE};

/// Bᵀ (6 x 6); [`input_transform`] writes its rows out.
#[cfg_attr(not(test), allow(dead_code))]
const BT: [[f32; 6]; 6] = [
    [4.0, 0.0, -5.0, 0.0, 1.0, 0.0],
    [0.0, -4.0, -4.0, 1.0, 1.0, 0.0],
    [0.0, 4.0, -4.0, -1.0, 1.0, 0.0],
    [0.0, -2.0, -1.0, 2.0, 1.0, 0.0],
    [0.0, 2.0, -1.0, -2.0, 1.0, 0.0],
    [0.0, 4.0, 0.0, -5.0, 0.0, 1.0],
];
/// G (6 x 5).
const G: [[f32; 5]; 6] = [
    [0.25, 0.0, 0.0, 0.0, 0.0],
    [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
    [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
    [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0, 1.0 / 3.0, 2.0 / 3.0],
    [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0, -1.0 / 3.0, 2.0 / 3.0],
    [0.0, 0.0, 0.0, 0.0, 1.0],
];
/// Aᵀ (2 x 6); [`output_transform`] writes its rows out.
#[cfg_attr(not(test), allow(dead_code))]
const AT: [[f32; 6]; 2] = [
    [1.0, 1.0, 1.0, 1.0, 1.0, 0.0],
    [0.0, 1.0, -1.0, 2.0, -2.0, 1.0],
];

/// One inter-frame block (M = 5) in the Winograd domain: 6 matrices `c x c`.
pub(super) struct FrameWinograd {
    c: usize,
    u: Vec<f32>,
    bias: Vec<f32>,
}

/// Per-thread buffers of transformed windows and products.
#[derive(Default)]
pub(super) struct FrameScratch {
    v: Vec<f32>,
    m: Vec<f32>,
}

impl FrameWinograd {
    /// The transformed kernels of `conv` (5 taps), or `None` for another kernel length.
    pub fn new(conv: &Conv) -> Option<FrameWinograd> {
        if conv.taps != 5 || conv.cin != conv.cout {
            return None;
        }
        let n = conv.cin * conv.cout;
        let mut u = vec![0.0; 6 * n];
        for (k, row) in G.iter().enumerate() {
            for (j, g) in row.iter().enumerate() {
                for (u, w) in u[k * n..(k + 1) * n].iter_mut().zip(conv.tap(j)) {
                    *u += g * w;
                }
            }
        }
        Some(FrameWinograd {
            c: conv.cin,
            u,
            bias: conv.b.clone(),
        })
    }

    /// Frames needed in the padded input for `q` outputs: whole pairs plus the kernel's 4.
    pub fn padded_frames(q: usize) -> usize {
        2 * q.div_ceil(2) + 4
    }

    /// The block with bias and LeakyReLU: `a` holds [`padded_frames`](Self::padded_frames)
    /// frames of `block` floats (P pixels x C channels; the padding filled), `out` the `q`
    /// output frames.
    pub fn conv(&self, a: &[f32], out: &mut [f32], q: usize, block: usize, s: &mut FrameScratch) {
        #[cfg(target_arch = "x86_64")]
        if super::kernels::has_avx2() {
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            return unsafe { self.conv_avx2(a, out, q, block, s) };
        }
        self.conv_body(a, out, q, block, s);
    }

    /// [`conv`](Self::conv) compiled for AVX2 (the transforms vectorise wider).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn conv_avx2(&self, a: &[f32], out: &mut [f32], q: usize, block: usize, s: &mut FrameScratch) {
        self.conv_body(a, out, q, block, s);
    }

    #[inline(always)]
    fn conv_body(&self, a: &[f32], out: &mut [f32], q: usize, block: usize, s: &mut FrameScratch) {
        let c = self.c;
        let pairs = q.div_ceil(2);
        let p = block / c;
        s.v.resize(6 * pairs * block, 0.0);
        s.m.resize(6 * pairs * block, 0.0);
        {
            let mut slabs = s.v.chunks_exact_mut(pairs * block);
            let mut v: [&mut [f32]; 6] = std::array::from_fn(|_| slabs.next().expect("6"));
            for i in 0..pairs {
                let x: [&[f32]; 6] =
                    std::array::from_fn(|j| &a[(2 * i + j) * block..(2 * i + j + 1) * block]);
                let o: [&mut [f32]; 6] = {
                    let [v0, v1, v2, v3, v4, v5] = &mut v;
                    let at = i * block..(i + 1) * block;
                    [
                        &mut v0[at.clone()],
                        &mut v1[at.clone()],
                        &mut v2[at.clone()],
                        &mut v3[at.clone()],
                        &mut v4[at.clone()],
                        &mut v5[at],
                    ]
                };
                input_transform(&x, o, block);
            }
        }
        for k in 0..6 {
            let at = k * pairs * block;
            let u = &self.u[k * c * c..(k + 1) * c * c];
            matmul(pairs * p, c, c, &s.v[at..], c, u, &mut s.m[at..], c, false);
        }
        for i in 0..pairs {
            let m: [&[f32]; 6] =
                std::array::from_fn(|k| &s.m[(k * pairs + i) * block..(k * pairs + i + 1) * block]);
            let (first, second) = out[2 * i * block..].split_at_mut(block);
            let second = if 2 * i + 1 < q {
                Some(&mut second[..block])
            } else {
                None
            };
            output_transform(&m, first, second, &self.bias);
        }
    }
}

/// Bᵀ x of one window of 6 frames (slices of `len`) into the 6 transformed frames, in one
/// sweep (the rows of [`BT`] written out: no products with its zeros).
#[inline(always)]
fn input_transform(x: &[&[f32]; 6], o: [&mut [f32]; 6], len: usize) {
    let [o0, o1, o2, o3, o4, o5] = o;
    let (x0, x1, x2, x3, x4, x5) = (
        &x[0][..len],
        &x[1][..len],
        &x[2][..len],
        &x[3][..len],
        &x[4][..len],
        &x[5][..len],
    );
    let (o0, o1, o2, o3, o4, o5) = (
        &mut o0[..len],
        &mut o1[..len],
        &mut o2[..len],
        &mut o3[..len],
        &mut o4[..len],
        &mut o5[..len],
    );
    for e in 0..len {
        let (a, b, c, d, f, g) = (x0[e], x1[e], x2[e], x3[e], x4[e], x5[e]);
        o0[e] = 4.0 * a - 5.0 * c + f;
        o1[e] = -4.0 * b - 4.0 * c + d + f;
        o2[e] = 4.0 * b - 4.0 * c - d + f;
        o3[e] = -2.0 * b - c + 2.0 * d + f;
        o4[e] = 2.0 * b - c - 2.0 * d + f;
        o5[e] = 4.0 * b - 5.0 * d + g;
    }
}

/// Aᵀ m of one pair of output frames, with bias and LeakyReLU (the rows of [`AT`] written
/// out); the second frame only when there is one.
#[inline(always)]
fn output_transform(m: &[&[f32]; 6], first: &mut [f32], second: Option<&mut [f32]>, bias: &[f32]) {
    let c = bias.len();
    let act = |v: f32| if v < 0.0 { SLOPE * v } else { v };
    let mut second = second;
    for (p, y0) in first.chunks_exact_mut(c).enumerate() {
        let at = p * c..(p + 1) * c;
        let (m0, m1, m2, m3, m4, m5) = (
            &m[0][at.clone()],
            &m[1][at.clone()],
            &m[2][at.clone()],
            &m[3][at.clone()],
            &m[4][at.clone()],
            &m[5][at.clone()],
        );
        for ch in 0..c {
            y0[ch] = act(m0[ch] + m1[ch] + m2[ch] + m3[ch] + m4[ch] + bias[ch]);
        }
        if let Some(y) = second.as_deref_mut() {
            let y1 = &mut y[at];
            for ch in 0..c {
                y1[ch] = act(m1[ch] - m2[ch] + 2.0 * (m3[ch] - m4[ch]) + m5[ch] + bias[ch]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The written-out transforms are Bᵀ and Aᵀ (LeakyReLU after Aᵀ, with the bias).
    #[test]
    fn the_transforms_are_the_matrices() {
        let len = 3;
        let x: Vec<Vec<f32>> = (0..6)
            .map(|j| {
                (0..len)
                    .map(|e| ((j * 7 + e * 3) as f32 * 0.61).sin())
                    .collect()
            })
            .collect();
        let xs: [&[f32]; 6] = std::array::from_fn(|j| x[j].as_slice());
        let mut o = vec![vec![0.0f32; len]; 6];
        {
            let mut it = o.iter_mut();
            let os: [&mut [f32]; 6] = std::array::from_fn(|_| it.next().unwrap().as_mut_slice());
            input_transform(&xs, os, len);
        }
        for (k, row) in BT.iter().enumerate() {
            for e in 0..len {
                let want: f32 = (0..6).map(|j| row[j] * x[j][e]).sum();
                assert!((o[k][e] - want).abs() < 1e-5, "Bᵀ row {k}");
            }
        }
        let bias = [0.2f32, -0.1, 0.05];
        let (mut y0, mut y1) = (vec![0.0f32; 3], vec![0.0f32; 3]);
        output_transform(&xs, &mut y0, Some(&mut y1), &bias);
        for (o, y) in [&y0, &y1].into_iter().enumerate() {
            for ch in 0..3 {
                let v: f32 = (0..6).map(|k| AT[o][k] * x[k][ch]).sum::<f32>() + bias[ch];
                let want = if v < 0.0 { SLOPE * v } else { v };
                assert!((y[ch] - want).abs() < 1e-5, "Aᵀ row {o}");
            }
        }
    }

    /// Aᵀ [(G g) ⊙ (Bᵀ d)] is the correlation of d with g.
    #[test]
    fn the_matrices_compute_the_correlation() {
        let g = [0.3f32, -1.2, 0.7, 2.0, -0.4];
        let d = [1.0f32, -0.5, 2.5, 0.25, -1.5, 3.0];
        let gg: Vec<f32> = G
            .iter()
            .map(|r| r.iter().zip(&g).map(|(a, b)| a * b).sum())
            .collect();
        let bd: Vec<f32> = BT
            .iter()
            .map(|r| r.iter().zip(&d).map(|(a, b)| a * b).sum())
            .collect();
        for (i, row) in AT.iter().enumerate() {
            let y: f32 = (0..6).map(|k| row[k] * gg[k] * bd[k]).sum();
            let want: f32 = (0..5).map(|j| g[j] * d[i + j]).sum();
            assert!((y - want).abs() < 1e-5, "output {i}: {y} against {want}");
        }
    }
}
