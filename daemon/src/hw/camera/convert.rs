//! Raw pixels to linear frames: every backend's last step before a [`super::Frame`].
//!
//! Formats: GenICam's PFNC formats (Mono8/10/12/16, RGB8, BGR8, Bayer RG/GR/GB/BG in 8 to 16
//! bits, multi-byte samples little-endian as PFNC specifies) and the V4L2 formats UVC cameras
//! send (YUYV 4:2:2, GREY, Y16). Bayer mosaics are demosaiced bilinearly to RGB, or to mono
//! (Rec. 601 luma of the demosaiced RGB) where colour is not wanted. A [`Transfer`] undoes
//! the response curve a camera applied: GenICam cameras with gamma off are linear; UVC
//! cameras encode sRGB-like values, which [`srgb_to_linear`] inverts.
//!
//! Output: H x W x 3 `f32`, full scale 1.0; mono replicated into the three channels. The
//! output array is reused when its shape fits, so a steady stream does not allocate.

use ndarray::Array3;

/// Where the colour filters sit, named by the 2 x 2 block at the top-left corner.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cfa {
    /// R G / G B.
    Rg,
    /// G R / B G.
    Gr,
    /// G B / R G.
    Gb,
    /// B G / G R.
    Bg,
}

impl Cfa {
    /// The channel (0 = R, 1 = G, 2 = B) of the filter over pixel `(x, y)`.
    #[inline]
    pub fn channel(self, x: usize, y: usize) -> usize {
        let (ox, oy) = (x & 1, y & 1);
        // Position of red in the 2 x 2 block.
        let (rx, ry) = match self {
            Cfa::Rg => (0, 0),
            Cfa::Gr => (1, 0),
            Cfa::Gb => (0, 1),
            Cfa::Bg => (1, 1),
        };
        if ox == rx && oy == ry {
            0
        } else if ox != rx && oy != ry {
            2
        } else {
            1
        }
    }
}

/// A pixel format on the wire.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelFormat {
    /// One byte per pixel.
    Mono8,
    /// 10 significant bits in two bytes.
    Mono10,
    /// 12 significant bits in two bytes.
    Mono12,
    /// 16 bits.
    Mono16,
    /// R, G, B bytes.
    Rgb8,
    /// B, G, R bytes.
    Bgr8,
    /// A Bayer mosaic, one sample per pixel in one byte (`bits` = 8) or two (10 to 16).
    Bayer {
        /// Filter layout.
        cfa: Cfa,
        /// Significant bits per sample.
        bits: u8,
    },
    /// V4L2 YUYV: Y0 U Y1 V for each pair of pixels (4:2:2).
    Yuyv,
    /// V4L2 GREY: 8-bit luma.
    Grey,
    /// V4L2 Y16: 16-bit luma, little-endian.
    Y16,
}

/// PFNC codes of the GenICam formats this module reads, and their names.
const PFNC: &[(u32, &str, PixelFormat)] = &[
    (0x0108_0001, "Mono8", PixelFormat::Mono8),
    (0x0110_0003, "Mono10", PixelFormat::Mono10),
    (0x0110_0005, "Mono12", PixelFormat::Mono12),
    (0x0110_0007, "Mono16", PixelFormat::Mono16),
    (0x0218_0014, "RGB8", PixelFormat::Rgb8),
    (0x0218_0015, "BGR8", PixelFormat::Bgr8),
    (0x0108_0008, "BayerGR8", bayer(Cfa::Gr, 8)),
    (0x0108_0009, "BayerRG8", bayer(Cfa::Rg, 8)),
    (0x0108_000A, "BayerGB8", bayer(Cfa::Gb, 8)),
    (0x0108_000B, "BayerBG8", bayer(Cfa::Bg, 8)),
    (0x0110_000C, "BayerGR10", bayer(Cfa::Gr, 10)),
    (0x0110_000D, "BayerRG10", bayer(Cfa::Rg, 10)),
    (0x0110_000E, "BayerGB10", bayer(Cfa::Gb, 10)),
    (0x0110_000F, "BayerBG10", bayer(Cfa::Bg, 10)),
    (0x0110_0010, "BayerGR12", bayer(Cfa::Gr, 12)),
    (0x0110_0011, "BayerRG12", bayer(Cfa::Rg, 12)),
    (0x0110_0012, "BayerGB12", bayer(Cfa::Gb, 12)),
    (0x0110_0013, "BayerBG12", bayer(Cfa::Bg, 12)),
    (0x0110_002E, "BayerGR16", bayer(Cfa::Gr, 16)),
    (0x0110_002F, "BayerRG16", bayer(Cfa::Rg, 16)),
    (0x0110_0030, "BayerGB16", bayer(Cfa::Gb, 16)),
    (0x0110_0031, "BayerBG16", bayer(Cfa::Bg, 16)),
];

