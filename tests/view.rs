//! The browser view, in a real browser: Debian's chromium, driven headless
//! by playwright-core (tests/browser/drive.mjs; `.ci/run` installs both).
//! A live run, a run watched on the bus and a recording: the page loads,
//! knows the vehicles, its step counter moves, seeking goes where asked, and
//! a screenshot shows the ring. A browser that closes mid-run changes
//! nothing in the run's results; a taken port is bad input.

mod common;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command};
use std::sync::mpsc;
use std::time::Duration;

use common::{assert_bad_input, free_endpoint, platoon, spawn_platoon, state_payloads, stderr};

/// Vehicles of launch/ring.toml: 55 veh/km on 1 km.
const VEHICLES: u64 = 55;

/// The lines a process writes on stderr, as they come; the reader thread
/// ends with the process.
fn stderr_lines(child: &mut Child) -> mpsc::Receiver<String> {
    let (lines, received) = mpsc::channel();
    let stderr = child.stderr.take().expect("piped stderr");
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if lines.send(line).is_err() {
                break;
            }
        }
    });
    received
}

/// Waits for a stderr line containing `text`, returning it (and every line
/// before it, for messages).
fn wait_for(lines: &mpsc::Receiver<String>, text: &str, patience: Duration) -> String {
    let mut seen = Vec::new();
    let deadline = std::time::Instant::now() + patience;
    loop {
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        match lines.recv_timeout(left) {
            Ok(line) if line.contains(text) => return line,
            Ok(line) => seen.push(line),
            Err(_) => panic!(
                "no line with {text:?} within {patience:?}; saw:\n{}",
                seen.join("\n")
            ),
        }
    }
}

/// The page's URL from the `view: http://...` line.
fn url(lines: &mpsc::Receiver<String>) -> String {
    let line = wait_for(lines, "view: http://", Duration::from_secs(60));
    line.trim_start_matches("view: ").trim().to_string()
}

/// Runs tests/browser/drive.mjs and parses what it printed.
fn drive(args: &[&str]) -> serde_json::Value {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let output = Command::new("node")
        .arg(root.join("tests/browser/drive.mjs"))
        .args(args)
        .output()
        .expect(
            "node runs (the browser tests need Node.js, `npm ci --prefix tests/browser` and \
             Debian's chromium: .ci/run installs them)",
        );
    assert!(
        output.status.success(),
        "the browser driver failed (npm ci --prefix tests/browser; apt install chromium):\n{}",
        stderr(&output)
    );
    let text = String::from_utf8_lossy(&output.stdout);
    serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}"))
}

/// Ends a lingering view with SIGINT: a clean end, exit 0.
fn interrupt(child: Child) -> std::process::Output {
    // SAFETY: kill(2) with a valid pid and signal.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
    let output = child.wait_with_output().unwrap();
    assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
    output
}

/// What a screenshot of the ring canvas shows along the road's centre line.
#[derive(Debug, Default)]
struct RingPixels {
    road: usize,
    vehicles: usize,
    /// Separate vehicles (runs of vehicle pixels along the circle).
    runs: usize,
    grey: usize,
    blue: usize,
    amber: usize,
    samples: usize,
    corner_white: bool,
}

/// Reads the screenshot's pixels on the circle where the page draws the
/// road (canvas 520 x 520, radius 220 about the centre): the road's light
/// grey between the vehicles, the vehicles in their role's hue (HV grey,
/// LV1 amber, PV blue).
fn ring_pixels(path: &Path) -> RingPixels {
    let decoder = png::Decoder::new(std::fs::File::open(path).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buffer = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buffer).unwrap();
    assert_eq!(
        (info.width, info.height),
        (520, 520),
        "the ring canvas, at scale 1"
    );
    let channels = info.color_type.samples();
    let pixel = |x: usize, y: usize| {
        let at = (y * info.width as usize + x) * channels;
        [
            buffer[at] as i32,
            buffer[at + 1] as i32,
            buffer[at + 2] as i32,
        ]
    };
    let mut seen = RingPixels {
        corner_white: pixel(4, 4) == [255, 255, 255],
        ..RingPixels::default()
    };
    let mut previous_vehicle = false;
    let samples = 2880;
    for k in 0..samples {
        let angle = 2.0 * std::f64::consts::PI * k as f64 / samples as f64;
        let x = (260.0 + 220.0 * angle.cos()).round() as usize;
        let y = (260.0 + 220.0 * angle.sin()).round() as usize;
        let [r, g, b] = pixel(x, y);
        let near = |c: [i32; 3]| (r - c[0]).abs() + (g - c[1]).abs() + (b - c[2]).abs() < 12;
        seen.samples += 1;
        let vehicle = if near([229, 231, 235]) {
            seen.road += 1;
            false
        } else if near([255, 255, 255]) {
            false
        } else {
            seen.vehicles += 1;
            let spread = r.max(g).max(b) - r.min(g).min(b);
            if spread < 12 {
                seen.grey += 1;
            } else if b > r && b > g {
                seen.blue += 1;
            } else if r > b && g > b && r >= g {
                seen.amber += 1;
            }
            true
        };
        if vehicle && !previous_vehicle {
            seen.runs += 1;
        }
        previous_vehicle = vehicle;
    }
    seen
}

