//! `POST /v1/reconstructions`: a photometric-stereo stack uploaded as `multipart/form-data`,
//! reconstructed on the capture workers; the normal map comes back.
//!
//! # Format
//! Parts (a part's name is its form field name):
//! ```text
//! frames                 one part per frame, a PNG (8- or 16-bit, grey or RGB), in order;
//!                        the part's file name names the frame (001.png, ...)
//! light_directions.txt   x y z per frame, toward the light (DiLiGenT's file)
//! light_intensities.txt  r g b per frame
//! filenames.txt          optional: the frames' order by file name (else upload order)
//! mask.png               optional: 255 on the object (else every pixel)
//! dark.png               optional: a frame with every light off, subtracted first
//! solver                 optional text: a solver name (GET /v1/rig lists them)
//! tag                    optional text: the tag of the stored capture (format=json)
//! ```
//! With `format=json`, `?inspect=true|false` asks for the inspection outputs of the kept
//! capture (albedo, curvature, defects; default: the daemon's `[inspection] enabled`).
//! The answer is chosen by `?format=` or else `Accept`: `npy` (`application/x-npy`, the
//! default), `png` (`image/png`, the 8-bit view), or `json` (`application/json`): the stack
//! and its normal map are then kept as a capture (trigger `upload`) and the answer is 201
//! with that capture's JSON and links. Nothing is kept before the whole upload has been
//! read and checked, so a cut-off or malformed upload is a 4xx and changes nothing.
//!
//! Every PNG's header is read before any is decoded: frames, mask and dark frame must be
//! one size (422), a frame at most [`MAX_FRAME_PIXELS`] and the decoded stack at most
//! [`MAX_DECODED_BYTES`] (413). A frame may not take a name of the capture folder's own
//! files (`mask.png`, `dark.png`, `normal.png`, the inspection outputs: 422).

use std::path::Path;
use std::time::Instant;

use axum::Json;
use axum::extract::multipart::{Multipart, MultipartRejection};
use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use bytes::Bytes;
use ndarray::Array2;
use ndarray_npy::WriteNpyExt;
use rig_diligent::{NormalMap, Stack, lightfile, png};
use rig_solve::SolverKind;
use serde::Deserialize;

use super::captures::{CaptureView, capture_url};
use super::error::blocking;
use super::files::{NPY, attach};
use super::{AppError, AppState};
use crate::capture::Reconstruction;
use crate::capture::inspection;
use crate::record::{CaptureRequest, CaptureState, Failure, FailureKind, Trigger, validate_tag};
use crate::store::Timestamp;

/// Most frames one upload may hold.
pub const MAX_UPLOAD_FRAMES: usize = 1024;
/// Most pixels one uploaded frame may have (5000 x 5000): a PNG of a few kilobytes can
/// claim a frame of gigapixels, so headers are read before anything is decoded.
pub const MAX_FRAME_PIXELS: usize = 25_000_000;
/// Most bytes one upload's decoded stack may take (float32 RGB frames and dark frame).
pub const MAX_DECODED_BYTES: usize = 2 << 30;

/// File names of a capture folder that an uploaded frame may not take (the folder's own
/// mask, dark frame and outputs).
fn reserved(name: &str) -> bool {
    let own = [
        rig_diligent::folder::names::MASK,
        rig_diligent::folder::names::DARK,
        "normal.png",
        "error.png",
        "relight.png",
    ];
    own.iter()
        .copied()
        .chain(rig_solve::inspect::files::FILES.iter().map(|(n, _)| *n))
        .any(|r| r.eq_ignore_ascii_case(name))
}

/// The query of `POST /v1/reconstructions`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct UploadParams {
    /// `npy`, `png` or `json`.
    format: Option<String>,
    /// A solver's name (the `solver` part wins); read as the part is, so that both refuse
    /// an unknown name the same way.
    solver: Option<String>,
    /// With `format=json`: compute the inspection outputs (default: the daemon's
    /// `[inspection] enabled`).
    inspect: Option<bool>,
}

/// What the client gets back.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Format {
    Npy,
    Png,
    Json,
}

