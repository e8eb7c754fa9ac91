//! A native executor for the MT-PS-CNN family: the same ONNX weights as tract runs, computed
//! as matrix products over channels (the `gemm` crate) in an order that fits the network.
//!
//! - The initial and inter-frame stages have no spatial context: they run on the object's
//!   pixels alone. A background pixel's inputs are all zero, so its features are one vector
//!   per frame, computed once.
//! - The intra-frame stage runs one frame at a time on a band of rows with its receptive
//!   halo, and folds each frame into a running maximum: memory is a band of features, not
//!   the whole region times every frame.
//! - 3 x 3 intra-frame convolutions use Winograd's F(2x2, 3x3) ([`winograd`]): 16 products
//!   per 2 x 2 outputs instead of 36.
//!
//! tract stays the loader's check, the reference in tests, and the path for every other
//! graph; [`Native::from_onnx`] returns `None` for a graph outside the family.
//!
//! # Layout
//! - [`band`]: the inputs read per pixel, the band of rows, the blocks the mask needs.
//! - [`weights`]: the graph check and the weights as tap matrices.
//! - [`kernels`]: the matrix product, bias and activation, the frame padding.
//! - [`winograd`]: F(2x2, 3x3) for the intra-frame blocks; [`frames`]: F(2, 5) for the
//!   inter-frame blocks.
//! - this file: [`Native`], the bands, the stages, the head.

mod band;
mod frames;
mod kernels;
mod weights;
mod winograd;

use ndarray::{Array4, ArrayD, ArrayView4, ArrayView5, ArrayViewD};
use rayon::prelude::*;
use tract_onnx::prelude::Framework;

use self::band::{Band, Input, Lights, mask_spans, tiles_2x2, zero_border};
use self::frames::{FrameScratch, FrameWinograd};
use self::kernels::{SharedOut, bias_act, frame_pad, matmul};
use self::weights::Weights;
use self::winograd::Winograd;
use super::card::{Contract, ModelCard};
use super::evaluate::Evaluate;
use crate::error::{Result, SolveError};

/// Features one band may hold at most, in bytes (the band shrinks to fit).
const BAND_BYTES: usize = 256 << 20;
/// Floats of per-pixel stage scratch per chunk of pixels (a chunk's frames stay in cache).
const CHUNK_FLOATS: usize = 1 << 14;

/// The family's network, ready to run on `threads` threads. `Send + Sync`.
pub struct Native {
    weights: Weights,
    /// F(2, 5) of every inter-frame block (empty unless M = 5).
    frame_winograd: Vec<FrameWinograd>,
    /// F(2x2, 3x3) of every intra-frame block (empty unless N = 3).
    winograd: Vec<Winograd>,
    contract: Contract,
    threads: usize,
    pool: rayon::ThreadPool,
    /// The band buffer kept between passes (a pass running meanwhile allocates its own).
    buffer: std::sync::Mutex<Vec<f32>>,
}

impl std::fmt::Debug for Native {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Native")
            .field("width", &self.weights.width)
            .field("threads", &self.threads)
            .finish_non_exhaustive()
    }
}

