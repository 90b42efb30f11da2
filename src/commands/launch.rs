//! `platoon launch`: the run on Zenoh, with a clock, one node per vehicle and
//! a recorder.

use std::path::PathBuf;
use std::sync::Arc;

use platoon_launch::{Hosting, LaunchOptions};
use platoon_model::run::RunSpec;
use platoon_model::scenario::Scenario;
use platoon_nodes::clock::{self, ClockOptions};
use platoon_nodes::Ended;
use platoon_view::feed::Feed;
use platoon_view::picture::Origin;

use super::bus::BusArgs;
use super::{page, shared};
use crate::output;
use platoon_nodes::bus::BusOptions;

#[derive(clap::Args)]
pub struct Args {
    /// Launch file (TOML with [scenario] and [topology]).
    file: PathBuf,
    /// Override a key: `--set penetration=0.4`, `--set topology.kind=pf`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Leave these vehicles' commands to controllers outside (`3`, `3,7-9`):
    /// the launch-file key `external`. The run waits for them.
    #[arg(long, value_name = "IDS")]
    external: Option<String>,
    /// Do not host these vehicles at all (`3`, `3,7-9`): programs outside
    /// are them, publishing their states (node mode, docs/protocol.md).
    #[arg(long, value_name = "IDS")]
    outside: Option<String>,
    /// Outside observers (liveliness tokens `alive/observer/<name>`) to
    /// wait for before the first step.
    #[arg(long, value_name = "N", default_value_t = 0)]
    observers: u32,
    /// Where the vehicle nodes run: tasks, workers:K or processes.
    #[arg(long, default_value = "tasks", value_parser = clap::value_parser!(Hosting))]
    hosting: Hosting,
    /// The recording (default results/recordings/<run>.mcap).
    #[arg(long, value_name = "OUT.mcap")]
    record: Option<PathBuf>,
    /// Do not record.
    #[arg(long, conflicts_with = "record")]
    no_record: bool,
    /// Run id (default <name>-<unix ms>): the <run> of every key.
    #[arg(long)]
    run: Option<String>,
    /// Seconds a step may wait for its states before the run fails.
    #[arg(long, default_value_t = 10.0)]
    step_timeout: f64,
    /// Seconds every node has to join [default: 60 + 0.005 per vehicle].
    #[arg(long)]
    startup_timeout: Option<f64>,
    #[command(flatten)]
    bus: BusArgs,
    /// The Zenoh configuration of the worker and vehicle processes the
    /// launcher starts (their credentials; launch/secure/worker.json5)
    /// [default: the --zenoh-config, when it listens on nothing].
    #[arg(long, value_name = "FILE")]
    worker_config: Option<PathBuf>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
    /// Show the run in the browser: serves a page at ADDR [default: a free
    /// port on 127.0.0.1] and prints its URL. The page stays up after the
    /// run until Ctrl-C. It never sets the run's pace.
    #[arg(long, value_name = "ADDR", num_args = 0..=1,
          default_missing_value = page::DEFAULT_ADDRESS)]
    view: Option<std::net::SocketAddr>,
    /// With --view: start the run only once a page is open and has drawn
    /// (Ctrl-C gives up).
    #[arg(long, requires = "view")]
    view_wait: bool,
}

