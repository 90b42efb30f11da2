//! `platoon node clock|vehicle|worker|recorder`: one node started by hand,
//! e.g. on another machine, joining a run through Zenoh.

use std::path::PathBuf;
use std::sync::Arc;

use platoon_model::run::RunSpec;
use platoon_nodes::clock::ClockOptions;
use platoon_nodes::{clock, host, recorder, worker, Ended};

use super::bus::BusArgs;
use super::shared;
use crate::output;
use platoon_nodes::bus::BusOptions;
use zenoh::config::WhatAmI;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    node: Node,
}

#[derive(clap::Args, Clone)]
struct Common {
    /// Run id: the <run> of every key.
    #[arg(long)]
    run: String,
    /// Zenoh mode: peer, client or router. By default the clock is a peer,
    /// and the other nodes are clients of what they `--connect` to (the
    /// clock's, the launcher's or a router's endpoint), or peers when they
    /// only `--listen`: peers do not pass on what other peers publish.
    #[arg(long, value_parser = super::bus::modes(&["peer", "client", "router"]))]
    mode: Option<WhatAmI>,
    /// Seconds to wait for the clock to serve the run; for vehicles and
    /// workers also the longest silence of the clock once the run has begun
    /// (keep it above the clock's --step-timeout).
    #[arg(long, default_value_t = 60.0)]
    patience: f64,
    #[command(flatten)]
    bus: BusArgs,
}

#[derive(clap::Subcommand)]
enum Node {
    /// The clock: serves the run and steps it (prints the summary at the end).
    Clock {
        /// Launch file.
        file: PathBuf,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Wait for a recorder before the first step.
        #[arg(long)]
        recorder: bool,
        #[arg(long, default_value_t = 10.0)]
        step_timeout: f64,
        /// Outside observers to wait for before the first step.
        #[arg(long, value_name = "N", default_value_t = 0)]
        observers: u32,
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        common: Common,
    },
    /// One vehicle.
    Vehicle {
        #[arg(long)]
        id: u32,
        #[command(flatten)]
        common: Common,
    },
    /// A share of the vehicles, as tasks on one session.
    Worker {
        /// Vehicles to host: `A-B` (inclusive), one id, or a list (`0-2,5`).
        #[arg(long)]
        vehicles: String,
        #[command(flatten)]
        common: Common,
    },
    /// The recorder.
    Recorder {
        #[arg(long, value_name = "OUT.mcap")]
        out: PathBuf,
        #[command(flatten)]
        common: Common,
    },
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let hosts_vehicles = matches!(args.node, Node::Vehicle { .. } | Node::Worker { .. });
    let common = match &args.node {
        Node::Clock { common, .. }
        | Node::Vehicle { common, .. }
        | Node::Worker { common, .. }
        | Node::Recorder { common, .. } => common,
    };
    shared::run_id(Some(&common.run), "")?;
    let bus = common.bus.options(common.mode)?;
    // Vehicles publish from Zenoh's callbacks, on one thread
    // (platoon_nodes::bus::MAX_VEHICLES_PER_PROCESS).
    super::bus::one_zenoh_thread_if(hosts_vehicles || bus.needs_one_thread()?);
    crate::signals::install()?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async {
        match args.node {
            Node::Clock {
                file,
                sets,
                recorder,
                step_timeout,
                observers,
                json,
                common,
            } => {
                let clock = ClockOptions {
                    startup_timeout: shared::timeout("patience", common.patience)?,
                    step_timeout: shared::timeout("step-timeout", step_timeout)?,
                    observers,
                };
                let (scenario, launch_file) = shared::load_scenario(&file, &sets)?;
                let spec = RunSpec::new(common.run.clone(), scenario, launch_file);
                run_clock(spec, bus, &clock, recorder, json).await
            }
            Node::Vehicle { id, common } => {
                let (session, spec) = join_as(&common, true).await?;
                let silence = Some(shared::timeout("patience", common.patience)?);
                let vehicle = host::run(session.clone(), spec, vec![id], silence, None);
                let ended = until_stopped(&session, vehicle);
                finish(ended.await?)
            }
            Node::Worker { vehicles, common } => {
                let most = platoon_nodes::bus::MAX_VEHICLES_PER_PROCESS;
                let ids = platoon_launch::parse_vehicles(&vehicles, most).map_err(|e| {
                    crate::bad_input(format!(
                        "--vehicles {e} in one process (Zenoh's send queue)"
                    ))
                })?;
                let (session, spec) = join_as(&common, true).await?;
                let silence = Some(shared::timeout("patience", common.patience)?);
                let worker = worker::run(session.clone(), spec, ids, silence);
                let ended = until_stopped(&session, worker);
                finish(ended.await?)
            }
            Node::Recorder { out, common } => {
                let (session, spec) = join_as(&common, false).await?;
                let writer = platoon_recordings::RecordingWriter::create(&out, &spec)?;
                let stopped = crate::signals::stopped();
                let report = recorder::run(session, None, spec, writer, stopped).await?;
                eprintln!(
                    "recording: {} ({} messages)",
                    report.path.display(),
                    report.messages
                );
                finish(report.ended)
            }
        }
    })
}

