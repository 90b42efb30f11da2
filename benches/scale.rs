//! Scale: rings of 1 000 and 10 000 vehicles (10 and 100 km) launched with
//! the recorder, 10 simulated minutes, and a 24-hour run of 100 vehicles.
//! For each: the lockstep's vehicle-steps per second next to the inline
//! engine at the same N (the baseline, measured in the same run), the
//! start-up time, the launcher's peak memory per vehicle, whether the
//! recording holds exactly N x (K + 1) states, and how long `analyze` takes.
//!
//! `cargo bench --bench scale` runs every case; `-- 1000` (a vehicle count)
//! runs the cases of that size.

use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;

use platoon_model::engine;
use platoon_model::scenario::Scenario;
use platoon_recordings::analysis::analyze;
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

/// Runs `command`, returning its stderr, wall time and peak resident memory
/// (KiB, the largest of the process and the children it reaped).
fn run_measured(command: &mut Command) -> (String, f64, i64) {
    let started = Instant::now();
    // Reaped by wait4 below, which also gives its peak memory.
    #[allow(clippy::zombie_processes)]
    let child = command
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary starts");
    let pid = child.id() as libc::pid_t;
    let stderr = std::thread::spawn(move || {
        let mut text = String::new();
        std::io::Read::read_to_string(&mut child.stderr.unwrap(), &mut text).unwrap();
        text
    });
    let mut status = 0;
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: waits for our own child, writing into locals.
    let waited = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
    assert_eq!(waited, pid);
    let elapsed = started.elapsed().as_secs_f64();
    let text = stderr.join().unwrap();
    let status = std::process::ExitStatus::from_raw(status);
    assert!(status.success(), "{text}");
    (text, elapsed, usage.ru_maxrss)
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
         start-up s | peak MiB | KiB per vehicle | states = N(K+1) | analyze s |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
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
        let (stderr, wall, peak_kib) = run_measured(&mut command);
        let lockstep = lockstep_seconds(&stderr);
        let rate = vehicle_steps / lockstep;
        let started = Instant::now();
        let analysis = analyze(&recording, None, false).unwrap();
        let analyze_seconds = started.elapsed().as_secs_f64();
        assert_eq!(analysis.complete_steps, k + 1);
        let states = states_in(&recording);
        println!(
            "| {} | {n} | {k} | {:.0} k | {:.1} M | {:.3} | {:.1} | {:.0} | {:.1} | {} | {:.1} |",
            case.hosting,
            rate / 1e3,
            inline / 1e6,
            rate / inline,
            wall - lockstep,
            peak_kib as f64 / 1024.0,
            peak_kib as f64 / n as f64,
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
