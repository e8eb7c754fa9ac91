//! An error and its causes as one line ([`chain`]), for logs, `meta.json` failures and the
//! command line, and [`ReadFileError`], a file that a setting names and that could not be
//! read. A leaf: the scheduler, the HTTP layer and `main` all use it.

use std::error::Error;
use std::path::{Path, PathBuf};

/// A file named by a setting (`what`) that could not be read.
#[derive(Debug, thiserror::Error)]
#[error("{what} {}: {source}", path.display())]
pub struct ReadFileError {
    /// The setting, as people know it (`remote token_file`).
    pub what: &'static str,
    /// The file.
    pub path: PathBuf,
    /// The operating system's error.
    pub source: std::io::Error,
}

impl ReadFileError {
    /// `path`, named by `what`, gave `source`.
    pub fn new(what: &'static str, path: &Path, source: std::io::Error) -> ReadFileError {
        ReadFileError {
            what,
            path: path.into(),
            source,
        }
    }
}

/// `outer: inner: ...`, each cause once. Many errors (ours, `rig_diligent`'s, tract's) put
/// their source's text in their own message *and* return it from `source()`, so a cause
/// whose text is already in the line is left out rather than repeated.
pub fn chain(e: &(dyn Error + 'static)) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        let text = c.to_string();
        if !s.contains(&text) {
            s.push_str(": ");
            s.push_str(&text);
        }
        cur = c.source();
    }
    s
}

#[cfg(test)]
mod tests {
    use super::chain;

    #[derive(Debug, thiserror::Error)]
    #[error("reading {0}: {1}")]
    struct Repeats(&'static str, #[source] std::io::Error);

    #[derive(Debug, thiserror::Error)]
    #[error("solving")]
    struct Wraps(#[source] Repeats);

    #[test]
    fn a_cause_is_named_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let e = Wraps(Repeats("a.png", io));
        assert_eq!(chain(&e), "solving: reading a.png: no such file");
    }

    #[test]
    fn a_cause_not_in_the_message_is_appended() {
        #[derive(Debug, thiserror::Error)]
        #[error("outer")]
        struct Outer(#[source] std::io::Error);
        let e = Outer(std::io::Error::other("inner"));
        assert_eq!(chain(&e), "outer: inner");
    }
}