impl Native {
    /// The network of `onnx` (already checked against `card` by tract's loader), or `None`
    /// with the reason when the graph is not the family this executor runs.
    pub fn from_onnx(
        onnx: &[u8],
        card: &ModelCard,
        threads: usize,
    ) -> Result<std::result::Result<Native, String>> {
        let contract = card.version().ok_or_else(|| {
            SolveError::inference(format!("unknown contract {:?}", card.contract))
        })?;
        let proto = tract_onnx::onnx()
            .proto_model_for_read(&mut &onnx[..])
            .map_err(|e| SolveError::tract("reading the ONNX weights", e))?;
        let masked = card.config.mask.unwrap_or(true);
        let weights = match Weights::from_proto(&proto, masked) {
            Ok(w) => w,
            Err(why) => return Ok(Err(why)),
        };
        if weights.circular != contract.per_pixel_lights() && !weights.frames.is_empty() {
            return Ok(Err(format!(
                "the graph's frame padding does not match contract {contract}"
            )));
        }
        let winograd = if weights.n == 3 {
            weights.spatial.iter().map(Winograd::new).collect()
        } else {
            Vec::new()
        };
        let frame_winograd = weights
            .frames
            .iter()
            .map(FrameWinograd::new)
            .collect::<Option<Vec<_>>>()
            .unwrap_or_default();
        let threads = threads.max(1);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("cnn-{i}"))
            .build()
            .map_err(|e| SolveError::inference(format!("starting {threads} threads: {e}")))?;
        Ok(Ok(Native {
            weights,
            frame_winograd,
            winograd,
            contract,
            threads,
            pool,
            buffer: std::sync::Mutex::new(Vec::new()),
        }))
    }

    /// Threads the passes run on.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// One forward pass, as [`Evaluate::run`] on views: normals equal to the graph's (to
    /// float rounding) where `mask` is non-zero, zero elsewhere (the solver keeps only the
    /// mask). A contract-v2 network also takes one direction per frame (`lights`
    /// 1 x Q x 3), which is the constant per-pixel map without building it.
    pub fn forward(
        &self,
        images: ArrayView5<f32>,
        lights: ArrayViewD<f32>,
        mask: ArrayView4<f32>,
    ) -> Result<Array4<f32>> {
        let (b, q, c3, h, w) = images.dim();
        let want = super::evaluate::lights_shape(self.contract, q, h, w);
        let lights = if lights.shape() == want.as_slice() || lights.shape() == [1, q, 3] {
            match lights.ndim() {
                3 => lights.into_dimensionality().ok().map(Lights::Frames),
                _ => lights.into_dimensionality().ok().map(Lights::Pixels),
            }
        } else {
            None
        };
        let (Some(lights), true) = (lights, b == 1 && c3 == 3 && mask.dim() == (1, 1, h, w)) else {
            return Err(SolveError::inference(format!(
                "native: images {:?} and mask {:?} with lights of another shape than {want:?} \
                 do not fit {}",
                images.shape(),
                mask.shape(),
                self.contract
            )));
        };
        let mut out = Array4::<f32>::zeros((1, 3, h, w));
        if q == 0 || h == 0 || w == 0 {
            return Ok(out);
        }
        let input = Input {
            images,
            lights,
            mask,
            masked: self.weights.masked,
        };
        self.pool.install(|| self.bands(&input, q, h, w, &mut out));
        Ok(out)
    }

    /// Runs the region band by band into `out`.
    fn bands(&self, input: &Input, q: usize, h: usize, w: usize, out: &mut Array4<f32>) {
        let wt = &self.weights;
        let c = wt.width;
        let ps = wt.n / 2;
        let r = wt.radius();
        let wp = w + 2 * ps;
        let row_bytes = q * wp * c * 4;
        let band = (BAND_BYTES / row_bytes)
            .saturating_sub(2 * r + 2 * ps)
            .clamp(8.min(h), h);
        let background = self.background(q);
        let active = input.active(h, w);
        let mask_rows = mask_spans(&input.mask);
        // The band buffer of the last pass, reused: its pages are already mapped.
        let mut feats = std::mem::take(&mut *self.buffer.lock().expect("buffer poisoned"));
        for y0 in (0..h).step_by(band) {
            let y1 = (y0 + band).min(h);
            let ya = y0.saturating_sub(r);
            let yb = (y1 + r).min(h);
            let geo = Band {
                y0,
                y1,
                ya,
                nb: yb - ya + 2 * ps,
                wp,
                w,
                h,
                ps,
                c,
            };
            let frame_len = geo.nb * wp * c;
            if feats.len() < q * frame_len {
                feats.resize(q * frame_len, 0.0);
            }
            let feats = &mut feats[..q * frame_len];
            // Zeros in the border, the background's features off the active pixels (the
            // per-pixel stage writes those); nothing else of an earlier pass is read.
            feats
                .par_chunks_mut(frame_len)
                .enumerate()
                .for_each(|(k, f)| {
                    let bg = &background[k * c..(k + 1) * c];
                    let border = ps * wp * c;
                    f[..border].fill(0.0);
                    f[frame_len - border..].fill(0.0);
                    for y in ya..yb {
                        let row = geo.row(y) * wp;
                        f[row * c..(row + ps) * c].fill(0.0);
                        f[(row + ps + w) * c..(row + wp) * c].fill(0.0);
                        let cells = f[(row + ps) * c..(row + ps + w) * c].chunks_exact_mut(c);
                        for (cell, &on) in cells.zip(&active[y * w..(y + 1) * w]) {
                            if !on {
                                cell.copy_from_slice(bg);
                            }
                        }
                    }
                });
            let pixels: Vec<(usize, usize)> = (ya..yb)
                .flat_map(|y| (0..w).map(move |x| (y, x)))
                .filter(|&(y, x)| active[y * w + x])
                .collect();
            self.pixel_stage(input, &pixels, q, &geo, feats);
            let maxima = self.spatial_stage(feats, q, &geo, &mask_rows);
            self.head(&maxima, &geo, &input.mask, out);
        }
        *self.buffer.lock().expect("buffer poisoned") = feats;
    }

    /// The features of a pixel whose inputs are all zero, per frame: Q x C.
    fn background(&self, q: usize) -> Vec<f32> {
        let mut s = PixelScratch::default();
        let x = vec![0.0; q * 6];
        self.pixel_chunk(&x, 1, q, &mut s).to_vec()
    }

    /// The initial and inter-frame stages on `pixels` (row, column), written into `feats`.
    fn pixel_stage(
        &self,
        input: &Input,
        pixels: &[(usize, usize)],
        q: usize,
        geo: &Band,
        feats: &mut [f32],
    ) {
        let c = self.weights.width;
        let pad = self.weights.m / 2 * usize::from(!self.weights.frames.is_empty());
        let chunk = (CHUNK_FLOATS / ((q + 2 * pad + 1) * c)).clamp(4, 256);
        let frame_len = geo.nb * geo.wp * c;
        let shared = SharedOut::new(feats);
        pixels.par_chunks(chunk).for_each_init(
            || (PixelScratch::default(), Vec::new()),
            |(s, x), px| {
                let p = px.len();
                x.clear();
                x.resize(q * p * 6, 0.0);
                for k in 0..q {
                    for (i, &(y, xx)) in px.iter().enumerate() {
                        input.gather(k, y, xx, &mut x[(k * p + i) * 6..(k * p + i + 1) * 6]);
                    }
                }
                let f = self.pixel_chunk(x, p, q, s);
                for k in 0..q {
                    for (i, &(y, xx)) in px.iter().enumerate() {
                        let at = k * frame_len + geo.cell(y, xx) * c;
                        // SAFETY: every pixel is in one chunk only, so writes never overlap,
                        // and `at + c` is inside `feats` (the band holds row y, column xx).
                        unsafe { shared.write(at, &f[(k * p + i) * c..(k * p + i + 1) * c]) };
                    }
                }
            },
        );
    }

    /// Initial and inter-frame stages for `p` pixels: `x` is Q x P x 6, the result Q x P x C.
    fn pixel_chunk<'s>(&self, x: &[f32], p: usize, q: usize, s: &'s mut PixelScratch) -> &'s [f32] {
        let wt = &self.weights;
        let c = wt.width;
        let pad = if wt.frames.is_empty() { 0 } else { wt.m / 2 };
        let total = if self.frame_winograd.is_empty() {
            q + 2 * pad
        } else {
            FrameWinograd::padded_frames(q)
        };
        let len = total * p * c;
        s.a.resize(len, 0.0);
        s.b.resize(len, 0.0);
        let interior = pad * p * c..(pad + q) * p * c;
        let init = &wt.initial;
        matmul(
            q * p,
            6,
            c,
            x,
            6,
            init.tap(0),
            &mut s.a[interior.clone()],
            c,
            false,
        );
        bias_act(&mut s.a[interior.clone()], &init.b, true);
        for (li, conv) in wt.frames.iter().enumerate() {
            frame_pad(&mut s.a, q, pad, total, p * c, wt.circular);
            if let Some(fw) = self.frame_winograd.get(li) {
                fw.conv(&s.a, &mut s.b[interior.clone()], q, p * c, &mut s.winograd);
            } else {
                for j in 0..wt.m {
                    let a = &s.a[j * p * c..];
                    let out = &mut s.b[interior.clone()];
                    matmul(q * p, c, c, a, c, conv.tap(j), out, c, j > 0);
                }
                bias_act(&mut s.b[interior.clone()], &conv.b, true);
            }
            std::mem::swap(&mut s.a, &mut s.b);
        }
        &s.a[interior]
    }

    /// The intra-frame stage on every frame of the band, folded into the maximum over
    /// frames: (y1 - y0) x W x C.
    fn spatial_stage(
        &self,
        feats: &mut [f32],
        q: usize,
        geo: &Band,
        mask_rows: &[Option<(usize, usize)>],
    ) -> Vec<f32> {
        let c = geo.c;
        let layers = self.weights.spatial.len();
        let tiles: Vec<Vec<(usize, usize)>> = (0..layers)
            .map(|li| {
                let (r0, r1) = geo.layer_rows(layers - 1 - li);
                tiles_2x2(mask_rows, r0, r1, (layers - 1 - li) * geo.ps, geo.w)
            })
            .collect();
        let frame_len = geo.nb * geo.wp * c;
        let out_len = (geo.y1 - geo.y0) * geo.w * c;
        let per_thread = q.div_ceil(self.threads);
        feats
            .par_chunks_mut(frame_len)
            .with_min_len(per_thread)
            .fold(
                || (vec![f32::NEG_INFINITY; out_len], SpatialScratch::default()),
                |(mut maxima, mut s), frame| {
                    let last = self.spatial_frame(frame, geo, &tiles, &mut s);
                    for y in geo.y0..geo.y1 {
                        let src = &last[geo.cell(y, 0) * c..(geo.cell(y, 0) + geo.w) * c];
                        let dst = &mut maxima[(y - geo.y0) * geo.w * c..][..geo.w * c];
                        for (d, v) in dst.iter_mut().zip(src) {
                            *d = d.max(*v);
                        }
                    }
                    (maxima, s)
                },
            )
            .map(|(m, _)| m)
            .reduce_with(|mut a, b| {
                for (x, y) in a.iter_mut().zip(&b) {
                    *x = x.max(*y);
                }
                a
            })
            .expect("at least one frame")
    }

    /// The intra-frame blocks on one frame of the band; returns the buffer holding the last
    /// block's output (valid on rows y0..y1).
    fn spatial_frame<'f>(
        &self,
        frame: &'f mut [f32],
        geo: &Band,
        tiles: &[Vec<(usize, usize)>],
        s: &'f mut SpatialScratch,
    ) -> &'f [f32] {
        let wt = &self.weights;
        let layers = wt.spatial.len();
        if layers == 0 {
            return frame;
        }
        let c = geo.c;
        s.tmp.resize(frame.len(), 0.0);
        // Border rows are read as the window's zero padding; earlier bands may have left
        // values there.
        let border = geo.ps * geo.wp * c;
        s.tmp[..border].fill(0.0);
        let tail = frame.len() - border;
        s.tmp[tail..].fill(0.0);
        let mut in_frame = true;
        for (li, conv) in wt.spatial.iter().enumerate() {
            let (r0, r1) = geo.layer_rows(layers - 1 - li);
            let (src, dst): (&[f32], &mut [f32]) = if in_frame {
                (&*frame, &mut s.tmp)
            } else {
                (&s.tmp, &mut *frame)
            };
            match self.winograd.get(li) {
                Some(wg) => wg.conv(src, dst, geo, r1, &tiles[li], &mut s.winograd),
                None => direct_conv(conv, wt.n, src, dst, geo, r0, r1),
            }
            in_frame = !in_frame;
        }
        if in_frame { frame } else { &s.tmp }
    }

    /// The head on the band's maxima, normalised, into `out` (1 x 3 x H x W) where the mask
    /// is non-zero (the rest stays zero).
    fn head(&self, maxima: &[f32], geo: &Band, mask: &ArrayView4<f32>, out: &mut Array4<f32>) {
        let [h1, h2, h3] = &self.weights.head;
        let c = geo.c;
        let n = (geo.y1 - geo.y0) * geo.w;
        let chunk = (CHUNK_FLOATS / c.max(h1.cout).max(h2.cout)).max(16);
        let normals: Vec<[f32; 3]> = maxima
            .par_chunks(chunk * c)
            .flat_map_iter(|m| {
                let p = m.len() / c;
                let mut a = vec![0.0; p * h1.cout];
                matmul(p, c, h1.cout, m, c, h1.tap(0), &mut a, h1.cout, false);
                bias_act(&mut a, &h1.b, true);
                let mut b = vec![0.0; p * h2.cout];
                matmul(
                    p,
                    h1.cout,
                    h2.cout,
                    &a,
                    h1.cout,
                    h2.tap(0),
                    &mut b,
                    h2.cout,
                    false,
                );
                bias_act(&mut b, &h2.b, true);
                let mut o = vec![0.0; p * 3];
                matmul(p, h2.cout, 3, &b, h2.cout, h3.tap(0), &mut o, 3, false);
                bias_act(&mut o, &h3.b, false);
                o.chunks_exact(3)
                    .map(|v| {
                        let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt() + 1e-12;
                        [v[0] / len, v[1] / len, v[2] / len]
                    })
                    .collect::<Vec<_>>()
            })
            .collect();
        debug_assert_eq!(normals.len(), n);
        for (i, v) in normals.iter().enumerate() {
            let (y, x) = (geo.y0 + i / geo.w, i % geo.w);
            if mask[[0, 0, y, x]] == 0.0 {
                continue;
            }
            for (ch, value) in v.iter().enumerate() {
                out[[0, ch, y, x]] = *value;
            }
        }
    }
}

