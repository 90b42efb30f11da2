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

/// A Zenoh endpoint on a free loopback port.
pub fn free_endpoint() -> String {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    format!("tcp/127.0.0.1:{port}")
}
