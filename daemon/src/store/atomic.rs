//! Durable file operations: fsync files and folders, replace a file atomically, drop the
//! files of a capture folder that its `meta.json` does not list.

use std::fs;
use std::io::Write;
use std::path::Path;

use super::Error;

type Result<T> = std::result::Result<T, Error>;

/// Flushes a folder's entries (new names, renames) to disk.
pub(crate) fn sync_dir(dir: &Path) -> Result<()> {
    fs::File::open(dir)
        .and_then(|f| f.sync_all())
        .map_err(|e| Error::io(dir, e))
}

/// Flushes every file below `dir`, then each folder, so that a rename of `dir` publishes
/// complete contents.
pub(crate) fn sync_tree(dir: &Path) -> Result<()> {
    for entry in fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let path = entry.path();
        let kind = entry.file_type().map_err(|e| Error::io(&path, e))?;
        if kind.is_dir() {
            sync_tree(&path)?;
        } else if kind.is_file() {
            fs::File::open(&path)
                .and_then(|f| f.sync_all())
                .map_err(|e| Error::io(&path, e))?;
        }
    }
    sync_dir(dir)
}

/// Writes `bytes` to `dir/name` so that readers see the old file or the whole new one:
/// a temporary file beside it, fsync, rename, fsync the folder.
pub(crate) fn replace_file(dir: &Path, name: &str, bytes: &[u8]) -> Result<()> {
    let tmp = dir.join(format!(".{name}.tmp"));
    let target = dir.join(name);
    let mut f = fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
    f.write_all(bytes)
        .and_then(|_| f.sync_all())
        .map_err(|e| Error::io(&tmp, e))?;
    drop(f);
    fs::rename(&tmp, &target).map_err(|e| Error::io(&target, e))?;
    sync_dir(dir)
}

/// Removes from `dir` every file not in `keep` (paths relative to `dir`) other than
/// `meta.json`, and folders left empty. Returns how many files went.
pub(crate) fn prune(dir: &Path, keep: &[String]) -> Result<usize> {
    fn walk(root: &Path, rel: &str, keep: &[String], removed: &mut usize) -> Result<()> {
        let here = if rel.is_empty() {
            root.to_path_buf()
        } else {
            root.join(rel)
        };
        for entry in fs::read_dir(&here).map_err(|e| Error::io(&here, e))? {
            let entry = entry.map_err(|e| Error::io(&here, e))?;
            let name = entry.file_name().to_string_lossy().into_owned();
            let sub = if rel.is_empty() {
                name.clone()
            } else {
                format!("{rel}/{name}")
            };
            let path = entry.path();
            let kind = entry.file_type().map_err(|e| Error::io(&path, e))?;
            if kind.is_dir() {
                walk(root, &sub, keep, removed)?;
                if fs::read_dir(&path)
                    .map_err(|e| Error::io(&path, e))?
                    .next()
                    .is_none()
                {
                    fs::remove_dir(&path).map_err(|e| Error::io(&path, e))?;
                }
            } else if sub != "meta.json" && !keep.contains(&sub) {
                fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
                *removed += 1;
            }
        }
        Ok(())
    }
    let mut removed = 0;
    walk(dir, "", keep, &mut removed)?;
    if removed > 0 {
        sync_dir(dir)?;
    }
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replace_and_prune() {
        let d = tempfile::tempdir().unwrap();
        replace_file(d.path(), "meta.json", b"{}").unwrap();
        replace_file(d.path(), "meta.json", b"{\"a\":1}").unwrap();
        assert_eq!(
            fs::read_to_string(d.path().join("meta.json")).unwrap(),
            "{\"a\":1}"
        );
        assert!(!d.path().join(".meta.json.tmp").exists());
        fs::write(d.path().join("001.png"), b"x").unwrap();
        fs::write(d.path().join("normal.npy"), b"half").unwrap();
        fs::create_dir(d.path().join("ground-truth")).unwrap();
        fs::write(d.path().join("ground-truth/normal.npy"), b"half").unwrap();
        let n = prune(d.path(), &["001.png".to_owned()]).unwrap();
        assert_eq!(n, 2);
        assert!(d.path().join("001.png").exists());
        assert!(d.path().join("meta.json").exists());
        assert!(!d.path().join("normal.npy").exists());
        assert!(!d.path().join("ground-truth").exists());
        sync_tree(d.path()).unwrap();
    }
}