const fn bayer(cfa: Cfa, bits: u8) -> PixelFormat {
    PixelFormat::Bayer { cfa, bits }
}

impl PixelFormat {
    /// The format with this PFNC code (what GenICam's `PixelFormat` reads as an integer).
    pub fn from_pfnc(code: u32) -> Option<PixelFormat> {
        PFNC.iter().find(|p| p.0 == code).map(|p| p.2)
    }

    /// The PFNC code; `None` for the V4L2-only formats.
    pub fn pfnc(self) -> Option<u32> {
        PFNC.iter().find(|p| p.2 == self).map(|p| p.0)
    }

    /// The GenICam name (`Mono16`, `BayerRG8`, ...), or the V4L2 fourcc.
    pub fn name(self) -> &'static str {
        match self {
            PixelFormat::Yuyv => "YUYV",
            PixelFormat::Grey => "GREY",
            PixelFormat::Y16 => "Y16",
            f => PFNC.iter().find(|p| p.2 == f).map_or("?", |p| p.1),
        }
    }

    /// The format by its GenICam name or V4L2 fourcc.
    pub fn from_name(name: &str) -> Option<PixelFormat> {
        match name {
            "YUYV" => Some(PixelFormat::Yuyv),
            "GREY" => Some(PixelFormat::Grey),
            "Y16" | "Y16 " => Some(PixelFormat::Y16),
            "RGB8Packed" => Some(PixelFormat::Rgb8),
            "BGR8Packed" => Some(PixelFormat::Bgr8),
            n => PFNC.iter().find(|p| p.1 == n).map(|p| p.2),
        }
    }

    /// Bytes a row of `width` pixels takes, without padding.
    pub fn row_bytes(self, width: usize) -> usize {
        width
            * match self {
                PixelFormat::Mono8 | PixelFormat::Grey => 1,
                PixelFormat::Bayer { bits, .. } => {
                    if bits <= 8 {
                        1
                    } else {
                        2
                    }
                }
                PixelFormat::Mono10 | PixelFormat::Mono12 | PixelFormat::Mono16 => 2,
                PixelFormat::Y16 | PixelFormat::Yuyv => 2,
                PixelFormat::Rgb8 | PixelFormat::Bgr8 => 3,
            }
    }

    /// Whether the format carries colour.
    pub fn is_color(self) -> bool {
        matches!(
            self,
            PixelFormat::Rgb8 | PixelFormat::Bgr8 | PixelFormat::Bayer { .. } | PixelFormat::Yuyv
        )
    }

    /// The largest sample value (full scale).
    fn max_value(self) -> f32 {
        match self {
            PixelFormat::Mono10 => 1023.0,
            PixelFormat::Mono12 => 4095.0,
            PixelFormat::Mono16 | PixelFormat::Y16 => 65535.0,
            PixelFormat::Bayer { bits, .. } => ((1u32 << bits.clamp(1, 16)) - 1) as f32,
            _ => 255.0,
        }
    }
}

/// The response curve to undo.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Transfer {
    /// Values are proportional to light already.
    Linear,
    /// The sRGB curve (IEC 61966-2-1), which UVC cameras approximate.
    Srgb,
}

/// What to make of colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ColorMode {
    /// Keep R, G and B.
    Rgb,
    /// Rec. 601 luma, in all three channels.
    Mono,
}

