//! The fuzzers' corpora and every crash reproducer they found, replayed as
//! ordinary tests: each input must meet the checks the fuzz targets apply
//! (`fuzz/checks.rs`).

#[path = "../fuzz/checks.rs"]
mod checks;

use std::path::{Path, PathBuf};

/// The files of `fuzz/corpus/<target>` and `fuzz/regressions/<target>`.
fn inputs(target: &str) -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let mut files = Vec::new();
    for folder in ["corpus", "regressions"] {
        let Ok(entries) = std::fs::read_dir(root.join(folder).join(target)) else {
            continue;
        };
        files.extend(entries.map(|e| e.unwrap().path()));
    }
    files.sort();
    assert!(!files.is_empty(), "no inputs for {target}");
    files
}

#[test]
fn launch_file_inputs() {
    for file in inputs("launch_file") {
        checks::check_launch_file(&std::fs::read(&file).unwrap());
    }
}

#[test]
fn bus_message_inputs() {
    for file in inputs("bus_message") {
        checks::check_bus_message(&std::fs::read(&file).unwrap());
    }
}

#[test]
fn recording_inputs() {
    let dir = tempfile::tempdir().unwrap();
    for file in inputs("recording") {
        checks::check_recording(&std::fs::read(&file).unwrap(), dir.path());
    }
}
