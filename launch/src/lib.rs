//! The platoon launcher: starts a run's clock, vehicles and recorder on
//! Zenoh, hosted one of three ways, and waits for the run to end.
//!
//! - `tasks`: every node a tokio task on one shared peer session (nothing
//!   listens unless asked; no router, no network set-up).
//! - `workers:K`: the vehicles spread over K worker processes, clients of a
//!   router session the launcher opens on a free loopback port.
//! - `processes`: every vehicle its own process, likewise.
//!
//! The clock and the recorder always live in the launcher's process.

#![warn(missing_docs)]

use std::future::Future;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use platoon_model::engine::Summary;
use platoon_model::run::RunSpec;
use platoon_model::BadInput;
use platoon_nodes::bus::{free_loopback_port, BusOptions, LocalStates};
use platoon_nodes::clock::{self, ClockOptions, ClockReport};
use platoon_nodes::recorder::{self, RecorderReport};
use platoon_nodes::worker;
use platoon_nodes::{host, Ended};
use platoon_recordings::RecordingWriter;
use tokio::process::{Child, Command};
use tokio::task::JoinHandle;
use zenoh::Session;

pub mod replay;

/// Where the vehicle nodes run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hosting {
    /// Every vehicle a task on the launcher's session.
    Tasks,
    /// The vehicles spread over K worker processes.
    Workers(u32),
    /// Every vehicle its own process.
    Processes,
}

impl std::str::FromStr for Hosting {
    type Err = String;
    fn from_str(text: &str) -> Result<Hosting, String> {
        let expected = "expected tasks, workers:K (K >= 1) or processes";
        match text {
            "tasks" => Ok(Hosting::Tasks),
            "processes" => Ok(Hosting::Processes),
            _ => match text.strip_prefix("workers:").map(str::parse::<u32>) {
                Some(Ok(k)) if k >= 1 => Ok(Hosting::Workers(k)),
                _ => Err(format!("unknown hosting `{text}`: {expected}")),
            },
        }
    }
}

impl std::fmt::Display for Hosting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Hosting::Tasks => write!(f, "tasks"),
            Hosting::Workers(k) => write!(f, "workers:{k}"),
            Hosting::Processes => write!(f, "processes"),
        }
    }
}

/// Everything a launch needs besides the run itself.
#[derive(Debug, Clone)]
pub struct LaunchOptions {
    /// Where the vehicle nodes run.
    pub hosting: Hosting,
    /// The recording to write, if any.
    pub record: Option<PathBuf>,
    /// The launcher session's Zenoh options (`--listen`, `--connect`, `--zenoh-config`).
    pub bus: BusOptions,
    /// The Zenoh configuration file of the worker and vehicle processes.
    pub worker_config: Option<PathBuf>,
    /// How patient the clock is.
    pub clock: ClockOptions,
    /// The `platoon` executable, for worker and vehicle processes.
    pub executable: PathBuf,
    /// Vehicles the launcher does not host (ascending): programs outside
    /// are them (node mode, docs/protocol.md), and the run waits for them.
    pub outside: Vec<u32>,
}

impl LaunchOptions {
    /// Whether these options can launch `spec`'s run: a worker process
    /// hosts at most [`platoon_nodes::bus::MAX_VEHICLES_PER_PROCESS`]
    /// vehicles (tasks any number on the launcher's session, processes one
    /// each), and the vehicles outside are the run's, none of them external.
    pub fn check(&self, spec: &RunSpec) -> Result<(), BadInput> {
        let n = spec.roster.ring.vehicles;
        if let Hosting::Workers(k) = self.hosting {
            let each = n.div_ceil(k) as usize;
            let most = platoon_nodes::bus::MAX_VEHICLES_PER_PROCESS;
            if each > most {
                return Err(BadInput(format!(
                    "--hosting workers:{k} with {n} vehicles: {each} vehicles in one process: \
                     at most {most}"
                )));
            }
        }
        if let Some(id) = self.outside.iter().find(|&&id| id >= n) {
            return Err(BadInput(format!(
                "--outside {id}: the run has vehicles 0-{}",
                n - 1
            )));
        }
        if let Some(id) = self
            .outside
            .iter()
            .find(|id| spec.scenario.external.contains(id))
        {
            return Err(BadInput(format!(
                "vehicle {id} is both --outside (a whole vehicle outside) and external (only \
                 its commands from outside)"
            )));
        }
        Ok(())
    }
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The run's summary, as the clock folded it.
    pub summary: Summary,
    /// Wall time of the lockstep.
    pub elapsed: Duration,
    /// What the recorder wrote, when there was one.
    pub recording: Option<RecorderReport>,
    /// Malformed payloads the clock ignored.
    pub malformed: u64,
}

