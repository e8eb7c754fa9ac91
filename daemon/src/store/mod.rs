//! Captures on disk: one DiLiGenT-layout folder per capture under the data directory,
//! written atomically, and a SQLite catalogue for listing and search.
//!
//! ```text
//! <data>/lock                 held by the running daemon (one per data directory)
//! <data>/catalog.sqlite3      the catalogue (WAL mode)
//! <data>/tmp/                 folders being written; emptied on start
//! <data>/captures/<id>/       one capture:
//!     filenames.txt light_directions.txt light_intensities.txt mask.png dark.png 001.png ...
//!     meta.json               CaptureMeta: request, pose, state, timings, quality, versions,
//!                             and `files`, the complete files of the capture
//!     rig_model.json          the near-light and camera model, when the rig has one
//!     normal.npy normal.png   the result (float32 H x W x 3; an 8-bit view)
//!     depth.npy mesh.ply      depth along the camera axis (float32 H x W, mm) and its mesh
//!     ground-truth/normal.npy simulated captures only (and ground-truth/depth.npy)
//! ```
//!
//! A capture folder appears whole or not at all: it is written under `tmp/`, fsynced and
//! renamed into `captures/`. Outputs added later are written under `tmp/` too, renamed in,
//! and become part of the capture only when the `meta.json` listing them replaces the old
//! one. On [`Store::open`] the catalogue is reconciled with the folders (see
//! [`Reconciliation`]): whatever a crash cut off is marked failed and never served
//! half-written.
//!
//! All methods block (file system, SQLite); call them from `spawn_blocking` in async code.
//!
//! # Layout
//! - [`id`]: [`CaptureId`], validated ids that cannot leave the data directory.
//! - [`meta`]: [`CaptureMeta`] and its parts (timings, quality); the request, state and
//!   failure it records are [`crate::record`]'s.
//! - [`timestamp`]: [`Timestamp`], RFC 3339 wall-clock instants.
//! - [`catalog`]: the SQLite catalogue, [`ListQuery`], [`Page`], [`Cursor`].
//! - `reconcile`: bringing catalogue and folders together on start.
//! - `atomic`: fsync, atomic replace, pruning.
//! - [`error`]: [`Error`], what can go wrong.

mod atomic;
pub mod catalog;
pub mod error;
pub mod id;
pub mod meta;
mod reconcile;
pub mod timestamp;

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use ndarray::Array2;
use rig_diligent::{NormalMap, Stack};

pub use catalog::{Cursor, ListQuery, MAX_LIST_LIMIT, Page};
pub use error::Error;
pub use id::{CaptureId, InvalidId};
pub use meta::{CaptureMeta, GroundTruthError, InspectionMeta, Quality, StackInfo, Timings};
pub use reconcile::{Quarantined, Reconciliation};
pub use timestamp::Timestamp;

use crate::record::{CaptureRequest, CaptureState, Trigger};
use catalog::Catalog;

/// Result type of the store.
pub type Result<T> = std::result::Result<T, Error>;

/// The capture's metadata file.
pub const META_FILE: &str = "meta.json";
/// The normal map, float32 H x W x 3.
pub const NORMAL_NPY: &str = "normal.npy";
/// An 8-bit view of the normal map.
pub const NORMAL_PNG: &str = "normal.png";
/// Ground-truth normals of a simulated capture (a folder of its own so that nobody takes
/// them for a result).
pub const GROUND_TRUTH_NPY: &str = "ground-truth/normal.npy";
/// Ground-truth depth of a simulated capture, float32 H x W, millimetres along the axis.
pub const GROUND_TRUTH_DEPTH_NPY: &str = "ground-truth/depth.npy";
/// Depth along the camera axis, float32 H x W (millimetres with a rig model, else pixels).
pub const DEPTH_NPY: &str = "depth.npy";
/// The mesh of the depth, binary PLY.
pub const MESH_PLY: &str = "mesh.ply";

/// The data directory: capture folders and their catalogue.
pub struct Store {
    root: PathBuf,
    catalog: Mutex<Catalog>,
    // Held for the store's life: a second daemon on the same directory is refused.
    _lock: fs::File,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store").field("root", &self.root).finish()
    }
}