/// The ring's screenshot: road and vehicles, HVs and platoon followers
/// (p = 0.6 of 55 vehicles: 22 HVs and 33 CAVs) each visible apart.
fn assert_ring_drawn(path: &Path) {
    let seen = ring_pixels(path);
    assert!(seen.corner_white, "{seen:?}");
    assert!(
        seen.road > seen.samples / 10,
        "road visible between vehicles: {seen:?}"
    );
    assert!(
        seen.vehicles > seen.samples / 10,
        "vehicles on the road: {seen:?}"
    );
    assert!(
        seen.runs as u64 >= VEHICLES / 2,
        "vehicles drawn apart: {seen:?}"
    );
    assert!(
        seen.grey > 0 && seen.blue > 0 && seen.amber > 0,
        "HV, PV and LV1 hues: {seen:?}"
    );
}

#[test]
fn a_live_run_in_the_browser_and_a_browser_closing_mid_run_change_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let viewed_recording = dir.path().join("viewed.mcap");
    let plain_recording = dir.path().join("plain.mcap");
    let viewed = viewed_recording.to_str().unwrap();
    let mut launch = spawn_platoon(&[
        "launch",
        "launch/ring.toml",
        "--json",
        "--run",
        "viewed",
        "--record",
        viewed,
        "--view",
        "--view-wait",
    ]);
    let lines = stderr_lines(&mut launch);
    let url = url(&lines);
    wait_for(&lines, "waiting for a page", Duration::from_secs(30));
    let screenshot = dir.path().join("live.png");
    let seen = drive(&["live", &url, screenshot.to_str().unwrap()]);
    // The browser is closed now, mid-run (a run of 36 000 steps).
    let (first, second) = (&seen["first"], &seen["second"]);
    assert_eq!(first["vehicles"], VEHICLES, "{seen}");
    assert_eq!(first["drawn"], VEHICLES, "{seen}");
    assert_eq!(first["rows"], VEHICLES, "the roster: {seen}");
    assert_eq!(first["state"], "running", "{seen}");
    let steps = |read: &serde_json::Value| read["step"].as_u64().unwrap();
    assert!(
        steps(second) > steps(first),
        "the step counter advances: {seen}"
    );
    assert!(
        steps(second) < 36_000,
        "still mid-run when the browser closed: {seen}"
    );
    assert_eq!(seen["errors"], serde_json::json!([]), "{seen}");
    assert_ring_drawn(&screenshot);
    wait_for(&lines, "the run is over", Duration::from_secs(300));
    let output = interrupt(launch);
    let with_view: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();

    let plain = platoon(&[
        "launch",
        "launch/ring.toml",
        "--json",
        "--run",
        "plain",
        "--record",
        plain_recording.to_str().unwrap(),
    ]);
    assert_eq!(with_view, common::json(&plain));
    assert_eq!(
        state_payloads(&viewed_recording),
        state_payloads(&plain_recording),
        "the recorded states, byte for byte"
    );
}

#[test]
fn a_run_elsewhere_is_watched_on_the_bus() {
    let endpoint = free_endpoint();
    let launch = spawn_platoon(&[
        "launch",
        "launch/ring.toml",
        "--json",
        "--run",
        "watched",
        "--no-record",
        "--listen",
        &endpoint,
        "--observers",
        "1",
    ]);
    // The view joins once its page is open; the launcher waits for it.
    let mut view = spawn_platoon(&["view", "--connect", &endpoint, "--run", "watched", "--wait"]);
    let lines = stderr_lines(&mut view);
    let url = url(&lines);
    let dir = tempfile::tempdir().unwrap();
    let screenshot = dir.path().join("bus.png");
    let seen = drive(&["live", &url, screenshot.to_str().unwrap()]);
    assert_eq!(seen["first"]["vehicles"], VEHICLES, "{seen}");
    let steps = |read: &serde_json::Value| read["step"].as_u64().unwrap();
    assert!(steps(&seen["second"]) > steps(&seen["first"]), "{seen}");
    assert_eq!(seen["errors"], serde_json::json!([]), "{seen}");
    assert_ring_drawn(&screenshot);
    wait_for(&lines, "run watched is complete", Duration::from_secs(300));
    interrupt(view);
    let launched = launch.wait_with_output().unwrap();
    let summary = common::json(&launched);
    assert_eq!(summary["steps"], 36_000);
}

