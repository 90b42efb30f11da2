//! Runs across hosts: Linux network namespaces joined by veth pairs stand
//! for three machines. The hub (the launcher: clock and recorder) in one,
//! two workers in another, an outside observer in a third, over TCP and
//! over TLS (launch/secure/); then the link to the workers cut mid-run.
//! Making namespaces needs root and `ip`: without them each test says why
//! it is skipped and passes.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{json, platoon, state_payloads, stderr, with_sets};

/// Three namespaces: `hub` reaches `workers` on 10.S.1.0/24 and `observer`
/// on 10.S.2.0/24 (S from the process id and a test number, so tests
/// running at once do not meet). Deleted on drop.
struct Hosts {
    prefix: String,
    subnet: u32,
}

impl Hosts {
    /// The namespaces, or why they cannot be made here.
    fn new(test: u32) -> Result<Hosts, String> {
        if unsafe { libc::geteuid() } != 0 {
            return Err("network namespaces need root".into());
        }
        let subnet = (std::process::id() * 7 + test) % 200 + 20;
        let hosts = Hosts {
            prefix: format!("pl{}t{test}", std::process::id() % 100_000),
            subnet,
        };
        let (hub, workers, observer) = (hosts.ns("hub"), hosts.ns("wrk"), hosts.ns("obs"));
        let (a0, a1, b0, b1) = (
            hosts.link("a0"),
            hosts.link("a1"),
            hosts.link("b0"),
            hosts.link("b1"),
        );
        let s = subnet;
        let steps: Vec<Vec<String>> = [
            format!("netns add {hub}"),
            format!("netns add {workers}"),
            format!("netns add {observer}"),
            format!("link add {a0} netns {hub} type veth peer name {a1} netns {workers}"),
            format!("link add {b0} netns {hub} type veth peer name {b1} netns {observer}"),
            format!("-n {hub} addr add 10.{s}.1.1/24 dev {a0}"),
            format!("-n {workers} addr add 10.{s}.1.2/24 dev {a1}"),
            format!("-n {hub} addr add 10.{s}.2.1/24 dev {b0}"),
            format!("-n {observer} addr add 10.{s}.2.2/24 dev {b1}"),
            format!("-n {hub} link set {a0} up"),
            format!("-n {workers} link set {a1} up"),
            format!("-n {hub} link set {b0} up"),
            format!("-n {observer} link set {b1} up"),
            format!("-n {hub} link set lo up"),
            format!("-n {workers} link set lo up"),
            format!("-n {observer} link set lo up"),
        ]
        .iter()
        .map(|line| line.split(' ').map(String::from).collect())
        .collect();
        for step in steps {
            let output = Command::new("ip").args(&step).output();
            match output {
                Ok(o) if o.status.success() => {}
                Ok(o) => return Err(format!("ip {}: {}", step.join(" "), stderr(&o).trim())),
                Err(e) => return Err(format!("cannot run ip: {e}")),
            }
        }
        Ok(hosts)
    }

    fn ns(&self, host: &str) -> String {
        format!("{}{host}", self.prefix)
    }

    fn link(&self, end: &str) -> String {
        format!("{}{end}", self.prefix)
    }

    /// The hub's address as the workers (`1`) or the observer (`2`) see it.
    fn hub_address(&self, side: u32) -> String {
        format!("10.{}.{side}.1", self.subnet)
    }

    /// Starts `program args` in namespace `host`.
    fn spawn(&self, host: &str, program: &str, args: &[&str]) -> Child {
        Command::new("ip")
            .args(["netns", "exec", &self.ns(host), program])
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("ip netns exec starts")
    }

