//! Scale: rings of 1 000 and 10 000 vehicles (10 and 100 km) launched with
//! the recorder, 10 simulated minutes, and a 24-hour run of 100 vehicles.
//! For each: the lockstep's vehicle-steps per second next to the inline
//! engine at the same N (the baseline, measured in the same run), the time
//! until every node is ready, the launcher's peak memory per vehicle and
//! how much more it held during the start-up than while stepping, whether
//! the recording holds exactly N x (K + 1) states, and how long `analyze`
//! takes.
//!
//! `cargo bench --bench scale` runs every case; `-- 1000` (a vehicle count)
//! runs the cases of that size.

use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;

use platoon_analysis::analyze::analyze;
use platoon_model::engine;
use platoon_model::scenario::Scenario;
use platoon_recordings::{Kind, RecordingReader};

struct Case {
    hosting: &'static str,
    vehicles: u32,
    duration: f64,
}

const CASES: [Case; 6] = [
    Case {
        hosting: "tasks",
        vehicles: 100,
        duration: 600.0,
    },
    Case {
        hosting: "tasks",
        vehicles: 100,
        duration: 86_400.0,
    },
    Case {
        hosting: "tasks",
        vehicles: 1_000,
        duration: 600.0,
    },
    Case {
        hosting: "workers:2",
        vehicles: 1_000,
        duration: 600.0,
    },
    Case {
        hosting: "tasks",
        vehicles: 10_000,
        duration: 600.0,
    },
    Case {
        hosting: "workers:2",
        vehicles: 10_000,
        duration: 600.0,
    },
];

fn sets(case: &Case) -> Vec<String> {
    vec![
        format!("vehicles={}", case.vehicles),
        format!("ring_length={}", case.vehicles as f64 * 10.0),
        format!("duration={}", case.duration),
        "warmup=0".into(),
    ]
}

/// What one launch measured.
struct Measured {
    stderr: String,
    /// Seconds from the start to the end of the process.
    wall: f64,
    /// Seconds from the start until the clock had every node ready.
    ready: f64,
    /// Peak resident memory (KiB) of the launcher and the children it
    /// reaped (`wait4`).
    peak_kib: i64,
    /// The launcher's largest resident memory (KiB) before every node was
    /// ready, and its median after (sampled every 10 ms).
    startup_kib: i64,
    steady_kib: i64,
}

/// The resident memory of `pid` in KiB, if it still runs.
fn resident_kib(pid: libc::pid_t) -> Option<i64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Runs `command` (its clock logging at info level), measuring it.
fn run_measured(command: &mut Command) -> Measured {
    let started = Instant::now();
    // Reaped by wait4 below, which also gives its peak memory.
    #[allow(clippy::zombie_processes)]
    let child = command
        .env("PLATOON_LOG", "warn,zenoh=off,platoon_nodes::clock=info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary starts");
    let pid = child.id() as libc::pid_t;
    let ready_at = std::sync::Arc::new(std::sync::Mutex::new(None));
    let stderr = {
        let ready_at = ready_at.clone();
        std::thread::spawn(move || {
            let mut text = String::new();
            let lines = std::io::BufRead::lines(std::io::BufReader::new(child.stderr.unwrap()));
            for line in lines {
                let line = line.unwrap();
                if line.contains("every node ready") {
                    *ready_at.lock().unwrap() = Some(started.elapsed().as_secs_f64());
                }
                text.push_str(&line);
                text.push('\n');
            }
            text
        })
    };
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let sampler = {
        let (ready_at, done) = (ready_at.clone(), done.clone());
        std::thread::spawn(move || {
            let (mut startup, mut steady) = (0, Vec::new());
            while !done.load(std::sync::atomic::Ordering::Relaxed) {
                if let Some(kib) = resident_kib(pid) {
                    match *ready_at.lock().unwrap() {
                        None => startup = startup.max(kib),
                        Some(_) => steady.push(kib),
                    }
                }
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            steady.sort();
            (startup, steady.get(steady.len() / 2).copied().unwrap_or(0))
        })
    };
    let mut status = 0;
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: waits for our own child, writing into locals.
    let waited = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
    assert_eq!(waited, pid);
    let wall = started.elapsed().as_secs_f64();
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    let (startup_kib, steady_kib) = sampler.join().unwrap();
    let stderr = stderr.join().unwrap();
    let status = std::process::ExitStatus::from_raw(status);
    assert!(status.success(), "{stderr}");
    let ready = ready_at
        .lock()
        .unwrap()
        .expect("the clock logs the handshake's end");
    Measured {
        stderr,
        wall,
        ready,
        peak_kib: usage.ru_maxrss,
        startup_kib,
        steady_kib,
    }
}

/// `R steps/s` from the launcher's rate line.
fn lockstep_seconds(stderr: &str) -> f64 {
    let line = stderr
        .lines()
        .find(|l| l.contains("steps/s"))
        .expect("a rate line");
    let after = line.split(" in ").nth(1).expect("`in <seconds> s`");
    after.split(' ').next().unwrap().parse().unwrap()
}

fn states_in(path: &Path) -> u64 {
    RecordingReader::open(path)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.kind == Kind::State)
        .count() as u64
}