fn format_of(params: &UploadParams, headers: &HeaderMap) -> Result<Format, AppError> {
    if let Some(f) = &params.format {
        return match f.as_str() {
            "npy" => Ok(Format::Npy),
            "png" => Ok(Format::Png),
            "json" => Ok(Format::Json),
            _ => Err(AppError::bad_request(
                "invalid_query",
                format!("format: {f:?} is not npy, png or json"),
            )),
        };
    }
    let Some(accept) = headers.get(header::ACCEPT).and_then(|v| v.to_str().ok()) else {
        return Ok(Format::Npy);
    };
    for media in accept.split(',') {
        let m = media.split(';').next().unwrap_or("").trim();
        match m {
            "application/x-npy" | "application/octet-stream" | "*/*" | "application/*" => {
                return Ok(Format::Npy);
            }
            "image/png" | "image/*" => return Ok(Format::Png),
            "application/json" => return Ok(Format::Json),
            _ => {}
        }
    }
    Err(AppError::NotAcceptable(format!(
        "cannot answer {accept:?}: the normal map comes as application/x-npy, image/png or application/json"
    )))
}

/// The parts of an upload, read but not yet decoded.
#[derive(Default)]
struct Parts {
    frames: Vec<(String, Bytes)>,
    directions: Option<Bytes>,
    intensities: Option<Bytes>,
    filenames: Option<Bytes>,
    mask: Option<Bytes>,
    dark: Option<Bytes>,
    solver: Option<String>,
    tag: Option<String>,
}

fn bad(message: impl Into<String>) -> AppError {
    AppError::bad_request("malformed_upload", message)
}

fn invalid(message: impl Into<String>) -> AppError {
    AppError::Unprocessable {
        code: "invalid_stack",
        message: message.into(),
    }
}

fn text(name: &str, b: &Bytes) -> Result<String, AppError> {
    String::from_utf8(b.to_vec()).map_err(|_| bad(format!("part {name} is not UTF-8 text")))
}

/// A frame's name: its file name if that is a plain `.png` name, else `NNN.png`.
fn frame_name(file_name: Option<&str>, k: usize) -> String {
    match file_name.map(str::trim) {
        Some(n)
            if n.ends_with(".png")
                && n.len() <= 128
                && !n.starts_with('.')
                && !n.contains(['/', '\\', '\0']) =>
        {
            n.to_owned()
        }
        _ => format!("{:03}.png", k + 1),
    }
}

async fn read_parts(mut mp: Multipart) -> Result<Parts, AppError> {
    let mut p = Parts::default();
    while let Some(field) = mp.next_field().await? {
        let name = field.name().unwrap_or("").to_owned();
        let file_name = field.file_name().map(str::to_owned);
        let data = field.bytes().await?;
        let once = |slot: &mut Option<Bytes>, data: Bytes| {
            if slot.replace(data).is_some() {
                Err(bad(format!("part {name} was sent twice")))
            } else {
                Ok(())
            }
        };
        match name.as_str() {
            "frames" | "frame" | "frames[]" => {
                if p.frames.len() == MAX_UPLOAD_FRAMES {
                    return Err(bad(format!("more than {MAX_UPLOAD_FRAMES} frames")));
                }
                let n = frame_name(file_name.as_deref(), p.frames.len());
                if reserved(&n) {
                    return Err(invalid(format!(
                        "frame name {n} is reserved (a capture folder's own file): name \
                         frames 001.png, 002.png, ..."
                    )));
                }
                if p.frames.iter().any(|(m, _)| *m == n) {
                    return Err(bad(format!("two frames are named {n}")));
                }
                p.frames.push((n, data));
            }
            "light_directions.txt" | "light_directions" => once(&mut p.directions, data)?,
            "light_intensities.txt" | "light_intensities" => once(&mut p.intensities, data)?,
            "filenames.txt" | "filenames" => once(&mut p.filenames, data)?,
            "mask.png" | "mask" => once(&mut p.mask, data)?,
            "dark.png" | "dark" => once(&mut p.dark, data)?,
            "solver" => p.solver = Some(text(&name, &data)?.trim().to_owned()),
            "tag" => p.tag = Some(text(&name, &data)?.trim().to_owned()),
            other => {
                return Err(bad(format!(
                    "unknown part {:?} (expected frames, light_directions.txt, \
                     light_intensities.txt, filenames.txt, mask.png, dark.png, solver, tag)",
                    other.chars().take(64).collect::<String>()
                )));
            }
        }
    }
    if p.frames.is_empty() {
        return Err(bad("the upload has no frames (parts named frames)"));
    }
    Ok(p)
}

