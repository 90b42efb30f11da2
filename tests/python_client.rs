//! The Python client's own tests (clients/python/tests), against this
//! build's `platoon`: a Python controller conforms byte for byte, and the
//! Gymnasium environment passes Gymnasium's checker. `.ci/run` installs the
//! client (tests/requirements.txt).

use std::process::Command;

#[test]
fn the_python_client_passes_its_tests() {
    let output = Command::new("python3")
        .args([
            "-m",
            "unittest",
            "discover",
            "-s",
            "clients/python/tests",
            "-v",
        ])
        .env("PLATOON", env!("CARGO_BIN_EXE_platoon"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("python3 runs");
    let text = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{text}");
    assert!(
        text.contains("Ran 16 tests") && text.ends_with("OK\n"),
        "{text}"
    );
}