fn main() {
    let only: Option<u32> = std::env::args().skip(1).find_map(|a| a.parse().ok());
    let dir = tempfile::tempdir().unwrap();
    println!(
        "| hosting | N | K | lockstep vehicle-steps/s | inline vehicle-steps/s | lockstep / inline | \
         ready s | closing s | peak MiB | KiB per vehicle | start-up B per vehicle | \
         states = N(K+1) | analyze s |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for case in CASES
        .iter()
        .filter(|c| only.is_none_or(|n| n == c.vehicles))
    {
        let mut scenario = Scenario::default();
        for set in sets(case) {
            scenario.assign(&set).unwrap();
        }
        scenario.validate().unwrap();
        let (n, k) = (case.vehicles as u64, scenario.steps());
        let vehicle_steps = (n * k) as f64;
        let started = Instant::now();
        std::hint::black_box(engine::run(&scenario));
        let inline = vehicle_steps / started.elapsed().as_secs_f64();

        let recording = dir.path().join("scale.mcap");
        let mut command = Command::new(env!("CARGO_BIN_EXE_platoon"));
        command
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .args(["launch", "launch/ring.toml", "--hosting", case.hosting])
            .args([
                "--record",
                recording.to_str().unwrap(),
                "--startup-timeout",
                "3600",
            ]);
        for set in sets(case) {
            command.args(["--set", &set]);
        }
        let measured = run_measured(&mut command);
        let lockstep = lockstep_seconds(&measured.stderr);
        let rate = vehicle_steps / lockstep;
        let started = Instant::now();
        let analysis = analyze(&recording, None, false).unwrap();
        let analyze_seconds = started.elapsed().as_secs_f64();
        assert_eq!(analysis.complete_steps, k + 1);
        let states = states_in(&recording);
        let peak_kib = measured.peak_kib as f64;
        // Bytes per vehicle the start-up held above the lockstep's level.
        let startup_excess = (measured.startup_kib - measured.steady_kib).max(0) as f64;
        println!(
            "| {} | {n} | {k} | {:.0} k | {:.1} M | {:.3} | {:.1} | {:.1} | {:.0} | {:.1} | {:.0} | {} | {:.1} |",
            case.hosting,
            rate / 1e3,
            inline / 1e6,
            rate / inline,
            measured.ready,
            measured.wall - measured.ready - lockstep,
            peak_kib / 1024.0,
            peak_kib / n as f64,
            startup_excess * 1024.0 / n as f64,
            if states == n * (k + 1) {
                "yes".to_string()
            } else {
                format!("NO: {states}")
            },
            analyze_seconds
        );
        std::fs::remove_file(&recording).unwrap();
    }
}
