//! End-to-end tests of `platoon info` and `platoon analyze`: a recording is
//! all a user needs, and a bad one is a clear error.

mod common;

use std::path::Path;

use common::{json, platoon, stderr, with_sets};

fn path_str(path: &Path) -> &str {
    path.to_str().expect("a UTF-8 path")
}

const SETS: [&str; 4] = ["duration=60", "warmup=20", "strategy=VTG2-CS", "density=40"];

#[test]
fn analyze_equals_the_run_to_the_last_digit_inline_and_launched() {
    let dir = tempfile::tempdir().unwrap();
    for command in ["run", "launch"] {
        let recording = dir.path().join(format!("{command}.mcap"));
        let summary = json(&platoon(&with_sets(
            command,
            &SETS,
            &["--record", path_str(&recording)],
        )));
        let analysis = json(&platoon(&["analyze", path_str(&recording), "--json"]));
        for (key, value) in summary.as_object().unwrap() {
            assert_eq!(&analysis[key], value, "{command}: {key}");
        }
        assert_eq!(analysis["complete_steps"], 601);
        // Per role: HV 16 vehicles, one LV1, CS followers.
        assert!(analysis["per_role"]["HV"]["mean_speed"].as_f64().unwrap() > 0.0);
        assert!(analysis["per_role"].get("LV1").is_some());
        assert!(analysis["per_role"].get("PV").is_some());
    }
    // The same recording with another warmup equals the run with that warmup.
    let recording = dir.path().join("run.mcap");
    let rerun = json(&platoon(&with_sets(
        "run",
        &[SETS[0], "warmup=50", SETS[2], SETS[3]],
        &[],
    )));
    let analysis = json(&platoon(&[
        "analyze",
        path_str(&recording),
        "--json",
        "--warmup",
        "50",
    ]));
    assert_eq!(analysis["fuel_g_per_km"], rerun["fuel_g_per_km"]);
    let per_vehicle = json(&platoon(&[
        "analyze",
        path_str(&recording),
        "--json",
        "--per-vehicle",
    ]));
    assert_eq!(per_vehicle["per_vehicle"].as_array().unwrap().len(), 40);
}

#[test]
fn info_shows_channels_counts_and_the_scenario() {
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("r.mcap");
    json(&platoon(&with_sets(
        "run",
        &SETS,
        &["--record", path_str(&recording), "--run", "info-test"],
    )));
    let output = platoon(&["info", path_str(&recording)]);
    assert!(output.status.success(), "{}", stderr(&output));
    let text = String::from_utf8_lossy(&output.stdout);
    // 40 vehicles x 601 states + 600 ticks + start and stop.
    for line in [
        "run          info-test",
        "strategy     VTG2-CS  (topology paper)",
        "messages     24642 from t = 0 s to 60 s",
        "channels     42",
        "platoon/info-test/vehicle/0/state",
    ] {
        assert!(text.contains(line), "{line:?} not in\n{text}");
    }
}

#[test]
fn bad_recordings_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let not_mcap = dir.path().join("notes.mcap");
    std::fs::write(&not_mcap, "this is not a recording\n").unwrap();
    let output = platoon(&["analyze", path_str(&not_mcap)]);
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("not an MCAP file"),
        "{}",
        stderr(&output)
    );

    let missing = dir.path().join("missing.mcap");
    let output = platoon(&["info", path_str(&missing)]);
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("missing.mcap"),
        "{}",
        stderr(&output)
    );

    // An MCAP file of another tool: no scenario inside.
    let foreign = dir.path().join("foreign.mcap");
    {
        let mut writer = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(&foreign).unwrap(),
        ))
        .unwrap();
        let channel = writer
            .add_channel(0, "/imu", "json", &Default::default())
            .unwrap();
        writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: channel,
                    sequence: 0,
                    log_time: 0,
                    publish_time: 0,
                },
                b"{}",
            )
            .unwrap();
        writer.finish().unwrap();
    }
    let output = platoon(&["analyze", path_str(&foreign)]);
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("no `platoon` metadata"),
        "{}",
        stderr(&output)
    );
}

#[test]
fn a_truncated_recording_is_analysed_up_to_its_last_complete_step() {
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("full.mcap");
    json(&platoon(&with_sets(
        "run",
        &["duration=600", "warmup=10"],
        &["--record", path_str(&recording)],
    )));
    let bytes = std::fs::read(&recording).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let output = platoon(&["analyze", path_str(&cut), "--json"]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("truncated after"),
        "{}",
        stderr(&output)
    );
    let analysis: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let steps = analysis["complete_steps"].as_u64().unwrap();
    assert!(steps > 100 && steps < 6001, "{steps}");
}