/// A buffer that cannot be what it claims to be.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{format} {width}x{height}: {reason}")]
pub struct ConvertError {
    /// The format's name.
    pub format: &'static str,
    /// Claimed width.
    pub width: usize,
    /// Claimed height.
    pub height: usize,
    /// What is wrong.
    pub reason: String,
}

/// The layout of one raw image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RawLayout {
    /// Format.
    pub format: PixelFormat,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Bytes from one row to the next (at least the row's bytes; more with padding).
    pub stride: usize,
}

impl RawLayout {
    /// A layout without row padding.
    pub fn packed(format: PixelFormat, width: usize, height: usize) -> RawLayout {
        RawLayout {
            format,
            width,
            height,
            stride: format.row_bytes(width),
        }
    }

    /// Bytes the image needs.
    pub fn bytes(&self) -> usize {
        if self.height == 0 {
            return 0;
        }
        self.stride * (self.height - 1) + self.format.row_bytes(self.width)
    }
}

/// The sRGB decoding curve: encoded value in 0..1 to linear light in 0..1.
#[inline]
pub fn srgb_to_linear(v: f32) -> f32 {
    if v <= 0.04045 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// The sRGB encoding curve (the inverse of [`srgb_to_linear`]); for tests and simulators.
#[inline]
pub fn linear_to_srgb(v: f32) -> f32 {
    if v <= 0.003_130_8 {
        v * 12.92
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    }
}

/// A 256-entry table of [`srgb_to_linear`] for 8-bit samples.
fn srgb_table() -> &'static [f32; 256] {
    static TABLE: std::sync::OnceLock<[f32; 256]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| std::array::from_fn(|i| srgb_to_linear(i as f32 / 255.0)))
}

/// Converts `raw` (laid out as `layout`) into `out`, reshaping it if needed.
pub fn to_linear(
    raw: &[u8],
    layout: RawLayout,
    transfer: Transfer,
    color: ColorMode,
    out: &mut Array3<f32>,
) -> Result<(), ConvertError> {
    let RawLayout {
        format,
        width: w,
        height: h,
        stride,
    } = layout;
    let fail = |reason: String| ConvertError {
        format: format.name(),
        width: w,
        height: h,
        reason,
    };
    if w == 0 || h == 0 {
        return Err(fail("empty image".into()));
    }
    if stride < format.row_bytes(w) {
        return Err(fail(format!(
            "row stride {stride} is less than a row ({} bytes)",
            format.row_bytes(w)
        )));
    }
    if format == PixelFormat::Yuyv && w % 2 == 1 {
        return Err(fail("YUYV needs an even width".into()));
    }
    if raw.len() < layout.bytes() {
        return Err(fail(format!(
            "{} bytes, {} needed",
            raw.len(),
            layout.bytes()
        )));
    }
    if out.dim() != (h, w, 3) {
        *out = Array3::zeros((h, w, 3));
    }
    let scale = 1.0 / format.max_value();
    let lut = srgb_table();
    let curve = |v: f32| match transfer {
        Transfer::Linear => v,
        Transfer::Srgb => srgb_to_linear(v.clamp(0.0, 1.0)),
    };
    let row = |y: usize| &raw[y * stride..y * stride + format.row_bytes(w)];
    let u16_at = |r: &[u8], i: usize| u16::from_le_bytes([r[2 * i], r[2 * i + 1]]) as f32;
    let out_s = out
        .as_slice_mut()
        .expect("a freshly made or standard-layout array");
    match format {
        PixelFormat::Mono8 | PixelFormat::Grey => {
            for y in 0..h {
                let r = row(y);
                for x in 0..w {
                    let v = match transfer {
                        Transfer::Linear => r[x] as f32 * scale,
                        Transfer::Srgb => lut[r[x] as usize],
                    };
                    out_s[(y * w + x) * 3..][..3].fill(v);
                }
            }
        }
        PixelFormat::Mono10 | PixelFormat::Mono12 | PixelFormat::Mono16 | PixelFormat::Y16 => {
            for y in 0..h {
                let r = row(y);
                for x in 0..w {
                    let v = curve(u16_at(r, x) * scale);
                    out_s[(y * w + x) * 3..][..3].fill(v);
                }
            }
        }
        PixelFormat::Rgb8 | PixelFormat::Bgr8 => {
            let order = if format == PixelFormat::Rgb8 {
                [0, 1, 2]
            } else {
                [2, 1, 0]
            };
            for y in 0..h {
                let r = row(y);
                for x in 0..w {
                    let o = &mut out_s[(y * w + x) * 3..][..3];
                    for c in 0..3 {
                        let b = r[3 * x + order[c]];
                        o[c] = match transfer {
                            Transfer::Linear => b as f32 * scale,
                            Transfer::Srgb => lut[b as usize],
                        };
                    }
                }
            }
            mono_if(color, out_s);
        }
        PixelFormat::Yuyv => {
            for y in 0..h {
                let r = row(y);
                for pair in 0..w / 2 {
                    let q = &r[4 * pair..4 * pair + 4];
                    let (cb, cr) = (q[1] as f32 - 128.0, q[3] as f32 - 128.0);
                    for (k, luma) in [q[0], q[2]].into_iter().enumerate() {
                        let rgb = ycbcr_to_rgb(luma as f32, cb, cr);
                        let o = &mut out_s[(y * w + 2 * pair + k) * 3..][..3];
                        for c in 0..3 {
                            o[c] = curve(rgb[c]);
                        }
                    }
                }
            }
            mono_if(color, out_s);
        }
        PixelFormat::Bayer { cfa, bits } => {
            let sample = |x: usize, y: usize| -> f32 {
                let r = row(y);
                let v = if bits <= 8 { r[x] as f32 } else { u16_at(r, x) };
                v * scale
            };
            demosaic(w, h, cfa, sample, out_s);
            if transfer == Transfer::Srgb {
                out_s.iter_mut().for_each(|v| *v = curve(*v));
            }
            mono_if(color, out_s);
        }
    }
    Ok(())
}

