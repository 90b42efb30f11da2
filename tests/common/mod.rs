//! Helpers shared by the end-to-end tests.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};

use platoon_messages::topics;
use platoon_recordings::{Kind, RecordingReader};

/// Starts the real `platoon` binary from the repository root, its output
/// piped.
pub fn spawn_platoon(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_platoon"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary starts")
}

/// The secure example (launch/secure/) for a test, in `dir`: certificates
/// made there (naming `addresses` besides 127.0.0.1), and each role's
/// configuration `<role>.json5` pointing at them, edited by `edit`.
pub fn secure_example(dir: &Path, addresses: &[String], edit: impl Fn(String) -> String) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let certs = dir.join("certs");
    let made = Command::new("sh")
        .arg("launch/secure/make-certificates.sh")
        .arg(&certs)
        .args(addresses)
        .current_dir(root)
        .output()
        .expect("sh runs");
    assert!(made.status.success(), "{}", stderr(&made));
    let passwords = root.join("launch/secure/passwords.txt");
    for role in ["launcher", "worker", "observer"] {
        let example = root.join(format!("launch/secure/{role}.json5"));
        let text = std::fs::read_to_string(example)
            .unwrap()
            .replace("launch/secure/certs/", &format!("{}/", certs.display()))
            .replace(
                "launch/secure/passwords.txt",
                &passwords.display().to_string(),
            );
        std::fs::write(dir.join(format!("{role}.json5")), edit(text)).unwrap();
    }
}

/// Runs the real `platoon` binary from the repository root.
pub fn platoon(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_platoon"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the binary runs")
}

/// The command line `platoon <command> launch/ring.toml --json --set ...`.
pub fn with_sets<'a>(command: &'a str, sets: &'a [&'a str], extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![command, "launch/ring.toml", "--json"];
    for set in sets {
        args.extend(["--set", set]);
    }
    args.extend_from_slice(extra);
    args
}

pub fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// The JSON a successful command printed.
pub fn json(output: &Output) -> serde_json::Value {
    assert!(output.status.success(), "{}", stderr(output));
    serde_json::from_slice(&output.stdout).expect("one JSON object")
}

/// Every state payload of a recording, by vehicle, in recorded order.
pub fn state_payloads(path: &Path) -> BTreeMap<u32, Vec<Vec<u8>>> {
    let mut reader = RecordingReader::open(path).expect("a readable recording");
    let run = reader.spec().run.clone();
    let mut states: BTreeMap<u32, Vec<Vec<u8>>> = BTreeMap::new();
    for message in &mut reader {
        let message = message.expect("a complete recording");
        if message.kind == Kind::State {
            let id = topics::vehicle_of_state_key(&run, &message.topic).expect("a state topic");
            states.entry(id).or_default().push(message.data);
        }
    }
    states
}

/// Asserts a bad-input failure: exit code 2 and `message` on stderr.
pub fn assert_bad_input(output: &Output, message: &str) {
    assert_eq!(output.status.code(), Some(2), "{}", stderr(output));
    assert!(
        stderr(output).contains(message),
        "{message:?} not in {}",
        stderr(output)
    );
}

/// A Zenoh endpoint on a free loopback port. The port is below the
/// system's ephemeral range, so no connection of another test takes it as
/// its local port between this check and the launcher's bind (which port 0
/// could not promise); each call of a test binary gets another, and a port
/// something already listens on is skipped.
pub fn free_endpoint() -> String {
    use std::sync::atomic::{AtomicU32, Ordering};
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let ephemeral = std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range")
        .ok()
        .and_then(|range| range.split_whitespace().next()?.parse::<u32>().ok())
        .unwrap_or(32768);
    let (low, high) = (10_000, ephemeral.max(20_000));
    let start = std::process::id().wrapping_mul(7919);
    loop {
        let port = low + start.wrapping_add(NEXT.fetch_add(1, Ordering::Relaxed)) % (high - low);
        if std::net::TcpListener::bind(("127.0.0.1", port as u16)).is_ok() {
            return format!("tcp/127.0.0.1:{port}");
        }
    }
}

