//! `GET /v1/captures/{id}/archive.tar`: the capture folder as a tar stream.
//!
//! # Format
//! A POSIX ustar archive of one folder named after the capture, holding exactly the files
//! its `meta.json` lists, and `meta.json` itself, so that it unpacks into a DiLiGenT folder:
//! ```text
//! <id>/meta.json <id>/filenames.txt <id>/light_directions.txt <id>/light_intensities.txt
//! <id>/mask.png <id>/dark.png <id>/001.png ... <id>/normal.npy <id>/normal.png
//! <id>/ground-truth/normal.npy          (simulated captures)
//! ```
//! Tar rather than zip: the frames are PNG already (zip would not shrink them), tar streams
//! with no central directory, and `Content-Length` is known before the first byte.
//! Every file is opened before the answer starts, so the archive is one consistent state
//! of the capture even if it changes while it streams. Two bounds keep the file descriptors
//! they hold in check, each answered `429 busy` when reached: at most
//! [`HttpOptions::max_archives`](super::HttpOptions::max_archives) stream at once, and
//! together they hold at most
//! [`HttpOptions::max_archive_files`](super::HttpOptions::max_archive_files) files open.

use std::path::PathBuf;

use axum::body::{Body, Bytes};
use axum::extract::rejection::PathRejection;
use axum::extract::{Path, State};
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use futures_util::{StreamExt, stream};
use tokio::io::AsyncReadExt;

use super::error::blocking;
use super::files::attach;
use super::lookup::capture_id;
use super::{AppError, AppState};
use crate::store::META_FILE;

const BLOCK: u64 = 512;

enum Part {
    Bytes(Bytes),
    File {
        file: std::fs::File,
        size: u64,
        name: String,
    },
}

fn header_block(path: &str, size: u64, mtime: u64, dir: bool) -> Result<Bytes, AppError> {
    let mut h = tar::Header::new_ustar();
    h.set_path(path)
        .map_err(|e| AppError::internal(format!("tar name {path}: {e}")))?;
    h.set_size(size);
    h.set_mtime(mtime);
    h.set_mode(if dir { 0o755 } else { 0o644 });
    h.set_entry_type(if dir {
        tar::EntryType::Directory
    } else {
        tar::EntryType::Regular
    });
    h.set_cksum();
    Ok(Bytes::copy_from_slice(h.as_bytes()))
}

fn padding(size: u64) -> u64 {
    (BLOCK - size % BLOCK) % BLOCK
}

/// Opens every file and plans the archive: its parts and its length.
fn plan(dir: PathBuf, id: &str, files: &[String]) -> Result<(Vec<Part>, u64), AppError> {
    let mut names: Vec<String> = vec![META_FILE.to_owned()];
    names.extend(files.iter().filter(|f| *f != META_FILE).cloned());
    let mut parts = Vec::new();
    let mut total = 0u64;
    let mut dirs = vec![String::new()];
    let mut push = |p: Part, len: u64, parts: &mut Vec<Part>| {
        parts.push(p);
        total += len;
    };
    push(
        Part::Bytes(header_block(&format!("{id}/"), 0, 0, true)?),
        BLOCK,
        &mut parts,
    );
    for name in names {
        let path = dir.join(&name);
        let file = std::fs::File::open(&path)
            .map_err(|e| AppError::internal(format!("{}: {e}", path.display())))?;
        let md = file
            .metadata()
            .map_err(|e| AppError::internal(format!("{}: {e}", path.display())))?;
        let mtime = md
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_secs());
        if let Some((parent, _)) = name.rsplit_once('/')
            && !dirs.iter().any(|d| d == parent)
        {
            dirs.push(parent.to_owned());
            push(
                Part::Bytes(header_block(&format!("{id}/{parent}/"), 0, mtime, true)?),
                BLOCK,
                &mut parts,
            );
        }
        let size = md.len();
        push(
            Part::Bytes(header_block(&format!("{id}/{name}"), size, mtime, false)?),
            BLOCK,
            &mut parts,
        );
        push(Part::File { file, size, name }, size, &mut parts);
        let pad = padding(size);
        if pad > 0 {
            push(
                Part::Bytes(Bytes::from(vec![0u8; pad as usize])),
                pad,
                &mut parts,
            );
        }
    }
    // The end of the archive: two zero blocks.
    push(
        Part::Bytes(Bytes::from(vec![0u8; 2 * BLOCK as usize])),
        2 * BLOCK,
        &mut parts,
    );
    Ok((parts, total))
}

