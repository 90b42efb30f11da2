//! `platoon analyze` of a one-hour, 100-vehicle recording (3.6 million state
//! messages): wall time and peak memory of the command, against the time to
//! write the recording (`platoon run --record`) measured in the same run.
//! Target: under 5 s, streaming (peak memory well under the decompressed size).
//!
//! `cargo bench --bench analyze`

use std::process::Command;
use std::time::{Duration, Instant};

/// Runs the command, polling its peak resident memory (VmHWM, kB).
fn timed(args: &[&str]) -> (f64, u64) {
    let started = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_platoon"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let status = format!("/proc/{}/status", child.id());
    let mut peak = 0;
    loop {
        if let Ok(text) = std::fs::read_to_string(&status) {
            if let Some(line) = text.lines().find(|l| l.starts_with("VmHWM:")) {
                peak = peak.max(
                    line.split_whitespace()
                        .nth(1)
                        .and_then(|v| v.parse().ok())
                        .unwrap_or(0),
                );
            }
        }
        if let Some(exit) = child.try_wait().unwrap() {
            assert!(exit.success(), "{args:?} failed");
            return (started.elapsed().as_secs_f64(), peak);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn main() {
    let dir = std::env::temp_dir().join(format!("platoon-analyze-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let recording = dir.join("hour.mcap");
    let path = recording.to_str().unwrap();
    let launch = concat!(env!("CARGO_MANIFEST_DIR"), "/launch/ring.toml");
    let (write, write_peak) = timed(&[
        "run",
        launch,
        "--set",
        "vehicles=100",
        "--record",
        path,
        "--json",
    ]);
    let size = std::fs::metadata(&recording).unwrap().len();
    let messages = 100 * 36_001 + 36_000 + 2;
    println!(
        "write (run --record): {write:.2} s, peak {} MiB, file {:.1} MiB",
        write_peak / 1024,
        size as f64 / (1 << 20) as f64
    );
    let decompressed = messages as f64 * (44.0 + 31.0) / (1 << 20) as f64;
    let (analyze, peak) = (0..3)
        .map(|_| timed(&["analyze", path, "--json"]))
        .fold((f64::INFINITY, 0), |(t, p), (t2, p2)| {
            (t.min(t2), p.max(p2))
        });
    println!(
        "analyze: {analyze:.2} s for {messages} messages ({:.1} M msgs/s), {:.2} x the write time; peak {} MiB against ~{decompressed:.0} MiB of decompressed records",
        messages as f64 / analyze / 1e6,
        analyze / write,
        peak / 1024
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
