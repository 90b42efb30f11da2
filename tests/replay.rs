//! End-to-end tests of `platoon replay`: a recorded replay gives back the
//! same payloads per channel, and a selective replay without overrides
//! reproduces the recording bit for bit.

mod common;

use std::process::{Command, Stdio};

use common::{free_endpoint, json, platoon, state_payloads, stderr, with_sets};

const SETS: [&str; 4] = ["duration=20", "warmup=5", "vehicles=10", "strategy=VTG2-CS"];

fn s(path: &std::path::Path) -> &str {
    path.to_str().unwrap()
}

/// `dir/original.mcap`: the inline run of [`SETS`].
fn recorded(dir: &std::path::Path) -> std::path::PathBuf {
    let original = dir.join("original.mcap");
    json(&platoon(&with_sets(
        "run",
        &SETS,
        &["--record", s(&original)],
    )));
    original
}

/// The offset of the last byte of the first chunk record: compressed data,
/// so changing it breaks the chunk's decompression or its CRC.
fn inside_first_chunk(bytes: &[u8]) -> usize {
    let mut at = 8; // the magic
    loop {
        let opcode = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        if opcode == 0x06 {
            return at + 9 + len - 1;
        }
        at += 9 + len;
    }
}

#[test]
fn recording_a_replay_gives_back_the_same_payloads() {
    let dir = tempfile::tempdir().unwrap();
    let original = recorded(dir.path());
    let endpoint = free_endpoint();
    let copy = dir.path().join("copy.mcap");
    let recorder = Command::new(env!("CARGO_BIN_EXE_platoon"))
        .args([
            "node",
            "recorder",
            "--run",
            "replayed",
            "--out",
            s(&copy),
            "--listen",
            &endpoint,
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let output = platoon(&[
        "replay",
        s(&original),
        "--rate",
        "0",
        "--run",
        "replayed",
        "--wait",
        "20",
        "--connect",
        &endpoint,
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(stderr(&output).contains(&format!(
        "replayed {} messages as run replayed",
        10 * 201 + 200 + 2
    )));
    let recorded = recorder.wait_with_output().unwrap();
    assert!(recorded.status.success(), "{}", stderr(&recorded));
    assert!(state_payloads(&copy) == state_payloads(&original));
    let summary = json(&platoon(&["analyze", s(&original), "--json"]));
    let replayed = json(&platoon(&["analyze", s(&copy), "--json"]));
    assert_eq!(summary["fuel_g_per_km"], replayed["fuel_g_per_km"]);
}

#[test]
fn selective_replay_without_overrides_reproduces_the_recording() {
    let dir = tempfile::tempdir().unwrap();
    let original = dir.path().join("original.mcap");
    let summary = json(&platoon(&with_sets(
        "run",
        &SETS,
        &["--record", s(&original)],
    )));
    let live = dir.path().join("live.mcap");
    let output = platoon(&[
        "replay",
        s(&original),
        "--live",
        "6-9",
        "--record",
        s(&live),
        "--json",
    ]);
    let report = json(&output);
    assert!(stderr(&output).contains("do not react to the live ones"));
    assert_eq!(report["live"], serde_json::json!([6, 7, 8, 9]));
    assert_eq!(report["summary"]["fuel_g_per_km"], summary["fuel_g_per_km"]);
    assert_eq!(report["summary"]["min_gap"], summary["min_gap"]);
    // Every vehicle's states, live or played back, are the recorded bytes.
    assert!(state_payloads(&live) == state_payloads(&original));
    // Another strategy for the platoon: its vehicles drive differently.
    let other = json(&platoon(&[
        "replay",
        s(&original),
        "--live",
        "6-9",
        "--set",
        "strategy=BS-CS",
        "--json",
    ]));
    assert_ne!(
        other["live_figures"]["mean_speed"],
        report["live_figures"]["mean_speed"]
    );
    assert_eq!(other["summary"]["strategy"], "BS-CS");
    // The traffic itself cannot change.
    let output = platoon(&[
        "replay",
        s(&original),
        "--live",
        "6",
        "--set",
        "vehicles=12",
    ]);
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output)
            .contains("`vehicles` cannot change in a selective replay (recorded 10, asked 12)"),
        "{}",
        stderr(&output)
    );
    let output = platoon(&["replay", s(&original), "--live", "60"]);
    assert_eq!(output.status.code(), Some(2));
    assert!(stderr(&output).contains("--live 60: the recording's vehicle ids are below 10"));
}

#[test]
fn a_cut_recording_is_replayed_up_to_the_cut_and_a_damaged_one_is_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let original = recorded(dir.path());
    let bytes = std::fs::read(&original).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let output = platoon(&["replay", s(&cut), "--rate", "0", "--wait", "0"]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("truncated after"),
        "{}",
        stderr(&output)
    );
    // A byte of a compressed chunk changed.
    let mut damaged = bytes.clone();
    damaged[inside_first_chunk(&bytes)] ^= 0xff;
    let bad = dir.path().join("damaged.mcap");
    std::fs::write(&bad, damaged).unwrap();
    let output = platoon(&["replay", s(&bad), "--rate", "0", "--wait", "0"]);
    assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
    let info = platoon(&["info", s(&bad)]);
    assert_eq!(info.status.code(), Some(2), "{}", stderr(&info));
}
