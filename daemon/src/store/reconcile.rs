//! Bringing the catalogue and the capture folders together when the store opens.
//!
//! The order of writes makes this decidable: a folder appears by rename, whole; the folder's
//! `meta.json` is replaced before the catalogue row is updated; outputs count only once a
//! `meta.json` lists them. So after a crash:
//! - anything under `tmp/` is a cut-off write (or delete) and goes;
//! - a row in a non-final state whose folder's `meta.json` is final finished on disk: the row
//!   catches up;
//! - any other row in a non-final state was cut off: it is marked failed (`interrupted`), and
//!   files its `meta.json` does not list are removed;
//! - a folder without a row is indexed again (failed if it was not finished);
//! - a finished row whose folder has gone loses its files (and `done` becomes `failed`).

use std::collections::HashMap;
use std::fs;
use std::path::PathBuf;

use super::{
    CaptureId, CaptureMeta, CaptureState, Error, Failure, FailureKind, META_FILE, Result, Store,
    atomic,
};

/// What [`Store::open`] found and did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Reconciliation {
    /// Temporary folders (writes cut off by a crash) removed.
    pub temporary_removed: usize,
    /// Captures that were not finished when the daemon stopped; now failed.
    pub interrupted: Vec<CaptureId>,
    /// Captures finished on disk whose catalogue row lagged; now done.
    pub completed: Vec<CaptureId>,
    /// Folders missing from the catalogue; added to it.
    pub reindexed: Vec<CaptureId>,
    /// Captures whose folder has gone; their files are dropped from the catalogue.
    pub missing: Vec<CaptureId>,
    /// Entries of `captures/` that are not captures (bad name, no readable `meta.json`);
    /// left alone.
    pub skipped: Vec<PathBuf>,
}

impl Reconciliation {
    /// Whether nothing needed doing.
    pub fn is_clean(&self) -> bool {
        *self == Reconciliation::default()
    }
}

impl Store {
    pub(super) fn reconcile(&self) -> Result<Reconciliation> {
        let mut report = Reconciliation::default();

        let tmp = self.root.join("tmp");
        for entry in fs::read_dir(&tmp).map_err(|e| Error::io(&tmp, e))? {
            let path = entry.map_err(|e| Error::io(&tmp, e))?.path();
            let r = if path.is_dir() {
                fs::remove_dir_all(&path)
            } else {
                fs::remove_file(&path)
            };
            r.map_err(|e| Error::io(&path, e))?;
            report.temporary_removed += 1;
        }

        let mut folders: HashMap<CaptureId, CaptureMeta> = HashMap::new();
        let captures = self.root.join("captures");
        for entry in fs::read_dir(&captures).map_err(|e| Error::io(&captures, e))? {
            let path = entry.map_err(|e| Error::io(&captures, e))?.path();
            let name = path.file_name().unwrap_or_default().to_string_lossy();
            let Ok(id) = CaptureId::parse(&name) else {
                report.skipped.push(path);
                continue;
            };
            match read_meta(&path.join(META_FILE)) {
                Some(m) if m.id == id && path.is_dir() => {
                    folders.insert(id, m);
                }
                _ => report.skipped.push(path),
            }
        }

        let rows = self.catalog().all()?;
        for row in rows {
            let folder = folders.remove(&row.id);
            let dir = self.folder_of(&row.id);
            if !row.state.is_final() {
                if let Some(f) = folder.as_ref().filter(|f| f.state.is_final()) {
                    atomic::prune(&dir, &f.files)?;
                    self.catalog().put(f)?;
                    tracing::info!(id = %f.id, state = %f.state, "capture finished on disk; catalogue caught up");
                    report.completed.push(f.id.clone());
                    continue;
                }
                let mut m = row;
                let was = m.state;
                match folder {
                    Some(f) => {
                        m.files = f.files;
                        m.stack = f.stack;
                        atomic::prune(&dir, &m.files)?;
                    }
                    None => m.files.clear(),
                }
                m.fail(Failure::new(
                    FailureKind::Interrupted,
                    format!("rigd stopped while the capture was {was}"),
                ));
                self.save(&m)?;
                tracing::warn!(id = %m.id, was = %was, "capture cut off by a stop; marked failed");
                report.interrupted.push(m.id);
            } else if folder.is_some() {
                atomic::prune(&dir, &row.files)?;
            } else if !row.files.is_empty() {
                let mut m = row;
                m.files.clear();
                if m.state == CaptureState::Done {
                    m.fail(Failure::new(
                        FailureKind::Storage,
                        "the capture folder is missing from the data directory",
                    ));
                }
                self.catalog().put(&m)?;
                tracing::warn!(id = %m.id, "capture folder missing");
                report.missing.push(m.id);
            }
        }

        let mut rest: Vec<CaptureMeta> = folders.into_values().collect();
        rest.sort_by(|a, b| a.id.cmp(&b.id));
        for mut m in rest {
            atomic::prune(&self.folder_of(&m.id), &m.files)?;
            if !m.state.is_final() {
                let was = m.state;
                m.fail(Failure::new(
                    FailureKind::Interrupted,
                    format!("rigd stopped while the capture was {was}"),
                ));
                self.save(&m)?;
                report.interrupted.push(m.id.clone());
            } else {
                self.catalog().put(&m)?;
            }
            tracing::info!(id = %m.id, "capture folder indexed again");
            report.reindexed.push(m.id);
        }
        Ok(report)
    }
}

fn read_meta(path: &std::path::Path) -> Option<CaptureMeta> {
    let bytes = fs::read(path).ok()?;
    match serde_json::from_slice(&bytes) {
        Ok(m) => Some(m),
        Err(e) => {
            tracing::warn!(path = %path.display(), error = %e, "unreadable meta.json; folder skipped");
            None
        }
    }
}