    /// Cuts the link between the hub and the workers.
    fn cut_workers(&self) {
        let output = Command::new("ip")
            .args([
                "-n",
                &self.ns("hub"),
                "link",
                "set",
                &self.link("a0"),
                "down",
            ])
            .output()
            .unwrap();
        assert!(output.status.success(), "{}", stderr(&output));
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for host in ["hub", "wrk", "obs"] {
            // What still runs there (a failed test's nodes) goes first; the
            // veth pairs go with their namespaces.
            let ns = self.ns(host);
            if let Ok(pids) = Command::new("ip").args(["netns", "pids", &ns]).output() {
                for pid in String::from_utf8_lossy(&pids.stdout).split_whitespace() {
                    if let Ok(pid) = pid.parse::<i32>() {
                        unsafe { libc::kill(pid, libc::SIGKILL) };
                    }
                }
            }
            let _ = Command::new("ip").args(["netns", "del", &ns]).output();
        }
    }
}

const PLATOON: &str = env!("CARGO_BIN_EXE_platoon");

fn wait(child: Child) -> Output {
    child.wait_with_output().unwrap()
}

fn path_str(path: &Path) -> &str {
    path.to_str().expect("a UTF-8 path")
}

/// The secure example's configurations with certificates that name the
/// hub's addresses, in `dir` (as tests/secure.rs makes them).
fn secure_configs(dir: &Path, hosts: &Hosts) -> (PathBuf, PathBuf, PathBuf) {
    let addresses = [hosts.hub_address(1), hosts.hub_address(2)];
    // Each host gets its endpoints from the command line.
    common::secure_example(dir, &addresses, |text| {
        text.replace("[\"tls/127.0.0.1:7447\"]", "[]")
    });
    let config = |role: &str| dir.join(format!("{role}.json5"));
    (config("launcher"), config("worker"), config("observer"))
}

/// One run over the three hosts: the hub hosts no vehicle (all 55 are
/// outside it, on two workers), records, and waits for the observer.
/// `protocol` is tcp or tls. The hub's, the workers' and the observer's
/// outputs. `hub_extra` and `worker_extra` are more arguments for them.
fn across_hosts(
    hosts: &Hosts,
    dir: &Path,
    protocol: &str,
    sets: &[&str],
    (hub_extra, worker_extra): (&[&str], &[&str]),
) -> (Child, Vec<Child>, Child) {
    let run = format!("hosts-{protocol}");
    let recording = dir.join(format!("{protocol}.mcap"));
    let port = 7447;
    let to_workers = format!("{protocol}/{}:{port}", hosts.hub_address(1));
    let to_observer = format!("{protocol}/{}:{port}", hosts.hub_address(2));
    let secure = (protocol == "tls").then(|| secure_configs(dir, hosts));
    let mut hub_args = with_sets("launch", sets, &["--outside", "0-54", "--observers", "1"]);
    let recording_arg = path_str(&recording).to_string();
    let hub_config;
    hub_args.extend(["--run", &run, "--record", &recording_arg]);
    hub_args.extend(["--listen", &to_workers, "--listen", &to_observer]);
    hub_args.extend_from_slice(hub_extra);
    if let Some((launcher, _, _)) = &secure {
        hub_config = path_str(launcher).to_string();
        hub_args.extend(["--zenoh-config", &hub_config]);
    }
    let hub = hosts.spawn("hub", PLATOON, &hub_args);
    let mut workers = Vec::new();
    for vehicles in ["0-27", "28-54"] {
        let mut args = vec!["node", "worker", "--run", &run, "--vehicles", vehicles];
        args.extend(["--connect", &to_workers]);
        args.extend_from_slice(worker_extra);
        let worker_config;
        if let Some((_, worker, _)) = &secure {
            worker_config = path_str(worker).to_string();
            args.extend(["--zenoh-config", &worker_config]);
        }
        workers.push(hosts.spawn("wrk", PLATOON, &args));
    }
    let mut args = vec!["clients/python/examples/observe.py", &run, &to_observer];
    let observer_config;
    if let Some((_, _, observer)) = &secure {
        observer_config = path_str(observer).to_string();
        args.extend(["--zenoh-config", &observer_config]);
    }
    let observer = hosts.spawn("obs", "python3", &args);
    (hub, workers, observer)
}