impl Evaluate for Native {
    fn contract(&self) -> Contract {
        self.contract
    }

    fn describe(&self) -> String {
        format!("native, {} threads", self.threads)
    }

    fn run(
        &self,
        images: ndarray::Array5<f32>,
        lights: ArrayD<f32>,
        mask: Array4<f32>,
    ) -> Result<Array4<f32>> {
        self.forward(images.view(), lights.view(), mask.view())
    }
}

#[derive(Default)]
struct PixelScratch {
    a: Vec<f32>,
    b: Vec<f32>,
    winograd: FrameScratch,
}

#[derive(Default)]
struct SpatialScratch {
    tmp: Vec<f32>,
    winograd: winograd::Scratch,
}

/// An N x N convolution (zero padding) of window rows r0..r1 from `src` into `dst`, both
/// band buffers, as N products whose rows are consecutive cells: a row of N cells side by
/// side is one N x C input row. The border cells written in passing are zeroed after.
fn direct_conv(
    conv: &weights::Conv,
    n: usize,
    src: &[f32],
    dst: &mut [f32],
    geo: &Band,
    r0: usize,
    r1: usize,
) {
    let (c, wp, ps) = (geo.c, geo.wp, geo.ps);
    let start = geo.cell(r0, 0);
    let end = geo.cell(r1 - 1, geo.w);
    let rows = end - start;
    for dy in 0..n {
        let a = &src[(start + dy * wp - ps * wp - ps) * c..];
        let taps = &conv.w[dy * n * c * c..(dy + 1) * n * c * c];
        matmul(
            rows,
            n * c,
            c,
            a,
            c,
            taps,
            &mut dst[start * c..end * c],
            c,
            dy > 0,
        );
    }
    bias_act(&mut dst[start * c..end * c], &conv.b, true);
    zero_border(dst, geo, r0, r1);
}