impl Store {
    /// Opens the data directory `dir` (creating it), locks it, and reconciles the catalogue
    /// with the folders.
    pub fn open(dir: impl Into<PathBuf>) -> Result<(Store, Reconciliation)> {
        let root: PathBuf = dir.into();
        for d in [root.clone(), root.join("captures"), root.join("tmp")] {
            create_private_dir(&d)?;
        }
        let lock_path = root.join("lock");
        let lock = fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&lock_path)
            .map_err(|e| Error::io(&lock_path, e))?;
        match lock.try_lock() {
            Ok(()) => {}
            Err(fs::TryLockError::WouldBlock) => return Err(Error::Locked(root)),
            Err(fs::TryLockError::Error(e)) => return Err(Error::io(&lock_path, e)),
        }
        let catalog = Catalog::open(&root.join("catalog.sqlite3"))?;
        let store = Store {
            root,
            catalog: Mutex::new(catalog),
            _lock: lock,
        };
        let report = store.reconcile()?;
        Ok((store, report))
    }

    /// Bytes free for this process on the data directory's file system.
    // The fields are u32 on some 32-bit targets (the Pi), u64 here.
    #[allow(clippy::useless_conversion)]
    pub fn free_bytes(&self) -> std::io::Result<u64> {
        let s = nix::sys::statvfs::statvfs(&self.root).map_err(std::io::Error::from)?;
        Ok(u64::from(s.blocks_available()) * u64::from(s.fragment_size()))
    }

    /// The data directory.
    pub fn data_dir(&self) -> &Path {
        &self.root
    }

    fn catalog(&self) -> std::sync::MutexGuard<'_, Catalog> {
        // A panic while holding the lock leaves nothing half-done in SQLite (each call is
        // one statement), so a poisoned lock is safe to take.
        self.catalog.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn folder_of(&self, id: &CaptureId) -> PathBuf {
        self.root.join("captures").join(id.as_str())
    }

    fn temp_path(&self, id: &CaptureId, what: &str) -> PathBuf {
        static N: AtomicU64 = AtomicU64::new(0);
        // The dots make sure a temporary name is never a valid id.
        self.root.join("tmp").join(format!(
            "{id}.{what}.{}.{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ))
    }

    /// Records a new queued capture and returns it.
    pub fn create(&self, request: CaptureRequest, trigger: Trigger) -> Result<CaptureMeta> {
        let at = Timestamp::now();
        loop {
            let meta = CaptureMeta::new(
                CaptureId::generate(at),
                request.clone(),
                trigger.clone(),
                at,
            );
            if self.catalog().insert(&meta)? {
                return Ok(meta);
            }
        }
    }

    /// A capture's metadata.
    pub fn get(&self, id: &CaptureId) -> Result<CaptureMeta> {
        self.catalog()
            .get(id)?
            .ok_or_else(|| Error::NotFound(id.clone()))
    }

    /// One page of captures, newest first.
    pub fn list(&self, query: &ListQuery) -> Result<Page> {
        self.catalog().list(query)
    }

    /// How many captures are in each state, for metrics (states with none are left out).
    pub fn count_by_state(&self) -> Result<Vec<(CaptureState, u64)>> {
        self.catalog().count_by_state()
    }

    /// Writes `meta`: the catalogue row, and the folder's `meta.json` (atomically) if the
    /// capture has a folder. Files `meta.files` names become servable here.
    pub fn save(&self, meta: &CaptureMeta) -> Result<()> {
        let dir = self.folder_of(&meta.id);
        if dir.is_dir() {
            atomic::replace_file(&dir, META_FILE, &meta_json(meta)?)?;
        }
        self.catalog().put(meta)
    }

    /// Stores the stack (and ground truth) as the capture's folder, atomically, and saves
    /// `meta` with `stack` and `files` filled in.
    pub fn write_stack(
        &self,
        meta: &mut CaptureMeta,
        stack: &Stack,
        ground_truth: Option<&NormalMap>,
        ground_truth_depth: Option<&Array2<f32>>,
    ) -> Result<()> {
        let target = self.folder_of(&meta.id);
        if target.exists() {
            return Err(Error::io(
                &target,
                std::io::Error::new(std::io::ErrorKind::AlreadyExists, "capture folder exists"),
            ));
        }
        let tmp = self.temp_path(&meta.id, "stack");
        let result = (|| {
            rig_diligent::write_folder(&tmp, stack)?;
            let mut files = vec![
                rig_diligent::folder::names::FILENAMES.to_owned(),
                rig_diligent::folder::names::DIRECTIONS.to_owned(),
                rig_diligent::folder::names::INTENSITIES.to_owned(),
                rig_diligent::folder::names::MASK.to_owned(),
            ];
            if stack.dark.is_some() {
                files.push(rig_diligent::folder::names::DARK.to_owned());
            }
            if stack.rig.is_some() {
                files.push(rig_diligent::rig_model::FILE.to_owned());
            }
            files.extend(stack.names.iter().cloned());
            if let Some(gt) = ground_truth {
                let gt_dir = tmp.join("ground-truth");
                fs::create_dir(&gt_dir).map_err(|e| Error::io(&gt_dir, e))?;
                rig_diligent::npy::write_normals(&tmp.join(GROUND_TRUTH_NPY), gt)?;
                files.push(GROUND_TRUTH_NPY.to_owned());
                if let Some(d) = ground_truth_depth {
                    rig_diligent::npy::write_map(&tmp.join(GROUND_TRUTH_DEPTH_NPY), d)?;
                    files.push(GROUND_TRUTH_DEPTH_NPY.to_owned());
                }
            }
            meta.files = files;
            meta.stack = Some(StackInfo {
                frames: stack.len(),
                width: stack.width(),
                height: stack.height(),
                dark: stack.dark.is_some(),
            });
            fs::write(tmp.join(META_FILE), meta_json(meta)?)
                .map_err(|e| Error::io(tmp.join(META_FILE), e))?;
            atomic::sync_tree(&tmp)?;
            fs::rename(&tmp, &target).map_err(|e| Error::io(&target, e))?;
            atomic::sync_dir(&self.root.join("captures"))
        })();
        if result.is_err() {
            let _ = fs::remove_dir_all(&tmp);
            meta.files.clear();
            return result;
        }
        self.catalog().put(meta)
    }

    /// Adds `normal.npy` and `normal.png` (and `depth.npy`, `mesh.ply` when given) to the
    /// capture's folder and to `meta.files`. They are part of the capture once
    /// [`Store::save`] writes `meta`.
    pub fn write_outputs(
        &self,
        meta: &mut CaptureMeta,
        normals: &NormalMap,
        mask: &Array2<bool>,
        depth: Option<(&Array2<f32>, &[u8])>,
        inspection: Option<&rig_solve::inspect::Inspection>,
    ) -> Result<()> {
        let dir = self.folder_of(&meta.id);
        if !dir.is_dir() {
            return Err(Error::io(
                &dir,
                std::io::Error::new(std::io::ErrorKind::NotFound, "the stack is not stored"),
            ));
        }
        let tmp = self.temp_path(&meta.id, "out");
        let mut names = vec![NORMAL_NPY, NORMAL_PNG];
        if depth.is_some() {
            names.extend([DEPTH_NPY, MESH_PLY]);
        }
        let result = (|| {
            create_private_dir(&tmp)?;
            rig_diligent::npy::write_normals(&tmp.join(NORMAL_NPY), normals)?;
            rig_diligent::png::write_normal_png(&tmp.join(NORMAL_PNG), normals, mask)?;
            if let Some((d, mesh)) = depth {
                rig_diligent::npy::write_map(&tmp.join(DEPTH_NPY), d)?;
                fs::write(tmp.join(MESH_PLY), mesh)
                    .map_err(|e| Error::io(tmp.join(MESH_PLY), e))?;
            }
            if let Some(i) = inspection {
                names.extend(
                    i.write_to(&tmp, mask)
                        .map_err(|e| Error::Inspection(e.to_string()))?,
                );
            }
            atomic::sync_tree(&tmp)?;
            for name in names.iter() {
                fs::rename(tmp.join(name), dir.join(name))
                    .map_err(|e| Error::io(dir.join(name), e))?;
            }
            atomic::sync_dir(&dir)
        })();
        let _ = fs::remove_dir_all(&tmp);
        result?;
        for name in names {
            if !meta.files.iter().any(|f| f == name) {
                meta.files.push(name.to_owned());
            }
        }
        Ok(())
    }

    /// The path of a complete file of a capture. `name` must be one of `meta.files`
    /// (`normal.npy`, `001.png`, `ground-truth/normal.npy`, ...) or `meta.json`; nothing
    /// else is ever resolved, so no name can reach outside the capture folder.
    pub fn file(&self, id: &CaptureId, name: &str) -> Result<PathBuf> {
        let meta = self.get(id)?;
        if name == META_FILE && self.folder_of(id).join(META_FILE).is_file() {
            return Ok(self.folder_of(id).join(META_FILE));
        }
        if meta.files.iter().any(|f| f == name) {
            Ok(self.folder_of(id).join(name))
        } else {
            Err(Error::NoSuchFile {
                id: id.clone(),
                name: name.chars().take(120).collect(),
            })
        }
    }

    /// The capture's folder, if its stack is stored. Serve only `meta.files` and
    /// `meta.json` from it.
    pub fn folder(&self, id: &CaptureId) -> Result<Option<PathBuf>> {
        let meta = self.get(id)?;
        let dir = self.folder_of(&meta.id);
        Ok(dir.is_dir().then_some(dir))
    }

    /// Deletes a finished capture: its folder and its catalogue row.
    pub fn delete(&self, id: &CaptureId) -> Result<()> {
        let meta = self.get(id)?;
        if !meta.state.is_final() {
            return Err(Error::Active(meta.id, meta.state));
        }
        let dir = self.folder_of(id);
        let mut trash = None;
        if dir.exists() {
            // Move it out of captures/ first: a crash now leaves it in tmp/, emptied on start.
            let t = self.temp_path(id, "deleted");
            fs::rename(&dir, &t).map_err(|e| Error::io(&dir, e))?;
            atomic::sync_dir(&self.root.join("captures"))?;
            trash = Some(t);
        }
        self.catalog().delete(id)?;
        if let Some(t) = trash {
            fs::remove_dir_all(&t).map_err(|e| Error::io(&t, e))?;
        }
        Ok(())
    }
}

fn meta_json(meta: &CaptureMeta) -> Result<Vec<u8>> {
    let mut v = meta.to_checked_json(true)?;
    v.push(b'\n');
    Ok(v)
}

fn create_private_dir(d: &Path) -> Result<()> {
    let mut b = fs::DirBuilder::new();
    b.recursive(true);
    #[cfg(unix)]
    std::os::unix::fs::DirBuilderExt::mode(&mut b, 0o750);
    b.create(d).map_err(|e| Error::io(d, e))
}

#[cfg(test)]
mod tests;
