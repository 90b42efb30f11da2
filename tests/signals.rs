//! SIGINT, SIGTERM and SIGHUP stop every long-running command cleanly: the
//! recording closed with its summary, children reaped, exit code 128 + n;
//! and no process the launcher started outlives it, whatever kills it.

mod common;

use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use common::{free_endpoint, platoon, stderr, Watched, LOCKSTEP_STARTS};

const SIGNALS: [(&str, i32); 3] = [("INT", 2), ("TERM", 15), ("HUP", 1)];

fn path_str(path: &Path) -> &str {
    path.to_str().expect("a UTF-8 path")
}

fn signal(pid: u32, name: &str) {
    let status = Command::new("kill")
        .args([&format!("-{name}"), &pid.to_string()])
        .status()
        .unwrap();
    assert!(status.success());
}

/// A launch of run `run` that would take hours (4 vehicles as processes,
/// 20 otherwise), once its lockstep has started.
fn long_launch(hosting: &str, run: &str, recording: &[&str]) -> Watched {
    let vehicles = match hosting {
        "processes" => "vehicles=4",
        _ => "vehicles=20",
    };
    let mut args = vec![
        "launch",
        "launch/ring.toml",
        "--hosting",
        hosting,
        "--run",
        run,
    ];
    args.extend_from_slice(recording);
    args.extend(["--set", "duration=360000", "--set", vehicles]);
    let launch = Watched::spawn(&args);
    launch.wait_for(LOCKSTEP_STARTS, Duration::from_secs(60));
    launch
}