/// Limited-range BT.601 Y'CbCr (what UVC's YUYV carries) to R'G'B' in 0..1.
#[inline]
fn ycbcr_to_rgb(y: f32, cb: f32, cr: f32) -> [f32; 3] {
    let y = (y - 16.0) * (255.0 / 219.0);
    let (cb, cr) = (cb * (255.0 / 224.0), cr * (255.0 / 224.0));
    let r = y + 1.402 * cr;
    let g = y - 0.344_136 * cb - 0.714_136 * cr;
    let b = y + 1.772 * cb;
    [r, g, b].map(|v| (v / 255.0).clamp(0.0, 1.0))
}

/// Replaces R, G, B by their Rec. 601 luma when mono is wanted.
fn mono_if(color: ColorMode, px: &mut [f32]) {
    if color == ColorMode::Mono {
        for o in px.chunks_exact_mut(3) {
            let l = 0.299 * o[0] + 0.587 * o[1] + 0.114 * o[2];
            o.fill(l);
        }
    }
}

/// Bilinear demosaicing: a pixel keeps its own sample for its filter's colour; each other
/// colour is the mean of that colour's samples among its eight neighbours (edges clamped).
fn demosaic(w: usize, h: usize, cfa: Cfa, sample: impl Fn(usize, usize) -> f32, out: &mut [f32]) {
    for y in 0..h {
        for x in 0..w {
            let own = cfa.channel(x, y);
            let mut sum = [0.0f32; 3];
            let mut n = [0u32; 3];
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    if dx == 0 && dy == 0 {
                        continue;
                    }
                    let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                    if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                        continue;
                    }
                    let (nx, ny) = (nx as usize, ny as usize);
                    let c = cfa.channel(nx, ny);
                    if c != own {
                        sum[c] += sample(nx, ny);
                        n[c] += 1;
                    }
                }
            }
            let o = &mut out[(y * w + x) * 3..][..3];
            for c in 0..3 {
                o[c] = if c == own {
                    sample(x, y)
                } else if n[c] > 0 {
                    sum[c] / n[c] as f32
                } else {
                    // A 1-pixel-wide image: nothing of this colour around.
                    sample(x, y)
                };
            }
        }
    }
}

#[cfg(test)]
mod tests;
