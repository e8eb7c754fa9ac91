//! [`Error`]: what can go wrong in the store.

use std::path::PathBuf;

use super::{CaptureId, InvalidId};
use crate::record::CaptureState;

/// What went wrong reading or writing the data directory or its catalogue.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An id that cannot name a capture.
    #[error(transparent)]
    InvalidId(#[from] InvalidId),
    /// No capture has this id.
    #[error("no capture {0}")]
    NotFound(CaptureId),
    /// The capture is not finished, so it cannot be deleted.
    #[error("capture {0} is {1}; cancel it before deleting it")]
    Active(CaptureId, CaptureState),
    /// The capture has no complete file of this name.
    #[error("capture {id} has no file {name:?}")]
    NoSuchFile {
        /// The capture.
        id: CaptureId,
        /// The name asked for.
        name: String,
    },
    /// Another process holds the data directory.
    #[error("{0}: another rigd is using this data directory")]
    Locked(PathBuf),
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The catalogue failed.
    #[error("catalogue: {0}")]
    Db(#[from] rusqlite::Error),
    /// A `meta.json` (or catalogue row) could not be read.
    #[error("{path}: {source}")]
    Meta {
        /// Where it came from.
        path: PathBuf,
        /// The parser's error.
        source: serde_json::Error,
    },
    /// A record that would not read back, so it was not written: JSON has no NaN or
    /// infinity (serde_json writes `null`), and a plain number refuses `null`.
    #[error("capture {id}: its record would not read back, so it was not written: {source}")]
    Unrecordable {
        /// The capture.
        id: CaptureId,
        /// Why it would not read back.
        source: serde_json::Error,
    },
    /// The stack could not be written.
    #[error(transparent)]
    Stack(#[from] rig_diligent::Error),
    /// The inspection files could not be written.
    #[error("inspection files: {0}")]
    Inspection(String),
    /// A catalogue cursor that this store did not make.
    #[error("invalid cursor {0:?}")]
    InvalidCursor(String),
}

impl Error {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Error {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}
