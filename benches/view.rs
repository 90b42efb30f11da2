//! The view never sets the pace: the launcher's steps per second with a
//! real browser watching the whole run (headless chromium, as in
//! tests/view.rs, drawing every frame it is sent) against the same run
//! without a view, measured in the same session, alternating, median of
//! five each; and the view's sampler alone (`--view`, no page). Also the
//! frames per second the page received (at most about 30, whatever the
//! step rate).
//!
//! `cargo bench --bench view` (needs node, `npm ci --prefix tests/browser`
//! and Debian's chromium, as the tests do).

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

/// 55 vehicles, four simulated hours: 144 000 steps, several seconds of
/// lockstep with the recorder on.
const SETS: [&str; 2] = ["--set", "duration=14400"];

/// How a run is watched.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Watch {
    None,
    /// `--view`, no page open.
    Sampler,
    /// `--view --view-wait` and chromium on the page for the whole run.
    Browser,
}

struct Measured {
    steps_per_second: f64,
    /// Frames the page received, per second of the run, for a browser.
    frames_per_second: Option<f64>,
}

/// The rate the launcher reports: `K steps (... s simulated) in X s: R steps/s, ...`.
fn reported_rate(line: &str) -> Option<f64> {
    let (_, rest) = line.split_once(" s: ")?;
    rest.split_whitespace().next()?.parse().ok()
}

fn launch(watch: Watch, recording: &Path) -> Measured {
    let mut args = vec!["launch", "launch/ring.toml", "--json"];
    args.extend(SETS);
    args.extend(["--record", recording.to_str().unwrap()]);
    match watch {
        Watch::None => {}
        Watch::Sampler => args.push("--view"),
        Watch::Browser => args.extend(["--view", "--view-wait"]),
    }
    let mut child = Command::new(env!("CARGO_BIN_EXE_platoon"))
        .args(&args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary starts");
    let lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let mut browser = None;
    let mut rate = None;
    for line in lines.map_while(Result::ok) {
        if let Some(url) = line.strip_prefix("view: http://") {
            if watch == Watch::Browser {
                let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/browser/watch.mjs");
                let page = Command::new("node")
                    .arg(script)
                    .arg(format!("http://{url}"))
                    .stdout(Stdio::piped())
                    .spawn()
                    .expect("node runs");
                browser = Some(page);
            }
        }
        if line.contains("steps/s") {
            rate = reported_rate(&line);
        }
        if line.contains("the run is over") {
            // The lingering page: a clean end.
            // SAFETY: kill(2) with a valid pid and signal.
            unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
        }
    }
    let status = child.wait().unwrap();
    assert!(status.success(), "the launch failed");
    let frames_per_second = browser.map(|page| {
        let output = page.wait_with_output().unwrap();
        assert!(output.status.success(), "the browser failed");
        let seen: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
        seen["frames"].as_f64().unwrap() / seen["seconds"].as_f64().unwrap()
    });
    Measured {
        steps_per_second: rate.expect("the launcher's rate line"),
        frames_per_second,
    }
}

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

fn main() {
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("bench.mcap");
    let watches = [Watch::None, Watch::Sampler, Watch::Browser];
    let mut rates = vec![Vec::new(); watches.len()];
    let mut frames = Vec::new();
    for round in 0..5 {
        for (i, &watch) in watches.iter().enumerate() {
            let measured = launch(watch, &recording);
            println!(
                "round {round} {watch:?}: {:.0} steps/s{}",
                measured.steps_per_second,
                measured
                    .frames_per_second
                    .map_or(String::new(), |f| format!(
                        ", the page received {f:.1} frames/s"
                    ))
            );
            rates[i].push(measured.steps_per_second);
            frames.extend(measured.frames_per_second);
        }
    }
    let baseline = median(rates[0].clone());
    println!("\n55 vehicles, 144 000 steps, tasks, recorder on; median of 5:");
    println!("| run | steps/s | ratio to no view |");
    println!("|---|---:|---:|");
    for (i, watch) in watches.iter().enumerate() {
        let rate = median(rates[i].clone());
        let name = match watch {
            Watch::None => "no view (baseline)",
            Watch::Sampler => "--view, no page open",
            Watch::Browser => "--view, chromium drawing every frame",
        };
        println!("| {name} | {rate:.0} | {:.2} |", rate / baseline);
    }
    println!("page frames/s: median {:.1}", median(frames));
}
