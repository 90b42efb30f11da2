//! SIGINT, SIGTERM and SIGHUP stop every long-running command cleanly: the
//! recording closed with its summary, children reaped, exit code 128 + n;
//! and no process the launcher started outlives it, whatever kills it.

mod common;

use std::path::Path;
use std::process::{Child, Command, Output};
use std::time::{Duration, Instant};

use common::{free_endpoint, platoon, stderr};

const SIGNALS: [(&str, i32); 3] = [("INT", 2), ("TERM", 15), ("HUP", 1)];

fn path_str(path: &Path) -> &str {
    path.to_str().expect("a UTF-8 path")
}

fn signal(child: &Child, name: &str) {
    let status = Command::new("kill")
        .args([&format!("-{name}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
}

/// A launch of run `run` that would take hours (4 vehicles as processes,
/// 20 otherwise).
fn long_launch(hosting: &str, run: &str, recording: &[&str]) -> Child {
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
    common::spawn_platoon(&args)
}

/// Waits for the child, at most `limit`.
fn wait(mut child: Child, limit: Duration) -> Output {
    let started = Instant::now();
    while child.try_wait().unwrap().is_none() {
        assert!(started.elapsed() < limit, "still running after {limit:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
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
            std::thread::sleep(Duration::from_millis(2500));
            signal(&child, name);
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
        std::thread::sleep(Duration::from_millis(2500));
        assert!(processes_of(&run).len() > 1, "the children run");
        signal(&child, "KILL");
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
    let launch = common::spawn_platoon(&[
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
    let recorder = common::spawn_platoon(&[
        "node",
        "recorder",
        "--run",
        "signal-recorder",
        "--connect",
        &endpoint,
        "--out",
        path_str(&recording),
    ]);
    std::thread::sleep(Duration::from_millis(2500));
    signal(&recorder, "TERM");
    let output = wait(recorder, Duration::from_secs(10));
    assert_eq!(output.status.code(), Some(143), "{}", stderr(&output));
    assert_closed(&recording);
    signal(&launch, "TERM");
    let output = wait(launch, Duration::from_secs(20));
    assert_eq!(output.status.code(), Some(143), "{}", stderr(&output));
}

#[test]
fn an_inline_run_and_a_sweep_stop_cleanly_and_a_sweep_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("inline.mcap");
    let child = common::spawn_platoon(&[
        "run",
        "launch/ring.toml",
        "--record",
        path_str(&recording),
        "--set",
        "duration=3600000",
    ]);
    std::thread::sleep(Duration::from_millis(1500));
    signal(&child, "TERM");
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
    let child = common::spawn_platoon(&args.iter().map(String::as_str).collect::<Vec<_>>());
    std::thread::sleep(Duration::from_millis(1000));
    signal(&child, "TERM");
    let output = wait(child, Duration::from_secs(30));
    assert_eq!(output.status.code(), Some(143), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("interrupted by SIGTERM after"),
        "{}",
        stderr(&output)
    );
    let rows = |path: &Path| std::fs::read_to_string(path).unwrap().lines().count() - 1;
    let results = out.join("results.csv");
    let done = rows(&results);
    assert!(done < 60, "{done} rows: the sweep was not stopped early");
    let args = sweep(&[]);
    let output = platoon(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(rows(&results), 60);
}