/// The protocol of the launcher's link to its child processes: TLS when
/// the launcher's configuration listens on TLS (a secured run's children
/// must not be reachable over plain TCP), else TCP.
fn local_protocol(bus: &BusOptions) -> anyhow::Result<&'static str> {
    let tls = bus
        .listen_endpoints()?
        .iter()
        .any(|endpoint| endpoint.starts_with("tls/"));
    Ok(if tls { "tls" } else { "tcp" })
}

/// Launches `spec` and waits for the end. `progress` hears every finished
/// step; `cancel` aborts the run (the recording is still closed properly).
pub async fn launch(
    spec: Arc<RunSpec>,
    options: &LaunchOptions,
    progress: impl FnMut(clock::Finished),
    cancel: impl Future<Output = String>,
) -> anyhow::Result<Outcome> {
    let mut bus = options.bus.clone();
    let endpoint = match options.hosting {
        Hosting::Tasks => None,
        Hosting::Workers(_) | Hosting::Processes => {
            bus.mode = Some(zenoh::config::WhatAmI::Router);
            let local = format!(
                "{}/127.0.0.1:{}",
                local_protocol(&bus)?,
                free_loopback_port()?
            );
            bus.listen.push(local.clone());
            Some(local)
        }
    };
    let start = |session: &Session, local: &LocalStates| {
        host_vehicles(&spec, options, endpoint.as_deref(), session, local)
    };
    let (report, recording) = lockstep(
        &spec,
        &bus,
        options.record.as_deref(),
        &options.clock,
        start,
        progress,
        cancel,
    )
    .await?;
    Ok(Outcome {
        summary: report.summary,
        elapsed: report.elapsed,
        recording,
        malformed: report.malformed,
    })
}

/// Starts the vehicle nodes as `options.hosting` says: tasks on `session`
/// (their states to the clock and recorder through `local`), or processes
/// that connect to `endpoint`.
fn host_vehicles(
    spec: &Arc<RunSpec>,
    options: &LaunchOptions,
    endpoint: Option<&str>,
    session: &Session,
    local: &LocalStates,
) -> anyhow::Result<Nodes> {
    let mut nodes = Nodes::default();
    let n = spec.roster.ring.vehicles;
    let hosted: Vec<u32> = (0..n)
        .filter(|id| options.outside.binary_search(id).is_err())
        .collect();
    match (options.hosting, endpoint) {
        (Hosting::Tasks, _) => {
            let local = Some(local.clone());
            let vehicles = host::run(session.clone(), spec.clone(), hosted, None, local);
            nodes.tasks.push(tokio::spawn(vehicles));
        }
        (Hosting::Workers(k), Some(endpoint)) => {
            let count = hosted.len() as u32;
            for w in 0..k.min(count) {
                let share = worker::share(count, w, k.min(count));
                let ids: Vec<u32> = share.iter().map(|&i| hosted[i as usize]).collect();
                let args = ["worker", "--vehicles", &format_vehicles(&ids)];
                nodes
                    .children
                    .push(spawn_node(options, &spec.run, endpoint, &args)?);
            }
        }
        (Hosting::Processes, Some(endpoint)) => {
            for id in hosted {
                let args = ["vehicle", "--id", &id.to_string()];
                nodes
                    .children
                    .push(spawn_node(options, &spec.run, endpoint, &args)?);
            }
        }
        _ => unreachable!("non-task hosting has an endpoint"),
    }
    Ok(nodes)
}

/// The nodes of a run besides its clock and recorder.
#[derive(Default)]
pub(crate) struct Nodes {
    /// Nodes on the launcher's session.
    pub tasks: Vec<JoinHandle<anyhow::Result<Ended>>>,
    /// Nodes in processes of their own.
    pub children: Vec<Child>,
}

