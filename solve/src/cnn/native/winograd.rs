//! Winograd's F(2x2, 3x3) (Lavin and Gray, 2016) for the intra-frame 3 x 3 convolutions:
//! each 2 x 2 block of outputs is 16 channel products of transformed 4 x 4 input tiles with
//! transformed kernels, instead of 36 products of the direct form. The transforms are
//! additions and halvings, exact enough that the result matches the direct form to float
//! rounding (the tests hold it to 1e-4 on normals against tract).

use super::Band;
use super::kernels::matmul;
use super::weights::{Conv, SLOPE};

/// Floats of transformed tiles per chunk (a chunk's products stay in cache).
const CHUNK_FLOATS: usize = 1 << 17;

/// One 3 x 3 block's kernels in the Winograd domain: 16 matrices `cin x cout`.
pub(super) struct Winograd {
    cin: usize,
    cout: usize,
    u: Vec<f32>,
    bias: Vec<f32>,
}

/// Per-thread buffers of transformed tiles and products.
#[derive(Default)]
pub(super) struct Scratch {
    v: Vec<f32>,
    m: Vec<f32>,
    /// Where a tile's second output row goes when the band ends after its first.
    spare: Vec<f32>,
}

impl Winograd {
    /// `G g Gᵀ` of every kernel of `conv` (3 x 3 taps).
    pub fn new(conv: &Conv) -> Winograd {
        let (cin, cout) = (conv.cin, conv.cout);
        let mut u = vec![0.0; 16 * cin * cout];
        for i in 0..cin {
            for o in 0..cout {
                let g = |dy: usize, dx: usize| conv.w[((dy * 3 + dx) * cin + i) * cout + o];
                // G g: 4 x 3.
                let column = |x: usize| {
                    let (a, b, c) = (g(0, x), g(1, x), g(2, x));
                    [a, 0.5 * (a + b + c), 0.5 * (a - b + c), c]
                };
                let columns = [column(0), column(1), column(2)];
                let gg: [[f32; 3]; 4] =
                    std::array::from_fn(|r| std::array::from_fn(|x| columns[x][r]));
                // (G g) Gᵀ: 4 x 4.
                for (r, row) in gg.iter().enumerate() {
                    let (a, b, c) = (row[0], row[1], row[2]);
                    let t = [a, 0.5 * (a + b + c), 0.5 * (a - b + c), c];
                    for (s, v) in t.iter().enumerate() {
                        u[((r * 4 + s) * cin + i) * cout + o] = *v;
                    }
                }
            }
        }
        Winograd {
            cin,
            cout,
            u,
            bias: conv.b.clone(),
        }
    }

    /// The block (with bias and LeakyReLU) on `tiles` (the top-left output pixel of each
    /// 2 x 2 block, window coordinates; rows end at `r1`) of `src` into `dst`, band buffers
    /// with a one-cell zero border; only outputs inside the window and above `r1` are
    /// written.
    pub fn conv(
        &self,
        src: &[f32],
        dst: &mut [f32],
        geo: &Band,
        r1: usize,
        tiles: &[(usize, usize)],
        s: &mut Scratch,
    ) {
        #[cfg(target_arch = "x86_64")]
        if super::kernels::has_avx2() {
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            return unsafe { self.conv_avx2(src, dst, geo, r1, tiles, s) };
        }
        self.conv_body(src, dst, geo, r1, tiles, s);
    }

    /// [`conv`](Self::conv) compiled for AVX2: the transforms are loops the compiler
    /// vectorises, and the default x86-64 target stops at SSE2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn conv_avx2(
        &self,
        src: &[f32],
        dst: &mut [f32],
        geo: &Band,
        r1: usize,
        tiles: &[(usize, usize)],
        s: &mut Scratch,
    ) {
        self.conv_body(src, dst, geo, r1, tiles, s);
    }

    #[inline(always)]
    fn conv_body(
        &self,
        src: &[f32],
        dst: &mut [f32],
        geo: &Band,
        r1: usize,
        tiles: &[(usize, usize)],
        s: &mut Scratch,
    ) {
        let (c, co) = (self.cin, self.cout);
        debug_assert_eq!(c, geo.c);
        let total = tiles.len();
        let chunk = (CHUNK_FLOATS / (16 * c.max(co))).max(16);
        s.v.resize(16 * chunk * c, 0.0);
        s.m.resize(16 * chunk * co, 0.0);
        let zero = vec![0.0f32; c];
        let cells = src.len() / c;
        for t0 in (0..total).step_by(chunk) {
            let n = chunk.min(total - t0);
            // Input transform: Bᵀ d B of each tile, V[tile][position][channel].
            for t in 0..n {
                let (oy, ox) = tiles[t0 + t];
                // Top-left input cell: window row oy - 1, column ox - 1.
                let row = geo.row(oy) - 1;
                let col = ox;
                // Plain loops, not `array::from_fn`: its closures are not inlined into this
                // target_feature function (3.6 % of a pass in `perf`).
                let mut d: [&[f32]; 16] = [zero.as_slice(); 16];
                for (k, d) in d.iter_mut().enumerate() {
                    let (yy, xx) = (row + k / 4, col + k % 4);
                    let cell = yy * geo.wp + xx;
                    if xx < geo.wp && cell < cells {
                        *d = &src[cell * c..(cell + 1) * c];
                    }
                }
                let out = &mut s.v[t * 16 * c..(t + 1) * 16 * c];
                input_tile(&d, out, c);
            }
            for pos in 0..16 {
                let a = &s.v[pos * c..];
                let u = &self.u[pos * c * co..(pos + 1) * c * co];
                matmul(n, c, co, a, 16 * c, u, &mut s.m[pos * co..], 16 * co, false);
            }
            // Output transform: Aᵀ m A, bias, activation, the valid cells only.
            for t in 0..n {
                let (oy, ox) = tiles[t0 + t];
                let rows = (r1 - oy).min(2);
                let cols = (geo.w - ox).min(2);
                let block = &s.m[t * 16 * co..(t + 1) * 16 * co];
                let mut m: [&[f32]; 16] = [&[]; 16];
                for (k, m) in m.iter_mut().enumerate() {
                    *m = &block[k * co..(k + 1) * co];
                }
                // The tile's two output rows, two cells each.
                let top = geo.cell(oy, ox) * co;
                let (upper, lower) = dst[top..].split_at_mut(geo.wp * co);
                let mut y: [&mut [f32]; 4] = {
                    let (a, b) = upper[..2 * co].split_at_mut(co);
                    let (c2, d2) = if rows > 1 {
                        lower[..2 * co].split_at_mut(co)
                    } else {
                        s.spare.resize(2 * co, 0.0);
                        s.spare.split_at_mut(co)
                    };
                    [a, b, c2, d2]
                };
                output_tile(&m, &mut y, &self.bias, cols);
            }
        }
    }
}