/// The clock of `spec`'s run on a session of `bus` (a peer unless the
/// options or the configuration name a mode), waiting for a `recorder` if
/// asked: it serves the run and steps it, then prints the summary.
async fn run_clock(
    spec: RunSpec,
    bus: BusOptions,
    options: &ClockOptions,
    recorder: bool,
    json: bool,
) -> anyhow::Result<()> {
    if bus.listen_endpoints()?.is_empty() && bus.connect_endpoints()?.is_empty() {
        // Multicast scouting is off: nothing could reach it.
        return Err(crate::bad_input(
            "a clock started by hand needs --listen ENDPOINT (where the other nodes \
             --connect), or --connect ENDPOINT (a Zenoh router's)",
        ));
    }
    let mode = bus.named_mode()?.unwrap_or(WhatAmI::Peer);
    let session = BusOptions {
        mode: Some(mode),
        ..bus
    }
    .open()
    .await?;
    clock::refuse_a_second_clock(&session, &spec.run).await?;
    let progress = output::Progress::new(
        spec.scenario.steps(),
        spec.scenario.dt,
        spec.roster.ring.vehicles,
    );
    let stopped = crate::signals::stopped();
    let report = clock::run(
        &session,
        None,
        &spec,
        options,
        recorder,
        |done| progress.set(done.step),
        stopped,
    )
    .await;
    progress.finish();
    let report = report?;
    output::rate(
        report.summary.steps,
        report.summary.duration,
        report.summary.vehicles,
        report.elapsed,
    );
    output::summary(&report.summary, json)
}

/// [`join`] with a node's common arguments.
async fn join_as(
    common: &Common,
    hosts_vehicles: bool,
) -> anyhow::Result<(zenoh::Session, Arc<RunSpec>)> {
    super::bus::join(
        &common.run,
        common.mode,
        common.patience,
        &common.bus,
        hosts_vehicles,
    )
    .await
}

/// Runs a node until its run ends or a signal comes; then the session is
/// closed, so the node leaves the run at once (its token goes with it).
async fn until_stopped(
    session: &zenoh::Session,
    node: impl std::future::Future<Output = anyhow::Result<Ended>>,
) -> anyhow::Result<Ended> {
    let ended = tokio::select! {
        ended = node => ended,
        why = crate::signals::stopped() => Ok(Ended::Aborted(format!("interrupted by {why}"))),
    };
    let _ = session.close().await;
    ended
}

fn finish(ended: Ended) -> anyhow::Result<()> {
    match ended {
        Ended::Stopped => Ok(()),
        Ended::Aborted(why) => anyhow::bail!("the run was aborted: {why}"),
    }
}
