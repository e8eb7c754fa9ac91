use super::*;

fn convert(raw: &[u8], layout: RawLayout, transfer: Transfer, color: ColorMode) -> Array3<f32> {
    let mut out = Array3::zeros((0, 0, 3));
    to_linear(raw, layout, transfer, color, &mut out).unwrap();
    out
}

/// Mosaics an RGB image (values 0..=max) as `cfa` would see it, `bytes` per sample.
fn mosaic(img: &Array3<f32>, cfa: Cfa, max: f32, bytes: usize) -> Vec<u8> {
    let (h, w, _) = img.dim();
    let mut raw = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let v = (img[[y, x, cfa.channel(x, y)]] * max).round() as u16;
            if bytes == 1 {
                raw.push(v as u8);
            } else {
                raw.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    raw
}

#[test]
fn pfnc_codes_and_names_match_genicam() {
    // The values aravis's fake camera lists in its GenICam file.
    assert_eq!(PixelFormat::from_pfnc(17301505), Some(PixelFormat::Mono8));
    assert_eq!(PixelFormat::from_pfnc(17825799), Some(PixelFormat::Mono16));
    assert_eq!(PixelFormat::from_pfnc(35127316), Some(PixelFormat::Rgb8));
    assert_eq!(
        PixelFormat::from_pfnc(17301513),
        Some(PixelFormat::Bayer {
            cfa: Cfa::Rg,
            bits: 8
        })
    );
    assert_eq!(PixelFormat::from_pfnc(17301515).unwrap().name(), "BayerBG8");
    for &(code, name, f) in PFNC {
        assert_eq!(PixelFormat::from_name(name), Some(f));
        assert_eq!(f.pfnc(), Some(code));
        assert_eq!(f.name(), name);
    }
    assert_eq!(PixelFormat::from_pfnc(0x1234), None);
    assert_eq!(PixelFormat::Yuyv.pfnc(), None);
    assert_eq!(PixelFormat::from_name("YUYV"), Some(PixelFormat::Yuyv));
}

#[test]
fn mono_formats_scale_to_full_scale_and_honour_the_stride() {
    // 3 x 2 Mono8 with 2 bytes of padding per row.
    let raw = [0u8, 51, 255, 9, 9, 255, 102, 0, 9, 9];
    let layout = RawLayout {
        format: PixelFormat::Mono8,
        width: 3,
        height: 2,
        stride: 5,
    };
    let out = convert(&raw, layout, Transfer::Linear, ColorMode::Rgb);
    assert_eq!(out.dim(), (2, 3, 3));
    assert!((out[[0, 1, 0]] - 0.2).abs() < 1e-7);
    assert_eq!(out[[0, 2, 2]], 1.0);
    assert!((out[[1, 1, 1]] - 0.4).abs() < 1e-7);
    assert_eq!(out[[1, 2, 0]], 0.0);
    // Mono16 little-endian; Mono12 full scale is 4095.
    let raw16 = [0xff, 0xff, 0x00, 0x80];
    let out = convert(
        &raw16,
        RawLayout::packed(PixelFormat::Mono16, 2, 1),
        Transfer::Linear,
        ColorMode::Rgb,
    );
    assert_eq!(out[[0, 0, 0]], 1.0);
    assert!((out[[0, 1, 2]] - 32768.0 / 65535.0).abs() < 1e-7);
    let raw12 = 4095u16.to_le_bytes();
    let out = convert(
        &raw12,
        RawLayout::packed(PixelFormat::Mono12, 1, 1),
        Transfer::Linear,
        ColorMode::Rgb,
    );
    assert_eq!(out[[0, 0, 1]], 1.0);
}

#[test]
fn bad_buffers_are_refused_with_a_reason() {
    let mut out = Array3::zeros((0, 0, 3));
    let e = to_linear(
        &[0u8; 5],
        RawLayout::packed(PixelFormat::Mono16, 3, 1),
        Transfer::Linear,
        ColorMode::Rgb,
        &mut out,
    )
    .unwrap_err();
    assert!(e.to_string().contains("5 bytes, 6 needed"), "{e}");
    let e = to_linear(
        &[0u8; 12],
        RawLayout {
            format: PixelFormat::Rgb8,
            width: 2,
            height: 2,
            stride: 4,
        },
        Transfer::Linear,
        ColorMode::Rgb,
        &mut out,
    )
    .unwrap_err();
    assert!(e.reason.contains("stride"), "{e}");
    let e = to_linear(
        &[0u8; 6],
        RawLayout::packed(PixelFormat::Yuyv, 3, 1),
        Transfer::Linear,
        ColorMode::Rgb,
        &mut out,
    )
    .unwrap_err();
    assert!(e.reason.contains("even width"), "{e}");
}

#[test]
fn rgb_and_bgr_keep_their_channels_and_mono_is_luma() {
    let raw = [255u8, 0, 51];
    let rgb = convert(
        &raw,
        RawLayout::packed(PixelFormat::Rgb8, 1, 1),
        Transfer::Linear,
        ColorMode::Rgb,
    );
    let close = |a: &Array3<f32>, b: [f32; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-7);
    assert!(close(&rgb, [1.0, 0.0, 0.2]), "{rgb:?}");
    let bgr = convert(
        &raw,
        RawLayout::packed(PixelFormat::Bgr8, 1, 1),
        Transfer::Linear,
        ColorMode::Rgb,
    );
    assert!(close(&bgr, [0.2, 0.0, 1.0]), "{bgr:?}");
    let mono = convert(
        &raw,
        RawLayout::packed(PixelFormat::Rgb8, 1, 1),
        Transfer::Linear,
        ColorMode::Mono,
    );
    let l = 0.299 + 0.114 * 0.2;
    assert!(mono.iter().all(|&v| (v - l).abs() < 1e-6), "{mono:?}");
}

#[test]
fn bayer_demosaics_flat_colour_exactly_for_every_layout_and_depth() {
    let (w, h) = (7, 6);
    let mut img = Array3::zeros((h, w, 3));
    for y in 0..h {
        for x in 0..w {
            img[[y, x, 0]] = 0.8;
            img[[y, x, 1]] = 0.4;
            img[[y, x, 2]] = 0.2;
        }
    }
    for cfa in [Cfa::Rg, Cfa::Gr, Cfa::Gb, Cfa::Bg] {
        for (bits, max, bytes) in [(8u8, 255.0, 1), (12, 4095.0, 2), (16, 65535.0, 2)] {
            let raw = mosaic(&img, cfa, max, bytes);
            let f = PixelFormat::Bayer { cfa, bits };
            let out = convert(
                &raw,
                RawLayout::packed(f, w, h),
                Transfer::Linear,
                ColorMode::Rgb,
            );
            for (c, want) in [0.8f32, 0.4, 0.2].into_iter().enumerate() {
                let q = (want * max).round() / max;
                let worst = out
                    .slice(ndarray::s![.., .., c])
                    .iter()
                    .fold(0.0f32, |a, &v| a.max((v - q).abs()));
                assert!(worst < 1e-6, "{cfa:?} {bits} bits, channel {c}: {worst}");
            }
        }
    }
}

#[test]
fn bayer_demosaics_gradients_closely_and_each_layout_puts_red_where_it_says() {
    let (w, h) = (16, 12);
    let mut img = Array3::zeros((h, w, 3));
    for y in 0..h {
        for x in 0..w {
            img[[y, x, 0]] = 0.1 + 0.04 * x as f32;
            img[[y, x, 1]] = 0.2 + 0.03 * y as f32;
            img[[y, x, 2]] = 0.7 - 0.02 * (x + y) as f32;
        }
    }
    for cfa in [Cfa::Rg, Cfa::Gr, Cfa::Gb, Cfa::Bg] {
        let raw = mosaic(&img, cfa, 65535.0, 2);
        let f = PixelFormat::Bayer { cfa, bits: 16 };
        let out = convert(
            &raw,
            RawLayout::packed(f, w, h),
            Transfer::Linear,
            ColorMode::Rgb,
        );
        // Bilinear interpolation is exact on linear ramps away from the edges.
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                for c in 0..3 {
                    let d = (out[[y, x, c]] - img[[y, x, c]]).abs();
                    assert!(d < 1e-4, "{cfa:?} ({x},{y}) channel {c}: {d}");
                }
            }
        }
    }
    // Interpreting an RG mosaic as BG swaps red and blue.
    let raw = mosaic(&img, Cfa::Rg, 65535.0, 2);
    let wrong = convert(
        &raw,
        RawLayout::packed(
            PixelFormat::Bayer {
                cfa: Cfa::Bg,
                bits: 16,
            },
            w,
            h,
        ),
        Transfer::Linear,
        ColorMode::Rgb,
    );
    assert!((wrong[[5, 5, 0]] - img[[5, 5, 2]]).abs() < 0.05);
    // Mono from Bayer: the luma of the demosaiced colour.
    let mono = convert(
        &raw,
        RawLayout::packed(
            PixelFormat::Bayer {
                cfa: Cfa::Rg,
                bits: 16,
            },
            w,
            h,
        ),
        Transfer::Linear,
        ColorMode::Mono,
    );
    let l = 0.299 * img[[5, 5, 0]] + 0.587 * img[[5, 5, 1]] + 0.114 * img[[5, 5, 2]];
    assert!((mono[[5, 5, 0]] - l).abs() < 1e-4 && mono[[5, 5, 0]] == mono[[5, 5, 2]]);
}