/// The configuration the launcher's child processes get: `--worker-config`
/// (checked like every Zenoh configuration), or the launcher's own unless
/// it listens (a child would take the launcher's port).
fn worker_config(args: &Args, bus: &BusOptions) -> anyhow::Result<Option<PathBuf>> {
    if let Some(path) = &args.worker_config {
        super::bus::check_config("--worker-config", path)?;
        return Ok(Some(path.clone()));
    }
    let Some(path) = &bus.config_file else {
        return Ok(None);
    };
    if args.hosting == Hosting::Tasks {
        return Ok(None);
    }
    // As the launcher of worker processes opens it: a router.
    let listening = BusOptions {
        mode: Some(zenoh::config::WhatAmI::Router),
        listen: Vec::new(),
        ..bus.clone()
    }
    .listen_endpoints()
    .map_err(|e| crate::bad_input(format!("--zenoh-config {}: {e:#}", path.display())))?;
    if !listening.is_empty() {
        return Err(crate::bad_input(format!(
            "--hosting {} with --zenoh-config {} (which listens on {}) needs --worker-config FILE: \
             the Zenoh configuration of the processes the launcher starts (e.g. \
             launch/secure/worker.json5)",
            args.hosting,
            path.display(),
            listening.join(", ")
        )));
    }
    Ok(Some(path.clone()))
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let mut sets = args.sets.clone();
    sets.extend(args.external.iter().map(|ids| format!("external={ids}")));
    let (scenario, launch_file) = shared::load_scenario(&args.file, &sets)?;
    let run = shared::run_id(args.run.as_deref(), &scenario.name)?;
    let options = options(&args, &scenario, &run)?;
    let spec = Arc::new(RunSpec::new(run, scenario, launch_file));
    options.check(&spec)?;
    // The children's link is TLS when the launcher listens on TLS.
    super::bus::one_zenoh_thread_if(options.bus.needs_one_thread()?);
    let view = args
        .view
        .map(|address| page::bind("--view", address))
        .transpose()?;
    crate::signals::install()?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let progress = output::Progress::new(
        spec.scenario.steps(),
        spec.scenario.dt,
        spec.roster.ring.vehicles,
    );
    // The view's sampler hears every step; its server runs beside the run.
    let (mut sampler, page) = match view {
        Some(bound) => {
            let (feed, sampler) = Feed::new(&spec, Origin::Live);
            let server = page::serve(bound, platoon_view::Source::Feed(feed.clone()))?;
            (Some(sampler), Some((feed, server)))
        }
        None => (None, None),
    };
    if let (true, Some((feed, _))) = (args.view_wait, &page) {
        eprintln!("view: waiting for a page to open and draw");
        runtime.block_on(async {
            tokio::select! {
                () = feed.first_ready_page() => Ok(()),
                why = crate::signals::stopped() => Err(anyhow::anyhow!("no run: stopped by {why} before a page was ready")),
            }
        })?;
    }
    let outcome = runtime.block_on(platoon_launch::launch(
        spec.clone(),
        &options,
        |done| {
            progress.set(done.step);
            if let Some(sampler) = &mut sampler {
                sampler.step(done.step, done.states, done.metrics);
            }
        },
        crate::signals::stopped(),
    ));
    progress.finish();
    let result = report(&args, outcome);
    if let Some((feed, server)) = page {
        let (ended, what) = match &result {
            Ok(()) => (
                Ended::Stopped,
                "the run is over; the page shows its end".into(),
            ),
            Err(e) => (
                Ended::Aborted(format!("{e:#}")),
                format!("the run failed ({e:#}); the page shows how far it got"),
            ),
        };
        page::end_feed(&feed, &ended);
        runtime.block_on(page::after_run(server, &ended, &what))?;
    }
    result
}

/// The launch options the command line gives for run `run` of `scenario`.
fn options(args: &Args, scenario: &Scenario, run: &str) -> anyhow::Result<LaunchOptions> {
    let record = (!args.no_record).then(|| {
        args.record
            .clone()
            .unwrap_or_else(|| shared::default_recording(run))
    });
    let startup_timeout = match args.startup_timeout {
        Some(seconds) => shared::timeout("startup-timeout", seconds)?,
        None => clock::startup_timeout(scenario.vehicle_count()),
    };
    let outside = match &args.outside {
        None => Vec::new(),
        Some(text) => platoon_launch::parse_vehicles(text, scenario.vehicle_count() as usize)
            .map_err(|e| crate::bad_input(format!("--outside {text}: {e}")))?,
    };
    let bus = args.bus.options(None)?;
    let worker_config = worker_config(args, &bus)?;
    Ok(LaunchOptions {
        hosting: args.hosting,
        record,
        bus,
        worker_config,
        clock: ClockOptions {
            startup_timeout,
            step_timeout: shared::timeout("step-timeout", args.step_timeout)?,
            observers: args.observers,
        },
        executable: std::env::current_exe()?,
        outside,
    })
}

/// What the launch prints at its end: the rate, warnings, the recording and
/// the summary.
fn report(args: &Args, outcome: anyhow::Result<platoon_launch::Outcome>) -> anyhow::Result<()> {
    let outcome = outcome?;
    output::rate(
        outcome.summary.steps,
        outcome.summary.duration,
        outcome.summary.vehicles,
        outcome.elapsed,
    );
    if outcome.malformed > 0 {
        eprintln!(
            "warning: {} malformed messages on the run's topics were ignored",
            outcome.malformed
        );
    }
    if let Some(recording) = &outcome.recording {
        eprintln!(
            "recording: {} ({} messages)",
            recording.path.display(),
            recording.messages
        );
    }
    output::summary(&outcome.summary, args.json)
}