#[test]
fn a_recording_plays_and_seeks_in_the_browser() {
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("short.mcap");
    let recording = recording.to_str().unwrap();
    let made = platoon(&[
        "launch",
        "launch/ring.toml",
        "--set",
        "duration=300",
        "--set",
        "warmup=100",
        "--record",
        recording,
    ]);
    assert!(made.status.success(), "{}", stderr(&made));
    let mut view = spawn_platoon(&["view", recording]);
    let lines = stderr_lines(&mut view);
    let url = url(&lines);
    let screenshot = dir.path().join("recording.png");
    let seen = drive(&[
        "recording",
        &url,
        screenshot.to_str().unwrap(),
        "123.4",
        "300",
    ]);
    assert_eq!(seen["first"]["vehicles"], VEHICLES, "{seen}");
    assert_eq!(
        seen["first"]["step"], 0,
        "a recording opens paused at its start: {seen}"
    );
    assert_eq!(seen["first"]["state"], "paused", "{seen}");
    // Seeking to 123.4 s shows step 1234 (dt = 0.1 s).
    assert_eq!(seen["sought"]["step"], 1234, "{seen}");
    assert_eq!(seen["sought"]["shown"], "1234 / 3000", "{seen}");
    // A second at 10x: about 10 s further (100 steps), less the page's lag.
    let played = seen["played"]["step"].as_u64().unwrap();
    assert!((1234 + 50..=1234 + 130).contains(&played), "{seen}");
    // At the last step the page shows the run's own summary figures.
    assert_eq!(seen["ended"]["step"], 3000, "{seen}");
    let analyzed = common::json(&platoon(&["analyze", recording, "--json"]));
    let mean_speed = analyzed["mean_speed"].as_f64().unwrap();
    let expected = format!("{mean_speed:.2} m/s ({:.1} km/h)", mean_speed * 3.6);
    assert_eq!(seen["ended"]["figures"], expected, "{seen}");
    assert_eq!(seen["errors"], serde_json::json!([]), "{seen}");
    assert_ring_drawn(&screenshot);
    interrupt(view);
}

#[test]
fn a_taken_port_and_bad_arguments_are_bad_input() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let address = taken.local_addr().unwrap().to_string();
    let launch = platoon(&["launch", "launch/ring.toml", "--view", &address]);
    assert_bad_input(
        &launch,
        &format!("--view {address}: cannot serve the view on {address}"),
    );
    assert!(stderr(&launch).contains("in use"), "{}", stderr(&launch));

    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("r.mcap");
    let recording = recording.to_str().unwrap();
    let made = platoon(&[
        "run",
        "launch/ring.toml",
        "--set",
        "duration=10",
        "--set",
        "warmup=0",
        "--record",
        recording,
    ]);
    assert!(made.status.success(), "{}", stderr(&made));
    assert_bad_input(&platoon(&["view", recording, &address]), "in use");
    assert_bad_input(&platoon(&["view"]), "needs a recording");
    assert_bad_input(
        &platoon(&["view", recording, "nowhere"]),
        "view address `nowhere` is invalid",
    );
    assert_bad_input(&platoon(&["view", "missing.mcap"]), "missing.mcap");
    assert_bad_input(
        &platoon(&["view", recording, "--run", "x"]),
        "a recording or --run, not both",
    );
    assert_bad_input(
        &platoon(&["view", "--run", "x", "--name", "a/b"]),
        "--name `a/b` is invalid",
    );
    let bytes = std::fs::read(recording).unwrap();
    let damaged = dir.path().join("cut-in-header.mcap");
    std::fs::write(&damaged, &bytes[..40]).unwrap();
    assert_bad_input(
        &platoon(&["view", damaged.to_str().unwrap()]),
        "cut-in-header.mcap",
    );
    // Cut in the middle: shown up to its last complete step, with a warning.
    let truncated = dir.path().join("cut.mcap");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let mut view = spawn_platoon(&["view", truncated.to_str().unwrap()]);
    let lines = stderr_lines(&mut view);
    let warning = wait_for(&lines, "warning:", Duration::from_secs(30));
    assert!(
        warning.contains("truncated") && warning.contains("complete steps"),
        "{warning}"
    );
    url(&lines);
    interrupt(view);
}
