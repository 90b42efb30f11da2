//! `platoon replay`: a recording back on Zenoh, or some of its vehicles live
//! inside the recorded traffic (`--live`).

use std::path::PathBuf;
use std::time::Duration;

use platoon_launch::replay::{self, ReplayOptions};
use serde::Serialize;

use super::bus::BusArgs;
use super::recording::recording_error;
use crate::output;

#[derive(clap::Args)]
pub struct Args {
    /// The recording.
    recording: PathBuf,
    /// Speed-up of the recorded timing (0: as fast as possible).
    #[arg(long, default_value_t = 1.0)]
    rate: f64,
    /// Start at this simulated time (s).
    #[arg(long, default_value_t = 0.0)]
    start: f64,
    /// Only topics intersecting this Zenoh key expression, e.g. `platoon/*/vehicle/3/state`.
    #[arg(long)]
    topics: Option<String>,
    /// Play again and again (Ctrl-C stops).
    #[arg(long = "loop")]
    looped: bool,
    /// Publish under this run id.
    #[arg(long)]
    run: Option<String>,
    /// Seconds to wait for a subscriber before playing.
    #[arg(long, default_value_t = 2.0)]
    wait: f64,
    /// Run these vehicles live (`3`, `3-6`, `3,5,9`), the others played back.
    #[arg(long, value_name = "IDS")]
    live: Option<String>,
    /// With --live: override how the live vehicles drive (strategy, topology.kind).
    #[arg(long = "set", value_name = "KEY=VALUE", requires = "live")]
    sets: Vec<String>,
    /// With --live: record the selective replay.
    #[arg(long, value_name = "OUT.mcap", requires = "live")]
    record: Option<PathBuf>,
    /// With --live: print the result as JSON.
    #[arg(long, requires = "live")]
    json: bool,
    #[command(flatten)]
    bus: BusArgs,
}

fn parse_ids(text: &str) -> anyhow::Result<Vec<u32>> {
    platoon_launch::parse_vehicles(text, platoon_model::keys::MAX_VEHICLES as usize)
        .map_err(|e| crate::bad_input(format!("--live {text}: {e:#}")))
}

#[derive(Serialize)]
struct LiveReport {
    live: Vec<u32>,
    note: &'static str,
    live_figures: platoon_model::metrics::Figures,
    summary: platoon_model::engine::Summary,
}

const NOTE: &str = "the recorded vehicles do not react to the live ones";

/// The live vehicles' figures, as JSON or a table.
fn print_live(report: &LiveReport, json: bool) -> anyhow::Result<()> {
    if json {
        outln!("{}", serde_json::to_string(report)?);
        return Ok(());
    }
    let f = &report.live_figures;
    outln!(
        "live vehicles {:?} ({} inside the recorded traffic)",
        report.live,
        report.summary.strategy
    );
    outln!("  mean speed  {:.3} m/s", f.mean_speed);
    outln!(
        "  fuel        {}",
        f.fuel_g_per_km
            .map_or("undefined".into(), |x| format!("{x:.2} g/km"))
    );
    outln!("  collisions  {}", f.collisions);
    outln!("  min gap     {:.3} m", f.min_gap);
    Ok(())
}

pub fn main(args: Args) -> anyhow::Result<()> {
    if !(args.rate.is_finite() && args.rate >= 0.0) {
        return Err(crate::bad_input(format!(
            "--rate {} is invalid: expected a speed-up >= 0",
            args.rate
        )));
    }
    for (flag, seconds) in [("--start", args.start), ("--wait", args.wait)] {
        if Duration::try_from_secs_f64(seconds).is_err() {
            return Err(crate::bad_input(format!(
                "{flag} {seconds} is invalid: expected seconds >= 0"
            )));
        }
    }
    if let Some(pattern) = &args.topics {
        super::bus::check_key_expr("--topics", pattern)?;
    }
    // Fail on a bad file before any network set-up.
    let recorded = platoon_recordings::RecordingReader::open(&args.recording)
        .map_err(recording_error)?
        .spec()
        .clone();
    let bus = args.bus.options(None)?;
    super::bus::one_zenoh_thread_if(bus.needs_one_thread()?);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    crate::signals::install()?;
    let cancel = crate::signals::stopped();
    if let Some(live) = &args.live {
        let ids = parse_ids(live)?;
        let s = &recorded.scenario;
        let progress = output::Progress::new(s.steps(), s.dt, recorded.roster.ring.vehicles);
        let outcome = runtime.block_on(replay::replay_live(
            &args.recording,
            ids,
            &args.sets,
            args.record.clone(),
            &bus,
            |done| progress.set(done.step),
            cancel,
        ));
        progress.finish();
        let outcome = outcome?;
        eprintln!("note: {NOTE}");
        if let Some(r) = &outcome.recording {
            eprintln!("recording: {} ({} messages)", r.path.display(), r.messages);
        }
        let report = LiveReport {
            live: outcome.live_ids,
            note: NOTE,
            live_figures: outcome.live,
            summary: outcome.summary,
        };
        return print_live(&report, args.json);
    }
    let options = ReplayOptions {
        rate: args.rate,
        start: args.start,
        topics: args.topics.clone(),
        looped: args.looped,
        run: args.run.clone(),
        wait: Duration::try_from_secs_f64(args.wait)?,
        bus,
    };
    let report = runtime.block_on(replay::replay(&args.recording, &options, cancel))?;
    eprintln!(
        "replayed {} messages as run {} ({} pass(es))",
        report.messages, report.run, report.passes
    );
    Ok(())
}
