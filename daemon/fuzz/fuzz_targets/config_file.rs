//! `rigd.toml`: a configuration file's text gives a configuration or an error naming the
//! file, never a panic.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use rigd::config::Config;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("rigd.toml");
    if let Err(e) = Config::from_file_text(text, path) {
        assert!(e.to_string().contains("rigd.toml"), "{e}");
    }
});
