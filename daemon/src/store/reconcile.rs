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
//!
//! Nothing one capture holds stops the others, or the daemon: a catalogue row that does not
//! decode is copied to `quarantine/<id>.row.json` and dropped (its folder, if readable,
//! indexes it again), a folder with a capture's name and no readable `meta.json` is moved
//! to `quarantine/`, and a capture whose repair fails is left as it is; each with its
//! reason in [`Reconciliation::quarantined`] and the log.

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};

use super::{CaptureId, CaptureMeta, Error, META_FILE, Result, Store, atomic};
use crate::record::{CaptureState, Failure, FailureKind};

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
    /// Entries of `captures/` whose names are not capture ids; left alone.
    pub skipped: Vec<PathBuf>,
    /// What could not be used or repaired, with why (see the module documentation).
    pub quarantined: Vec<Quarantined>,
}

/// One thing reconciling set aside.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Quarantined {
    /// A capture id, or a path.
    pub what: String,
    /// Why, and where it went.
    pub reason: String,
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
            match r {
                Ok(()) => report.temporary_removed += 1,
                Err(e) => report.set_aside(
                    path.display().to_string(),
                    format!("a cut-off write that cannot be removed: {e}"),
                ),
            }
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
                Ok(m) if m.id == id && path.is_dir() => {
                    folders.insert(id, m);
                }
                Ok(m) => {
                    self.quarantine(&mut report, &path, &format!("its meta.json names {}", m.id))
                }
                Err(why) => self.quarantine(&mut report, &path, &why),
            }
        }

        let (rows, bad) = self.catalog().all()?;
        for super::catalog::BadRow { id, json, why } in bad {
            let keep = self
                .quarantine_dir()
                .join(format!("{}.row.json", safe_name(&id)));
            let saved =
                fs::create_dir_all(self.quarantine_dir()).and_then(|()| fs::write(&keep, &json));
            let reason = match saved
                .map_err(|e| Error::io(&keep, e))
                .and_then(|()| self.catalog().delete_raw(&id))
            {
                Ok(()) => format!(
                    "catalogue row unreadable ({why}); copied to {} and dropped",
                    keep.display()
                ),
                Err(e) => {
                    format!("catalogue row unreadable ({why}); left (cannot set it aside: {e})")
                }
            };
            report.set_aside(id, reason);
        }
        for row in rows {
            let id = row.id.clone();
            let folder = folders.remove(&row.id);
            if let Err(e) = self.reconcile_row(row, folder, &mut report) {
                report.set_aside(id.to_string(), format!("cannot be repaired: {e}"));
            }
        }

        let mut rest: Vec<CaptureMeta> = folders.into_values().collect();
        rest.sort_by(|a, b| a.id.cmp(&b.id));
        for m in rest {
            let id = m.id.clone();
            if let Err(e) = self.reindex(m, &mut report) {
                report.set_aside(id.to_string(), format!("cannot be indexed again: {e}"));
            }
        }
        Ok(report)
    }

    /// A catalogue row against its folder (if any).
    fn reconcile_row(
        &self,
        row: CaptureMeta,
        folder: Option<CaptureMeta>,
        report: &mut Reconciliation,
    ) -> Result<()> {
        let dir = self.folder_of(&row.id);
        if !row.state.is_final() {
            if let Some(f) = folder.as_ref().filter(|f| f.state.is_final()) {
                atomic::prune(&dir, &f.files)?;
                self.catalog().put(f)?;
                tracing::info!(id = %f.id, state = %f.state, "capture finished on disk; catalogue caught up");
                report.completed.push(f.id.clone());
                return Ok(());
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
        Ok(())
    }

    /// A folder the catalogue lacks, added to it.
    fn reindex(&self, mut m: CaptureMeta, report: &mut Reconciliation) -> Result<()> {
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
        Ok(())
    }

    fn quarantine_dir(&self) -> PathBuf {
        self.root.join("quarantine")
    }

    /// Moves a capture folder that cannot be read to `quarantine/`, with its reason beside it.
    fn quarantine(&self, report: &mut Reconciliation, path: &Path, why: &str) {
        let name = path
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned();
        let q = self.quarantine_dir();
        let to = q.join(&name);
        let moved = fs::create_dir_all(&q)
            .and_then(|()| fs::rename(path, &to))
            .and_then(|()| fs::write(q.join(format!("{name}.reason.txt")), format!("{why}\n")));
        let reason = match moved {
            Ok(()) => format!("{why}; moved to {}", to.display()),
            Err(e) => format!("{why}; left in place (cannot move it: {e})"),
        };
        report.set_aside(path.display().to_string(), reason);
    }
}

impl Reconciliation {
    fn set_aside(&mut self, what: String, reason: String) {
        tracing::warn!(what = %what, reason = %reason, "data directory: set aside");
        self.quarantined.push(Quarantined { what, reason });
    }
}

/// A row id as a file name (it may not be a valid capture id).
fn safe_name(id: &str) -> String {
    id.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .take(64)
        .collect()
}

/// A folder's `meta.json`, or why it cannot be used.
fn read_meta(path: &Path) -> std::result::Result<CaptureMeta, String> {
    let bytes = fs::read(path).map_err(|e| format!("no readable meta.json: {e}"))?;
    serde_json::from_slice(&bytes).map_err(|e| format!("meta.json does not parse: {e}"))
}