/// Waits for the command, at most `limit`.
fn wait(mut child: Watched, limit: Duration) -> Output {
    let started = Instant::now();
    while child.running() {
        assert!(started.elapsed() < limit, "still running after {limit:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait()
}

/// More than a recording's start (header, metadata, launch file): its
/// first chunk of steps is written (the writer hands over 256 KiB at a time).
const FIRST_CHUNK: u64 = 64 * 1024;

/// Waits until `path` holds more than `bytes`: a command that writes it is
/// under way.
fn wait_for_growth(path: &Path, bytes: u64) {
    common::wait_until(&format!("{} past {bytes} bytes", path.display()), || {
        std::fs::metadata(path).is_ok_and(|m| m.len() > bytes)
    });
}

/// Processes whose command line names run `run`, besides `except`.
fn processes_of(run: &str) -> Vec<u32> {
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|entry| {
            let pid: u32 = entry.file_name().to_str()?.parse().ok()?;
            let cmdline = std::fs::read(entry.path().join("cmdline")).ok()?;
            let args: Vec<&[u8]> = cmdline.split(|&b| b == 0).collect();
            let named = args
                .windows(2)
                .any(|w| w[0] == b"--run" && w[1] == run.as_bytes());
            named.then_some(pid)
        })
        .collect()
}

/// Asserts that no process of `run` is left within `limit`.
fn assert_gone(run: &str, limit: Duration) {
    let started = Instant::now();
    while !processes_of(run).is_empty() {
        assert!(
            started.elapsed() < limit,
            "processes of {run} still running after {limit:?}: {:?}",
            processes_of(run)
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// `info` reads the recording whole: a summary section, no warning.
fn assert_closed(recording: &Path) {
    let info = platoon(&["info", path_str(recording)]);
    assert!(info.status.success(), "{}", stderr(&info));
    let text = String::from_utf8_lossy(&info.stdout);
    assert!(!text.contains("no summary section"), "{text}");
    assert!(stderr(&info).is_empty(), "{}", stderr(&info));
}

#[test]
fn every_signal_stops_a_launch_cleanly_in_every_hosting() {
    let dir = tempfile::tempdir().unwrap();
    for hosting in ["tasks", "workers:2", "processes"] {
        for (name, number) in SIGNALS {
            let run = format!("signal-{}-{name}", hosting.replace(':', ""));
            let recording = dir.path().join(format!("{run}.mcap"));
            let child = long_launch(hosting, &run, &["--record", path_str(&recording)]);
            signal(child.id(), name);
            let output = wait(child, Duration::from_secs(20));
            let why = format!("interrupted by SIG{name}");
            assert_eq!(
                output.status.code(),
                Some(128 + number),
                "{}",
                stderr(&output)
            );
            assert!(stderr(&output).contains(&why), "{}", stderr(&output));
            assert!(!stderr(&output).contains("panicked"), "{}", stderr(&output));
            assert_closed(&recording);
            assert_gone(&run, Duration::from_secs(5));
        }
    }
}

#[test]
fn no_child_outlives_a_killed_launcher() {
    for hosting in ["workers:2", "processes"] {
        let run = format!("sigkill-{}", hosting.replace(':', ""));
        let child = long_launch(hosting, &run, &["--no-record"]);
        assert!(processes_of(&run).len() > 1, "the children run");
        signal(child.id(), "KILL");
        let output = wait(child, Duration::from_secs(5));
        assert_eq!(output.status.code(), None, "killed by a signal");
        assert_gone(&run, Duration::from_secs(10));
    }
}

#[test]
fn a_recorder_started_by_hand_closes_its_file_on_sigterm() {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint();
    let recording = dir.path().join("by-hand.mcap");
    let launch = Watched::spawn(&[
        "launch",
        "launch/ring.toml",
        "--run",
        "signal-recorder",
        "--listen",
        &endpoint,
        "--no-record",
        "--set",
        "duration=360000",
    ]);
    let recorder = Watched::spawn(&[
        "node",
        "recorder",
        "--run",
        "signal-recorder",
        "--connect",
        &endpoint,
        "--out",
        path_str(&recording),
    ]);
    // The recorder joined the run, and its steps reach the file.
    launch.wait_for(LOCKSTEP_STARTS, Duration::from_secs(60));
    wait_for_growth(&recording, FIRST_CHUNK);
    signal(recorder.id(), "TERM");
    let output = wait(recorder, Duration::from_secs(10));
    assert_eq!(output.status.code(), Some(143), "{}", stderr(&output));
    assert_closed(&recording);
    signal(launch.id(), "TERM");
    let output = wait(launch, Duration::from_secs(20));
    assert_eq!(output.status.code(), Some(143), "{}", stderr(&output));
}

#[test]
fn an_inline_run_and_a_sweep_stop_cleanly_and_a_sweep_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("inline.mcap");
    let child = Watched::spawn(&[
        "run",
        "launch/ring.toml",
        "--record",
        path_str(&recording),
        "--set",
        "duration=3600000",
    ]);
    wait_for_growth(&recording, FIRST_CHUNK);
    signal(child.id(), "TERM");
    let output = wait(child, Duration::from_secs(20));
    assert_eq!(output.status.code(), Some(143), "{}", stderr(&output));
    assert!(stderr(&output).contains("interrupted by SIGTERM at step"));
    assert_closed(&recording);

    // 60 one-hour rows on one thread take seconds: stop after one.
    let grid = dir.path().join("grid.toml");
    std::fs::write(
        &grid,
        "[scenario]\nduration = 3600\n[[grid]]\nseed = [1, 2, 3, 4, 5, 6]\n\
         density = [10, 20, 30, 40, 50, 60, 70, 80, 90, 100]\npenetration = [0.5]\n\
         platoon_intensity = [0.5]\n",
    )
    .unwrap();
    let out = dir.path().join("sweep");
    let sweep = |extra: &[&str]| {
        let mut args = vec![
            "sweep",
            path_str(&grid),
            "--out",
            path_str(&out),
            "--no-plot",
        ];
        args.extend_from_slice(extra);
        args.iter().map(|s| s.to_string()).collect::<Vec<_>>()
    };
    let args = sweep(&["--jobs", "1"]);
    let child = Watched::spawn(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let results = out.join("results.csv");
    let rows = |path: &Path| {
        std::fs::read_to_string(path)
            .unwrap()
            .lines()
            .count()
            .saturating_sub(1)
    };
    // The header, then a first row: the sweep is under way.
    common::wait_until("a first row", || results.exists() && rows(&results) >= 1);
    signal(child.id(), "TERM");
    let output = wait(child, Duration::from_secs(30));
    assert_eq!(output.status.code(), Some(143), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("interrupted by SIGTERM after"),
        "{}",
        stderr(&output)
    );
    let done = rows(&results);
    assert!(done < 60, "{done} rows: the sweep was not stopped early");
    let args = sweep(&[]);
    let output = platoon(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(rows(&results), 60);
}
