//! Files given to `info`, `analyze` and `export`.
#![no_main]

#[path = "../checks.rs"]
mod checks;

use std::sync::OnceLock;

static SCRATCH: OnceLock<tempfile::TempDir> = OnceLock::new();

libfuzzer_sys::fuzz_target!(|bytes: &[u8]| {
    let dir = SCRATCH.get_or_init(|| tempfile::tempdir().expect("a scratch folder"));
    checks::check_recording(bytes, dir.path());
});