/// Decodes and checks the parts into a stack (blocking: PNG decoding).
fn decode(p: Parts) -> Result<Stack, AppError> {
    let need = |b: &Option<Bytes>, name: &str| {
        b.clone()
            .ok_or_else(|| bad(format!("the upload has no {name}")))
    };
    let dirs = need(&p.directions, "light_directions.txt")?;
    let ints = need(&p.intensities, "light_intensities.txt")?;
    let e = |e: rig_diligent::Error| invalid(e.to_string());
    let lights = lightfile::parse_triples(
        &text("light_directions.txt", &dirs)?,
        Path::new("light_directions.txt"),
    )
    .map_err(e)?;
    let intensities = lightfile::parse_triples(
        &text("light_intensities.txt", &ints)?,
        Path::new("light_intensities.txt"),
    )
    .map_err(e)?;
    let mut frames = p.frames;
    if let Some(f) = &p.filenames {
        let order =
            lightfile::parse_filenames(&text("filenames.txt", f)?, Path::new("filenames.txt"))
                .map_err(e)?;
        let mut sorted = Vec::with_capacity(order.len());
        for n in &order {
            let k = frames.iter().position(|(m, _)| m == n).ok_or_else(|| {
                invalid(format!("filenames.txt lists {n}, which was not uploaded"))
            })?;
            sorted.push(frames.swap_remove(k));
        }
        if let Some((n, _)) = frames.first() {
            return Err(invalid(format!(
                "frame {n} was uploaded but filenames.txt does not list it"
            )));
        }
        frames = sorted;
    }
    check_sizes(&frames, p.mask.as_ref(), p.dark.as_ref())?;
    let mut names = Vec::with_capacity(frames.len());
    let mut images = Vec::with_capacity(frames.len());
    for (n, b) in frames {
        images.push(png::decode_frame(&b, Path::new(&n)).map_err(e)?);
        names.push(n);
    }
    let (h, w, _) = images[0].dim();
    let mask = match &p.mask {
        Some(b) => png::decode_mask(b, Path::new("mask.png")).map_err(e)?,
        None => Array2::from_elem((h, w), true),
    };
    let dark = match &p.dark {
        Some(b) => Some(png::decode_frame(b, Path::new("dark.png")).map_err(e)?),
        None => None,
    };
    let mut stack = Stack {
        names,
        frames: images,
        lights,
        intensities,
        mask,
        dark,
        rig: None,
    };
    stack.validate().map_err(e)?;
    if stack.mask_pixels() == 0 {
        return Err(invalid("the mask has no object pixels"));
    }
    Ok(stack)
}

/// Reads every PNG's header: all frames (and mask and dark frame) one size, within
/// [`MAX_FRAME_PIXELS`], the decoded stack within [`MAX_DECODED_BYTES`].
fn check_sizes(
    frames: &[(String, Bytes)],
    mask: Option<&Bytes>,
    dark: Option<&Bytes>,
) -> Result<(), AppError> {
    let dims = |name: &str, b: &Bytes| {
        png::dimensions(b, Path::new(name)).map_err(|e| invalid(e.to_string()))
    };
    let (first, b0) = &frames[0];
    let (w, h) = dims(first, b0)?;
    if w.saturating_mul(h) > MAX_FRAME_PIXELS {
        return Err(AppError::TooLarge(format!(
            "frame {first} is {w}x{h}: more than {MAX_FRAME_PIXELS} pixels"
        )));
    }
    let named = frames.iter().map(|(n, b)| (n.as_str(), b));
    let extra = [("mask.png", mask), ("dark.png", dark)]
        .into_iter()
        .filter_map(|(n, b)| b.map(|b| (n, b)));
    for (n, b) in named.chain(extra) {
        let (wn, hn) = dims(n, b)?;
        if (wn, hn) != (w, h) {
            return Err(invalid(format!(
                "{n} is {wn}x{hn}, frame {first} is {w}x{h}: every frame, the mask and the \
                 dark frame are one size"
            )));
        }
    }
    let images = frames.len() + usize::from(dark.is_some());
    let bytes = images.saturating_mul(w * h * 3 * std::mem::size_of::<f32>());
    if bytes > MAX_DECODED_BYTES {
        return Err(AppError::TooLarge(format!(
            "{images} images of {w}x{h} decode to {} MiB, more than the {} MiB one upload may take",
            bytes >> 20,
            MAX_DECODED_BYTES >> 20
        )));
    }
    Ok(())
}

fn npy_bytes(n: &NormalMap) -> Result<Vec<u8>, AppError> {
    let mut out = Vec::new();
    n.write_npy(&mut out).map_err(AppError::internal)?;
    Ok(out)
}