/// One of the [`HttpOptions::max_archives`](super::HttpOptions::max_archives) slots that
/// archives and RTI fits share, or `429 busy`.
pub(super) fn slot(st: &AppState) -> Result<tokio::sync::OwnedSemaphorePermit, AppError> {
    st.archive_slot().ok_or_else(|| AppError::Busy {
        message: format!(
            "{} archives or RTI fits are under way, the most at once; retry shortly",
            st.options().max_archives
        ),
        retry_after: std::time::Duration::from_secs(2),
    })
}

/// The capture's `meta.json` and stored folder (blocking), or why there is none: no
/// frames kept (404 `no_such_file`) or not yet (409 `not_ready`).
pub(super) fn stored_folder(
    store: &crate::store::Store,
    key: &crate::store::CaptureId,
) -> Result<(crate::store::CaptureMeta, PathBuf), AppError> {
    let meta = store.get(key)?;
    let Some(dir) = store.folder(key)? else {
        return Err(if meta.state.is_final() {
            AppError::not_found(
                "no_such_file",
                format!("capture {key} has no stored frames"),
            )
        } else {
            AppError::NotReady(format!(
                "capture {key} is {}; its folder is there once the frames are in",
                meta.state
            ))
        });
    };
    Ok((meta, dir))
}

/// `GET /v1/captures/{id}/archive.tar`.
pub(super) async fn archive(
    State(st): State<AppState>,
    path: Result<Path<String>, PathRejection>,
) -> Result<Response, AppError> {
    let id = capture_id(path)?;
    // Held by the body until the stream ends or the client goes away.
    let slot = slot(&st)?;
    let store = st.scheduler().store().clone();
    let key = id.clone();
    let (meta, dir) = blocking(move || stored_folder(&store, &key)).await?;
    // `meta.json` and every listed file, before any is opened.
    let files = 1 + meta.files.iter().filter(|f| *f != META_FILE).count();
    let open = st.archive_files(files).ok_or_else(|| AppError::Busy {
        message: format!(
            "archives under way hold {} files open, the most at once, and this one needs {files}; \
             retry shortly",
            st.options().max_archive_files
        ),
        retry_after: std::time::Duration::from_secs(2),
    })?;
    let key = id.clone();
    let (parts, total) = blocking(move || plan(dir, key.as_str(), &meta.files)).await?;
    let body = stream::iter(parts)
        .map(|part| match part {
            Part::Bytes(b) => stream::once(async move { Ok::<_, std::io::Error>(b) }).boxed(),
            Part::File { file, size, name } => {
                let f = tokio::fs::File::from_std(file);
                stream::try_unfold((f, 0u64), move |(mut f, sent)| {
                    let name = name.clone();
                    async move {
                        if sent == size {
                            return Ok(None);
                        }
                        let mut buf = vec![0u8; (size - sent).min(64 * 1024) as usize];
                        let n = f.read(&mut buf).await?;
                        if n == 0 {
                            // A short file would make the archive lie: fail the stream.
                            return Err(std::io::Error::other(format!(
                                "{name} shrank while it was sent"
                            )));
                        }
                        buf.truncate(n);
                        Ok(Some((Bytes::from(buf), (f, sent + n as u64))))
                    }
                })
                .boxed()
            }
        })
        .flatten()
        .inspect(move |_| {
            let _ = (&slot, &open);
        });
    let mut resp = Body::from_stream(body).into_response();
    let h = resp.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/x-tar"),
    );
    h.insert(header::CONTENT_LENGTH, HeaderValue::from(total));
    attach(h, &format!("{id}.tar"));
    Ok(resp)
}