impl Nodes {
    /// Waits until `deadline` for the nodes to exit (they do on Stop or
    /// Error), then ends the processes that have not.
    async fn stop(self, deadline: tokio::time::Instant) {
        for task in self.tasks {
            match tokio::time::timeout_at(deadline, task).await {
                Ok(Ok(Ok(Ended::Stopped | Ended::Aborted(_)))) => {}
                Ok(Ok(Err(e))) => tracing::warn!("a node task failed: {e:#}"),
                Ok(Err(e)) => tracing::warn!("a node task panicked: {e}"),
                Err(_) => tracing::warn!("a node task did not stop"),
            }
        }
        for mut child in self.children {
            if tokio::time::timeout_at(deadline, child.wait())
                .await
                .is_err()
            {
                let _ = child.kill().await;
            }
        }
    }
}

/// One lockstep run, the same for `launch` and a selective replay: the
/// recording is created first (a path that cannot be written fails before
/// anything starts), then the session, the nodes that `start` hosts, the
/// recorder and the clock; at the end every node gets one shared moment to
/// exit and the session closes, whatever failed. Hosts that `start` puts on
/// the session deliver their states to the clock and the recorder through
/// the [`LocalStates`] it is given.
pub(crate) async fn lockstep(
    spec: &Arc<RunSpec>,
    bus: &BusOptions,
    record: Option<&Path>,
    clock_options: &ClockOptions,
    start: impl FnOnce(&Session, &LocalStates) -> anyhow::Result<Nodes>,
    progress: impl FnMut(clock::Finished),
    cancel: impl Future<Output = String>,
) -> anyhow::Result<(ClockReport, Option<RecorderReport>)> {
    let writer = record
        .map(|path| RecordingWriter::create(path, spec))
        .transpose()?;
    let session = bus.open().await?;
    if let Err(e) = clock::refuse_a_second_clock(&session, &spec.run).await {
        let _ = session.close().await;
        return Err(e);
    }
    // Observers waited for must hear every state from the first step on.
    let local = LocalStates::new(clock_options.observers == 0);
    let nodes = match start(&session, &local) {
        Ok(nodes) => nodes,
        Err(e) => {
            let _ = session.close().await;
            return Err(e);
        }
    };
    let records = writer.is_some();
    let recorder = writer.map(|writer| {
        // The clock's Error or Stop ends it; it needs no cancel of its own.
        let recorder = recorder::run(
            session.clone(),
            Some(local.clone()),
            spec.clone(),
            writer,
            std::future::pending(),
        );
        tokio::spawn(recorder)
    });
    let report = clock::run(
        &session,
        Some(&local),
        spec,
        clock_options,
        records,
        progress,
        cancel,
    )
    .await;
    let recording = match recorder {
        Some(task) => match task.await.context("the recorder task") {
            Ok(Ok(report)) => Ok(Some(report)),
            Ok(Err(e)) | Err(e) => Err(e),
        },
        None => Ok(None),
    };
    nodes
        .stop(tokio::time::Instant::now() + Duration::from_secs(5))
        .await;
    let _ = session.close().await;
    let run = &spec.run;
    match (report, recording) {
        (Ok(report), Ok(recording)) => Ok((report, recording)),
        (Err(e), Ok(Some(r))) => Err(e.context(format!(
            "run {run} failed (recording closed: {})",
            r.path.display()
        ))),
        (Err(e), Ok(None)) => Err(e.context(format!("run {run} failed"))),
        // The recorder's failure (a full disk) is the cause: the clock only
        // saw it leave.
        (report, Err(recorder)) => {
            if let Err(clock) = report {
                tracing::info!("the clock: {clock:#}");
            }
            Err(recorder.context(format!("run {run} failed")))
        }
    }
}