/// `POST /v1/reconstructions`.
pub(super) async fn reconstruct(
    State(st): State<AppState>,
    params: Result<Query<UploadParams>, QueryRejection>,
    headers: HeaderMap,
    mp: Result<Multipart, MultipartRejection>,
) -> Result<Response, AppError> {
    let Query(params) = params?;
    let format = format_of(&params, &headers)?;
    // Before the body is read: the uploads in flight bound the memory they hold.
    let _slot = st.scheduler().admit_upload()?;
    let mp = mp.map_err(|e| {
        AppError::UnsupportedMediaType(format!(
            "{} (send the stack as multipart/form-data)",
            e.body_text()
        ))
    })?;
    let mut parts = read_parts(mp).await?;
    let invalid = |message: String| AppError::Unprocessable {
        code: "invalid_request",
        message,
    };
    let solver = parts
        .solver
        .take()
        .filter(|s| !s.is_empty())
        .or_else(|| params.solver.clone());
    let solver = solver
        .map(|s| s.parse::<SolverKind>())
        .transpose()
        .map_err(|e| invalid(format!("solver: {e}")))?;
    // Before the stack is decoded: a solver that is not offered costs nothing.
    st.scheduler()
        .reconstructor()
        .check_solver(solver)
        .map_err(|e| invalid(e.message))?;
    let tag = parts.tag.take().filter(|t| !t.is_empty());
    if let Some(t) = &tag {
        validate_tag(t).map_err(|m| AppError::bad_request("malformed_upload", m))?;
    }
    let stack = blocking(move || decode(parts)).await?;
    // Only a kept upload needs the stack afterwards; the others need its mask at most.
    let kept = (format == Format::Json).then(|| stack.clone());
    let mask = stack.mask.clone();
    let t = Instant::now();
    let r = st.scheduler().reconstruct(stack, solver).await?;
    let took = t.elapsed();
    st.metrics()
        .reconstruction_took("upload", took.as_secs_f64());
    match format {
        Format::Npy => {
            let bytes = blocking(move || npy_bytes(&r.normals)).await?;
            let mut resp = bytes.into_response();
            resp.headers_mut()
                .insert(header::CONTENT_TYPE, HeaderValue::from_static(NPY));
            attach(resp.headers_mut(), "normal.npy");
            Ok(resp)
        }
        Format::Png => {
            let bytes = blocking(move || {
                png::encode_normal_png(&r.normals, &mask).map_err(AppError::internal)
            })
            .await?;
            let mut resp = bytes.into_response();
            resp.headers_mut()
                .insert(header::CONTENT_TYPE, HeaderValue::from_static("image/png"));
            attach(resp.headers_mut(), "normal.png");
            Ok(resp)
        }
        Format::Json => {
            let stack = kept.expect("kept for json");
            let inspect = params.inspect;
            keep(st, stack, r, solver, tag, inspect, took.as_millis() as u64).await
        }
    }
}

/// Stores an uploaded stack and its normal map as a finished capture.
async fn keep(
    st: AppState,
    stack: Stack,
    r: Reconstruction,
    solver: Option<SolverKind>,
    tag: Option<String>,
    inspect: Option<bool>,
    reconstruct_ms: u64,
) -> Result<Response, AppError> {
    let store = st.scheduler().store().clone();
    let config = st.scheduler().options().inspection.clone();
    let meta = blocking(move || {
        let request = CaptureRequest {
            tag,
            solver,
            inspect,
            ..CaptureRequest::default()
        };
        let mut meta = store.create(request, Trigger::Upload)?;
        meta.quality.object_pixels = Some(stack.mask_pixels() as u64);
        meta.quality.solver = r.figures.clone();
        let inspected =
            inspection::record(&mut meta, inspection::run(&stack, &r, &config, inspect));
        let written = (|| {
            store.write_stack(&mut meta, &stack, None, None)?;
            store.write_outputs(
                &mut meta,
                &r.normals,
                &stack.mask,
                r.depth.as_ref().zip(r.mesh.as_deref()),
                inspected.as_ref(),
            )?;
            meta.versions.extend(r.versions.clone());
            meta.timings.reconstruct_ms = Some(reconstruct_ms);
            meta.state = CaptureState::Done;
            meta.timings.finished = Some(Timestamp::now());
            store.save(&meta)
        })();
        if let Err(e) = written {
            meta.fail(Failure::new(
                FailureKind::Storage,
                format!("storing the upload: {e}"),
            ));
            let _ = store.save(&meta);
            return Err(AppError::from(e));
        }
        Ok(meta)
    })
    .await?;
    let mut resp = (StatusCode::CREATED, Json(CaptureView::new(&meta))).into_response();
    resp.headers_mut().insert(
        header::LOCATION,
        HeaderValue::from_str(&capture_url(&meta.id)).map_err(AppError::internal)?,
    );
    Ok(resp)
}