#[test]
fn a_run_across_three_hosts_equals_inline_mode_over_tcp_and_tls() {
    let hosts = match Hosts::new(1) {
        Ok(hosts) => hosts,
        Err(why) => return eprintln!("skipped: {why}"),
    };
    let dir = tempfile::tempdir().unwrap();
    let sets = ["duration=30", "warmup=5"];
    let inline = dir.path().join("inline.mcap");
    let expected = json(&platoon(&with_sets(
        "run",
        &sets,
        &["--record", path_str(&inline)],
    )));
    for protocol in ["tcp", "tls"] {
        let (hub, workers, observer) =
            across_hosts(&hosts, dir.path(), protocol, &sets, (&[], &[]));
        let hub = wait(hub);
        assert!(hub.status.success(), "{protocol}: {}", stderr(&hub));
        assert_eq!(json(&hub), expected, "{protocol}");
        let recording = dir.path().join(format!("{protocol}.mcap"));
        assert!(
            state_payloads(&recording) == state_payloads(&inline),
            "{protocol}"
        );
        for worker in workers {
            let worker = wait(worker);
            assert!(worker.status.success(), "{protocol}: {}", stderr(&worker));
        }
        let observer = wait(observer);
        assert!(
            observer.status.success(),
            "{protocol}: {}",
            stderr(&observer)
        );
        let seen = json(&observer);
        assert_eq!(seen["end"], "stop", "{protocol}");
        assert_eq!(seen["states"], 55 * 301, "{protocol}");
    }
}

#[test]
fn a_cut_link_between_hosts_ends_the_run_with_a_named_error_and_a_readable_recording() {
    let hosts = match Hosts::new(2) {
        Ok(hosts) => hosts,
        Err(why) => return eprintln!("skipped: {why}"),
    };
    let dir = tempfile::tempdir().unwrap();
    // Long enough to be under way when the link goes down.
    let sets = ["duration=36000", "warmup=5"];
    let extra: (&[&str], &[&str]) = (&["--step-timeout", "2"], &["--patience", "5"]);
    let (hub, workers, observer) = across_hosts(&hosts, dir.path(), "tcp", &sets, extra);
    let recording = dir.path().join("tcp.mcap");
    // Under way: the recorder has written its first chunks.
    let started = Instant::now();
    while std::fs::metadata(&recording).map_or(0, |m| m.len()) < 1 << 20 {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the run did not start"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    hosts.cut_workers();
    let cut = Instant::now();
    let hub = wait(hub);
    let took = cut.elapsed();
    assert_eq!(hub.status.code(), Some(1), "{}", stderr(&hub));
    let text = stderr(&hub);
    // The step timeout names the vehicles it waits for (or Zenoh's lease
    // ends first and the clock names those that left).
    assert!(
        text.contains("no state from vehicle") || text.contains("left the run"),
        "{text}"
    );
    assert!(
        took < Duration::from_secs(20),
        "the run took {took:?} to fail"
    );
    let info = platoon(&["info", path_str(&recording)]);
    assert!(info.status.success(), "{}", stderr(&info));
    // The observer, on a link that still works, heard the Error.
    let observer = wait(observer);
    assert_eq!(json(&observer)["end"], "error", "{}", stderr(&observer));
    // The workers, cut off, hear nothing (Zenoh would wait minutes for TCP
    // to give up): each leaves after its --patience of silence.
    for mut worker in workers {
        while worker.try_wait().unwrap().is_none() {
            assert!(
                cut.elapsed() < Duration::from_secs(30),
                "a worker is still running"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        let worker = wait(worker);
        assert_eq!(worker.status.code(), Some(1));
        assert!(
            stderr(&worker).contains("nothing from the clock for"),
            "{}",
            stderr(&worker)
        );
    }
}