#[test]
fn srgb_curve_round_trips_and_decodes_8_bit_grey() {
    for i in 0..=100 {
        let v = i as f32 / 100.0;
        assert!((srgb_to_linear(linear_to_srgb(v)) - v).abs() < 1e-5, "{v}");
    }
    // Mid-grey 0.5 encoded is about 0.214 linear.
    assert!((srgb_to_linear(0.5) - 0.214).abs() < 1e-3);
    let raw = [0u8, 128, 255];
    let out = convert(
        &raw,
        RawLayout::packed(PixelFormat::Grey, 3, 1),
        Transfer::Srgb,
        ColorMode::Mono,
    );
    assert_eq!(out[[0, 0, 0]], 0.0);
    assert!((out[[0, 1, 1]] - srgb_to_linear(128.0 / 255.0)).abs() < 1e-6);
    assert!((out[[0, 2, 2]] - 1.0).abs() < 1e-6);
    // Y16 with the curve undone too.
    let raw = 32768u16.to_le_bytes();
    let out = convert(
        &raw,
        RawLayout::packed(PixelFormat::Y16, 1, 1),
        Transfer::Srgb,
        ColorMode::Mono,
    );
    assert!((out[[0, 0, 0]] - srgb_to_linear(32768.0 / 65535.0)).abs() < 1e-6);
}

