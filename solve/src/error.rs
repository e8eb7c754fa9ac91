//! [`SolveError`]: what can go wrong choosing lights, loading a model or solving.

use std::path::PathBuf;

/// An error of the solvers. Every variant says what to fix.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SolveError {
    /// The stack does not fit together or cannot be solved (counts, sizes, empty mask).
    #[error("bad stack: {0}")]
    Stack(String),
    /// A capture folder, frame or light file could not be read, or the stack it makes does
    /// not hold together; the data crate's error, whole (its file, its OS or codec error).
    #[error(transparent)]
    Data(#[from] rig_diligent::Error),
    /// A solver name other than `cnn`, `ls` and `robust`.
    #[error("unknown solver {0:?}: cnn, ls or robust")]
    UnknownSolver(String),
    /// A `--lights` selection that does not parse or does not fit the stack.
    #[error("bad light selection: {0}")]
    Lights(String),
    /// A model file or its card could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The model card is not valid JSON of the expected form.
    #[error("model card {path}: {message}")]
    Card {
        /// The card (`<name>.json`), or `<embedded>`.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
    /// The model breaks the contract of `model/CONTRACT.md` (inputs, outputs, opset,
    /// preprocessing, order or file hash).
    #[error("model {path} breaks the contract: {message}")]
    Contract {
        /// The ONNX file, or `<embedded>`.
        path: PathBuf,
        /// What differs.
        message: String,
    },
    /// tract failed to load, optimise or run the network, or the network's output was not
    /// what its card says.
    #[error("inference failed: {message}")]
    Inference {
        /// What failed, with tract's causes on one line.
        message: String,
        /// tract's error, when it was one: its causes are its sources.
        source: Option<Box<dyn std::error::Error + Send + Sync>>,
    },
    /// An inference server did not answer, or answered something else than the network's
    /// output: the network itself may be fine, so a caller may fall back.
    #[error("remote inference failed: {0}")]
    Remote(String),
    /// The caller gave up (a client that went away): the solve stopped between rounds.
    #[error("cancelled: nobody waits for this reconstruction any more")]
    Cancelled,
}

impl SolveError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        SolveError::Io {
            path: path.into(),
            source,
        }
    }

    /// Wraps a tract error: its causes on one line in the message, and kept as the source.
    pub(crate) fn tract(context: &str, e: tract_onnx::prelude::TractError) -> Self {
        SolveError::Inference {
            message: format!("{context}: {e:#}"),
            source: Some(e.into()),
        }
    }

    /// An inference failure of our own finding (a shape, a thread pool), without a source.
    pub(crate) fn inference(message: impl Into<String>) -> Self {
        SolveError::Inference {
            message: message.into(),
            source: None,
        }
    }
}

/// Result type of the solvers.
pub type Result<T> = std::result::Result<T, SolveError>;

#[cfg(test)]
mod tests {
    use super::SolveError;
    use std::error::Error;

    #[test]
    fn a_data_error_keeps_its_file_and_its_os_error() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "gone");
        let e = SolveError::from(rig_diligent::Error::Io {
            path: "obj/mask.png".into(),
            source: io,
        });
        assert_eq!(e.to_string(), "obj/mask.png: gone");
        let SolveError::Data(rig_diligent::Error::Io { path, .. }) = &e else {
            panic!("not the data crate's error: {e:?}");
        };
        assert_eq!(path.to_str(), Some("obj/mask.png"));
        let os = e.source().and_then(|s| s.downcast_ref::<std::io::Error>());
        assert_eq!(os.map(|o| o.kind()), Some(std::io::ErrorKind::NotFound));
    }

    #[test]
    fn a_tract_error_keeps_its_causes_in_the_message_and_as_sources() {
        use tract_onnx::prelude::TractError;
        let inner = TractError::msg("shape mismatch").context("optimising node 7");
        let e = SolveError::tract("running the network", inner);
        assert_eq!(
            e.to_string(),
            "inference failed: running the network: optimising node 7: shape mismatch"
        );
        let mut causes = vec![];
        let mut cur = e.source();
        while let Some(c) = cur {
            causes.push(c.to_string());
            cur = c.source();
        }
        assert_eq!(causes, ["optimising node 7", "shape mismatch"]);
    }
}
