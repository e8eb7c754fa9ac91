//! Errors of reading and writing stacks.

use std::path::PathBuf;

/// What went wrong reading or writing a DiLiGenT folder. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A PNG could not be decoded or encoded.
    #[error("{path}: {source}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The codec's error.
        source: image::ImageError,
    },
    /// A `.npy` file could not be read or written.
    #[error("{path}: {message}")]
    Npy {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
    /// A text file has a line that is not what the format says.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        message: String,
    },
    /// A file reads but what it says is unusable (a light behind the object, counts that
    /// disagree).
    #[error("{path}: {message}")]
    Invalid {
        /// The file (or folder).
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
    /// The parts of a stack do not fit together (counts, sizes, values).
    #[error("inconsistent stack: {0}")]
    Inconsistent(String),
}

impl Error {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}