/// Bᵀ d B of one tile: `d` its 16 input cells (row-major, `c` channels each) into `out`
/// (16 x c), eight channels at a time through local arrays (which the compiler knows
/// alias nothing, so it vectorises them).
#[inline(always)]
fn input_tile(d: &[&[f32]; 16], out: &mut [f32], c: usize) {
    let mut ch = 0;
    while ch + 8 <= c {
        input_lanes::<8>(d, out, c, ch);
        ch += 8;
    }
    while ch < c {
        input_lanes::<1>(d, out, c, ch);
        ch += 1;
    }
}

#[inline(always)]
fn input_lanes<const L: usize>(d: &[&[f32]; 16], out: &mut [f32], c: usize, ch: usize) {
    let mut x = [[0.0f32; L]; 16];
    for (x, d) in x.iter_mut().zip(d) {
        x.copy_from_slice(&d[ch..ch + L]);
    }
    let mut o = [[0.0f32; L]; 16];
    for l in 0..L {
        // Bᵀ d along the columns j: t[4 r + j].
        let mut t = [0.0f32; 16];
        for j in 0..4 {
            let (a, b, cc, e) = (x[j][l], x[4 + j][l], x[8 + j][l], x[12 + j][l]);
            t[j] = a - cc;
            t[4 + j] = b + cc;
            t[8 + j] = cc - b;
            t[12 + j] = b - e;
        }
        // (Bᵀ d) B along each row i.
        for i in 0..4 {
            let (a, b, cc, e) = (t[4 * i], t[4 * i + 1], t[4 * i + 2], t[4 * i + 3]);
            o[4 * i][l] = a - cc;
            o[4 * i + 1][l] = b + cc;
            o[4 * i + 2][l] = cc - b;
            o[4 * i + 3][l] = b - e;
        }
    }
    for (k, o) in o.iter().enumerate() {
        out[k * c + ch..k * c + ch + L].copy_from_slice(o);
    }
}

/// Aᵀ m A with bias and LeakyReLU of one tile into its 2 x 2 output cells `y` (row-major;
/// the second column only when `cols` is 2), eight channels at a time.
#[inline(always)]
fn output_tile(m: &[&[f32]; 16], y: &mut [&mut [f32]; 4], bias: &[f32], cols: usize) {
    let co = bias.len();
    let mut ch = 0;
    while ch + 8 <= co {
        output_lanes::<8>(m, y, bias, ch, cols);
        ch += 8;
    }
    while ch < co {
        output_lanes::<1>(m, y, bias, ch, cols);
        ch += 1;
    }
}

#[inline(always)]
fn output_lanes<const L: usize>(
    m: &[&[f32]; 16],
    y: &mut [&mut [f32]; 4],
    bias: &[f32],
    ch: usize,
    cols: usize,
) {
    let mut x = [[0.0f32; L]; 16];
    for (x, m) in x.iter_mut().zip(m) {
        x.copy_from_slice(&m[ch..ch + L]);
    }
    let mut b = [0.0f32; L];
    b.copy_from_slice(&bias[ch..ch + L]);
    let mut o = [[0.0f32; L]; 4];
    for l in 0..L {
        // Aᵀ m: two rows of four; then along each row.
        let mut s = [0.0f32; 8];
        for j in 0..4 {
            s[j] = x[j][l] + x[4 + j][l] + x[8 + j][l];
            s[4 + j] = x[4 + j][l] - x[8 + j][l] - x[12 + j][l];
        }
        for i in 0..2 {
            let (a, bb, cc, e) = (s[4 * i], s[4 * i + 1], s[4 * i + 2], s[4 * i + 3]);
            let v0 = a + bb + cc + b[l];
            let v1 = bb - cc - e + b[l];
            o[2 * i][l] = if v0 < 0.0 { SLOPE * v0 } else { v0 };
            o[2 * i + 1][l] = if v1 < 0.0 { SLOPE * v1 } else { v1 };
        }
    }
    for (k, o) in o.iter().enumerate() {
        if k % 2 == 0 || cols > 1 {
            y[k][ch..ch + L].copy_from_slice(o);
        }
    }
}
