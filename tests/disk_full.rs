//! A full disk stops a recorded run at once, names the file, the cause and
//! the step, and leaves a recording readable up to the last complete step.
//! The disk is a 2 MiB tmpfs (mounting needs root, as in CI; elsewhere the
//! test says why it skips).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{platoon, stderr, with_sets};

/// Unmounts the tmpfs when the test ends, also when it fails.
struct Mounted(PathBuf);

impl Drop for Mounted {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

fn small_disk(at: &Path) -> Result<Mounted, String> {
    std::fs::create_dir_all(at).map_err(|e| e.to_string())?;
    let output = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=2m", "tmpfs"])
        .arg(at)
        .output()
        .map_err(|e| format!("cannot run mount: {e}"))?;
    if !output.status.success() {
        return Err(String::from_utf8_lossy(&output.stderr).trim().to_string());
    }
    Ok(Mounted(at.to_path_buf()))
}

/// The step a "failed at step K" message names.
fn failed_step(text: &str) -> u64 {
    let after = text.split("failed at step ").nth(1).expect("the step");
    let digits: String = after.chars().take_while(char::is_ascii_digit).collect();
    digits.parse().unwrap()
}

#[test]
fn a_full_disk_stops_the_run_at_once_and_leaves_a_readable_recording() {
    let dir = tempfile::tempdir().unwrap();
    let mount = dir.path().join("small");
    let _mounted = match small_disk(&mount) {
        Ok(mounted) => mounted,
        Err(why) => {
            eprintln!("skipped: no 2 MiB tmpfs to fill (mounting needs root): {why}");
            return;
        }
    };
    // Ten simulated hours of the README's ring fill 2 MiB within minutes.
    let steps = 360_000;
    for command in ["run", "launch"] {
        let path = mount.join(format!("{command}.mcap"));
        let path_text = path.to_str().unwrap();
        let output = platoon(&with_sets(
            command,
            &["duration=36000"],
            &["--record", path_text],
        ));
        let text = stderr(&output);
        assert_eq!(output.status.code(), Some(1), "{command}: {text}");
        assert!(
            text.contains("No space left on device"),
            "{command}: {text}"
        );
        assert!(
            text.contains(&format!("writing {path_text} failed at step ")),
            "{text}"
        );
        // It stopped at once: the failed step is far from the end.
        let failed = failed_step(&text);
        assert!(
            failed > 100 && failed < steps / 10,
            "{command}: step {failed}"
        );
        // The file reads up to its last complete step, with a warning.
        let info = platoon(&["info", path_text]);
        assert!(info.status.success(), "{}", stderr(&info));
        let analysis = platoon(&["analyze", path_text, "--json"]);
        assert!(analysis.status.success(), "{}", stderr(&analysis));
        let json = common::json(&analysis);
        let complete = json["complete_steps"].as_u64().unwrap();
        assert!(
            complete > 100 && complete <= failed + 1,
            "{complete} of {failed}"
        );
        assert!(json["warning"].as_str().is_some(), "{json}");
        std::fs::remove_file(&path).unwrap();
    }
}