/// The log filter of a [`Watched`] command: the default's, and the nodes'
/// milestones ("every node ready after a handshake ...").
pub const MILESTONES: &str = "warn,zenoh=off,zenoh_transport::unicast::universal::tx=error,\
                              platoon_nodes=info";

/// The line the clock logs when every node is ready and the lockstep starts.
pub const LOCKSTEP_STARTS: &str = "every node ready after a handshake";

/// A running `platoon` whose stderr is read as it comes, so that a test
/// waits for what the command says (a log line) instead of sleeping.
pub struct Watched {
    child: Child,
    stderr: std::sync::Arc<(std::sync::Mutex<String>, std::sync::Condvar)>,
    reader: std::thread::JoinHandle<()>,
}

impl Watched {
    /// Starts `platoon args` from the repository root with the
    /// [`MILESTONES`] log filter, its output piped.
    pub fn spawn(args: &[&str]) -> Watched {
        let mut command = Command::new(env!("CARGO_BIN_EXE_platoon"));
        command.args(args).env("PLATOON_LOG", MILESTONES);
        Watched::start(command)
    }

    /// Starts `command` with its output piped.
    pub fn start(mut command: Command) -> Watched {
        use std::io::BufRead;
        let mut child = command
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("the command starts");
        let pipe = child.stderr.take().expect("piped");
        let stderr =
            std::sync::Arc::new((std::sync::Mutex::new(String::new()), Default::default()));
        let shared = stderr.clone();
        let reader = std::thread::spawn(move || {
            let (text, grew): &(std::sync::Mutex<String>, std::sync::Condvar) = &shared;
            for line in std::io::BufReader::new(pipe).lines() {
                let Ok(line) = line else { break };
                let mut text = text.lock().unwrap();
                text.push_str(&line);
                text.push('\n');
                grew.notify_all();
            }
            // The end of the output is news too: nothing more will come.
            text.lock().unwrap().push('\u{4}');
            grew.notify_all();
        });
        Watched {
            child,
            stderr,
            reader,
        }
    }

    /// The process id.
    pub fn id(&self) -> u32 {
        self.child.id()
    }

    /// Waits until stderr holds `needle`, at most `limit`; panics with what
    /// the command said if it ends or the limit passes first.
    pub fn wait_for(&self, needle: &str, limit: std::time::Duration) {
        let (text, grew) = &*self.stderr;
        let deadline = std::time::Instant::now() + limit;
        let mut text = text.lock().unwrap();
        while !text.contains(needle) {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            assert!(
                !text.ends_with('\u{4}') && !left.is_zero(),
                "{needle:?} not said within {limit:?}: {text}"
            );
            text = grew.wait_timeout(text, left).unwrap().0;
        }
    }

    /// Whether the command is still running.
    pub fn running(&mut self) -> bool {
        self.child.try_wait().unwrap().is_none()
    }

    /// Waits for the command to end: its status, stdout and whole stderr.
    pub fn wait(self) -> Output {
        let mut output = self.child.wait_with_output().expect("the command ends");
        self.reader.join().unwrap();
        let text = self.stderr.0.lock().unwrap();
        output.stderr = text.trim_end_matches('\u{4}').as_bytes().to_vec();
        output
    }
}

/// Waits until `done()` holds, checking every 20 ms; panics naming `what`
/// after a minute (a guard against a hang, not a pace).
pub fn wait_until(what: &str, mut done: impl FnMut() -> bool) {
    let started = std::time::Instant::now();
    while !done() {
        assert!(
            started.elapsed() < std::time::Duration::from_secs(60),
            "no {what} within a minute"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// A client session of the launcher's router on `endpoint`.
pub async fn client(endpoint: &str) -> zenoh::Session {
    let bus = platoon_nodes::bus::BusOptions {
        mode: Some(zenoh::config::WhatAmI::Client),
        connect: vec![endpoint.to_string()],
        connect_patience: Some(std::time::Duration::from_secs(30)),
        ..Default::default()
    };
    bus.open().await.unwrap()
}

/// Waits on `session` until the clock of `run` is on the network.
pub async fn clock_of(session: &zenoh::Session, run: &str) {
    let clock = session
        .liveliness()
        .declare_subscriber(topics::alive(run, "clock"))
        .history(true)
        .await
        .unwrap();
    clock.recv_async().await.unwrap();
}
