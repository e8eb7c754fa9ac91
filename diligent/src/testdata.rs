//! Where the real test data lives, for every crate's tests and benches: one place instead of
//! a path helper per test file.
//!
//! The data folder holds `diligent-ball/` (the DiLiGenT ball, 16-bit) and `diligent-crop/`
//! (the ten DiLiGenT objects as the benchmark's 8-bit crops). It is `$RIG_DATA_DIR` when
//! that is set, else `../shared/data` beside the checkout. A test that needs an object calls
//! [`find`] (or the [`require_data!`](crate::require_data) macro) and, when the object is
//! absent, is skipped with a line on stderr naming the test, so a clone with no data passes;
//! with `RIG_REQUIRE_DATA=1` (as `.ci/run` sets) absence fails the test instead.

use std::path::{Path, PathBuf};

/// Environment variable naming the data folder.
pub const DATA_DIR_VAR: &str = "RIG_DATA_DIR";
/// Environment variable that turns missing data into a failure (any value but `0` or empty).
pub const REQUIRE_VAR: &str = "RIG_REQUIRE_DATA";

/// The data folder: `$RIG_DATA_DIR`, else `../shared/data` beside the checkout.
pub fn data_dir() -> PathBuf {
    match std::env::var_os(DATA_DIR_VAR) {
        Some(d) if !d.is_empty() => PathBuf::from(d),
        _ => PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data")),
    }
}

/// Whether missing data must fail rather than skip.
pub fn required() -> bool {
    std::env::var(REQUIRE_VAR).is_ok_and(|v| !v.is_empty() && v != "0")
}

/// `data_dir()/name` when it exists. Otherwise prints `skipped <test>: ...` to stderr and
/// returns `None`, or panics when [`required`].
pub fn find(name: &str) -> Option<PathBuf> {
    let test = std::thread::current()
        .name()
        .unwrap_or("<unnamed test>")
        .to_string();
    match locate(&data_dir(), name, &test) {
        Ok(p) => Some(p),
        Err(msg) if required() => {
            panic!("{msg}; {REQUIRE_VAR} is set, so missing data is a failure")
        }
        Err(msg) => {
            // Straight to the process's stderr, past the test harness's capture, so that
            // `cargo test` lists what it skipped.
            use std::io::Write as _;
            let _ = writeln!(std::io::stderr(), "skipped {msg}");
            None
        }
    }
}

/// `dir/name` if it exists, else the message that names `test` and what it needs.
fn locate(dir: &Path, name: &str, test: &str) -> Result<PathBuf, String> {
    let p = dir.join(name);
    if p.exists() {
        Ok(p)
    } else {
        Err(format!(
            "{test}: needs {} (set {DATA_DIR_VAR} to a folder holding diligent-ball/ and \
             diligent-crop/; see the README's \"Test data\")",
            p.display()
        ))
    }
}

/// `let dir = require_data!("diligent-ball");`: the object's folder, or return from the test
/// (skipped) when it is absent; see [`find`].
#[macro_export]
macro_rules! require_data {
    ($name:expr) => {
        match $crate::testdata::find($name) {
            Some(p) => p,
            None => return,
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locates_what_exists_and_names_what_is_missing() {
        let here = Path::new(env!("CARGO_MANIFEST_DIR"));
        assert_eq!(locate(here, "src", "t").unwrap(), here.join("src"));
        let e = locate(here, "diligent-nothing", "my_test").unwrap_err();
        assert!(
            e.starts_with("my_test: needs ") && e.contains(DATA_DIR_VAR),
            "{e}"
        );
    }

    #[test]
    fn the_default_folder_is_beside_the_checkout() {
        if std::env::var_os(DATA_DIR_VAR).is_none() {
            assert!(data_dir().ends_with("shared/data"), "{:?}", data_dir());
        }
    }
}