fn spawn_node(
    options: &LaunchOptions,
    run: &str,
    endpoint: &str,
    args: &[&str],
) -> anyhow::Result<Child> {
    let mut command = Command::new(&options.executable);
    command
        .arg("node")
        .args(args)
        .args(["--run", run, "--mode", "client", "--connect", endpoint]);
    // As patient as the clock: for the spec, and for the clock's silence
    // (with a margin over the step timeout: the clock's own error comes first).
    let step = options.clock.step_timeout + Duration::from_secs(5);
    let patience = options.clock.startup_timeout.max(step);
    command.args(["--patience", &patience.as_secs_f64().to_string()]);
    if let Some(config) = &options.worker_config {
        command.arg("--zenoh-config").arg(config);
    }
    command
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .kill_on_drop(true);
    end_with_parent(&mut command);
    let child = command.spawn().with_context(|| {
        format!(
            "starting {} node {}",
            options.executable.display(),
            args.join(" ")
        )
    })?;
    Ok(child)
}

/// A child gets SIGTERM when the launcher dies, by any means (SIGKILL
/// too), and stops as on any SIGTERM: it leaves the run and exits. Linux
/// sends the parent-death signal when the spawning *thread* ends: nodes are
/// spawned from the runtime's worker threads, which live as long as the
/// launcher.
#[cfg(target_os = "linux")]
fn end_with_parent(command: &mut Command) {
    let parent = std::process::id() as libc::pid_t;
    // SAFETY: between fork and exec the closure makes only async-signal-safe
    // calls (prctl, getppid, raise) and allocates nothing.
    unsafe {
        command.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The launcher may have died before the prctl.
            if libc::getppid() != parent {
                libc::raise(libc::SIGTERM);
            }
            Ok(())
        });
    }
}

/// Elsewhere the clock's liveliness token is the only tie: a node whose
/// clock leaves mid-run stops.
#[cfg(not(target_os = "linux"))]
fn end_with_parent(_: &mut Command) {}

/// Parses vehicle ids (`0-2,5,7-9`, [`platoon_model::ids::parse`]), at
/// most `most`; sorted, each once.
pub fn parse_vehicles(text: &str, most: usize) -> Result<Vec<u32>, BadInput> {
    let mut ids = platoon_model::ids::parse(text, most)?;
    ids.dedup();
    Ok(ids)
}

/// Vehicle ids as [`parse_vehicles`] reads them: runs of consecutive ids as
/// `A-B`, separated by commas.
pub use platoon_model::ids::format as format_vehicles;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_launch_is_checked_against_its_run() {
        let mut scenario = platoon_model::scenario::Scenario::default();
        scenario.set("external", "3").unwrap();
        let spec = RunSpec::new("r", scenario, String::new());
        let options = |hosting, outside: &[u32]| LaunchOptions {
            hosting,
            record: None,
            bus: BusOptions::default(),
            worker_config: None,
            clock: ClockOptions::default(),
            executable: PathBuf::new(),
            outside: outside.to_vec(),
        };
        let n = spec.roster.ring.vehicles;
        let check = |hosting, outside: &[u32]| options(hosting, outside).check(&spec);
        assert_eq!(check(Hosting::Workers(1), &[0, 1]), Ok(()));
        assert_eq!(
            check(Hosting::Tasks, &[n]).unwrap_err().0,
            format!("--outside {n}: the run has vehicles 0-{}", n - 1)
        );
        assert!(check(Hosting::Tasks, &[3])
            .unwrap_err()
            .0
            .starts_with("vehicle 3 is both"));
        // A worker's share is bounded by its session's send queue.
        let most = platoon_nodes::bus::MAX_VEHICLES_PER_PROCESS as u32;
        let mut many = platoon_model::scenario::Scenario::default();
        many.set("vehicles", &(most + 1).to_string()).unwrap();
        many.set("ring_length", &(10.0 * (most + 1) as f64).to_string())
            .unwrap();
        let spec = RunSpec::new("r", many, String::new());
        assert_eq!(options(Hosting::Workers(2), &[]).check(&spec), Ok(()));
        assert_eq!(
            options(Hosting::Workers(1), &[])
                .check(&spec)
                .unwrap_err()
                .0,
            format!(
                "--hosting workers:1 with {} vehicles: {} vehicles in one process: at most {most}",
                most + 1,
                most + 1
            )
        );
    }

    #[test]
    fn a_vehicle_listed_twice_is_started_once() {
        assert_eq!(parse_vehicles("5,1-2,2", 10).unwrap(), [1, 2, 5]);
        assert_eq!(format_vehicles(&[1, 2, 5]), "1-2,5");
        assert!(parse_vehicles("0-5,6-11", 10).is_err());
    }
}