/// Limited-range BT.601 encoding, as a UVC camera does it.
fn rgb_to_ycbcr(rgb: [f32; 3]) -> [u8; 3] {
    let [r, g, b] = rgb.map(|v| v * 255.0);
    let y = 0.299 * r + 0.587 * g + 0.114 * b;
    let cb = (b - y) / 1.772;
    let cr = (r - y) / 1.402;
    [
        (16.0 + y * 219.0 / 255.0).round() as u8,
        (128.0 + cb * 224.0 / 255.0).round() as u8,
        (128.0 + cr * 224.0 / 255.0).round() as u8,
    ]
}

#[test]
fn yuyv_decodes_to_the_colours_encoded_and_undoes_srgb() {
    let colours = [
        [0.9f32, 0.3, 0.1],
        [0.2, 0.6, 0.8],
        [1.0, 1.0, 1.0],
        [0.0; 3],
    ];
    let mut raw = Vec::new();
    for pair in colours.chunks(2) {
        let a = rgb_to_ycbcr(pair[0]);
        let b = rgb_to_ycbcr(pair[1]);
        // One chroma pair for both pixels: use the first's (both share it in 4:2:2).
        raw.extend_from_slice(&[a[0], a[1], b[0], a[2]]);
    }
    let out = convert(
        &raw,
        RawLayout::packed(PixelFormat::Yuyv, 4, 1),
        Transfer::Linear,
        ColorMode::Rgb,
    );
    for c in 0..3 {
        assert!((out[[0, 0, c]] - colours[0][c]).abs() < 0.02, "{out:?}");
        assert!((out[[0, 2, c]] - 1.0).abs() < 0.01, "white: {out:?}");
        assert!(out[[0, 3, c]] < 0.01, "black: {out:?}");
    }
    // The sRGB-encoded mid grey decodes to its linear value.
    let g = rgb_to_ycbcr([0.5; 3]);
    let raw = [g[0], g[1], g[0], g[2]];
    let out = convert(
        &raw,
        RawLayout::packed(PixelFormat::Yuyv, 2, 1),
        Transfer::Srgb,
        ColorMode::Mono,
    );
    assert!(
        (out[[0, 1, 0]] - srgb_to_linear(0.5)).abs() < 0.01,
        "{out:?}"
    );
}

#[test]
fn the_output_array_is_reused_when_its_shape_fits() {
    let raw = [10u8; 12];
    let mut out = Array3::zeros((3, 4, 3));
    let before = out.as_ptr();
    to_linear(
        &raw,
        RawLayout::packed(PixelFormat::Mono8, 4, 3),
        Transfer::Linear,
        ColorMode::Mono,
        &mut out,
    )
    .unwrap();
    assert_eq!(out.as_ptr(), before);
    assert!((out[[2, 3, 2]] - 10.0 / 255.0).abs() < 1e-7);
}
